"""Any vertical-plane manoeuvre from a :class:`~supercav.manoeuvres.spec.ManoeuvreSpec` (issue 11).

:func:`build_problem` turns a spec into a TDGPM problem with the dive's dynamics and history
(``dive._dive_functions``, rate formulation: states ``[x, y, V, Theta, theta, omega, delta_N,
delta_F]``, controls the deflection rates, thrust at its trim value — or, with ``[controls]
thrust``, the thrust as a 9th state driven by its rate, a 3rd control): one
``OptimalControlProblem`` per phase, a ``MultiPhaseProblem`` when there are several (the state is
continuous across a boundary, the delayed cavity reads across it). :func:`plan` solves it in
stages (coarse global mesh, then a fine one), replays it in the forward simulator
(``verify.verify_dive`` on a duck-typed result) and measures the largest bound / path
constraint violation on a fine grid (:meth:`ManoeuvreResult.constraint_violation`).

The paper's dive is :func:`supercav.manoeuvres.spec.dive_spec`; in paper mode its optimum is the
one of ``solve_dive`` (tests/manoeuvres/test_library.py).
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from ..tdgpm import MultiPhaseProblem, OptimalControlProblem, Solver, solve
from ..vehicle import (
    ContactModel,
    cavity_section_at_station,
    loads,
    transom_immersion,
    trim,
)
from ..vehicle.dynamics import derivative_from_loads
from ..vehicle.states import State
from .dive import _dive_functions, delayed_track, dive_parameters
from .planner import (
    BOUND_POINTS,
    FINE_NODES,
    FINE_SEGMENTS,
    PATH_POINTS,
    solver_bounds,
    stage_meshes,
)
from .report import CONSTRAINT_TOLERANCE
from .result import ManoeuvreResult, assess_manoeuvre, trajectory_table
from .rows import alpha_row, state_scale, vehicle_bounds
from .spec import THRUST, ManoeuvreSpec
from .terms import CONTACT_BUDGET, CONTACT_SCALE, _pwl, _trim_value, start_past

__all__ = ["build_problem", "plan", "ManoeuvreResult", "plain_guess", "assess_manoeuvre",
           "check_start", "end_trims", "n_states", "trajectory_table",
           "FINE_SEGMENTS", "FINE_NODES", "BOUND_POINTS", "PATH_POINTS", "CONSTRAINT_TOLERANCE"]

_DEG = math.pi / 180.0
# smoothing width [m of x] of the kinks of a piecewise-linear floor / ceiling inside the NLP
_KINK_WIDTH = 0.05
# the y bounds of a phase: its end depths widened by half their span (at least this) each way
_MIN_SPAN = 10.0


def _groups(spec: ManoeuvreSpec) -> list[list[int]]:
    """Runs of consecutive phases that end at a given depth: the phases with a free end depth
    before it and that phase (a trailing run of free ends is one group too)."""
    out, cur = [], []
    for k, ph in enumerate(spec.phases):
        cur.append(k)
        if ph.end_of(State.Y) is not None:
            out.append(cur)
            cur = []
    if cur:
        out.append(cur)
    return out


def _end_depths(spec: ManoeuvreSpec) -> list[float]:
    """Depth below the start at each phase boundary [0, end_1, ...] (for the bounds and the
    guess only): a given end depth, else on the straight line (in guessed time) between the
    given depths around it (or the previous one when no later depth is given)."""
    taus = _durations(spec)
    d = [0.0] * (len(spec.phases) + 1)
    for grp in _groups(spec):
        a = d[grp[0]]
        c = spec.phases[grp[-1]].end_of(State.Y)
        b = a if c is None else 0.5 * (c.lo + c.hi)
        total = sum(taus[k] for k in grp)
        run = 0.0
        for k in grp:
            run += taus[k]
            d[k + 1] = a + (b - a) * run / total
    return d


def _durations(spec: ManoeuvreSpec) -> list[float]:
    """Guessed duration of each phase: x-distance / speed when an end x is given, else the
    dive's rule 2 sqrt(|depth change| / 7.4 m/s^2) (dive.initial_guess) over a run of phases
    up to a given end depth, shared equally (each at least its duration_min); base.tf_guess for
    a one-phase spec. Each is moved into its phase's duration window [tf_min, tf_max]: a glide
    guessed over the rule's 2.33 s sampled on a phase fixed at 3 s or 4 s failed the coarse
    stage (Restoration_Failed), the glide over the phase's own duration converges (10 m at
    minimum effort in 2.5 / 3.0 / 4.0 s: 22 / 18 / 23 coarse iterations; 2.5 s took 142)."""
    return [min(max(tau, ph.bounds.tf_min), ph.bounds.tf_max)
            for tau, ph in zip(_rule_durations(spec), spec.phases, strict=True)]


def _rule_durations(spec: ManoeuvreSpec) -> list[float]:
    if len(spec.phases) == 1 and spec.base.tf_guess is not None:
        return [spec.base.tf_guess]
    out = [0.0] * len(spec.phases)
    x_prev, d_prev = 0.0, 0.0
    for grp in _groups(spec):
        c = spec.phases[grp[-1]].end_of(State.Y)
        d_end = d_prev if c is None else 0.5 * (c.lo + c.hi)
        share = 2.0 * math.sqrt(max(abs(d_end - d_prev), 1.0) / 7.4) / len(grp)
        for k in grp:
            ph = spec.phases[k]
            cx = ph.end_of(State.X)
            if cx is not None:
                x_end = 0.5 * (cx.lo + cx.hi)
                out[k] = max((x_end - x_prev) / spec.base.speed, 0.3)
                x_prev = x_end
            else:
                out[k] = max(share, ph.duration_min)
                x_prev += out[k] * spec.base.speed
        d_prev = d_end
    return out


def _has_contact(spec: ManoeuvreSpec) -> bool:
    return any(ph.contact for ph in spec.phases)


def n_states(spec: ManoeuvreSpec) -> int:
    """States of the spec's problem: the dive's 8, the thrust (index THRUST = 8) with
    ``[controls] thrust``, then the contact integral z with a no-contact limit."""
    return (State.DELTA_F + 1) + (spec.thrust is not None) + _has_contact(spec)


def end_trims(spec: ManoeuvreSpec) -> dict:
    """{phase index: Trim} at the fixed end speed of every phase that asks for ``end_trim``."""
    out = {}
    for k, ph in enumerate(spec.phases):
        if any(c.end_trim for _, c in ph.end):
            v = ph.end_of(State.V).lo
            tk = trim(spec.base.params, speed=v)
            if not getattr(tk, "success", True):
                raise ValueError(f"phase[{k}].end.speed: trim at {v:g} m/s did not converge "
                                 f"('end_trim')")
            out[k] = tk
    return out


def check_start(spec: ManoeuvreSpec, tr) -> None:
    """ValueError (one line, the field named) if the start trim ``tr`` is outside the thrust
    control's range, or an 'end_trim' thrust is; called by :func:`plan` and the CLI before any
    solve."""
    th = spec.thrust
    if th is None:
        return
    if not th.min_N <= tr.thrust <= th.max_N:
        raise ValueError(f"controls.thrust: the start trim thrust {tr.thrust:.1f} N at "
                         f"{spec.base.speed:g} m/s must lie in [min_N, max_N] = "
                         f"[{th.min_N:g}, {th.max_N:g}] N")
    for k, tk in end_trims(spec).items():
        c = spec.phases[k].end_of(THRUST)
        if c is not None and c.end_trim and not th.min_N <= tk.thrust <= th.max_N:
            raise ValueError(f"phase[{k}].end.thrust_N: the end trim thrust {tk.thrust:.1f} N "
                             f"must lie in [controls.thrust.min_N, max_N] = [{th.min_N:g}, "
                             f"{th.max_N:g}] N")


def start_trim(spec: ManoeuvreSpec, tr):
    """The trim result the problem uses: ``tr``, with its thrust replaced by a given
    ``start.state.thrust_N`` at constant thrust (no thrust control): the given motor thrust,
    e.g. the one of the manoeuvre whose end state starts this one."""
    st = spec.start
    if st is None or st.thrust is None or spec.thrust is not None:
        return tr
    from dataclasses import replace

    return replace(tr, thrust=float(st.thrust))


def start_values(spec: ManoeuvreSpec, tr) -> list[float]:
    """The start state [x, y, V, Theta, theta, omega, delta_N, delta_F] (+ [T] with thrust
    control): level trim at base.y0 / base.speed, or the spec's given start state (its missing
    deflections / thrust at their trim values)."""
    cfg, st = spec.base, spec.start
    if st is None:
        x = [0.0, cfg.y0, cfg.speed, 0.0, 0.0, 0.0, float(tr.delta_N), float(tr.delta_F)]
    else:
        x = [0.0, cfg.y0, cfg.speed, st.path_angle, st.pitch, st.omega,
             float(tr.delta_N) if st.delta_N is None else st.delta_N,
             float(tr.delta_F) if st.delta_F is None else st.delta_F]
    if spec.thrust is not None:
        x.append(float(tr.thrust) if st is None or st.thrust is None else st.thrust)
    return x


def _functions(spec: ManoeuvreSpec, k: int):
    """(dynamics, history, n_states) of phase k: the dive's (8 states); with thrust as a control
    the thrust T as a 9th state (T' = u[2]) that replaces the constant trim thrust in the loads;
    with a no-contact limit in any phase the contact integral z as the last state (same loads,
    plus h0)."""
    cfg = spec.base
    dyn, hist = _dive_functions(cfg)
    thr = spec.thrust is not None
    contact = _has_contact(spec)
    past0 = start_past(spec)
    if past0 is not None:  # a given start: its past, its deflections (and thrust)
        st = spec.start

        def hist(s, p):
            dn = p["delta_N_trim"] if st.delta_N is None else st.delta_N
            df = p["delta_F_trim"] if st.delta_F is None else st.delta_F
            return list(past0(s)) + [dn + 0.0 * s, df + 0.0 * s]

    if not thr and not contact:
        return dyn, hist, State.DELTA_F + 1
    lim = spec.phases[k].path.h0_max if spec.phases[k].contact else None
    pv = cfg.params

    def history(s, p):
        h = list(hist(s, p))
        if thr:
            f0 = p["thrust"] if spec.start is None or spec.start.thrust is None else \
                spec.start.thrust
            h.append(f0 + 0.0 * s)
        return h + [0.0 * s] if contact else h

    def dynamics(t, x, u, past, p):
        X, ages, track = delayed_track(cfg, t, x, past)
        T = x[THRUST] if thr else p["thrust"]
        ld = loads(X, [x[State.DELTA_N], x[State.DELTA_F]], track, ages, pv, T,
                   ContactModel(p["contact_width"]))
        f = derivative_from_loads(X, ld, pv) + [u[0], u[1]]
        if thr:
            f.append(u[2])
        if not contact:
            return f
        if lim is None:
            return f + [0.0 * X[2]]
        e = ca.fmax(0.0, ld.h0_raw - lim) / CONTACT_SCALE
        return f + [e * e]

    return dynamics, history, n_states(spec)


def _path_rows(cfg, ph, b, y0: float):
    """(path callable, path bounds) of a phase: the angle of attack, the floor / ceiling
    (kinks smoothed over _KINK_WIDTH) and the pointwise immersion limits (past-reading rows of
    the delayed cavity at the transom)."""
    floor = _pwl(ph.path.floor, _KINK_WIDTH) if ph.path.floor else None
    ceiling = _pwl(ph.path.ceiling, _KINK_WIDTH) if ph.path.ceiling else None
    lim = ph.path
    pw_max = lim.h0_max is not None and lim.contact_limit == "pointwise"
    pw_min = lim.h0_min is not None

    def rows(t, x):
        g = [alpha_row(x)]
        if floor is not None:
            g.append(floor(x[State.X]) - (y0 - x[State.Y]))
        if ceiling is not None:
            g.append((y0 - x[State.Y]) - ceiling(x[State.X]))
        return g

    def immersion(t, x, past):
        """[h_+, h_-]: the transom immersion into the lower / upper cavity wall, the
        expression of the contact force (vehicle.transom_immersion, delayed cavity)."""
        X, ages, track = delayed_track(cfg, t, x, past)
        sec = cavity_section_at_station(X, track, ages, cfg.params.L, cfg.params)
        return [transom_immersion(b_, sec.e, sec.R_c, cfg.params) for b_ in (1.0, -1.0)]

    if pw_max or pw_min:
        side = 0 if lim.planing_wall == "lower" else 1

        def path(t, x, u, past, p):
            h = immersion(t, x, past)
            g = rows(t, x)
            if pw_max:
                g += h
            if pw_min:
                g.append(h[side])
            return g
    else:
        def path(t, x, u, p):
            return rows(t, x)

    n_g = 1 + (floor is not None) + (ceiling is not None)
    g_lo = [-b.alpha_max] + [0.0] * (n_g - 1)
    g_hi: list[Any] = [b.alpha_max] + [None] * (n_g - 1)
    if pw_max:
        g_lo += [None, None]
        g_hi += [lim.h0_max, lim.h0_max]
    if pw_min:
        g_lo.append(lim.h0_min)
        g_hi.append(lim.h0_max)
    path_bounds = (g_lo, g_hi)
    return path, path_bounds


def _phase_problem(spec: ManoeuvreSpec, k: int, tr, depths, stage: int,
                   trims_end: dict | None = None) -> OptimalControlProblem:
    cfg = spec.base
    ph = spec.phases[k]
    b = ph.bounds
    th = spec.thrust
    y0 = cfg.y0
    dynamics, history, n = _functions(spec, k)
    tr_end = (trims_end or {}).get(k)
    grp = next(g for g in _groups(spec) if k in g)  # the bounds of the run's straight glide
    ya, yb = y0 - depths[grp[0]], y0 - depths[grp[-1] + 1]
    span = max(abs(ya - yb), _MIN_SPAN)
    y_lo, y_hi = min(ya, yb) - 0.5 * span, max(ya, yb) + 0.5 * span
    lo, hi = vehicle_bounds(b, y_lo, y_hi, (b.delta_N_max, b.delta_F_max))

    final: list[Any] = [None] * n
    for idx, c in ph.end:
        if c.trim or c.end_trim:
            final[idx] = _trim_value(c, idx, tr, tr_end)
            continue
        lo_v, hi_v = (y0 - c.hi, y0 - c.lo) if idx == State.Y else (c.lo, c.hi)
        final[idx] = lo_v if lo_v == hi_v else (lo_v, hi_v)
    if k == 0:
        initial: list[Any] = start_values(spec, tr)[:State.DELTA_F + 1]
    else:
        initial = [None] * n
    extra_scale = []
    u_lo, u_hi = [-b.rate_N_max, -b.rate_F_max], [b.rate_N_max, b.rate_F_max]
    u_scale = [b.rate_N_max, b.rate_F_max]
    if th is not None:
        lo.append(th.min_N)
        hi.append(th.max_N)
        if k == 0:
            initial.append(start_values(spec, tr)[THRUST])
        extra_scale.append(max(float(tr.thrust), 1.0))
        u_lo.append(-th.rate_max_N_s)
        u_hi.append(th.rate_max_N_s)
        u_scale.append(th.rate_max_N_s)
    if _has_contact(spec):
        lo.append(0.0)
        hi.append(None)
        final[n - 1] = (0.0, CONTACT_BUDGET)
        if k == 0:
            initial.append(0.0)
        extra_scale.append(CONTACT_BUDGET)
    tmin = [q.bounds.tf_min for q in spec.phases]
    tmax = [q.bounds.tf_max for q in spec.phases]
    t0 = 0.0 if k == 0 else (sum(tmin[:k]), sum(tmax[:k]))
    tf = (sum(tmin[:k + 1]), sum(tmax[:k + 1]))

    path, path_bounds = _path_rows(cfg, ph, b, y0)
    last = k == len(spec.phases) - 1
    tw, ew = spec.time_weight, spec.effort_weight + spec.regularization
    running = None
    if ew > 0.0:
        def running(t, x, u, p):
            e = (u[0] / b.rate_N_max) ** 2 + (u[1] / b.rate_F_max) ** 2
            if th is not None:
                e = e + (u[2] / th.rate_max_N_s) ** 2
            return ew * e
    terminal = None
    if last and spec.objective == "max_final_speed":
        v_ref = cfg.speed

        def terminal(t0_, xa, tf_, xb, p):
            return -xb[2] / v_ref  # J = -V(t_f) / V0: the largest final speed
    elif last and tw > 0.0:
        def terminal(t0_, xa, tf_, xb, p):
            return tw * tf_
    dmax = max(max(abs(d) for d in depths), 1.0)
    scale = state_scale(cfg.speed, dmax, b) + extra_scale
    return OptimalControlProblem(
        n_states=n, n_controls=len(u_lo), dynamics=dynamics, history=history,
        running_cost=running, terminal_cost=terminal, t0=t0, tf=tf,
        initial_state=initial, final_state=final, state_bounds=(lo, hi),
        control_bounds=(u_lo, u_hi),
        path_constraints=path, path_bounds=path_bounds, state_scale=scale,
        control_scale=u_scale,
        parameters=dive_parameters(cfg, tr, stage),
        duration=(ph.duration_min, math.inf) if ph.duration_min > 0.0 else None)


def build_problem(spec: ManoeuvreSpec, trim_result=None, stage: int = -1):
    """The spec as a TDGPM problem: an OptimalControlProblem (one phase) or a MultiPhaseProblem;
    runtime parameters as the dive's (``dive.PARAMETERS``; the contact width of ``stage``)."""
    tr = trim(spec.base.params, speed=spec.base.speed) if trim_result is None else trim_result
    tr = start_trim(spec, tr)
    depths = _end_depths(spec)
    te = end_trims(spec)
    probs = [_phase_problem(spec, k, tr, depths, stage, te) for k in range(len(spec.phases))]
    return probs[0] if len(probs) == 1 else MultiPhaseProblem(tuple(probs))


def plain_guess(spec: ManoeuvreSpec, tr) -> dict:
    """Straight glides between the phase end depths (dive.initial_guess per phase: positions on
    the line at the trim speed, path angle and pitch of the line, trim deflections, zero rates).
    With thrust as a control the speed goes linearly to a phase's given end speed (the middle
    of a range) and the thrust linearly to its 'end_trim' / fixed end value (else it stays at
    the start trim thrust)."""
    cfg = spec.base
    depths = _end_depths(spec)
    taus = _durations(spec)
    T = np.concatenate([[0.0], np.cumsum(taus)])
    # the straight glide of a run of phases (free end depths inside it): its path angle
    slope = {}
    for grp in _groups(spec):
        dd = depths[grp[-1] + 1] - depths[grp[0]]
        for k in grp:
            slope[k] = -math.atan2(dd, cfg.speed * sum(taus[j] for j in grp))
    n = n_states(spec)
    thr = spec.thrust is not None
    te = end_trims(spec) if thr else {}
    v_a = cfg.speed
    f_a = start_values(spec, tr)[THRUST] if thr else float(tr.thrust)
    ts, xs = [], []
    for k, tau in enumerate(taus):
        t = np.linspace(0.0, tau, 11)
        s = t / tau
        dd = depths[k + 1] - depths[k]
        gamma = slope[k]
        x = np.zeros((t.size, n))
        x[:, State.X] = cfg.speed * (t + T[k])
        x[:, State.Y] = cfg.y0 - depths[k] - dd * s
        x[:, State.V] = cfg.speed
        x[:, State.GAMMA] = gamma
        x[:, State.PITCH] = gamma
        x[:, State.DELTA_N] = tr.delta_N
        x[:, State.DELTA_F] = tr.delta_F
        if thr:
            ph = spec.phases[k]
            cv, cf = ph.end_of(State.V), ph.end_of(THRUST)
            v_b = v_a if cv is None else 0.5 * (cv.lo + cv.hi)
            f_b = f_a
            if cf is not None:
                f_b = (_trim_value(cf, THRUST, tr, te.get(k)) if (cf.trim or cf.end_trim)
                       else 0.5 * (cf.lo + cf.hi))
            x[:, State.V] = v_a + (v_b - v_a) * s
            x[:, THRUST] = f_a + (f_b - f_a) * s
            v_a, f_a = v_b, f_b
        ts.append(t + T[k])
        xs.append(x)
    t = np.concatenate(ts)
    g = {"t": t, "x": np.concatenate(xs),
         "u": np.zeros((t.size, 3 if thr else 2))}
    if len(taus) == 1:
        g["tf"] = float(T[-1])
    else:
        g["T"] = T
    return g


def plan(spec: ManoeuvreSpec, trim_result=None) -> ManoeuvreResult:
    """Solve ``spec`` in stages (see ManoeuvreSpec.mesh), each warm-started from the previous;
    a failed stage stops the sequence. Never raises for non-convergence."""
    cfg = spec.base
    tr = trim(cfg.params, speed=cfg.speed) if trim_result is None else trim_result
    if not getattr(tr, "success", True):
        raise ValueError(f"start.speed: trim at {cfg.speed:g} m/s did not converge")
    check_start(spec, tr)
    tr = start_trim(spec, tr)
    te = end_trims(spec)
    problem = build_problem(spec, tr)
    multi = len(spec.phases) > 1
    guess0 = plain_guess(spec, tr)
    options = dict(cfg.ipopt_options) or None
    g: Any = guess0
    stages = []
    used = []
    pw = any(ph.path.pointwise for ph in spec.phases)
    for k, stage in enumerate(stage_meshes(spec.mesh, cfg.nodes, spec.fine_segments)):
        m = [stage.mesh] * len(spec.phases) if multi else stage.mesh
        pk = dive_parameters(cfg, tr, k)
        solver = Solver(problem, m, guess=guess0 if (k == 0 or spec.mesh == "paper") else g,
                        options=options, parameters=pk, **solver_bounds(stage, pw))
        sol = solver.solve(pk, guess=g)
        stages.append(sol)
        used.append(stage.nodes)
        if not sol.success:
            break
        g = sol
    if spec.mesh == "auto" and stages[-1].success:
        sol = _adaptive_stage(spec, problem, pk, stages[-1], options, pw)
        stages.append(sol)
        used.append(int(sum(sol.mesh.nodes)))
    return ManoeuvreResult(spec=spec, trim=tr, stages=tuple(stages), nodes_used=tuple(used),
                           end_trims=te)


def _adaptive_stage(spec: ManoeuvreSpec, problem, parameters: dict, fine, options,
                    pointwise: bool):
    """mesh = "auto": the hp-adaptive mesh (supercav.tdgpm.adaptive) from the fine stage's
    mesh, solution and parameters, with its between-node bounds (BOUND_POINTS, the control
    bounds on the Bernstein coefficients, the path constraints at PATH_POINTS / BOUND_POINTS
    points), to ``spec.tolerance`` in at most ``spec.mesh_iterations`` solves. Its success
    needs IPOPT's convergence AND the mesh tolerance met (else Mesh_Tolerance_Not_Met)."""
    cfg = spec.base
    return solve(problem, mesh="auto", tolerance=spec.tolerance, guess=fine, options=options,
                 parameters=parameters, initial_mesh=fine.mesh,
                 bound_points=BOUND_POINTS, bound_controls=True,
                 bound_path=PATH_POINTS if pointwise else True,
                 max_iterations=spec.mesh_iterations, jit=True if cfg.jit else None)

