"""Closed-loop receding-horizon guidance of the dive (delay-aware, docs/guidance.md).

At every control period the loop measures the plant's state (with seeded noise if configured),
takes the plant's actual past from the simulator's history buffer, re-solves the REMAINING
manoeuvre from there and applies the new plan's deflections until the next period:

- **Choice: shrinking-horizon minimum time** to the same end conditions as the nominal dive
  (depth y0 - depth, level: Theta = theta = omega = 0, deflections back at the planner's trim),
  J = t_f of the remaining horizon. It needs no reference trajectory (a tracking formulation
  would have to decide what to track once the plant is off the plan) and it is the nominal
  problem itself, restarted from now.
- **Built once.** :class:`RecedingHorizon` is one :class:`~supercav.tdgpm.Solver` on one
  parametric problem: local time t = 0 is "now"; the initial state (8 values: the 6 vehicle
  states and the 2 commanded deflections) and the past over the cavity window [-H, 0],
  H = 2L/V_min, are runtime parameters. The past is a Chebyshev series of degree
  ``history_degree`` per state in tau = 2 s / H + 1 (s clamped to [-H, 0]) whose coefficients
  are parameters, fitted to the plant's history buffer at Chebyshev points. x is taken relative to
  the current x (the dynamics are invariant to it). The dynamics are the dive's
  (``dive._dive_functions``, smoothed contact of the last stage's width).
- **Warm start: shift.** Each re-solve starts from the previous step's primal-dual point with
  the primal replaced by the previous plan shifted by one period (its trajectory from "now" to its
  end, re-sampled on the new horizon's nodes).
- **Applied controls.** The commanded deflections follow the new plan's deflection polynomials
  (states of the rate formulation, so the command is continuous) until the next period. When the
  plan's remaining time is at most ``final_hold`` x period, the loop applies it to its end and
  stops: the end of that plan is the end of the manoeuvre.
- **Model correction.** The planner's dynamics carry z' += b_z + a_z (alpha + delta_F) for
  z = V, Theta, omega (the fins' incidence: the measured plant-model difference of a cavitation
  number or fin error is affine in it), with b, a estimated every period by recursive least
  squares from the applied plan's prediction error (:class:`_ModelCorrection`); with
  measurement noise the planner gets each coefficient shrunk by its confidence
  (``correction_shrink``: a minimum-time planner exploits a noisy point estimate).
- **A failed solve** (IPOPT not converged, or an exception) does not stop the loop: it is
  retried as a continuation in the parameters from the previous plan's prediction of now to
  the measured state (``retry = "continuation"``; a failed pre-launch plan likewise from the
  nominal start); if that fails too the step is counted as failed, the previous plan keeps
  being applied (shifted; after its end, the trim deflections are held) and the next step
  re-solves from the last converged solution (a staged retry with a lagged correction, a retry
  with the model correction off, from a cold start, or none are options: ``retry``).

The plant is ``flight.simulate`` with the EXACT contact model and a vehicle whose parameters
differ from the planner's (:class:`GuidanceConfig`: mass, inertia, cavitation number, cavitator
drag coefficient, fin lift (fin chord) as relative errors), initial offsets, vertical force
pulses through the mass centre (``simulate(..., external_force=...)``), seeded measurement noise
and an actuator delay. The nominal plan replayed open loop in the same plant is the comparison.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..dde import InitialHistory
from ..manoeuvres.dive import DiveConfig, DivePlanner, DiveResult
from ..manoeuvres.flight import simulate
from ..vehicle import level_flight_history
from .config import _DEG, GuidanceConfig, plant_params
from .estimation import _ModelCorrection, _StateFilter
from .horizon import (
    RecedingHorizon,
    _correction_key,
    _predicted_parameters,
    _prelaunch_retry,
    _state_key,
)
from .plant import ActuatorModel, Actuators, _Command, _ForceProfile, _initial_state
from .policy import Linearisation, PlanFeedback


@dataclass(frozen=True)
class StepRecord:
    """One control period: start time [s], solve time [s], IPOPT iterations and status, whether
    the plan was replaced (``action`` "new plan") or the previous one held, the plan's remaining
    time [s]."""

    t: float
    solve_s: float
    iterations: int
    status: str
    success: bool
    action: str
    remaining_s: float
    # the model correction this step's plan used: biases (V', Theta', omega') and slopes per rad
    # of the fins' incidence
    correction: tuple = ()
    solve_cpu_s: float = float("nan")  # CPU time of the step's solve(s) [s] (process time)



@dataclass(frozen=True, eq=False)
class GuidanceResult:
    """One closed-loop run (see :func:`run_guidance`); ``summary()`` is the report."""

    dive: DiveConfig
    config: GuidanceConfig
    nominal: DiveResult
    t: np.ndarray  # closed loop output times [s]
    x: np.ndarray  # plant states (k, 6)
    u: np.ndarray  # fin deflections (k, 2) [rad]
    h0: np.ndarray  # transom immersion [m]
    open_loop: Any  # SimulationResult of the nominal plan in the same plant
    steps: tuple[StepRecord, ...]
    final_time: float
    errors: dict
    open_loop_errors: dict
    status: str
    message: str
    build_time: float
    target: dict = field(default_factory=dict)
    actuators: dict = field(default_factory=dict)  # largest command / flown vs bounds
    open_loop_actuators: dict = field(default_factory=dict)
    plant_time: float = float("nan")  # s, the plant's own minimum time (the oracle)

    @property
    def solve_times(self) -> np.ndarray:
        return np.array([s.solve_s for s in self.steps], dtype=float)

    @property
    def solve_cpu_times(self) -> np.ndarray:
        return np.array([s.solve_cpu_s for s in self.steps], dtype=float)

    def summary(self) -> dict:
        st = self.solve_times
        b = self.dive.bounds
        tf_nom = float(self.nominal.solution.tf)
        failed = [s for s in self.steps if not s.success]
        q = (lambda f: float(f(st))) if st.size else (lambda f: float("nan"))
        return {
            "status": self.status,
            "message": self.message,
            "depth_m": float(self.dive.depth),
            "final_time_s": float(self.final_time),
            "nominal_time_s": tf_nom,
            "time_ratio": float(self.final_time / tf_nom),
            "plant_time_s": float(self.plant_time),
            "plant_time_ratio": float(self.final_time / self.plant_time),
            "depth_error_m": self.errors["depth_m"],
            "pitch_error_deg": self.errors["pitch_deg"],
            "path_angle_error_deg": self.errors["path_angle_deg"],
            "pitch_rate_error_degps": self.errors["pitch_rate_degps"],
            "deflection_error_deg": self.errors["deflection_deg"],
            "max_immersion_m": float(np.max(self.h0)) if self.h0.size else 0.0,
            "max_deflection_deg": [float(np.max(np.abs(self.u[:, k]))) / _DEG for k in (0, 1)],
            "deflection_bound_deg": [b.delta_N_max / _DEG, b.delta_F_max / _DEG],
            "max_rate_degps": self.errors["max_rate_degps"],
            "rate_bound_degps": [b.rate_N_max / _DEG, b.rate_F_max / _DEG],
            "open_loop": {"depth_error_m": self.open_loop_errors["depth_m"],
                          "pitch_error_deg": self.open_loop_errors["pitch_deg"],
                          "max_immersion_m": self.open_loop_errors["max_immersion_m"],
                          "success": self.open_loop_errors["success"]},
            "steps": len(self.steps),
            "failed_steps": len(failed),
            "failures": [{"t_s": s.t, "status": s.status, "action": s.action} for s in failed],
            "step_solve_s": {"median": q(np.median), "p95": q(lambda a: np.percentile(a, 95)),
                             "max": q(np.max)},
            "step_solve_cpu_s": _quantiles(self.solve_cpu_times),
            # in flight (the pre-launch plan, step 0, is made before the manoeuvre starts)
            "inflight_step_cpu_s": _quantiles(self.solve_cpu_times[1:], p99=True),
            "fallback_steps": sum(1 for s in self.steps if s.action.startswith("fallback")),
            "actuators": dict(self.actuators),
            "step_iterations_median": float(np.median([s.iterations for s in self.steps]))
            if self.steps else float("nan"),
            "horizon": {"nodes": self.config.nodes, "breaks": list(self.config.breaks),
                        "bound_points": self.config.bound_points,
                        "history_degree": self.config.history_degree,
                        "ipopt_tol": self.config.ipopt_tol, "period_s": self.config.period},
            "planner_cavity": self.config.cavity,
            "build_time_s": float(self.build_time),
        }

    def trajectory_table(self) -> tuple[list[str], list[list[float]]]:
        header = ["t_s", "x_m", "y_m", "V_mps", "Theta_rad", "theta_rad", "omega_radps",
                  "delta_N_rad", "delta_F_rad", "h0_m"]
        rows = np.column_stack([self.t, self.x, self.u, self.h0]).tolist()
        return header, rows


def _quantiles(a, p99: bool = False) -> dict:
    a = np.asarray(a, dtype=float)
    keys = ("median", "p95", "p99", "max") if p99 else ("median", "p95", "max")
    if not a.size:
        return {k: float("nan") for k in keys}
    out = {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
           "max": float(np.max(a))}
    if p99:
        out["p99"] = float(np.percentile(a, 99))
    return {k: out[k] for k in keys}


def _end_errors(x_end, u_end, target, rate_max: float = float("nan")) -> dict:
    return {"depth_m": float(x_end[1] - target["y"]),
            "path_angle_deg": float(x_end[3]) / _DEG,
            "pitch_deg": float(x_end[4]) / _DEG,
            "pitch_rate_degps": float(x_end[5]) / _DEG,
            "deflection_deg": float(np.max(np.abs(np.asarray(u_end) - target["u"]))) / _DEG,
            "max_rate_degps": rate_max}



def run_guidance(dive: DiveConfig | None = None, config: GuidanceConfig | None = None, *,
                 planner: DivePlanner | None = None, nominal: DiveResult | None = None,
                 horizon: RecedingHorizon | None = None, record: list | None = None,
                 plant_time: float | None = None) -> GuidanceResult:
    """Fly the dive closed loop in the perturbed plant (module docstring) and replay the nominal
    plan open loop in the same plant. ``planner``, ``nominal`` and ``horizon`` may be passed to
    reuse them between runs (their dive config must be ``dive``). ``plant_time``: the plant's
    own minimum time (:func:`plant_minimum_time`; computed when needed and not given). Never
    raises for a failed solve or simulation: the status says so."""
    dive = DiveConfig(depth=20.0, mesh="paper") if dive is None else dive
    g = GuidanceConfig() if config is None else config
    tic = time.perf_counter()
    if nominal is None:
        planner = DivePlanner(dive) if planner is None else planner
        nominal = planner.solve()
    tr = nominal.trim
    if horizon is None:
        horizon = RecedingHorizon(dive, tr, nominal, g.nodes, g.history_degree, g.cavity,
                                  g.ipopt_tol, g.breaks, g.bound_points, g.max_solve_cpu_s,
                                  g.bias_time_s, g.max_iter, g.rate_weight, jit=g.jit,
                                  bound_controls=g.bound_controls)
    build_time = time.perf_counter() - tic
    u_trim = np.array([tr.delta_N, tr.delta_F], dtype=float)
    target = {"y": dive.y0 - dive.depth, "u": u_trim}
    params = plant_params(dive, g)
    force = _ForceProfile(g.disturbances) if g.disturbances else None
    thrust = float(tr.thrust)
    x0 = _initial_state(dive, tr, g)
    history0 = InitialHistory(level_flight_history(float(x0[2]), float(x0[1]), float(x0[4]),
                                                   0.0, 0.0), vectorized=True)
    sim_kw = {"params": params, "thrust": thrust, "samples": g.plant_samples,
              "external_force": force}
    tf_nom = float(nominal.solution.tf)
    degree = horizon.max_degree + 1

    # ---- open loop: the nominal plan's deflections in the same plant
    ol_cmd = _Command(u_trim)
    ol_cmd.add(0.0, tf_nom, nominal.solution)
    try:
        ol_act = Actuators(ActuatorModel.for_dive(dive, g), u_trim)
        ol = simulate(ol_act.fly(ol_cmd, 0.0, tf_nom, max(dive.nodes[-1], 2) + 1),
                      x0, (0.0, tf_nom), history=history0, **sim_kw)
        ol_err = _end_errors(ol.x[-1], ol.u[-1], target)
        ol_actuators = ol_act.extremes()
        ol_err.update(max_immersion_m=float(np.max(ol.h0)), success=bool(ol.success))
    except Exception as exc:  # noqa: BLE001 - the comparison must not stop the run
        ol, ol_actuators = None, {}
        ol_err = {"depth_m": float("nan"), "pitch_deg": float("nan"),
                  "max_immersion_m": float("nan"), "success": False, "error": str(exc)}

    # ---- closed loop
    rng = np.random.default_rng(g.seed)
    noise = np.array([0.0, g.noise_depth_m, g.noise_speed_mps, g.noise_angle_deg * _DEG,
                      g.noise_angle_deg * _DEG, g.noise_rate_degps * _DEG])
    cmd = _Command(u_trim)
    act = Actuators(ActuatorModel.for_dive(dive, g), u_trim)
    it_cpu = None  # s, running estimate of the CPU time of one in-flight IPOPT iteration
    lin = None  # the fallback's linearisation (built at the first step without a new plan)
    feedback = None  # the fallback's time-varying LQR of the plan being held
    plan = None  # the plan being applied (a Solution in local time) and its start time
    plan_t0 = 0.0
    plan_params: dict = {}
    last_ok = None  # the last converged solution (warm start)
    last_ok_t0 = 0.0
    acceptable = None if g.acceptable_tol is None else {
        "ipopt.acceptable_tol": g.acceptable_tol, "ipopt.acceptable_iter": g.acceptable_iter,
        "ipopt.acceptable_constr_viol_tol": g.ipopt_tol, "ipopt.acceptable_dual_inf_tol": 1e10,
        "ipopt.acceptable_compl_inf_tol": g.ipopt_tol, "ipopt.acceptable_obj_change_tol": 1e20}
    # per-sample standard deviation of the measured prediction-error rates of V, Theta, omega
    # from the measurement noise (a difference of two measurements over one period)
    noise_rate = math.sqrt(2.0) * noise[[2, 3, 5]] / g.period
    corr = _ModelCorrection(g.correction, g.correction_forgetting, dive.bounds.alpha_max,
                            g.outlier_sigma, g.outlier_run, noise_rate)
    filt = _StateFilter(noise, [0.0, g.process_depth_m, g.process_speed_mps,
                                g.process_path_angle_deg * _DEG, g.process_pitch_deg * _DEG,
                                g.process_rate_degps * _DEG]) if g.estimator == "kalman" else None
    t, hist, x_now = 0.0, history0, x0.copy()
    ts, xs, us, hs = [], [], [], []
    steps: list[StepRecord] = []
    status, message = "reached", ""
    t_max = g.max_time_factor * tf_nom
    done = False
    while not done:
        # measure
        x_meas = x_now + noise * rng.standard_normal(6)
        x_meas[0] = x_now[0]
        # the fins' measured positions (what the actuators fly; the command when no limit,
        # lag, delay or quantisation acts)
        u_cmd = act.delta.copy()
        # the applied plan's prediction of now (from the previous estimate)
        pred_now = None
        if plan is not None and t > plan_t0 and t - plan_t0 <= float(plan.tf) + 1e-9:
            pred_now = np.asarray(plan.state(t - plan_t0), dtype=float).reshape(-1)[:6]
        x_est = x_meas if filt is None else \
            filt.update(x_meas, pred_now, (t - plan_t0) / g.period if plan else 1.0)
        s_fit = t + horizon.fit_points()
        if t > 0:
            past = np.asarray(hist(s_fit), dtype=float).reshape(-1, 6)
        else:  # before the first period the past is the initial function (level flight)
            past = np.column_stack([np.broadcast_to(np.asarray(v, dtype=float), s_fit.shape)
                                    for v in history0.fn(s_fit)])
        past[:, 0] -= x_now[0]
        # the measured past is consistent with the measured now: the window carries this
        # period's measurement error (an error constant over the 60 ms window). Without it a
        # 1 mm depth error is a fake 1 mm offset between the hull and its own cavity, as large
        # as the tail's clearance (docs/guidance.md)
        past += (x_est - x_now)[None, :]
        state8 = horizon.clip_state(np.concatenate([x_est, u_cmd]))
        # model correction: the last plan's prediction error over the last period
        if plan is not None and steps and steps[-1].success and t > plan_t0:
            dt = t - plan_t0
            pred = np.asarray(plan.state(np.array([0.25, 0.5, 0.75, 1.0]) * dt),
                              dtype=float).reshape(-1, 8)
            alpha_mean = float(np.mean(pred[:3, 4] - pred[:3, 3] + pred[:3, 7]))
            err = (x_meas[[2, 3, 5]] - pred[-1, [2, 3, 5]]) / dt
            used = np.array([plan_params[k] + plan_params[k.replace("bias", "slope")]
                             * alpha_mean for k in ("bias_V", "bias_Theta", "bias_omega")])
            corr.update(alpha_mean, err, used)
        p = horizon.parameters(state8, horizon.fit_past(past),
                               *corr.coefficients("telescoped" if g.correction_shrink and
                                                  g.shrink_telescoped else g.correction_shrink))
        if g.deflection_margin > 0:
            # the planner's deflection bounds held back by the margin (the plan's deflections
            # may exceed them between the bound points; the actuators saturate at the full
            # bounds); the fins' measured positions moved inside them
            _margin(p, state8, dive.bounds, g.deflection_margin)
        pred_state8 = None
        if pred_now is not None:
            pred_state8 = horizon.clip_state(np.concatenate([pred_now[:6], u_cmd]))
        p_used = p
        guess = None
        if last_ok is not None:
            guess = horizon.shifted(last_ok, t - last_ok_t0, p) or last_ok
        elif plan is None:
            guess = nominal.solution
        tic, cpu0 = time.perf_counter(), time.process_time()
        st = ""
        forced = steps and any(a - 1e-9 <= t < a + d - 1e-9 for a, d in g.fail_windows)
        try:
            if forced:  # fault injection (tests, docs): this step has no new plan
                raise _ForcedFailure("forced failure (fail_windows)")
            # the first plan is made before the manoeuvre starts (the vehicle is still in its
            # level flight): no CPU cap; in flight every attempt is capped
            caps = [c for c in (g.max_solve_cpu_s, g.max_step_cpu_s) if c is not None]
            if steps:
                cap = min(caps) if caps else None
                iters = g.max_iter
                if g.max_step_cpu_s is not None and g.predictive_cap and it_cpu is not None:
                    # the predictive cap: no iteration is started that cannot end before the
                    # step's deadline (one iteration's CPU time, a running estimate, is kept
                    # back from the cap; the iteration count likewise)
                    cap = max(0.01, math.floor((cap - it_cpu) * 100) / 100)
                    iters = max(1, min(iters, int((g.max_step_cpu_s - it_cpu) / it_cpu)))
                horizon.set_limits(cap, iters, acceptable)
            else:
                horizon.set_limits(None, 1000)
            sol = horizon.solve(p, guess)
            ok, st, its = bool(sol.success), str(sol.status), int(sol.iterations)
            if not ok and not steps:
                sol, ok, st, its = _prelaunch_retry(horizon, p, guess, sol, st, its)
            retry = g.retry
            if not ok and steps and g.max_step_cpu_s is not None:
                left = math.floor((g.max_step_cpu_s - (time.process_time() - cpu0)) * 100) / 100
                if left >= 0.02:
                    horizon.set_limits(min([left, *caps]), g.max_iter, acceptable)
                else:  # the step fails: the previous plan is held below
                    retry = "none"
                    st = f"{st}; no retry (step CPU budget {g.max_step_cpu_s:g} s spent)"
            if not ok and last_ok is not None and retry == "cold":
                cold = horizon.shifted(last_ok, t - last_ok_t0, p, as_dict=True)
                if cold is not None:
                    sol = horizon.solve(p, cold, warm=False)
                    ok = bool(sol.success)
                    st = f"{st}; cold retry: {sol.status}"
                    its += int(sol.iterations)
            elif not ok and retry == "staged" and pred_state8 is not None and plan_params:
                # the staged retry (docs/guidance.md "When a solve fails"): from the applied
                # plan's own prediction of now and the correction that plan was made with (where
                # the shifted plan is nearly optimal), to the measured state with that
                # correction, then to half and all of the new correction; the last converged
                # stage from the MEASURED state is flown (a plan on a lagging correction)
                p_pred = _predicted_parameters(horizon, pred_state8, state8, past)
                is_corr = _correction_key
                p_old = {k: plan_params[k] if is_corr(k) else p[k] for k in p}
                p_half = {k: 0.5 * (plan_params[k] + p[k]) if is_corr(k) else p[k] for k in p}
                stages = [(_inside_margin({k: p_pred[k] if _state_key(k) or k == "alpha_excess"
                                           else p_old[k] for k in p}), "predicted"),
                          (p_old, "measured, lagged correction"),
                          (p_half, "measured, half the new correction"), (p, "measured")]
                sols, st_c, its_c = horizon.staged([q for q, _ in stages], guess,
                                                   None if g.max_step_cpu_s is None
                                                   else cpu0 + g.max_step_cpu_s)
                its += its_c
                st = f"{st}; staged retry: " + ", ".join(
                    f"{stages[i][1]} {s_.status}" for i, s_ in enumerate(sols)) + st_c
                good = [i for i, s_ in enumerate(sols) if s_.success and i >= 1]
                if good:  # the last stage from the measured state that converged
                    i = good[-1]
                    sol, ok, p_used = sols[i], True, stages[i][0]
                    if i < len(stages) - 1:
                        st = f"{st}; flown: {stages[i][1]}"
                elif sols:
                    sol = sols[-1]
            elif not ok and retry == "continuation" and pred_state8 is not None:
                # a state jump: from the previous plan's own prediction of now (the measured
                # past shifted to end there), where the shifted plan is nearly optimal, to the
                # measured state in continuation steps
                # (only its state and past: everything else, the correction included, is p's)
                p_pred = _predicted_parameters(horizon, pred_state8, state8, past)
                p_pred = _inside_margin({k: p_pred[k] if _state_key(k) else p[k] for k in p})
                sol_c, st_c, its_c = horizon.continuation(
                    p_pred, p, guess, g.retry_continuation,
                    None if g.max_step_cpu_s is None else cpu0 + g.max_step_cpu_s)
                sol = sol if sol_c is None else sol_c
                ok = sol_c is not None and bool(sol_c.success)
                st = f"{st}; continuation from the predicted state: {st_c}"
                its += its_c
            elif not ok and retry == "uncorrected" and g.correction != "none":
                p_used = horizon.parameters(state8, horizon.fit_past(past))
                sol = horizon.solve(p_used, guess)
                ok = bool(sol.success)
                st = f"{st}; uncorrected retry: {sol.status}"
                its += int(sol.iterations)
        except _ForcedFailure as exc:
            sol, ok, st, its = None, False, str(exc), 0
        except Exception as exc:  # noqa: BLE001 - a failed step must not stop the loop
            sol, ok, st, its = None, False, f"{st}; exception: {exc}" if st else \
                f"exception: {exc}", -1
        solve_s = time.perf_counter() - tic
        solve_cpu_s = time.process_time() - cpu0
        if steps and its > 0:  # running estimate of one IPOPT iteration's CPU time
            one = solve_cpu_s / its
            it_cpu = one if it_cpu is None else 0.8 * it_cpu + 0.2 * one
        if record is not None:  # for diagnosis: what each step solved
            record.append({"t": t, "parameters": p, "guess": guess, "solution": sol,
                           "x_true": x_now.copy(), "x_meas": x_meas.copy(),
                           "x_est": np.asarray(x_est, dtype=float).copy()})
        if ok:
            plan, plan_t0, plan_params = sol, t, p_used
            last_ok, last_ok_t0 = sol, t
            action = "new plan"
            cmd.add(t, t + float(sol.tf), sol)
            feedback = None
        elif plan is not None and g.fallback == "lqr":
            # never open loop: the previous plan with the time-varying LQR of its linearisation
            # (guidance.policy)
            try:
                if feedback is None:
                    lin = Linearisation(horizon) if lin is None else lin
                    feedback = PlanFeedback(lin, plan, plan_t0, plan_params,
                                            min(g.fallback_period, g.period), t, dive.bounds)
                piece, v_fb = feedback.piece(t, x_est, u_cmd)
                cmd.add(t, t + piece.tf, piece)
                action = "fallback: previous plan + LQR"
            except Exception as exc:  # noqa: BLE001 - then the plan is held as it is
                action = f"held previous plan (fallback failed: {exc})"
        else:
            action = "held previous plan" if plan is not None else "held trim"
        remaining = (plan_t0 + float(plan.tf) - t) if plan is not None else float("nan")
        steps.append(StepRecord(t=float(t), solve_s=solve_s, iterations=its, status=st,
                                success=ok, action=action, remaining_s=float(remaining),
                                correction=tuple(float(v) for v in
                                                 np.concatenate(corr.coefficients())),
                                solve_cpu_s=solve_cpu_s))
        if plan is not None and remaining <= g.final_hold * g.period:
            t_next, done = plan_t0 + float(plan.tf), True
        else:
            t_next = t + g.period
        if t_next >= t_max:
            t_next, done = t_max, True
            status, message = "missed", f"the loop reached {t_max:.3f} s without ending"
        if g.stop_at_s is not None and t_next >= g.stop_at_s and not done:
            t_next, done = g.stop_at_s, True
            status, message = "missed", f"stopped at {g.stop_at_s:g} s (stop_at_s)"
        if t_next <= t + 1e-9:
            t_next = t + 1e-6
        # the plant over [t, t_next]; while the fallback flies, its feedback is updated every
        # fallback_period (an inner loop: measure, correct, fly)
        sub = [t, t_next]
        if action.startswith("fallback") and g.fallback_period < g.period:
            n_sub = max(1, int(round((t_next - t) / g.fallback_period)))
            sub = list(np.linspace(t, t_next, n_sub + 1))
        failed_sim = False
        for k_sub, (ta, tb) in enumerate(zip(sub[:-1], sub[1:], strict=True)):
            if k_sub > 0:  # re-measure and correct (the first sub-step's command is set)
                x_sub = x_now + noise * rng.standard_normal(6)
                x_sub[0] = x_now[0]
                try:
                    piece, v_fb = feedback.piece(ta, x_sub, act.delta)
                    cmd.add(ta, ta + piece.tf, piece)
                except Exception:  # noqa: BLE001 - keep the last correction
                    pass
            try:
                res = simulate(act.fly(cmd, ta, tb, degree),
                               None if ta > 0 else x0, (ta, tb),
                               history=hist if ta > 0 else history0, **sim_kw)
            except Exception as exc:  # noqa: BLE001
                status, message = "failed", f"plant simulation raised at t = {ta:.3f} s: {exc}"
                failed_sim = True
                break
            if not res.success:
                status, message = "failed", f"plant simulation failed at t = {ta:.3f} s: " \
                                            f"{res.message}"
                failed_sim = True
                break
            sl = slice(1, None) if ts else slice(None)
            ts.append(res.t[sl])
            xs.append(res.x[sl])
            us.append(res.u[sl])
            hs.append(res.h0[sl])
            hist, t, x_now = res.history, float(res.t[-1]), res.x[-1].copy()
        if failed_sim:
            break

    T = np.concatenate(ts) if ts else np.zeros(0)
    X = np.concatenate(xs) if xs else np.zeros((0, 6))
    U = np.concatenate(us) if us else np.zeros((0, 2))
    H0 = np.concatenate(hs) if hs else np.zeros(0)
    rates = np.abs(np.diff(U, axis=0)) / np.maximum(np.diff(T), 1e-12)[:, None] \
        if T.size > 1 else np.zeros((0, 2))
    rmax = [float(np.max(rates[:, k])) / _DEG if rates.size else 0.0 for k in (0, 1)]
    if X.shape[0]:
        err = _end_errors(X[-1], U[-1], target, rmax)
    else:
        err = _end_errors(np.full(6, np.nan), np.full(2, np.nan), target, rmax)
    if not any(s.success for s in steps):
        status, message = "failed", "no re-solve converged: " + (message or "no plan")
    elif status == "reached":
        checks = [("depth", abs(err["depth_m"]), g.depth_tol_m, "m"),
                  ("pitch", abs(err["pitch_deg"]), g.pitch_tol_deg, "deg"),
                  ("deflection", err["deflection_deg"], g.deflection_tol_deg, "deg"),
                  ]
        ext = act.extremes()
        for k, name in ((0, "delta_N"), (1, "delta_F")):
            checks.append((f"{name} command", ext["max_command_deg"][k] / ext[
                "deflection_bound_deg"][k] - 1.0, g.command_tol, "(relative, over bound)"))
            checks.append((f"{name} rate command", ext["max_command_rate_degps"][k] / ext[
                "rate_bound_degps"][k] - 1.0, g.command_tol, "(relative, over bound)"))
        if g.time_reference == "plant":
            if plant_time is None:
                plant_time = plant_minimum_time(dive, g)
            checks.append(("time vs the plant's own optimum", t / plant_time - 1.0
                           if math.isfinite(plant_time) else float("inf"), g.plant_time_tol,
                           "(relative)"))
        else:
            checks.append(("time", abs(t / tf_nom - 1.0), g.time_tol, "(relative)"))
        bad = [c for c in checks if not c[1] <= c[2]]
        if bad:
            status = "missed"
            message = "; ".join(f"{n} error {v:.4g} {u} > {tol:.4g}" for n, v, tol, u in bad)
        else:
            message = "end conditions reached within tolerance"
    return GuidanceResult(dive=dive, config=g, nominal=nominal, t=T, x=X, u=U, h0=H0,
                          open_loop=ol, steps=tuple(steps), final_time=float(t), errors=err,
                          open_loop_errors=ol_err, status=status, message=message,
                          build_time=build_time, target=target, actuators=act.extremes(),
                          open_loop_actuators=ol_actuators,
                          plant_time=float("nan") if plant_time is None else float(plant_time))


def plant_minimum_time(dive: DiveConfig, g: GuidanceConfig) -> float:
    """The oracle of "reached": the plant's own minimum time, the same dive solved with the
    plant's TRUE parameters (its own trim) from its true start (the depth and speed offsets; a
    pitch offset is not represented: the dive starts level), by the dive planner. NaN when that
    solve does not converge."""
    from dataclasses import replace

    try:
        own = DivePlanner(replace(dive, params=plant_params(dive, g))).solve(
            depth=dive.depth - g.offset_depth_m, speed=dive.speed + g.offset_speed_mps)
    except Exception:  # noqa: BLE001 - no oracle: the run cannot be judged on time
        return float("nan")
    return float(own.solution.tf) if own.success else float("nan")


def _margin(p: dict, state8, bounds, margin: float) -> None:
    """Hold the planner's deflection bounds ``margin`` (relative) inside the vehicle's (in the
    parameter mapping ``p``) and move the initial deflections of ``state8`` and ``p`` inside."""
    for i, key, full in ((6, "delta_N_max", bounds.delta_N_max),
                         (7, "delta_F_max", bounds.delta_F_max)):
        lim = full * (1.0 - margin)
        p[key] = lim
        v = min(max(float(state8[i]), -lim * (1 - 1e-6)), lim * (1 - 1e-6))
        state8[i] = v
        p[f"x0_{i}"] = v


def _inside_margin(p: dict) -> dict:
    """``p`` with its initial deflections moved inside its own (possibly margined) deflection
    bounds: the retries' predicted state is clipped to the vehicle's bounds only, and a start
    outside the margined bounds is a bad problem (the engine raises), not an infeasible one."""
    for i, key in ((6, "delta_N_max"), (7, "delta_F_max")):
        lim = float(p[key]) * (1 - 1e-6)
        p[f"x0_{i}"] = min(max(float(p[f"x0_{i}"]), -lim), lim)
    return p


class _ForcedFailure(Exception):
    """A step made to fail by ``GuidanceConfig.fail_windows``."""
