"""Closed-loop receding-horizon guidance of the dive or a single-phase manoeuvre spec
(delay-aware, docs/guidance.md; a spec's target, judge and oracle: guidance/target.py).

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
  are parameters, fitted to the plant's history buffer at Chebyshev points. For the dive x is
  taken relative to the current x (the dynamics are invariant to it; a spec's x is absolute: its
  floor and end x depend on it). The problem is the one builder's (``build_problem`` with a
  ``ParametricStart``; smoothed contact of the last stage's width).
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

- **Real time** (``max_step_cpu_s``, off by default; docs/guidance.md section 4): the step's
  CPU budget with the predictive iteration cap; an attempt that runs out passes its last
  primal-dual iterate on as the next period's warm start (``anytime``, shifted in time like a
  converged plan, or the same NLP resumed: ``anytime_resume``), the last converged plan flying
  under the fallback meanwhile; each step is recorded converged / continued / fallback with its
  CPU. Measured: the budgeted loop reaches less often than the unbudgeted one, hence off.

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
from ..manoeuvres.spec import ManoeuvreSpec
from ..vehicle import level_flight_history
from .config import _DEG, GuidanceConfig, plant_params
from .estimation import _ModelCorrection, _StateFilter
from .horizon import (
    X0,
    RecedingHorizon,
    _correction_key,
    _predicted_parameters,
    _prelaunch_retry,
    _state_key,
)
from .plant import ActuatorModel, Actuators, _Command, _ForceProfile, _initial_state
from .policy import Linearisation, PlanFeedback, _CorrectedPlan
from .target import (  # noqa: F401 - judge, flight_spec, plant_minimum_time: their old home
    end_errors,
    flight_spec,
    flight_target,
    judge,
    path_violation,
    plant_minimum_time,
    plant_oracle,
)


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
    # the real-time step (docs/guidance.md section 4): "converged" (a new plan), "continued"
    # (out of budget: its last iterate is the next attempt's warm start, the command the last
    # converged plan under the fallback) or "fallback" (no new plan, no iterate passed on)
    kind: str = ""
    warm_from: str = ""  # this attempt's start: "plan" (shifted), "iterate" (shifted), "nominal"
    # the running estimate of one iteration's CPU [s] this step's caps were set with
    iteration_cpu_s: float = float("nan")
    step_cpu_s: float = float("nan")  # CPU of the whole period's computation (measure..command)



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
    spec: Any = None  # the ManoeuvreSpec flown (None: the dive of ``dive``)
    oracle: dict = field(default_factory=dict)  # the plant oracle's mesh, status and reason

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
        extra = {}
        if self.spec is not None:
            extra = {"spec": self.spec.name, "x_error_m": self.errors.get("x_m"),
                     "path_violation_m": self.errors.get("path_m")}
        return {
            "status": self.status,
            "message": self.message,
            **extra,
            "depth_m": float(self.dive.depth) if self.spec is None
            else float(self.dive.y0 - self.target["y"]),
            "final_time_s": float(self.final_time),
            "nominal_time_s": tf_nom,
            "time_ratio": float(self.final_time / tf_nom),
            "plant_time_s": float(self.plant_time),
            "plant_oracle": dict(self.oracle),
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
            # the real-time steps in flight (docs/guidance.md section 4)
            "converged_steps": sum(1 for s in self.steps[1:] if s.kind == "converged"),
            "continued_steps": sum(1 for s in self.steps[1:] if s.kind == "continued"),
            "no_plan_steps": sum(1 for s in self.steps[1:] if s.kind == "fallback"),
            "inflight_period_cpu_s": _quantiles([s.step_cpu_s for s in self.steps[1:]],
                                                p99=True),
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


_end_errors = end_errors  # the old name (guidance.target.end_errors)



@dataclass
class _Run:
    """What is fixed for one run of the loop (made by :func:`_setup`)."""

    dive: DiveConfig
    g: GuidanceConfig
    nominal: DiveResult
    horizon: RecedingHorizon
    x0: np.ndarray
    history0: Any
    sim_kw: dict
    target: dict
    u_trim: np.ndarray
    noise: np.ndarray  # std of each measured state (x is not measured: 0)
    degree: int  # polynomial degree handed to the plant's command pieces
    acceptable: dict | None  # IPOPT's "acceptable" options of the in-flight attempts
    build_time: float
    spec: Any = None  # the ManoeuvreSpec flown (None: the dive)

    @property
    def tf_nom(self) -> float:
        return float(self.nominal.solution.tf)


@dataclass
class _Flight:
    """The loop's state between two control periods."""

    t: float
    hist: Any  # the plant's history (the simulator's buffer; the initial function at t = 0)
    x_now: np.ndarray  # the plant's true state
    plan: Any = None  # the plan being applied (a Solution in local time), its start time and
    plan_t0: float = 0.0  # parameters
    plan_params: dict = field(default_factory=dict)
    last_ok: Any = None  # the last converged solution (warm start) and its start time
    last_ok_t0: float = 0.0
    it_cpu: float | None = None  # s, running estimate of one in-flight IPOPT iteration's CPU
    # the anytime re-solve: the last out-of-budget attempt's iterate (a Solution of the
    # horizon's solver, not converged), its start time and the consecutive continuations
    iterate: Any = None
    iterate_t0: float = 0.0
    iterate_params: dict = field(default_factory=dict)  # the parameters it was made with
    continued: int = 0
    warm_from: str = ""  # what this period's warm start was made from
    fb_cpu: float | None = None  # s, running estimate of the CPU of one PlanFeedback build
    fb_plan: Any = None  # the plan whose feedback build was attempted (made or failed)
    lin: Any = None  # the fallback's linearisation (made at the first step without a new plan)
    feedback: Any = None  # the fallback's time-varying LQR of the plan being held
    steps: list = field(default_factory=list)
    pieces: list = field(default_factory=list)  # (t, x, u, h0) of each flown interval
    status: str = "reached"
    message: str = ""
    done: bool = False


@dataclass(frozen=True)
class Measurement:
    """One period's measurement and estimate: the measured state, the estimate given to the
    planner, the fins' measured positions, the applied plan's prediction of now, the past
    sampled at the horizon's fit points (consistent with the estimate) and the horizon's
    initial state (8 values, inside the planner's state bounds)."""

    x_meas: np.ndarray
    x_est: np.ndarray
    u_cmd: np.ndarray
    pred_now: np.ndarray | None
    past: np.ndarray
    state8: np.ndarray


@dataclass(frozen=True)
class PlanAttempt:
    """What :func:`plan` returns: the solution (None when forced to fail or on an exception),
    whether it is a new plan, IPOPT's status (with the retries'), the iterations, the
    parameters the solution was made with, wall and CPU time of the step."""

    solution: Any
    ok: bool
    status: str
    iterations: int
    params: dict
    solve_s: float
    cpu_s: float
    iterate: Any = None  # the out-of-budget attempt's last iterate (the anytime re-solve)
    it_cpu_s: float = float("nan")  # the estimate of one iteration's CPU the caps were set with


def _setup(dive, g, planner, nominal, horizon, spec=None) -> _Run:
    tic = time.perf_counter()
    if nominal is None:
        if planner is None:
            from ..manoeuvres.planner import Planner

            planner = DivePlanner(dive) if spec is None else Planner(spec)
        nominal = planner.solve()
    tr = nominal.trim
    if horizon is None:
        horizon = RecedingHorizon(dive if spec is None else spec, tr, nominal, g.nodes,
                                  g.history_degree, g.cavity,
                                  g.ipopt_tol, g.breaks, g.bound_points, g.max_solve_cpu_s,
                                  g.bias_time_s, g.max_iter, g.rate_weight, jit=g.jit,
                                  bound_controls=g.bound_controls,
                                  bound_states=(6, 7) if g.bound_deflections else ())
    build_time = time.perf_counter() - tic
    u_trim = np.array([tr.delta_N, tr.delta_F], dtype=float)
    x0 = _initial_state(dive, tr, g)
    history0 = InitialHistory(level_flight_history(float(x0[2]), float(x0[1]), float(x0[4]),
                                                   0.0, 0.0), vectorized=True)
    sim_kw = {"params": plant_params(dive, g), "thrust": float(tr.thrust),
              "samples": g.plant_samples,
              "external_force": _ForceProfile(g.disturbances) if g.disturbances else None}
    noise = np.array([0.0, g.noise_depth_m, g.noise_speed_mps, g.noise_angle_deg * _DEG,
                      g.noise_angle_deg * _DEG, g.noise_rate_degps * _DEG])
    acceptable = None if g.acceptable_tol is None else {
        "ipopt.acceptable_tol": g.acceptable_tol, "ipopt.acceptable_iter": g.acceptable_iter,
        "ipopt.acceptable_constr_viol_tol": g.ipopt_tol, "ipopt.acceptable_dual_inf_tol": 1e10,
        "ipopt.acceptable_compl_inf_tol": g.ipopt_tol, "ipopt.acceptable_obj_change_tol": 1e20}
    target = {"y": dive.y0 - dive.depth, "u": u_trim} if spec is None else \
        flight_target(horizon, u_trim)
    return _Run(dive=dive, g=g, nominal=nominal, horizon=horizon, x0=x0, history0=history0,
                sim_kw=sim_kw, target=target, u_trim=u_trim,
                noise=noise, degree=horizon.max_degree + 1, acceptable=acceptable,
                build_time=build_time, spec=spec)


def _open_loop(run: _Run):
    """The nominal plan's deflections flown in the same plant: (the simulation or None, its end
    errors, its actuators' extremes)."""
    if not run.g.open_loop_replay:
        return None, {"depth_m": float("nan"), "pitch_deg": float("nan"),
                      "max_immersion_m": float("nan"), "success": False,
                      "error": "not flown (open_loop_replay = false)"}, {}
    ol_cmd = _Command(run.u_trim)
    ol_cmd.add(0.0, run.tf_nom, run.nominal.solution)
    try:
        ol_act = Actuators(ActuatorModel.for_dive(run.dive, run.g), run.u_trim)
        ol = simulate(ol_act.fly(ol_cmd, 0.0, run.tf_nom, max(run.dive.nodes[-1], 2) + 1),
                      run.x0, (0.0, run.tf_nom), history=run.history0, **run.sim_kw)
        err = _end_errors(ol.x[-1], ol.u[-1], run.target)
        err.update(max_immersion_m=float(np.max(ol.h0)), success=bool(ol.success))
        return ol, err, ol_act.extremes()
    except Exception as exc:  # noqa: BLE001 - the comparison must not stop the run
        return None, {"depth_m": float("nan"), "pitch_deg": float("nan"),
                      "max_immersion_m": float("nan"), "success": False, "error": str(exc)}, {}


# ------------------------------------------------------------------ the steps of one period
def measure(x_now, noise, rng) -> np.ndarray:
    """The measured state: the true state plus seeded Gaussian noise of std ``noise`` (x, the
    horizontal position, is not measured: the dynamics do not depend on it)."""
    x_meas = x_now + noise * rng.standard_normal(6)
    x_meas[0] = x_now[0]
    return x_meas


def estimate(run: _Run, fl: _Flight, x_meas, u_fins, filt=None) -> Measurement:
    """The planner's view of now: the estimate (the measurement, or the state filter's on the
    applied plan's prediction), the past from the plant's history at the horizon's fit points,
    carrying this period's measurement error (an error constant over the cavity window: without
    it a 1 mm depth error is a fake 1 mm offset between the hull and its own cavity,
    docs/guidance.md), and the horizon's initial state."""
    g, hz, t = run.g, run.horizon, fl.t
    u_cmd = np.array(u_fins, dtype=float)  # the fins' measured positions
    pred_now = None
    if fl.plan is not None and t > fl.plan_t0 and t - fl.plan_t0 <= float(fl.plan.tf) + 1e-9:
        pred_now = np.asarray(fl.plan.state(t - fl.plan_t0), dtype=float).reshape(-1)[:6]
    x_est = x_meas if filt is None else \
        filt.update(x_meas, pred_now, (t - fl.plan_t0) / g.period if fl.plan else 1.0)
    s_fit = t + hz.fit_points()
    if t > 0:
        past = np.asarray(fl.hist(s_fit), dtype=float).reshape(-1, 6)
    else:  # before the first period the past is the initial function (level flight)
        past = np.column_stack([np.broadcast_to(np.asarray(v, dtype=float), s_fit.shape)
                                for v in run.history0.fn(s_fit)])
    if hz.x_relative:  # the dive's x is relative to now; a spec's absolute
        past[:, 0] -= fl.x_now[0]
    past += (x_est - fl.x_now)[None, :]
    state8 = hz.clip_state(np.concatenate([x_est, u_cmd]))
    return Measurement(x_meas=x_meas, x_est=np.asarray(x_est, dtype=float), u_cmd=u_cmd,
                       pred_now=pred_now, past=past, state8=state8)


def correct(fl: _Flight, m: Measurement, corr: _ModelCorrection) -> bool:
    """Update the model correction from the applied plan's prediction error over the last
    period (only after a period flown on a new plan). True when a sample was taken."""
    if not (fl.plan is not None and fl.steps and fl.steps[-1].success and fl.t > fl.plan_t0):
        return False
    dt = fl.t - fl.plan_t0
    pred = np.asarray(fl.plan.state(np.array([0.25, 0.5, 0.75, 1.0]) * dt),
                      dtype=float).reshape(-1, 8)
    alpha_mean = float(np.mean(pred[:3, 4] - pred[:3, 3] + pred[:3, 7]))
    err = (m.x_meas[[2, 3, 5]] - pred[-1, [2, 3, 5]]) / dt
    pp = fl.plan_params
    used = np.array([pp[k] + pp[k.replace("bias", "slope")] * alpha_mean
                     for k in ("bias_V", "bias_Theta", "bias_omega")])
    corr.update(alpha_mean, err, used)
    return True


def plan_parameters(run: _Run, m: Measurement, corr: _ModelCorrection):
    """The horizon's parameters for this period (state now, fitted past, the model correction
    shrunk by its confidence, the margined deflection bounds) and the applied plan's prediction
    of now as a horizon initial state (None without one), for the retries."""
    g, hz = run.g, run.horizon
    state8 = m.state8.copy()
    p = hz.parameters(state8, hz.fit_past(m.past),
                      *corr.coefficients("telescoped" if g.correction_shrink and
                                         g.shrink_telescoped else g.correction_shrink))
    if g.deflection_margin > 0:
        # the planner's deflection bounds held back by the margin (the plan's deflections may
        # exceed them between the bound points; the actuators saturate at the full bounds); the
        # fins' measured positions moved inside them
        _margin(p, state8, run.dive.bounds, g.deflection_margin)
    pred8 = None
    if m.pred_now is not None:
        pred8 = hz.clip_state(np.concatenate([m.pred_now[:6], m.u_cmd]))
    return p, state8, pred8


def warm_guess(run: _Run, fl: _Flight, p: dict):
    """The re-solve's start: the last out-of-budget attempt's iterate shifted to now (the
    anytime re-solve, its multipliers kept) when there is one, else the last converged plan
    shifted to now (its multipliers kept), or the nominal solution before the first plan.
    Sets ``fl.warm_from``."""
    if fl.iterate is not None and run.g.anytime_resume == "frozen":
        fl.warm_from = "iterate (frozen)"  # the same NLP resumed from its iterate exactly
        return fl.iterate
    if fl.iterate is not None:
        guess = run.horizon.shifted(fl.iterate, fl.t - fl.iterate_t0, p)
        if guess is not None and not isinstance(guess, dict):
            fl.warm_from = "iterate"
            return guess
        fl.iterate, fl.continued = None, 0  # cannot be shifted (or the NLP was widened)
    if fl.last_ok is not None:
        fl.warm_from = "plan"
        return run.horizon.shifted(fl.last_ok, fl.t - fl.last_ok_t0, p) or fl.last_ok
    fl.warm_from = "nominal" if fl.plan is None else ""
    return run.nominal.solution if fl.plan is None else None


#: IPOPT's statuses of an attempt that ran out of its budget (not of a failed one)
OUT_OF_BUDGET = ("Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded")


def _anytime(run: _Run, fl: _Flight, sol) -> bool:
    """True when this in-flight attempt ran out of its step budget with an iterate of the
    horizon's solver that the next period's attempt can continue from (the anytime re-solve:
    then no retry is made)."""
    g = run.g
    return bool(fl.steps and g.anytime and g.max_step_cpu_s is not None and sol is not None
                and not sol.success and str(sol.status) in OUT_OF_BUDGET
                and run.horizon.solver.owns(sol) and _progressed(sol))


def _progressed(sol) -> bool:
    """True when IPOPT's iterations reduced the primal infeasibility and the dual infeasibility
    did not grow tenfold (an iterate that moves away is not passed on; the next attempt starts
    from the shifted converged plan). True when IPOPT recorded no iterations."""
    it = (sol.stats or {}).get("iterations") or {}
    pr, du = list(it.get("inf_pr", [])), list(it.get("inf_du", []))
    if len(pr) < 2 or len(du) < 2:
        return True
    return bool(pr[-1] < pr[0] and du[-1] < 10.0 * max(du[0], 1e-12))


def _reserved_cpu(run: _Run, fl: _Flight) -> float:
    """CPU [s] of this step's budget kept for the fallback: with a budget and the LQR fallback,
    the running estimate of one :class:`~.policy.PlanFeedback` build when the plan being
    flown has none yet (the first step after a new plan that does not converge builds it)."""
    g = run.g
    if g.max_step_cpu_s is None or g.fallback != "lqr" or fl.plan is None \
            or fl.fb_plan is fl.plan or fl.fb_cpu is None:
        return 0.0
    return float(fl.fb_cpu)


def _step_budget(run: _Run, fl: _Flight) -> float | None:
    """The CPU [s] this step's IPOPT attempt may use: ``max_step_cpu_s`` less the fallback's
    reserve (:func:`_reserved_cpu`); None without a budget."""
    g = run.g
    return None if g.max_step_cpu_s is None else g.max_step_cpu_s - _reserved_cpu(run, fl)


def _set_step_limits(run: _Run, fl: _Flight) -> bool:
    """IPOPT's caps of this step's first attempt: none before launch; in flight the CPU caps,
    with the predictive cap (no iteration is started that cannot end before the step's deadline:
    one iteration's CPU time, a running estimate, is kept back from the cap; the iteration count
    likewise; the fallback's reserve is taken off the budget first; before any estimate, the
    first in-flight attempt gets half the budget). False when the fallback's reserve leaves no
    room for two iterations: then no attempt is made this period."""
    g, hz = run.g, run.horizon
    if not fl.steps:
        hz.set_limits(None, 1000)
        return True
    budget = _step_budget(run, fl)
    caps = [c for c in (g.max_solve_cpu_s, budget) if c is not None]
    cap = min(caps) if caps else None
    iters = g.max_iter
    if budget is not None and g.predictive_cap and fl.it_cpu is None:
        cap = max(0.01, math.floor(0.5 * cap * 100) / 100)
    elif budget is not None and g.predictive_cap:
        if _reserved_cpu(run, fl) > 0 and budget < 3 * fl.it_cpu:
            return False
        cap = max(0.01, math.floor((cap - fl.it_cpu) * 100) / 100)
        iters = max(1, min(iters, int((budget - fl.it_cpu) / fl.it_cpu)))
    hz.set_limits(cap, iters, run.acceptable)
    return True


def _retry(run: _Run, fl: _Flight, m: Measurement, p: dict, state8, pred8, guess, sol, st: str,
           its: int, cpu0: float):
    """A failed in-flight attempt retried as ``GuidanceConfig.retry`` says (docs/guidance.md
    "When a solve fails"). Returns (sol, ok, status, iterations, the parameters flown)."""
    g, hz = run.g, run.horizon
    ok, p_used, retry = False, p, g.retry
    cpu_end = None if g.max_step_cpu_s is None else cpu0 + g.max_step_cpu_s
    if g.max_step_cpu_s is not None:
        caps = [c for c in (g.max_solve_cpu_s, g.max_step_cpu_s) if c is not None]
        left = math.floor((g.max_step_cpu_s - (time.process_time() - cpu0)) * 100) / 100
        if left >= 0.02:
            hz.set_limits(min([left, *caps]), g.max_iter, run.acceptable)
        else:  # the step fails: the previous plan is held
            return sol, False, f"{st}; no retry (step CPU budget {g.max_step_cpu_s:g} s spent)", \
                its, p
    if retry == "cold" and fl.last_ok is not None:
        cold = hz.shifted(fl.last_ok, fl.t - fl.last_ok_t0, p, as_dict=True)
        if cold is not None:
            sol = hz.solve(p, cold, warm=False)
            ok, st, its = bool(sol.success), f"{st}; cold retry: {sol.status}", \
                its + int(sol.iterations)
    elif retry == "staged" and pred8 is not None and fl.plan_params:
        # from the applied plan's own prediction of now and the correction that plan was made
        # with (where the shifted plan is nearly optimal), to the measured state with that
        # correction, then to half and all of the new correction; the last converged stage from
        # the MEASURED state is flown (a plan on a lagging correction)
        p_pred = _predicted_parameters(hz, pred8, state8, m.past)
        old = fl.plan_params
        p_old = {k: old[k] if _correction_key(k) else p[k] for k in p}
        p_half = {k: 0.5 * (old[k] + p[k]) if _correction_key(k) else p[k] for k in p}
        stages = [(_inside_margin({k: p_pred[k] if _state_key(k) or k == "alpha_excess"
                                   else p_old[k] for k in p}), "predicted"),
                  (p_old, "measured, lagged correction"),
                  (p_half, "measured, half the new correction"), (p, "measured")]
        sols, st_c, its_c = hz.staged([q for q, _ in stages], guess, cpu_end)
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
    elif retry == "continuation" and pred8 is not None:
        # a state jump: from the previous plan's own prediction of now (the measured past
        # shifted to end there), where the shifted plan is nearly optimal, to the measured state
        # in continuation steps (only its state and past: everything else is p's)
        p_pred = _predicted_parameters(hz, pred8, state8, m.past)
        p_pred = _inside_margin({k: p_pred[k] if _state_key(k) else p[k] for k in p})
        sol_c, st_c, its_c = hz.continuation(p_pred, p, guess, g.retry_continuation, cpu_end)
        sol = sol if sol_c is None else sol_c
        ok = sol_c is not None and bool(sol_c.success)
        st, its = f"{st}; continuation from the predicted state: {st_c}", its + its_c
    elif retry == "uncorrected" and g.correction != "none":
        p_used = hz.parameters(state8, hz.fit_past(m.past))
        sol = hz.solve(p_used, guess)
        ok, st, its = bool(sol.success), f"{st}; uncorrected retry: {sol.status}", \
            its + int(sol.iterations)
    return sol, ok, st, its, p_used


def plan(run: _Run, fl: _Flight, m: Measurement, p: dict, state8, pred8, guess) -> PlanAttempt:
    """Re-solve the remaining manoeuvre from now (with the retries of a failed attempt; before
    launch without a CPU cap and with :func:`~.horizon._prelaunch_retry`). Never raises. Updates
    the running estimate of one IPOPT iteration's CPU time."""
    g, hz, t = run.g, run.horizon, fl.t
    tic, cpu0 = time.perf_counter(), time.process_time()
    sol, ok, st, its, p_used = None, False, "", 0, p
    try:
        if fl.steps and any(a - 1e-9 <= t < a + d - 1e-9 for a, d in g.fail_windows):
            raise _ForcedFailure("forced failure (fail_windows)")  # fault injection
        if fl.steps and g.step_method == "rti":  # one SQP step, warm from the shifted plan
            sol = hz.solver.rti(p, guess if guess is not None else fl.last_ok,
                                deadline_cpu_s=g.max_step_cpu_s)
            ok, st, its = bool(sol.success), str(sol.status), 1
            return _attempt(sol, ok, st, its, p, tic, cpu0, fl)
        if not _set_step_limits(run, fl):  # the period's CPU goes to the fallback's feedback
            return _attempt(None, False, "no attempt: the step's CPU budget is reserved for "
                            "the fallback's feedback of the new plan", 0, p, tic, cpu0, fl)
        if fl.warm_from == "iterate (frozen)":  # the parameters the iterate was made with
            p = p_used = fl.iterate_params
        sol = hz.solve(p, guess)
        ok, st, its = bool(sol.success), str(sol.status), int(sol.iterations)
        if not ok and not fl.steps:
            sol, ok, st, its = _prelaunch_retry(hz, p, guess, sol, st, its)
        if _anytime(run, fl, sol):  # out of budget: the iterate is the continuation
            return _attempt(sol, ok, st, its, p_used, tic, cpu0, fl, iterate=sol)
        if not ok and fl.steps:
            sol, ok, st, its, p_used = _retry(run, fl, m, p, state8, pred8, guess, sol, st, its,
                                              cpu0)
    except _ForcedFailure as exc:
        sol, ok, st, its = None, False, str(exc), 0
    except Exception as exc:  # noqa: BLE001 - a failed step must not stop the loop
        sol, ok, st, its = None, False, f"{st}; exception: {exc}" if st else \
            f"exception: {exc}", -1
    return _attempt(sol, ok, st, its, p_used, tic, cpu0, fl)


def _attempt(sol, ok, st, its, p_used, tic, cpu0, fl: _Flight, iterate=None) -> PlanAttempt:
    solve_s, cpu_s = time.perf_counter() - tic, time.process_time() - cpu0
    before = float("nan") if fl.it_cpu is None else float(fl.it_cpu)
    if fl.steps and its > 0:  # running estimate of one IPOPT iteration's CPU time
        one = cpu_s / its
        fl.it_cpu = one if fl.it_cpu is None else 0.8 * fl.it_cpu + 0.2 * one
    return PlanAttempt(solution=sol, ok=ok, status=st, iterations=its, params=p_used,
                       solve_s=solve_s, cpu_s=cpu_s, iterate=iterate, it_cpu_s=before)


def choose_command(run: _Run, fl: _Flight, att: PlanAttempt, m: Measurement, cmd: _Command
                   ) -> str:
    """The command of this period: the new plan when there is one; otherwise the fallback
    (``"lqr"``: the previous plan with the time-varying LQR of its linearisation; ``"hold"``:
    the previous plan as it is; trim before any plan). Returns the step's action."""
    g, t = run.g, fl.t
    if att.ok or att.iterate is None or fl.continued >= g.anytime_max:
        fl.iterate, fl.continued = None, 0
    elif fl.warm_from != "iterate (frozen)":  # the anytime re-solve: the next period's
        # attempt continues from this iterate (made from now)
        fl.iterate, fl.iterate_t0, fl.continued = att.iterate, t, fl.continued + 1
        fl.iterate_params = att.params
    else:  # frozen: the same NLP again next period (its start time and parameters kept)
        fl.iterate, fl.continued = att.iterate, fl.continued + 1
    if att.ok and fl.warm_from == "iterate (frozen)" and fl.iterate_t0 < t - 1e-9:
        # a frozen continuation converged: its plan starts when its state was measured; this
        # period flies it from now with the fins' present offset held (continuous, the plan's
        # rates); the next period builds its feedback
        t0 = fl.iterate_t0
        fl.plan, fl.plan_t0, fl.plan_params = att.solution, t0, att.params
        fl.last_ok, fl.last_ok_t0 = att.solution, t0
        fl.feedback = None
        tl = min(t - t0, float(att.solution.tf))
        d0 = m.u_cmd - np.asarray(att.solution.state(tl), dtype=float).reshape(-1)[6:8]
        piece = _CorrectedPlan(att.solution, tl, d0, np.zeros(2))
        cmd.add(t, t + piece.tf, piece)
        return "new plan (frozen continuation, started at its measurement)"
    if att.ok:
        fl.plan, fl.plan_t0, fl.plan_params = att.solution, t, att.params
        fl.last_ok, fl.last_ok_t0 = att.solution, t
        fl.feedback = None
        cmd.add(t, t + float(att.solution.tf), att.solution)
        if not fl.steps and g.fallback == "lqr" and g.max_step_cpu_s is not None:
            # with a budget: the fallback's linearisation and the pre-launch plan's feedback
            # are made before launch (their CPU is not in flight; it gives the first estimate of
            # a feedback build's CPU, kept back from the budget of the step that may need one)
            try:
                fl.lin = Linearisation(run.horizon) if fl.lin is None else fl.lin
                _build_feedback(run, fl, t)
            except Exception:  # noqa: BLE001 - then it is made when first needed
                fl.feedback = None
        return "new plan"
    if fl.plan is not None and g.fallback == "lqr":
        try:
            if fl.feedback is None:
                fl.lin = Linearisation(run.horizon) if fl.lin is None else fl.lin
                _build_feedback(run, fl, t)
            piece, _v = fl.feedback.piece(t, m.x_est, m.u_cmd)
            cmd.add(t, t + piece.tf, piece)
            return "fallback: previous plan + LQR"
        except Exception as exc:  # noqa: BLE001 - then the plan is held as it is
            return f"held previous plan (fallback failed: {exc})"
    return "held previous plan" if fl.plan is not None else "held trim"


def _build_feedback(run: _Run, fl: _Flight, t: float) -> None:
    """The fallback's TV-LQR of the plan being flown from ``t`` (``fl.feedback``), with the
    running estimate of its CPU time (``fl.fb_cpu``: the largest of the last build and 0.8 of
    the estimate, a cautious reserve)."""
    g, cpu0 = run.g, time.process_time()
    fl.fb_plan = fl.plan
    fl.feedback = PlanFeedback(fl.lin, fl.plan, fl.plan_t0, fl.plan_params,
                               min(g.fallback_period, g.period), t, run.dive.bounds)
    one = time.process_time() - cpu0
    fl.fb_cpu = one if fl.fb_cpu is None else max(one, 0.8 * fl.fb_cpu)


def record_step(fl: _Flight, att: PlanAttempt, action: str, corr: _ModelCorrection,
                step_cpu_s: float = float("nan")) -> StepRecord:
    """Append this period's :class:`StepRecord` (with the correction the plan used, the
    real-time kind of the step and its CPU time)."""
    remaining = (fl.plan_t0 + float(fl.plan.tf) - fl.t) if fl.plan is not None else float("nan")
    kind = "converged" if att.ok else ("continued" if fl.iterate is not None and
                                       fl.iterate is att.iterate else "fallback")
    rec = StepRecord(t=float(fl.t), solve_s=att.solve_s, iterations=att.iterations,
                     status=att.status, success=att.ok, action=action,
                     remaining_s=float(remaining),
                     correction=tuple(float(v) for v in np.concatenate(corr.coefficients())),
                     solve_cpu_s=att.cpu_s, kind=kind, warm_from=fl.warm_from,
                     iteration_cpu_s=att.it_cpu_s,
                     step_cpu_s=float(step_cpu_s))
    fl.steps.append(rec)
    return rec


def next_time(run: _Run, fl: _Flight) -> float:
    """The end of this period: the next control time, or the plan's end when at most
    ``final_hold`` periods of it remain (the end of the manoeuvre), or the loop's time limit /
    ``stop_at_s`` (status "missed"). Sets ``fl.done`` when the loop ends there."""
    g, t = run.g, fl.t
    remaining = fl.steps[-1].remaining_s if fl.steps else float("nan")
    if fl.plan is not None and remaining <= g.final_hold * g.period:
        t_next, fl.done = fl.plan_t0 + float(fl.plan.tf), True
    else:
        t_next = t + g.period
    t_max = g.max_time_factor * run.tf_nom
    if t_next >= t_max:
        t_next, fl.done = t_max, True
        fl.status, fl.message = "missed", f"the loop reached {t_max:.3f} s without ending"
    if g.stop_at_s is not None and t_next >= g.stop_at_s and not fl.done:
        t_next, fl.done = g.stop_at_s, True
        fl.status, fl.message = "missed", f"stopped at {g.stop_at_s:g} s (stop_at_s)"
    return t_next if t_next > t + 1e-9 else t + 1e-6


def fly(run: _Run, fl: _Flight, cmd: _Command, act: Actuators, t_next: float, action: str,
        rng) -> bool:
    """Fly the plant from ``fl.t`` to ``t_next`` on the command through the actuators (while
    the LQR fallback flies, its feedback is updated every ``fallback_period``: an inner loop of
    measure, correct, fly). Advances ``fl``; False (status "failed") when the simulation
    fails."""
    g, t = run.g, fl.t
    sub = [t, t_next]
    if action.startswith("fallback") and g.fallback_period < g.period:
        sub = list(np.linspace(t, t_next, max(1, int(round((t_next - t) / g.fallback_period)))
                               + 1))
    for k_sub, (ta, tb) in enumerate(zip(sub[:-1], sub[1:], strict=True)):
        if k_sub > 0:  # re-measure and correct (the first sub-step's command is set)
            x_sub = measure(fl.x_now, run.noise, rng)
            try:
                piece, _v = fl.feedback.piece(ta, x_sub, act.delta)
                cmd.add(ta, ta + piece.tf, piece)
            except Exception:  # noqa: BLE001 - keep the last correction
                pass
        try:
            res = simulate(act.fly(cmd, ta, tb, run.degree), None if ta > 0 else run.x0,
                           (ta, tb), history=fl.hist if ta > 0 else run.history0, **run.sim_kw)
        except Exception as exc:  # noqa: BLE001
            fl.status, fl.message = "failed", f"plant simulation raised at t = {ta:.3f} s: {exc}"
            return False
        if not res.success:
            fl.status = "failed"
            fl.message = f"plant simulation failed at t = {ta:.3f} s: {res.message}"
            return False
        sl = slice(1, None) if fl.pieces else slice(None)
        fl.pieces.append((res.t[sl], res.x[sl], res.u[sl], res.h0[sl]))
        fl.hist, fl.t, fl.x_now = res.history, float(res.t[-1]), res.x[-1].copy()
    return True


def run_guidance(dive: DiveConfig | ManoeuvreSpec | None = None,
                 config: GuidanceConfig | None = None, *,
                 planner: DivePlanner | None = None, nominal: DiveResult | None = None,
                 horizon: RecedingHorizon | None = None, record: list | None = None,
                 plant_time: float | None = None, progress=None) -> GuidanceResult:
    """Fly the dive closed loop in the perturbed plant (module docstring) and replay the nominal
    plan open loop in the same plant. ``planner``, ``nominal`` and ``horizon`` may be passed to
    reuse them between runs (their dive config must be ``dive``). ``plant_time``: the plant's
    own minimum time (:func:`plant_minimum_time`; computed when needed and not given).
    ``progress(text)`` hears each step (flight time, steps, failed steps; the CLI's progress
    line). Never raises for a failed solve or simulation: the status says so.

    One control period is the sequence :func:`measure`, :func:`estimate`, :func:`correct`,
    :func:`plan_parameters`, :func:`warm_guess`, :func:`plan`, :func:`choose_command`,
    :func:`record_step`, :func:`next_time`, :func:`fly`; :func:`judge` gives the status.

    ``dive`` may be a single-phase :class:`~supercav.manoeuvres.spec.ManoeuvreSpec` (rate
    formulation, no thrust control or contact integral, level trim start): the loop flies it
    to its end conditions (:mod:`supercav.guidance.target`) on the horizon the one builder
    makes of it; ``planner`` then is its Planner. A dive preset spec is its DiveConfig."""
    dive = DiveConfig(depth=20.0, mesh="paper") if dive is None else dive
    spec, dive = flight_spec(dive)
    g = GuidanceConfig() if config is None else config
    run = _setup(dive, g, planner, nominal, horizon, spec)
    ol, ol_err, ol_actuators = _open_loop(run)
    rng = np.random.default_rng(g.seed)
    cmd = _Command(run.u_trim)
    act = Actuators(ActuatorModel.for_dive(dive, g), run.u_trim)
    # per-sample standard deviation of the measured prediction-error rates of V, Theta, omega
    # from the measurement noise (a difference of two measurements over one period)
    noise_rate = math.sqrt(2.0) * run.noise[[2, 3, 5]] / g.period
    corr = _ModelCorrection(g.correction, g.correction_forgetting, dive.bounds.alpha_max,
                            g.outlier_sigma, g.outlier_run, noise_rate)
    filt = _StateFilter(run.noise, [0.0, g.process_depth_m, g.process_speed_mps,
                                    g.process_path_angle_deg * _DEG, g.process_pitch_deg * _DEG,
                                    g.process_rate_degps * _DEG]) \
        if g.estimator == "kalman" else None
    fl = _Flight(t=0.0, hist=run.history0, x_now=run.x0.copy())
    while not fl.done:
        cpu_step = time.process_time()
        m = estimate(run, fl, measure(fl.x_now, run.noise, rng), act.delta, filt)
        correct(fl, m, corr)
        p, state8, pred8 = plan_parameters(run, m, corr)
        guess = warm_guess(run, fl, p)
        att = plan(run, fl, m, p, state8, pred8, guess)
        if record is not None:  # for diagnosis: what each step solved
            record.append({"t": fl.t, "parameters": p, "guess": guess, "solution": att.solution,
                           "x_true": fl.x_now.copy(), "x_meas": m.x_meas.copy(),
                           "x_est": m.x_est.copy()})
        action = choose_command(run, fl, att, m, cmd)
        rec = record_step(fl, att, action, corr, time.process_time() - cpu_step)
        if progress is not None:
            failed = sum(not r.success for r in fl.steps)
            progress(f"t = {rec.t:.2f} s, step {len(fl.steps)}, {failed} failed, "
                     f"last {rec.status} in {1000 * rec.solve_s:.0f} ms")
        if not fly(run, fl, cmd, act, next_time(run, fl), action, rng):
            break
    return _result(run, fl, act, ol, ol_err, ol_actuators, plant_time)


def _result(run: _Run, fl: _Flight, act: Actuators, ol, ol_err, ol_actuators, plant_time):
    """The run's :class:`GuidanceResult` from the flown pieces, judged by :func:`judge`."""
    cols = list(zip(*fl.pieces, strict=True)) if fl.pieces else None
    T = np.concatenate(cols[0]) if cols else np.zeros(0)
    X = np.concatenate(cols[1]) if cols else np.zeros((0, 6))
    U = np.concatenate(cols[2]) if cols else np.zeros((0, 2))
    H0 = np.concatenate(cols[3]) if cols else np.zeros(0)
    rates = np.abs(np.diff(U, axis=0)) / np.maximum(np.diff(T), 1e-12)[:, None] \
        if T.size > 1 else np.zeros((0, 2))
    rmax = [float(np.max(rates[:, k])) / _DEG if rates.size else 0.0 for k in (0, 1)]
    if X.shape[0]:
        err = _end_errors(X[-1], U[-1], run.target, rmax)
    else:
        err = _end_errors(np.full(6, np.nan), np.full(2, np.nan), run.target, rmax)
    if run.spec is not None:
        err["path_m"] = path_violation(X, run.target)
    g = run.g
    oracle: dict = {}
    if fl.status == "reached" and any(s.success for s in fl.steps) and plant_time is None \
            and g.time_reference == "plant":
        oracle = plant_oracle(run.dive if run.spec is None else run.spec, g)
        plant_time = oracle["time_s"]
        note = "" if oracle["status"] == "optimal" else \
            f"its plan on mesh {oracle['mesh']!r} is {oracle['status']}: {oracle['reason']}"
    else:
        note = "the plant's own plan did not earn 'optimal'" if plant_time is not None else ""
    status, message = judge(g, err, act.extremes(), fl.t, run.tf_nom, plant_time, fl.status,
                            fl.message, any(s.success for s in fl.steps), note[:300])
    return GuidanceResult(dive=run.dive, config=g, nominal=run.nominal, t=T, x=X, u=U, h0=H0,
                          open_loop=ol, steps=tuple(fl.steps), final_time=float(fl.t),
                          errors=err, open_loop_errors=ol_err, status=status, message=message,
                          build_time=run.build_time, target=run.target,
                          actuators=act.extremes(), open_loop_actuators=ol_actuators,
                          plant_time=float("nan") if plant_time is None else float(plant_time),
                          spec=run.spec, oracle=oracle)


def _margin(p: dict, state8, bounds, margin: float) -> None:
    """Hold the planner's deflection bounds ``margin`` (relative) inside the vehicle's (in the
    parameter mapping ``p``) and move the initial deflections of ``state8`` and ``p`` inside."""
    for i, key, full in ((6, "delta_N_max", bounds.delta_N_max),
                         (7, "delta_F_max", bounds.delta_F_max)):
        lim = full * (1.0 - margin)
        p[key] = lim
        v = min(max(float(state8[i]), -lim * (1 - 1e-6)), lim * (1 - 1e-6))
        state8[i] = v
        p[X0[i]] = v


def _inside_margin(p: dict) -> dict:
    """``p`` with its initial deflections moved inside its own (possibly margined) deflection
    bounds: the retries' predicted state is clipped to the vehicle's bounds only, and a start
    outside the margined bounds is a bad problem (the engine raises), not an infeasible one."""
    for i, key in ((6, "delta_N_max"), (7, "delta_F_max")):
        lim = float(p[key]) * (1 - 1e-6)
        p[X0[i]] = min(max(float(p[X0[i]]), -lim), lim)
    return p


class _ForcedFailure(Exception):
    """A step made to fail by ``GuidanceConfig.fail_windows``."""
