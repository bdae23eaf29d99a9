"""The receding-horizon problem, built once, re-solved every control period."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np
from numpy.polynomial import chebyshev as _cheb

from ..manoeuvres.builder import ParametricStart, build_problem, start_parameter
from ..manoeuvres.dive import DiveConfig, DiveResult
from ..manoeuvres.elastic import elastic_end
from ..manoeuvres.phases import is_dive, n_states
from ..manoeuvres.spec import dive_spec
from ..tdgpm import Mesh, Solver
from ..vehicle import level_flight_history
from ..vehicle.states import VEHICLE_STATES, State

#: the horizon's model-correction parameters (biases, slopes in the fins' incidence)
CORRECTION_KEYS = ("bias_V", "bias_Theta", "bias_omega", "slope_V", "slope_Theta",
                   "slope_omega")

#: s, decay time of the relaxation of the angle-of-attack bound near "now" (our choice: two
#: control periods)
ALPHA_RELAX_S = 0.1


def _clenshaw(tau, coefs):
    b1 = b2 = 0.0 * tau
    for c in coefs[:0:-1]:
        b1, b2 = 2.0 * tau * b1 - b2 + c, b1
    return tau * b1 - b2 + coefs[0]


# the plan before launch, when it fails, is solved again with these IPOPT options, in turn
# (after the continuation of _prelaunch_retry)
PRELAUNCH_RETRIES = ({"ipopt.mumps_pivot_order": 0}, {"ipopt.mu_strategy": "adaptive"})


def _prelaunch_retry(horizon, p: dict, guess, sol, st: str, its: int):
    """The plan before launch when its solve failed (it has no time limit; without it no
    in-flight step has a warm start and the loop flies trim to the end): a continuation from
    the horizon's nominal start (the planner's own state and level past, ``horizon.defaults``,
    with this step's model correction): solved there, then warm at 1/2 and all of the way to the
    measured state and past; then ``PRELAUNCH_RETRIES`` from ``guess``. Returns (sol, ok,
    status, iterations)."""
    horizon.set_limits(None, 1000)
    base = {**horizon.defaults, **{k: v for k, v in p.items() if _correction_key(k)}}
    cur, notes, its_c = horizon.continuation(base, p, guess, 2)
    its += its_c
    st = f"{st}; continuation from the nominal start: {notes}"
    if cur.success:
        return cur, True, st, its
    for extra in PRELAUNCH_RETRIES:
        horizon.set_limits(None, 1000, extra)
        sol = horizon.solve(p, guess)
        st = f"{st}; retry {extra}: {sol.status}"
        its += int(sol.iterations)
        if sol.success:
            return sol, True, st, its
    return sol, False, st, its


def horizon_spec(spec, cavity: str | None = None, rate_weight: float = 0.0):
    """The spec of the remaining manoeuvre from "now": ``spec`` (a ManoeuvreSpec, or a
    DiveConfig: its ``dive_spec``) with the final time free down to 1 ms (the remaining time
    shrinks to nothing; the spec's tf_min and duration_min are of the whole manoeuvre), the
    planner's ``cavity`` and J += ``rate_weight`` x the normalised rate effort (the spec's
    regularization plus it)."""
    if isinstance(spec, DiveConfig):
        spec = dive_spec(spec)
    if len(spec.phases) != 1:
        raise ValueError(f"guide: single-phase specs only ({spec.name} has {len(spec.phases)} "
                         f"phases)")
    if spec.thrust is not None or n_states(spec) != N_VEHICLE:
        what = "thrust control" if spec.thrust is not None else "a contact integral state"
        raise ValueError(f"guide: specs with the {N_VEHICLE} states of the fins' rate "
                         f"formulation only ({spec.name} has {what})")
    ph = spec.phases[0]
    base = replace(spec.base, cavity=cavity) if cavity else spec.base
    ph = replace(ph, bounds=replace(ph.bounds, tf_min=TF_MIN_S), duration_min=0.0)
    return replace(spec, base=base, phases=(ph,),
                   regularization=spec.regularization + float(rate_weight))


#: s, the least remaining time of a horizon (the end of the manoeuvre comes closer every step)
TF_MIN_S = 1e-3
#: states of the horizon's vehicle: [x, y, V, Theta, theta, omega, delta_N, delta_F]
N_VEHICLE = State.DELTA_F + 1
#: the horizon's start parameters (the state now), by state index
X0 = tuple(start_parameter(i) for i in range(N_VEHICLE))


class RecedingHorizon:
    """The remaining manoeuvre from "now" (local t = 0) as one Solver, re-solved every period;
    its problem is the one builder's (``build_problem(spec, trim, start=ParametricStart(...))``,
    docs/architecture.md) for any single-phase spec of the rate formulation without thrust
    control or contact integral (the dive: ``dive_spec(config)``, a DiveConfig is taken as it).

    Parameters: :data:`X0` (``x0_x`` .. ``x0_delta_F``: the state now; x relative, 0, for the
    dive, absolute for a spec, whose floor / end may depend on x), ``c{i}_{j}`` (Chebyshev
    coefficient j of state i of the past over [-H, 0]), ``alpha_excess`` (the alpha bound's
    relaxation near now), the model correction ``bias_*`` / ``slope_*`` and the builder's
    runtime parameters (trim, contact width, deflection and rate bounds, the dive's depth).
    ``solve(params, guess)`` re-solves with no symbolic work.
    """

    def __init__(self, spec, trim_result, nominal: DiveResult, nodes=12,
                 history_degree: int = 6, cavity: str | None = None, tol: float = 1e-6,
                 breaks=(0.0, 1.0), bound_points: int = 0, max_cpu_s: float | None = None,
                 bias_time: float | None = None, max_iter: int = 60,
                 rate_weight: float = 0.0, jit: bool | None = None,
                 bound_controls: bool = False, elastic: dict | None = None,
                 bound_states: tuple = ()):
        if getattr(spec, "formulation", "rate") != "rate" or \
                getattr(getattr(spec, "base", None), "formulation", "rate") != "rate":
            raise ValueError("formulation: guidance needs the rate formulation (continuous "
                             "deflections)")
        self.spec = horizon_spec(spec, cavity, rate_weight)
        cfg = self.spec.base
        self.config = cfg
        self.bounds = b = self.spec.phases[0].bounds
        self.trim = trim_result
        # the dive's x is relative (nothing depends on it); a spec's floor / end x are absolute
        self.x_relative = is_dive(self.spec)
        self.H = 2.0 * cfg.params.L / b.speed_min
        self.degree = deg = int(history_degree)
        H = self.H
        sol = nominal.solution
        x_start = np.asarray(sol.state(0.0), dtype=float).reshape(-1)[:N_VEHICLE]
        if self.x_relative:
            x_start[State.X] = 0.0
        coefs = self._level_past(x_start)
        extra = {f"c{i}_{j}": float(coefs[i, j]) for i in range(VEHICLE_STATES)
                 for j in range(deg + 1)}
        extra.update({"alpha_excess": 0.0, **{k: 0.0 for k in CORRECTION_KEYS}})

        def history(s, p):
            tau = ca.fmax(ca.fmin(2.0 * s / H + 1.0, 1.0), -1.0)
            out = [_clenshaw(tau, [p[f"c{i}_{j}"] for j in range(deg + 1)])
                   for i in range(VEHICLE_STATES)]
            return out + [p[X0[State.DELTA_N]] + 0.0 * s, p[X0[State.DELTA_F]] + 0.0 * s]

        def correction(t, x, u, p):
            # the estimated model correction (offset-free receding horizon, docs/guidance.md):
            # z' += b_z + a_z alpha for z = V, Theta, omega, alpha the fins' geometric incidence
            # alpha + delta_F; the coefficients are estimated by the loop from its own
            # prediction errors (_ModelCorrection)
            w = 1.0 if bias_time is None else ca.exp(-t / bias_time)
            alpha = x[State.PITCH] - x[State.GAMMA] + x[State.DELTA_F]
            out = [0.0] * (State.OMEGA + 1)
            for i, z in ((State.V, "V"), (State.GAMMA, "Theta"), (State.OMEGA, "omega")):
                out[i] = w * (p[f"bias_{z}"] + p[f"slope_{z}"] * alpha)
            return out

        def alpha_relax(t, p):
            # |alpha| <= alpha_max, relaxed near "now" by the measured excess (decaying with
            # ALPHA_RELAX_S): a plant flying just outside the bound must not make the problem
            # infeasible at its first node
            return p["alpha_excess"] * ca.exp(-t / ALPHA_RELAX_S)

        self.start = ParametricStart(history=history, parameters=extra, correction=correction,
                                     state=x_start, alpha_relax=alpha_relax,
                                     runtime_bounds=True)
        hard = build_problem(self.spec, trim_result, start=self.start)
        self._hard = hard
        self.n_base = int(hard.n_states)
        self.elastic = None
        self.problem = hard
        if elastic:
            self.elastic = {int(i): float(elastic[i]) for i in sorted(elastic)}
            self.problem = elastic_end(hard, self.elastic)
        self.n_states = int(self.problem.n_states)
        self.defaults = dict(zip(hard.param_names, hard.param_defaults, strict=True))
        options = dict(cfg.ipopt_options)
        options.setdefault("ipopt.tol", float(tol))
        options.setdefault("ipopt.max_iter", int(max_iter))
        # MUMPS with the METIS ordering: the horizon's delay windows couple every node to the
        # segments its past reads, and METIS orders that KKT system better than the AMD the
        # engine picks for an NLP this small (acceptance case, one core, CPU per step, two runs
        # each: median 51 / 49 ms against 59 / 54 ms, p95 130 / 125 against 167 / 149 ms, the
        # same end state to 1e-8; benchmarks/README.md)
        options.setdefault("ipopt.mumps_pivot_order", 5)
        self.max_cpu_s = max_cpu_s
        tic = time.perf_counter()
        self.mesh = Mesh(breaks=tuple(breaks), nodes=nodes)
        self.solver = Solver(self.problem, self.mesh, guess=self.augment(sol),
                             options=options,
                             parameters=self.defaults, bound_points=int(bound_points),
                             bound_controls=bool(bound_controls), jit=jit,
                             bound_states=tuple(bound_states))
        self.build_time = time.perf_counter() - tic
        self.nodes = int(sum(self.mesh.nodes))
        self.max_degree = int(max(np.atleast_1d(self.mesh.nodes)))

    def _base_final(self, params: dict) -> list:
        """The end conditions of the hard problem at ``params`` (a number, a (lo, hi) pair or
        None per state)."""
        fs = self._hard.final_state
        return list(fs(params) if callable(fs) else fs)

    def target(self) -> dict:
        """The end the loop flies to, from the spec's end conditions (at the defaults): per
        state index an SI interval (lo, hi) (a fixed value: lo = hi; the dive's depth and the
        trim deflections included), free states absent."""
        out = {}
        for i, v in enumerate(self._base_final(self.defaults)):
            if v is None:
                continue
            lo, hi = (v, v) if not isinstance(v, (tuple, list)) else v
            out[i] = (float(lo), float(hi))
        return out

    def augment(self, guess, params: dict | None = None):
        """``guess`` (a Solution or a guess dict of the 8 vehicle states) with the elastic
        states added (e_i = x_i shifted to end on its target, a_i = |its end violation|); the
        guess itself without elastic end conditions or when it has them already."""
        if not self.elastic:
            return guess
        if isinstance(guess, dict):
            tt, xs = np.asarray(guess["t"], dtype=float), np.asarray(guess["x"], dtype=float)
            us, tf = np.asarray(guess["u"], dtype=float), float(guess["tf"])
        else:
            if np.asarray(guess.state(0.0)).size == self.n_states:
                return guess
            tf = float(guess.tf)
            tt = np.linspace(0.0, tf, 8 * int(np.sum(self.mesh.nodes)) + 1)
            xs = np.asarray(guess.state(tt), dtype=float).reshape(tt.size, -1)
            us = np.asarray(guess.control(tt), dtype=float).reshape(tt.size, -1)
        xs = xs[:, :self.n_base]
        fs = self._base_final(self.defaults if params is None else params)
        xend = xs[-1]
        es, as_ = [], []
        for i in self.elastic:
            lo, hi = (fs[i], fs[i]) if not isinstance(fs[i], (tuple, list)) else fs[i]
            c = float(xend[i]) - min(max(float(xend[i]), float(lo)), float(hi))
            es.append(xs[:, i] - c)
            as_.append(np.full(tt.size, abs(c)))
        return {"t": tt, "x": np.column_stack([xs, *es, *as_]), "u": us, "tf": tf}

    def end_violation(self, sol) -> dict:
        """The elastic end conditions' violations x_i(tf) - target_i and slacks a_i of a
        solution (empty without elastic end conditions)."""
        if not self.elastic:
            return {}
        xf = np.asarray(sol.final_state, dtype=float).reshape(-1)
        k, n = len(self.elastic), self.n_base
        return {i: {"violation": float(xf[i] - xf[n + j]), "slack": float(xf[n + k + j])}
                for j, i in enumerate(self.elastic)}

    def _solve_until(self, pk: dict, guess, cpu_end: float | None):
        """One solve at ``pk`` from ``guess``; with ``cpu_end`` (the process time by which it
        must end) capped at what is left, in whole 10 ms, and not started (None) with under
        20 ms left."""
        limits = dict(getattr(self, "_limits", None) or {})
        if cpu_end is not None:
            left = math.floor((cpu_end - time.process_time()) * 100) / 100
            if left < 0.02:
                return None
            cap = limits.get("ipopt.max_cpu_time")
            self._limits = {**limits, "ipopt.max_cpu_time":
                            left if cap is None else min(left, cap)}
        try:
            return self.solve(pk, guess)
        finally:
            self._limits = limits

    def continuation(self, p_from: dict, p_to: dict, guess, steps: int,
                     cpu_end: float | None = None):
        """Solve at p_from from ``guess``, then at p_from + k/steps (p_to - p_from) for
        k = 1..steps, each from the last solution. Returns (the last solution, a status
        summary, the total IPOPT iterations); stops at the first failure. ``cpu_end``: the
        process time by which the whole continuation must end (each solve is capped at what
        is left, in whole 10 ms; none is started with under 20 ms left)."""
        its, out = 0, []
        sol = self._solve_until(dict(p_from), guess, cpu_end)
        if sol is None:
            return None, "step CPU budget spent", 0
        its += int(sol.iterations)
        out.append(f"0/{steps} {sol.status}")
        for k in range(1, steps + 1):
            if not sol.success:
                break
            lam = k / steps
            pk = {key: float(p_from[key]) + lam * (float(p_to[key]) - float(p_from[key]))
                  for key in p_to}
            nxt = self._solve_until(pk, sol, cpu_end)
            if nxt is None:
                out.append("step CPU budget spent")
                sol = dataclasses.replace(sol, success=False)
                break
            sol = nxt
            its += int(sol.iterations)
            out.append(f"{k}/{steps} {sol.status}")
        return sol, ", ".join(out), its

    def staged(self, plist, guess, cpu_end: float | None = None):
        """Solve at each parameter mapping of ``plist`` in turn, each from the last solution
        (the first from ``guess``); stops at the first failure. Returns (the solutions, a note
        when the CPU budget ended it, the total IPOPT iterations). ``cpu_end`` as in
        :meth:`continuation`."""
        sols, its, note, g = [], 0, "", guess
        for pk in plist:
            sol = self._solve_until(dict(pk), g, cpu_end)
            if sol is None:
                note = "; step CPU budget spent"
                break
            sols.append(sol)
            its += int(sol.iterations)
            if not sol.success:
                break
            g = sol
        return sols, note, its

    # the past as Chebyshev coefficients -------------------------------------------------
    def fit_points(self) -> np.ndarray:
        """Local times s in [-H, 0] at which the past is sampled for the fit."""
        k = 2 * (self.degree + 1)
        tau = np.cos(np.pi * (2 * np.arange(k) + 1) / (2 * k))
        return 0.5 * self.H * (tau - 1.0)

    def fit_past(self, values: np.ndarray) -> np.ndarray:
        """Coefficients (6, degree + 1) of the states ``values`` (k, 6) at :meth:`fit_points`."""
        s = self.fit_points()
        tau = 2.0 * s / self.H + 1.0
        return _cheb.chebfit(tau, np.asarray(values, dtype=float), self.degree).T

    def _level_past(self, x0) -> np.ndarray:
        h = level_flight_history(float(x0[2]), float(x0[1]), float(x0[4]), 0.0, 0.0)
        s = self.fit_points()
        vals = np.array([[float(v) for v in np.broadcast_to(h(si), (6,))] for si in s])
        return self.fit_past(vals)

    def parameters(self, state8, coefs, bias=(0.0, 0.0, 0.0), slope=(0.0, 0.0, 0.0)) -> dict:
        """The parameter mapping for the state now (8 values, x relative), the past and the
        model correction: biases (V' [m/s^2], Theta' [rad/s], omega' [rad/s^2]) and slopes in
        the angle of attack (Theta' [1/s], omega' [1/s^2] per rad)."""
        p = dict(getattr(self, "defaults", {}))
        p["bias_V"], p["bias_Theta"], p["bias_omega"] = (float(v) for v in bias)
        p["slope_V"], p["slope_Theta"], p["slope_omega"] = (float(v) for v in slope)
        for i in range(N_VEHICLE):
            p[X0[i]] = float(state8[i])
        for i in range(VEHICLE_STATES):
            for j in range(self.degree + 1):
                p[f"c{i}_{j}"] = float(coefs[i, j])
        alpha = abs(float(state8[State.PITCH]) - float(state8[State.GAMMA]))
        amax = self.bounds.alpha_max
        p["alpha_excess"] = max(0.0, alpha - amax) * 1.2 + (0.02 * amax if alpha > amax else 0)
        return p

    def shifted(self, prev, dt: float, params: dict, as_dict: bool = False):
        """``prev`` (a solution of this solver) with its primal point replaced by its own
        trajectory from dt to its end, re-sampled on this horizon's nodes; its duals are kept.
        None when that cannot be formed (the caller then warm-starts from ``prev`` itself)."""
        if getattr(prev, "solver", None) is not self.solver:
            return None
        tf_new = float(prev.tf) - dt
        if tf_new <= 2e-3:
            return None
        tt = np.linspace(0.0, tf_new, 8 * self.nodes + 1)
        try:
            xs = np.asarray(prev.state(tt + dt), dtype=float)
            if self.x_relative:
                xs[:, State.X] -= xs[0, State.X]
            guess = {"t": tt, "x": xs, "u": np.asarray(prev.control(tt + dt), dtype=float),
                     "tf": tf_new}
            if as_dict:
                return guess
            if not self.solver.owns(prev):  # the NLP was widened since: a primal guess only
                return guess
            return self.solver.with_primal(prev, guess, params)
        except Exception:  # noqa: BLE001 - a guess that cannot be formed is not fatal
            return None

    def clip_state(self, state8) -> np.ndarray:
        """The measured state moved inside the planner's state bounds (a measured pitch rate or
        a commanded deflection just outside them would make the problem ill-posed); x = 0 for
        the dive (relative x)."""
        b = self.bounds
        x = np.array(state8, dtype=float)
        if self.x_relative:
            x[State.X] = 0.0
        lim = [(2, b.speed_min, b.speed_max), (3, -b.pitch_max, b.pitch_max),
               (4, -b.pitch_max, b.pitch_max), (5, -b.omega_max, b.omega_max),
               (6, -b.delta_N_max, b.delta_N_max), (7, -b.delta_F_max, b.delta_F_max)]
        for i, lo, hi in lim:
            x[i] = min(max(x[i], lo * (1 - 1e-6) if lo < 0 else lo * (1 + 1e-6)),
                       hi * (1 - 1e-6))
        return x

    def solve(self, params: dict, guess=None, warm: bool = True):
        """Re-solve with the limits of :meth:`set_limits` (IPOPT stops at its iteration or CPU
        cap: a status, not an error)."""
        return self.solver.solve(parameters=params, guess=guess, warm=warm,
                                 options=getattr(self, "_limits", None))

    def set_limits(self, cpu_s: float | None, max_iter: int, acceptable: dict | None = None
                   ) -> None:
        """IPOPT's CPU-time cap (None: none) and iteration cap of the following solves, passed
        per call (``Solver.solve(options=...)``: one IPOPT instance per distinct set, made once
        from the same NLP Functions, no symbolic work)."""
        lim = {"ipopt.max_iter": int(max_iter)}
        if cpu_s is not None:
            lim["ipopt.max_cpu_time"] = float(cpu_s)
        lim.update(acceptable or {})
        self._limits = lim



def _state_key(k: str) -> bool:
    """A horizon parameter of the state now or of the past (``x0_*``, ``c*_*``)."""
    return k.startswith("x0_") or (k[0] == "c" and k[1].isdigit())


def _predicted_parameters(horizon, pred_state8, state8, past) -> dict:
    """The horizon's parameters at the applied plan's own prediction of now (``pred_state8``):
    the measured past shifted by the same amount to end there, no model correction (the
    retries take theirs from the step's parameters)."""
    return horizon.parameters(pred_state8, horizon.fit_past(
        past + (pred_state8[:6] - state8[:6])[None, :]))


def _correction_key(k: str) -> bool:
    """A horizon parameter of the model correction (``bias_*``, ``slope_*``)."""
    return k.startswith(("bias_", "slope_"))

