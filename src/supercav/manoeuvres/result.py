"""The result of a manoeuvre solve (:class:`ManoeuvreResult`): its stages, thrust, exact loads,
the bound / path-constraint check between the nodes, summary and trajectory table; what
``verify.verify_dive`` and ``report.assess`` read. Built by ``library.plan``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..vehicle import level_flight_history, transom_immersion
from ..vehicle.compiled import compiled_vehicle
from ..vehicle.forces import EXACT
from ..vehicle.states import DEFLECTIONS, VEHICLE_STATES, Control, State
from .phases import is_dive, rate_formulation
from .rows import box_violations
from .spec import THRUST, ManoeuvreSpec
from .terms import CONTACT_SCALE, _pwl, _trim_value, start_past

__all__ = ["ManoeuvreResult", "DiveResult", "StagedStatus", "segment_grid", "stage_nodes",
           "trajectory_table", "assess_manoeuvre"]

_DEG = math.pi / 180.0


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




class _Joined:
    """A PhasedSolution seen as one Solution (what verify_dive reads): nodes, breaks and LG
    nodes of all phases in order."""

    def __init__(self, sol):
        self._sol = sol
        ph = sol.phases
        self.t0, self.tf = float(sol.t0), float(sol.tf)
        self.t = np.concatenate([p.t for p in ph])
        self.x = np.concatenate([p.x for p in ph])
        self.t_lg = np.concatenate([p.t_lg for p in ph])
        self.breaks = np.concatenate([ph[0].breaks] + [p.breaks[1:] for p in ph[1:]])
        self.initial_state = sol.initial_state
        self.final_state = sol.final_state

    def state(self, t):
        return self._sol.state(t)

    def control(self, t):
        return self._sol.control(t)


def stage_nodes(sol) -> int:
    """LG nodes of a stage's solution (of its first phase for a phased solution)."""
    s = sol.phases[0] if hasattr(sol, "phases") else sol
    return int(sum(s.mesh.nodes))


@dataclass(frozen=True)
class ManoeuvreResult(StagedStatus):
    """Stages of one manoeuvre solve (``stages[k]`` a Solution or PhasedSolution), the one
    result of every command (issue 19; ``DiveResult`` is the same class): ``spec`` what was
    solved (the dive is ``dive_spec(config)``), ``trim`` the start trim, ``nodes_used`` the LG
    nodes of each stage (per phase), ``end_trims`` the trims of 'end_trim' values; ``warmup``
    the quasi-steady warm-up solve (``guess = "straight"``), ``warm_started`` (only the final
    stage, warm-started from an earlier result) and ``retried`` (stages re-solved with the
    planner's RETRY_OPTIONS after a failed attempt). Duck-types what ``verify.verify_dive`` and
    ``report.assess`` read (``config`` is the spec's base DiveConfig, ``controls(t)`` the
    deflections)."""

    spec: ManoeuvreSpec
    trim: Any
    stages: tuple
    nodes_used: tuple = ()
    end_trims: dict = field(default_factory=dict)  # phase -> Trim of its 'end_trim' values
    warmup: Any = None
    warm_started: bool = False
    retried: tuple[int, ...] = ()

    def __post_init__(self):
        if not self.nodes_used:
            object.__setattr__(self, "nodes_used", tuple(stage_nodes(s) for s in self.stages))

    @property
    def config(self):
        return self.spec.base

    @property
    def raw_solution(self):
        return self.stages[-1]

    @property
    def solution(self):
        s = self.stages[-1]
        return _Joined(s) if hasattr(s, "phases") else s

    @property
    def phase_solutions(self) -> tuple:
        s = self.stages[-1]
        return tuple(s.phases) if hasattr(s, "phases") else (s,)

    def controls(self, t):
        """Deflections (delta_N, delta_F) [rad] of the final stage at times t (array (len, 2)):
        the deflection states, or the controls in the box formulation."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if not rate_formulation(self.spec):
            return np.asarray(self.stages[-1].control(t))
        return np.asarray(self.stages[-1].state(t))[:, DEFLECTIONS]

    def past_history(self):
        """The past before t = 0 as a vectorised s -> (6, len(s)) array (verify_dive and the
        snapshots read it), or None for the level trim start (their trim flight)."""
        return start_past(self.spec)

    @property
    def thrust_controlled(self) -> bool:
        return self.spec.thrust is not None

    @property
    def bounds_between_nodes(self) -> bool:
        """Whether the spec's mesh holds the bounds between the nodes (planner.holds_between_nodes;
        False in paper mode: at the nodes only)."""
        from .planner import holds_between_nodes

        return holds_between_nodes(self.spec.mesh)

    def thrust(self, t) -> np.ndarray:
        """Thrust [N] at times t: the planned thrust state with ``[controls] thrust``, else the
        start's constant trim thrust."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if not self.thrust_controlled:
            return np.full(t.shape, float(self.trim.thrust))
        return np.asarray(self.stages[-1].state(t), dtype=float)[:, THRUST].copy()

    def thrust_schedule(self):
        """The planned thrust history as a callable t -> N for the forward replay
        (``verify.verify_dive``): per segment the Chebyshev interpolant of the thrust state
        polynomial (flight.PolynomialControls, checked against the state to round-off), or
        None at constant trim thrust."""
        if not self.thrust_controlled:
            return None
        from .flight import PolynomialControls

        sol = self.solution
        breaks = np.asarray(sol.breaks, dtype=float)
        t_lg = np.asarray(sol.t_lg, dtype=float)
        # a state polynomial has one degree more than the LG nodes inside its segment
        degrees = [int(np.count_nonzero((t_lg > a) & (t_lg < b))) + 1
                   for a, b in zip(breaks[:-1], breaks[1:], strict=True)]

        def both(t):
            v = self.thrust(t)
            return np.column_stack([v, v])

        poly = PolynomialControls.from_function(both, breaks, degrees)
        probe = np.linspace(breaks[0], breaks[-1], 97)
        ref = self.thrust(probe)
        if np.max(np.abs(poly.values(probe)[:, 0] - ref)) > 1e-9 * (1.0 + np.max(np.abs(ref))):
            def plain(t):
                return float(self.thrust(min(max(t, breaks[0]), breaks[-1]))[0])
            return plain

        def fast(t):
            return float(poly.values([t])[0, 0])

        return fast

    def _grid(self, points: int = 40):
        out = []
        for k, sol in enumerate(self.phase_solutions):
            t = segment_grid(sol.breaks, points)
            out.append((k, t, np.asarray(sol.state(t))))
        return out

    def constraint_violations(self, points: int = 40) -> dict[str, float]:
        """Largest violation of each bound / path constraint on a fine grid (``points`` per
        segment of every phase), relative to its limit: the state and deflection bounds, the
        deflection (and thrust) rates and the angle of attack relative to the bound, a floor /
        ceiling relative to max(|limit|, 1 m), an end condition relative to max(|limit|, 1) in
        SI; 0 = none. The dive preset names its bounds without the phase (``delta_N``, ...) and
        checks the box bounds only (its end conditions are equalities at the last node), as
        result.json of ``supercav dive`` always did."""
        if is_dive(self.spec):
            sol = self.solution
            x = np.asarray(sol.state(segment_grid(sol.breaks, points)))
            u = np.asarray(sol.control(segment_grid(sol.breaks, points, one_sided=True)))
            return box_violations(x, u, self.spec.phases[0].bounds, rate_formulation(self.spec))
        out: dict[str, float] = {}

        def put(name, v):
            out[name] = max(out.get(name, 0.0), float(v))

        y0 = self.config.y0
        for k, t, x in self._grid(points):
            ph = self.spec.phases[k]
            b = ph.bounds
            # the box bounds and the rates (controls: the flown deflection / thrust rates, each
            # segment's interpolant up to both of its ends, one-sided at the breaks)
            sol = self.phase_solutions[k]
            u = np.asarray(sol.control(segment_grid(sol.breaks, points, one_sided=True)),
                           dtype=float)
            th = self.spec.thrust
            extra = [("thrust_rate", u[:, Control.THRUST_RATE], th.rate_max_N_s)] if th else []
            for name, v in box_violations(x, u, b, True, extra).items():
                put(f"phase{k}.{name}", v)
            if th is not None:
                scale = max(th.max_N, 1.0)
                put(f"phase{k}.thrust_min", max(np.max(th.min_N - x[:, THRUST]), 0.0) / scale)
                put(f"phase{k}.thrust_max", max(np.max(x[:, THRUST] - th.max_N), 0.0) / scale)
            d = y0 - x[:, State.Y]
            for name, pts, sign in (("floor", ph.path.floor, 1.0),
                                    ("ceiling", ph.path.ceiling, -1.0)):
                if not pts:
                    continue
                lim = _pwl(pts, 0.0)(x[:, State.X])
                v = sign * (d - lim)
                put(f"phase{k}.{name}", np.max(np.maximum(v, 0.0) / np.maximum(np.abs(lim),
                                                                                1.0)))
            if ph.path.h0_max is not None or ph.path.h0_min is not None:
                ld = self.loads_exact(t, x)
            if ph.path.h0_max is not None:
                put(f"phase{k}.h0", max(float(np.max(ld["h0"])) - ph.path.h0_max, 0.0)
                    / max(ph.path.h0_max, CONTACT_SCALE))
            if ph.path.h0_min is not None:
                b_ = 1.0 if ph.path.planing_wall == "lower" else -1.0
                h_side = transom_immersion(b_, ld["e_T"], ld["R_cT"], self.config.params)
                put(f"phase{k}.h0_min", max(ph.path.h0_min - float(np.min(h_side)), 0.0)
                    / ph.path.h0_min)
            xe = np.asarray(self.phase_solutions[k].final_state, dtype=float)
            for idx, c in ph.end:
                if c.trim or c.end_trim:
                    lo = hi = _trim_value(c, idx, self.trim, self.end_trims.get(k))
                else:
                    lo, hi = c.lo, c.hi
                v = (y0 - xe[State.Y]) if idx == State.Y else xe[idx]
                put(f"phase{k}.end{idx}", max(lo - v, v - hi, 0.0) / max(abs(lo), abs(hi), 1.0))
        return out

    def h0_exact(self, t, x) -> np.ndarray:
        """Transom immersion [m] with the exact contact model along the collocated trajectory
        at times t (states x), the delayed cavity from the collocated past (trim flight before
        t0), as in verify.verify_dive."""
        return self.loads_exact(t, x)["h0"]

    def loads_exact(self, t, x) -> dict:
        """The vehicle's load fields (``Loads``: h0, e_T, R_cT, ...) with the exact contact
        model along the collocated trajectory (see :meth:`h0_exact`)."""
        cfg = self.config
        cv = compiled_vehicle(cfg.params, cfg.samples, EXACT)
        level = self.past_history() or level_flight_history(cfg.speed, cfg.y0)
        sol = self.stages[-1]
        t0 = float(sol.t0)
        ages = cv.ages(x[:, State.V])
        s = (np.asarray(t)[:, None] - ages).ravel()
        past = np.asarray(sol.state(np.maximum(s, t0)), dtype=float).reshape(
            s.size, -1)[:, :VEHICLE_STATES]
        before = s < t0
        if before.any():
            past[before] = np.asarray(level(s[before]), dtype=float).T
        past = past.reshape(len(t), cfg.samples, VEHICLE_STATES)
        past[:, 0] = x[:, :VEHICLE_STATES]
        return cv.evaluate_loads(x[:, :VEHICLE_STATES], x[:, DEFLECTIONS], past, ages,
                                 self.thrust(t))

    def constraint_violation_max(self, points: int = 40) -> float:
        v = self.constraint_violations(points)
        return max(v.values()) if v else 0.0

    def phases_summary(self) -> list[dict]:
        out = []
        y0 = self.config.y0
        for sol in self.phase_solutions:
            xe = np.asarray(sol.final_state, dtype=float)
            end = {"x_m": float(xe[State.X]), "depth_m": float(y0 - xe[State.Y]),
                   "speed_mps": float(xe[State.V])}
            for key, idx in (("path_angle_deg", State.GAMMA), ("pitch_deg", State.PITCH),
                             ("omega_degps", State.OMEGA), ("delta_N_deg", State.DELTA_N),
                             ("delta_F_deg", State.DELTA_F)):
                end[key] = float(xe[idx] / _DEG)
            out.append({"final_time_s": float(sol.tf), "duration_s": float(sol.tf - sol.t0),
                        "end_state": end})
            if self.thrust_controlled:
                out[-1]["end_state"]["thrust_N"] = float(xe[THRUST])
        return out

    def bound_violation(self, points: int = 40) -> float:
        """Largest violation of :meth:`constraint_violations` (relative to its limit; 0: none).
        Paper mode enforces the bounds at the nodes only and its N = 20 polynomial overshoots
        them between the nodes (docs/reproduction.md)."""
        return self.constraint_violation_max(points)

    def summary(self) -> dict:
        """result.json's solver part: the flight summary, the largest violation between the
        nodes, each stage (nodes, segments, iterations, status, times, adaptive mesh iterations,
        retried) and, for a spec, its name, objective, each phase's end and, with thrust
        control, the thrust. The dive's record stays the dive's (its bounds as
        ``bound_violation_rel``, no phases: the report pages and the paper comparison read
        it as a dive)."""
        if is_dive(self.spec):
            return self.flight_summary() | {"bound_violation_rel": self.bound_violation(),
                                            "stages": self._stage_summaries()}
        sol = self.solution
        extra = {}
        if self.thrust_controlled:
            f = self.thrust(np.linspace(sol.t0, sol.tf, 401))
            extra["thrust"] = {"min_N": float(np.min(f)), "max_N": float(np.max(f)),
                               "final_N": float(f[-1]), "trim_N": float(self.trim.thrust)}
        return extra | {"name": self.spec.name} | self.flight_summary() | {
            "objective": float(self.stages[-1].objective),
            "constraint_violation_max": self.constraint_violation_max(),
            "phases": self.phases_summary(),
            "stages": self._stage_summaries()}

    def _stage_summaries(self) -> list[dict]:
        """Each stage: its nodes, segments, iterations, status, times, adaptive mesh
        iterations, whether it was retried, the backend that solved it (``backend_used``) and,
        where the fatrop backend fell back to IPOPT, why (``fallback``, else None)."""
        return [{"nodes": int(n), "segments": int(
                    (s.phases[0] if hasattr(s, "phases") else s).mesh.n_segments),
                 "iterations": int(s.iterations), "status": str(s.status),
                 "success": bool(s.success), "final_time_s": float(s.tf),
                 "build_time_s": float(s.timings.get("build", float("nan"))),
                 "solve_time_s": float(s.timings.get("solve", float("nan"))),
                 "mesh_iterations": len(getattr(s, "mesh_history", ())),
                 "retried": k in self.retried,
                 "backend_used": str(s.stats.get("backend", "ipopt")),
                 "fallback": s.stats.get("fatrop_fallback")}
                for k, (n, s) in enumerate(zip(self.nodes_used, self.stages, strict=True))]


#: the dive's result is the one result (issue 19); the old name stays
DiveResult = ManoeuvreResult


def trajectory_table(result: ManoeuvreResult, points: int | None = None):
    """``report.trajectory_table`` of a manoeuvre (t, states, deflections, rates, h0) plus, with
    thrust as a control, the thrust ``thrust_N`` and its rate ``thrust_rate_N_s``."""
    from .report import TRAJECTORY_POINTS
    from .report import trajectory_table as base

    n = TRAJECTORY_POINTS if points is None else points
    header, rows = base(result, n)
    if not result.thrust_controlled:
        return header, rows
    sol = result.solution
    t = np.linspace(float(sol.t0), float(sol.tf), n)
    f = result.thrust(t)
    rate = np.asarray(sol.control(t), dtype=float)[:, Control.THRUST_RATE]
    rows = [r + [float(a), float(b)] for r, a, b in zip(rows, f, rate, strict=True)]
    return header + ["thrust_N", "thrust_rate_N_s"], rows


def assess_manoeuvre(result: ManoeuvreResult, verification=None, *, replay_error=None):
    """``report.assess``: the one earned-status rule (IPOPT status, replay thresholds and the
    bounds between the nodes), kept under its old name."""
    from .report import assess

    return assess(result, verification, replay_error=replay_error)
