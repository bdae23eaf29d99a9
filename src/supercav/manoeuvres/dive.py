"""Minimum-time diving manoeuvre (paper eq. 11-18, section 4): the vehicle joined to the TDGPM core.

States ``[x, y, V, Theta, theta, omega]`` (plus ``[delta_N, delta_F]`` in the rate formulation),
controls ``[delta_N, delta_F]`` (box formulation) or their rates (rate formulation). Thrust is
held at its trim value. The vehicle starts in level trim flight at ``y0`` and must end level
(``Theta = theta = omega = 0``) ``depth`` metres deeper, in minimum time (eq. 13, ``J = t_f``).
The past before ``t0`` is the trim flight (a straight level line at ``V0``).

The delayed cavity enters as in the paper (section 3.2): at each node the window
``[t_i - 2L/V_i, t_i]`` is sampled at ``samples`` points through the core's ``past(s)``, the cavity
outline is built from the sampled cavitator track and immersion and planing are taken at the fins
and the transom (``supercav.vehicle``). With ``cavity="quasi-steady"`` the past is replaced by a
straight-line track along the current cavitator path (no memory), to show what the delay does.
Inside the optimiser every max(0, .) of the contact model is smoothed, with a width per stage
(``contact_width``); ``supercav.manoeuvres.verify`` replays the result with the exact model.

All bound choices and their reasons are in ``docs/reproduction.md``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from ..tdgpm import Mesh, OptimalControlProblem, Solution, Solver, solve
from ..vehicle import (
    ContactModel,
    trim,
)
from ..vehicle.model import SUPERCAVITATING
from ..vehicle.states import DEFLECTIONS, VEHICLE_STATES, State
from .config import DiveBounds, DiveConfig, config_from_dict, load_config
from .planner import holds_between_nodes, solver_bounds, stage_meshes
from .rows import alpha_row, box_violations, state_scale, vehicle_bounds

__all__ = [
    "DiveBounds",
    "DiveConfig",
    "DiveResult",
    "DivePlanner",
    "PARAMETERS",
    "dive_parameters",
    "dive_problem",
    "solve_dive",
    "load_config",
    "config_from_dict",
    "initial_guess",
]

_DEG = math.pi / 180.0
#: the vehicle model the manoeuvres fly (supercav.vehicle.model; a second model is one module)
MODEL = SUPERCAVITATING


#: runtime parameters of the dive NLP (re-solved without rebuilding, see DivePlanner): SI / rad
PARAMETERS = ("depth", "speed", "thrust", "delta_N_trim", "delta_F_trim", "contact_width",
              "delta_N_max", "delta_F_max", "rate_N_max", "rate_F_max")


def dive_parameters(config: DiveConfig, trim_result, stage: int = -1) -> dict:
    """Values of the dive's runtime parameters for ``config`` at solve stage ``stage``."""
    b = config.bounds
    k = len(config.nodes) - 1 if stage < 0 else stage
    return {"depth": float(config.depth), "speed": float(config.speed),
            "thrust": float(trim_result.thrust), "delta_N_trim": float(trim_result.delta_N),
            "delta_F_trim": float(trim_result.delta_F),
            "contact_width": float(config.stage_width(k)),
            "delta_N_max": b.delta_N_max, "delta_F_max": b.delta_F_max,
            "rate_N_max": b.rate_N_max, "rate_F_max": b.rate_F_max}


def delayed_track(config: DiveConfig, t, x, past):
    """(X, ages, track): the vehicle state X = x[:6], the sample ages over [0, 2L/V] and the
    cavitator's past states at them (paper section 3.2) from ``past(s)``, or the memoryless
    straight line with ``cavity = "quasi-steady"``."""
    pv, m = config.params, config.samples
    X = [x[k] for k in range(VEHICLE_STATES)]
    ages = MODEL.sample_ages(X[State.V], pv, m)
    if config.cavity == "quasi-steady":
        return X, ages, MODEL.quasi_steady_past(X, ages, pv)
    track = [X]
    for a in ages[1:]:
        xp = past(t - a)
        track.append([xp[k] for k in range(VEHICLE_STATES)])
    return X, ages, track


def _dive_functions(config: DiveConfig):
    """Dynamics and history callables for the core (the only place the two halves meet); every
    number that may change between solves comes from the parameter mapping ``p``."""
    pv = config.params
    rate = config.formulation == "rate"

    def history(s, p):
        h = MODEL.level_history(p["speed"], config.y0)(s)
        return h + [p["delta_N_trim"] + 0.0 * s, p["delta_F_trim"] + 0.0 * s] if rate else h

    def dynamics(t, x, u, past, p):
        X, ages, track = delayed_track(config, t, x, past)
        control = [x[State.DELTA_N], x[State.DELTA_F]] if rate else [u[0], u[1]]
        contact = ContactModel(p["contact_width"])
        f = MODEL.derivative(X, control, track, ages, pv, p["thrust"], contact)
        return f + [u[0], u[1]] if rate else f

    return dynamics, history


def dive_problem(config: DiveConfig, trim_result=None, stage: int = -1) -> OptimalControlProblem:
    """The minimum-time dive as an OptimalControlProblem (paper eq. 12-18) with the runtime
    parameters :data:`PARAMETERS`, their defaults from ``config``, its trim and the contact
    smoothing width of solve stage ``stage`` (default: the last stage's)."""
    tr = trim(config.params, speed=config.speed) if trim_result is None else trim_result
    b = config.bounds
    dynamics, history = _dive_functions(config)
    y0 = config.y0
    rate = config.formulation == "rate"

    def state_bounds(p):
        yf = y0 - p["depth"]
        return vehicle_bounds(b, yf - 0.5 * p["depth"], y0 + 0.5 * p["depth"],
                              (p["delta_N_max"], p["delta_F_max"]) if rate else None)

    def initial_state(p):
        x0 = [0.0, y0, p["speed"], 0.0, 0.0, 0.0]
        return x0 + [p["delta_N_trim"], p["delta_F_trim"]] if rate else x0

    def final_state(p):
        xf = [None, y0 - p["depth"], config.final_speed, 0.0, 0.0, 0.0]
        return xf + [p["delta_N_trim"], p["delta_F_trim"]] if rate else xf

    def control_bounds(p):
        if rate:
            return [-p["rate_N_max"], -p["rate_F_max"]], [p["rate_N_max"], p["rate_F_max"]]
        return [-p["delta_N_max"], -p["delta_F_max"]], [p["delta_N_max"], p["delta_F_max"]]

    scale = state_scale(config.speed, config.depth, b if rate else None)
    if rate:
        u_scale = [b.rate_N_max, b.rate_F_max]
    else:
        u_scale = [b.delta_N_max, b.delta_F_max]
    return OptimalControlProblem(
        n_states=config.n_states,
        n_controls=2,
        dynamics=dynamics,
        history=history,
        terminal_cost=lambda t0, xa, tf, xb, p: tf,  # eq. 13: J = t_f
        t0=0.0,
        tf=(b.tf_min, b.tf_max),
        initial_state=initial_state,
        final_state=final_state,
        state_bounds=state_bounds,
        control_bounds=control_bounds,
        path_constraints=lambda t, x, u, p: [alpha_row(x)],  # angle of attack theta - Theta
        path_bounds=([-b.alpha_max], [b.alpha_max]),
        state_scale=scale,
        control_scale=u_scale,
        parameters=dive_parameters(config, tr, stage),
    )


def initial_guess(config: DiveConfig, trim_result) -> dict:
    """The plain initial guess: a straight glide from the initial to the final depth.

    Positions move on the straight line between the end points at the trim speed, with the
    path angle and the pitch of that line (so the guessed cavity follows the guessed track) and
    trim deflections. The plain state-space straight line (Theta = theta = 0 while y falls) puts
    the past cavitator ~0.15 m above the hull and IPOPT fails from it (docs/reproduction.md).
    The final time guess is the same rule for every depth, unless ``config.tf_guess`` is set:
    ``2 sqrt(depth / a)`` with a = 7.4 m/s^2, the time of a bang-bang vertical acceleration
    through ``depth``, a fitted to the 10 m optimum (2.33 s). It is within 12 % of the optimum from
    1 m to 100 m (0.74 vs 0.83 s, 7.35 vs 6.97 s); the earlier 5-degree-glide rule
    (depth / (V sin 5 deg)) gave 0.13 s and 13.5 s there and both dives failed (docs/config.md).
    With ``config.guess == "straight"`` the angles stay zero (the literal straight line between
    the end states); ``solve_dive`` then first solves the quasi-steady-cavity problem from it.
    """
    tf = config.tf_guess or 2.0 * math.sqrt(config.depth / 7.4)
    t = np.linspace(0.0, tf, 11)
    s = t / tf
    gamma = -math.atan2(config.depth, config.speed * tf)
    x = np.zeros((t.size, config.n_states))
    x[:, State.X] = config.speed * t
    x[:, State.Y] = config.y0 - config.depth * s
    x[:, State.V] = config.speed
    if config.guess == "glide":
        x[:, State.GAMMA] = gamma
        x[:, State.PITCH] = gamma
    if config.formulation == "rate":
        x[:, State.DELTA_N] = trim_result.delta_N
        x[:, State.DELTA_F] = trim_result.delta_F
        u = np.zeros((t.size, 2))
    else:
        u = np.tile([trim_result.delta_N, trim_result.delta_F], (t.size, 1))
    return {"t": t, "x": x, "u": u, "tf": tf}


def segment_grid(breaks, points: int, one_sided: bool = False) -> np.ndarray:
    """``points`` equally spaced times in every segment [a, c] of ``breaks``, both ends
    included; ``one_sided`` pulls them in by 1e-9 of the segment, so that a piecewise control
    (discontinuous at the breaks) is evaluated on each segment's own side of its ends."""
    e = 1e-9 if one_sided else 0.0
    br = np.asarray(breaks, dtype=float)
    return np.concatenate([np.linspace(a + e * (c - a), c - e * (c - a), points)
                           for a, c in zip(br[:-1], br[1:], strict=True)])


class StagedStatus:
    """The solver side of a result solved in ``stages`` (DiveResult, the manoeuvre
    library's result): success, IPOPT status, solver status, first failed stage, and the
    summary keys they share."""

    @property
    def success(self) -> bool:
        """Every stage's solver succeeded (CasADi's flag: converged or acceptable level)."""
        return all(s.success for s in self.stages)

    @property
    def status(self) -> str:
        """IPOPT's return status of the deciding stage: the first failed one, else the last."""
        bad = [s for s in self.stages if not s.success]
        return str((bad[0] if bad else self.stages[-1]).status)

    @property
    def solver_status(self) -> str:
        """"converged" (final stage Solve_Succeeded), "acceptable" (Solved_To_Acceptable_Level)
        or "failed". Never "optimal": that needs the replay too (supercav.manoeuvres.report)."""
        if not self.success:
            return "failed"
        return {"Solve_Succeeded": "converged",
                "Solved_To_Acceptable_Level": "acceptable"}.get(self.status, "failed")

    @property
    def failed_stage(self) -> int | None:
        """Index of the first stage whose solver failed (None if none did)."""
        return next((k for k, s in enumerate(self.stages) if not s.success), None)

    def flight_summary(self, points: int = 401) -> dict:
        """The summary keys every staged result reports: final time, horizontal distance, peak
        |pitch| (on ``points`` times of the final stage), final speed, solver and IPOPT status."""
        sol = self.solution
        x = np.asarray(sol.x)
        xs = np.asarray(sol.state(np.linspace(sol.t0, sol.tf, points)))
        return {
            "final_time_s": float(sol.tf),
            "horizontal_distance_m": float(x[-1, State.X] - x[0, State.X]),
            "max_pitch_deg": float(np.max(np.abs(xs[:, State.PITCH])) / _DEG),
            "final_speed_mps": float(x[-1, State.V]),
            "status": self.solver_status,
            "return_status": self.status,
        }


@dataclass(frozen=True)
class DiveResult(StagedStatus):
    """Stages of one dive solve: ``stages[k]`` is the Solution with ``config.nodes[k]`` nodes."""

    config: DiveConfig
    trim: Any
    stages: tuple[Solution, ...]
    warmup: Solution | None = None  # quasi-steady warm-up solve (config.guess == "straight")
    warm_started: bool = False  # True: only the final stage, warm-started from an earlier result
    retried: tuple[int, ...] = ()  # stages re-solved with RETRY_OPTIONS after a failed attempt

    @property
    def solution(self) -> Solution:
        return self.stages[-1]

    @property
    def nodes_used(self) -> tuple[int, ...]:
        """Total LG nodes of each stage."""
        return tuple(int(sum(s.mesh.nodes)) for s in self.stages)

    @property
    def bounds_between_nodes(self) -> bool:
        """Whether the mesh mode holds the bounds between the nodes (planner.holds_between_nodes;
        False in paper mode: at the nodes only)."""
        return holds_between_nodes(self.config.mesh)

    def controls(self, t):
        """Deflections (delta_N, delta_F) [rad] of the final stage at times t (array (len, 2))."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        sol = self.solution
        if self.config.formulation == "rate":
            return np.asarray(sol.state(t))[:, DEFLECTIONS]
        return np.asarray(sol.control(t))

    def summary(self) -> dict:
        return self.flight_summary() | {
            "bound_violation_rel": self.bound_violation(),
            "stages": [{"nodes": int(sum(s.mesh.nodes)), "segments": int(s.mesh.n_segments),
                        "iterations": int(s.iterations),
                        "status": str(s.status), "success": bool(s.success),
                        "final_time_s": float(s.tf),
                        "build_time_s": float(s.timings.get("build", float("nan"))),
                        "solve_time_s": float(s.timings.get("solve", float("nan"))),
                        "mesh_iterations": len(s.mesh_history),
                        "retried": k in self.retried}
                       for k, s in enumerate(self.stages)],
        }

    def bound_violation(self, points: int = 40) -> float:
        """Largest violation of the state bounds, the angle-of-attack limit and the control
        bounds (the deflections, or in the rate formulation the flown deflection rates) between
        the nodes (``points`` per segment; the controls one-sided up to each segment's ends) of
        the final stage, relative to the bound (0: none). Paper mode enforces them at the nodes
        only, and its N = 20 polynomial overshoots (docs/reproduction.md); mesh = 'auto' holds
        the states and alpha also at AUTO_BOUND_POINTS points per segment and the controls
        everywhere."""
        v = self.constraint_violations(points)
        return max(v.values()) if v else 0.0

    def constraint_violations(self, points: int = 40) -> dict[str, float]:
        """Largest violation of each bound (``rows.box_violations``) between the nodes of the
        final stage (``points`` per segment; the controls one-sided up to each segment's
        ends), relative to the bound (0: none)."""
        sol = self.solution
        x = np.asarray(sol.state(segment_grid(sol.breaks, points)))
        u = np.asarray(sol.control(segment_grid(sol.breaks, points, one_sided=True)))
        return box_violations(x, u, self.config.bounds, self.config.formulation == "rate")


_PARAMETRIC_BOUNDS = ("delta_N_max", "delta_F_max", "rate_N_max", "rate_F_max")
# mesh = "auto": state bounds at 10 points inside every segment (measured on the 10 m dive: the
# between-node deflection violation falls from 7-13 % to 0.1-0.4 % of the bound on 16 x 4/5
# meshes) and at most 8 mesh iterations (docs/reproduction.md, "Adaptive mesh")
AUTO_BOUND_POINTS = 10
AUTO_MAX_ITERATIONS = 8
# A stage whose IPOPT run fails is solved once more from the same guess with the adaptive
# (Mehrotra-type) barrier update instead of IPOPT's monotone default. Found by the sweep: a planner
# built at 10 m / 85 m/s re-solving 30 m / 95 m/s ended its N = 5 stage in Restoration_Failed
# after 1510 iterations, while planners built at 30 m / 85, 10 m / 95, 20 m / 95, 30 m / 90 m/s
# converged (the NLP scaling follows the build values); with this option it converges in 20
# iterations to the same optimum (3.1236768261663 s, 1e-15). benchmarks/README.md, "Sweep".
RETRY_OPTIONS = (("ipopt.mu_strategy", "adaptive"),)


class DivePlanner:
    """The dive built once, re-solved many times (do-mpc style: one model, compiled once).

    ``DivePlanner(config)`` builds one :class:`~supercav.tdgpm.Solver` per stage mesh of
    ``config.nodes`` (paper mode: N = 5 then N = 20) on one parametric problem
    (:func:`dive_problem`); ``planner.solve(depth=..., speed=..., bounds=..., guess=...)`` re-solves
    for a new depth change, initial speed (the trim and the past are recomputed) and deflection /
    rate bounds with no symbolic work. ``guess`` may be a :class:`DiveResult` of this planner: the
    final stage is then warm-started from it directly (primal and dual values), skipping the coarse
    stage; if that warm start does not converge (the new values are too far from the old ones),
    the staged solve from the plain guess runs instead. Everything else in ``config`` is
    structure: a new value needs a new planner.
    """

    def __init__(self, config: DiveConfig | None = None):
        self.config = DiveConfig() if config is None else config
        cfg = self.config
        self._trims: dict[float, Any] = {}
        tr = self.trim(cfg.speed)
        tic = time.perf_counter()
        self.problem = dive_problem(cfg, tr)
        options = dict(cfg.ipopt_options) or None
        guess = initial_guess(cfg, tr)
        jit = True if cfg.jit else None  # None: the environment variable SUPERCAV_JIT decides
        self.solvers = []
        # mesh = "auto": only the first stage is a fixed mesh; the adaptive loop follows it
        for k, stage in enumerate(stage_meshes(cfg.mesh, cfg.nodes, auto_fine=False)):
            pk = dive_parameters(cfg, tr, k)
            self.solvers.append(Solver(self.problem, stage.mesh, guess=guess, options=options,
                                       parameters=pk, jit=jit, **solver_bounds(stage)))
        self._warmup = None
        if cfg.guess == "straight" and cfg.cavity == "delayed":
            q = replace(cfg, cavity="quasi-steady")
            self._warmup = Solver(dive_problem(q, tr, 0), cfg.nodes[0],
                                  guess=initial_guess(q, tr), options=options,
                                  parameters=dive_parameters(q, tr, 0), jit=jit)
        self.build_time = time.perf_counter() - tic

    def trim(self, speed: float):
        """The level trim at ``speed`` (cached)."""
        key = float(speed)
        if key not in self._trims:
            tr = trim(self.config.params, speed=key)
            if not getattr(tr, "success", True):
                raise ValueError(f"speed: trim at {key} m/s did not converge")
            self._trims[key] = tr
        return self._trims[key]

    def config_for(self, depth=None, speed=None, bounds: DiveBounds | None = None) -> DiveConfig:
        """The config of one solve (the planner's with the runtime values replaced); ValueError
        when ``bounds`` changes a bound that is structure (not a runtime parameter)."""
        cfg = self.config
        kw: dict[str, Any] = {}
        if depth is not None:
            kw["depth"] = depth
        if speed is not None:
            kw["speed"] = speed
        if bounds is not None:
            if not isinstance(bounds, DiveBounds):
                raise ValueError("bounds must be a DiveBounds")
            fixed = [f.name for f in fields(DiveBounds) if f.name not in _PARAMETRIC_BOUNDS
                     and getattr(bounds, f.name) != getattr(cfg.bounds, f.name)]
            if fixed:
                raise ValueError(f"bounds.{fixed[0]} is built into the planner; only "
                                 f"{', '.join(_PARAMETRIC_BOUNDS)} change between solves")
            kw["bounds"] = bounds
        return replace(cfg, **kw) if kw else cfg

    def solve(self, depth=None, speed=None, bounds: DiveBounds | None = None,
              guess=None) -> DiveResult:
        """Solve the dive for new runtime values (see the class docstring); never raises for
        non-convergence."""
        cfg = self.config_for(depth, speed, bounds)
        tr = self.trim(cfg.speed)
        stages: list[Solution] = []
        warmup = None
        if isinstance(guess, DiveResult) and guess.stages and \
                guess.solution._extra.get("solver") is self.solvers[-1]:
            sol = self.solvers[-1].solve(dive_parameters(cfg, tr), guess=guess.solution)
            if sol.success:
                return DiveResult(config=cfg, trim=tr, stages=(sol,), warm_started=True)
            guess = None  # too far for a warm start: the full staged solve from the plain guess
        g: Any = initial_guess(cfg, tr) if guess is None else guess
        if self._warmup is not None and guess is None:
            q = replace(cfg, cavity="quasi-steady")
            warmup = self._warmup.solve(dive_parameters(q, tr, 0), guess=initial_guess(q, tr))
            if not warmup.success:
                return DiveResult(config=cfg, trim=tr, stages=(warmup,), warmup=warmup)
            g = warmup
        retried = []
        for k, solver in enumerate(self.solvers):
            pk = dive_parameters(cfg, tr, k)
            sol = solver.solve(pk, guess=g)
            if not sol.success and "ipopt.mu_strategy" not in dict(cfg.ipopt_options):
                # one retry of a failed stage with IPOPT's adaptive barrier update (no rebuild)
                retry = solver.solve(pk, guess=g, options=dict(RETRY_OPTIONS))
                retried.append(k)
                if retry.success:  # the stage's time counts both attempts
                    retry.timings["solve"] += sol.timings["solve"]
                    sol = retry
            stages.append(sol)
            if not sol.success:
                break
            g = sol
        if cfg.mesh == "auto" and stages and stages[-1].success:
            stages.append(self._adaptive(cfg, tr, stages[-1]))
        return DiveResult(config=cfg, trim=tr, stages=tuple(stages), warmup=warmup,
                          retried=tuple(retried))

    def _adaptive(self, cfg: DiveConfig, tr, guess: Solution) -> Solution:
        """The final stage on the hp-adaptive mesh (supercav.tdgpm.adaptive) from the coarse
        stage: 8 segments of 5 nodes to start, the state bounds and the angle of attack also at
        AUTO_BOUND_POINTS points inside every segment, the control bounds on the Bernstein
        coefficients of every segment's control interpolant (held everywhere: in the rate
        formulation the flown deflection rate is that interpolant)."""
        return solve(self.problem, mesh="auto", tolerance=cfg.tolerance, guess=guess,
                     options=dict(cfg.ipopt_options) or None,
                     parameters=dive_parameters(cfg, tr, len(cfg.contact_width)),
                     initial_mesh=Mesh(breaks=np.linspace(0.0, 1.0, 9), nodes=5),
                     bound_points=AUTO_BOUND_POINTS, bound_controls=True, bound_path=True,
                     max_iterations=AUTO_MAX_ITERATIONS, jit=True if cfg.jit else None)


def solve_dive(config: DiveConfig | None = None, trim_result=None) -> DiveResult:
    """Solve the dive in stages (paper section 4: N = 5 from a plain guess, then N = 20 warm-started
    from it) with a :class:`DivePlanner` built for ``config``. A stage that fails stops the
    sequence; the result says so (never raises for non-convergence). The first stage's
    ``timings["build"]`` carries the planner's build time."""
    config = DiveConfig() if config is None else config
    planner = DivePlanner(config)
    if trim_result is not None:
        planner._trims[float(config.speed)] = trim_result
    res = planner.solve()
    if res.stages:
        res.stages[0].timings["build"] += planner.build_time
    return res
