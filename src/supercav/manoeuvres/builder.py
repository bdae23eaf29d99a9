"""The one problem builder (issue 19): a :class:`~supercav.manoeuvres.spec.ManoeuvreSpec` as a
TDGPM problem, for every command (``dive`` through :func:`~supercav.manoeuvres.spec.dive_spec`,
``plan``, the sweep and, with a :class:`ParametricStart`, the guidance horizon).

States ``[x, y, V, Theta, theta, omega, delta_N, delta_F]`` (rate formulation: controls the
deflection rates), thrust at its trim value -- or, with ``[controls] thrust``, the thrust as a
9th state driven by its rate, a 3rd control -- then the contact integral z with a no-contact
limit; one ``OptimalControlProblem`` per phase, a ``MultiPhaseProblem`` when there are several
(the state is continuous across a boundary, the delayed cavity reads across it).

The delayed cavity enters as in the paper (section 3.2): at each node the window
``[t_i - 2L/V_i, t_i]`` is sampled at ``samples`` points through the core's ``past(s)``
(:func:`delayed_track`); every max(0, .) of the contact model is smoothed with the width of the
solve stage (runtime parameter ``contact_width``).

Runtime parameters (:data:`PARAMETERS`, re-solved without rebuilding): the start speed and its
trim (``speed``, ``thrust``, ``delta_N_trim``, ``delta_F_trim``: the level start, trim end values),
``contact_width``; for the dive preset (``spec.preset == "dive"``) also ``depth`` (end depth,
y bounds ``[y_f - depth/2, y0 + depth/2]``) and the deflection / rate bounds, and the box
formulation (deflections as controls) -- exactly the NLP ``dive.dive_problem`` built before
issue 19 (tests/manoeuvres/test_pipeline_optima.py: equal to 1e-12).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca

from ..tdgpm import MultiPhaseProblem, OptimalControlProblem
from ..vehicle import (
    ContactModel,
    cavity_section_at_station,
    loads,
    transom_immersion,
    trim,
)
from ..vehicle.dynamics import derivative_from_loads
from ..vehicle.model import SUPERCAVITATING
from ..vehicle.states import STATE_NAMES, VEHICLE_STATES, BoxControl, Control, State
from .phases import (
    _end_depths,
    _groups,
    _has_contact,
    end_trims,
    is_dive,
    n_states,
    rate_formulation,
    start_trim,
    start_values,
)
from .rows import alpha_row, state_scale, vehicle_bounds
from .spec import THRUST, ManoeuvreSpec
from .terms import CONTACT_BUDGET, CONTACT_SCALE, _pwl, _trim_value, start_past

__all__ = ["build_problem", "ParametricStart", "PARAMETERS", "problem_parameters",
           "dive_parameters", "delayed_track", "start_parameter", "MODEL"]

#: the vehicle model the manoeuvres fly (supercav.vehicle.model; a second model is one module)
MODEL = SUPERCAVITATING
#: runtime parameters of every manoeuvre NLP (SI / rad; the dive preset reads all of them)
PARAMETERS = ("depth", "speed", "thrust", "delta_N_trim", "delta_F_trim", "contact_width",
              "delta_N_max", "delta_F_max", "rate_N_max", "rate_F_max")
# smoothing width [m of x] of the kinks of a piecewise-linear floor / ceiling inside the NLP
_KINK_WIDTH = 0.05
# the y bounds of a phase: its end depths widened by half their span (at least this) each way
_MIN_SPAN = 10.0


def dive_parameters(config, trim_result, stage: int = -1) -> dict:
    """Values of the runtime parameters :data:`PARAMETERS` for the DiveConfig ``config`` (a
    spec's ``base``) at solve stage ``stage`` (default: the last stage's contact width)."""
    b = config.bounds
    k = len(config.nodes) - 1 if stage < 0 else stage
    return {"depth": float(config.depth), "speed": float(config.speed),
            "thrust": float(trim_result.thrust), "delta_N_trim": float(trim_result.delta_N),
            "delta_F_trim": float(trim_result.delta_F),
            "contact_width": float(config.stage_width(k)),
            "delta_N_max": b.delta_N_max, "delta_F_max": b.delta_F_max,
            "rate_N_max": b.rate_N_max, "rate_F_max": b.rate_F_max}


def start_parameter(index: int) -> str:
    """Name of the runtime parameter of start state ``index``: ``x0_<STATE_NAMES[index]>``
    (``x0_x``, ``x0_y``, ``x0_V``, ``x0_Theta``, ``x0_theta``, ``x0_omega``, ``x0_delta_N``,
    ``x0_delta_F``, ``x0_thrust``)."""
    return f"x0_{STATE_NAMES[index]}"


@dataclass(frozen=True)
class ParametricStart:
    """A start given at solve time (the guidance horizon's "now", issue 19).

    - the initial state of the first phase is the runtime parameters ``x0_<state>``
      (:func:`start_parameter`; the contact integral, if any, still starts at 0); their
      defaults are ``state`` (the vehicle states, + the thrust with thrust control) or, unset,
      the spec's own fixed start;
    - ``history(s, p)`` -> the past of ``[x, y, V, Theta, theta, omega, delta_N, delta_F]`` at
      s <= t0 (CasADi s; may read ``p``); None: the spec's own past (level trim or its given
      start); a thrust state / contact integral are appended as usual;
    - ``parameters``: the extra runtime parameters (name -> default) ``history`` and
      ``correction`` read (e.g. Chebyshev coefficients of the past, model-correction terms);
    - ``correction(t, x, u, p)`` -> a list added to the first len(list) state derivatives (an
      additive dynamics correction, e.g. the horizon's estimated bias / slope), or None;
    - ``alpha_relax(t, p)`` -> the extra |alpha| allowed at local time t (the horizon's
      relaxation near "now" of a plant flying just outside alpha_max: the row
      alpha * alpha_max / (alpha_max + alpha_relax) is held in +-alpha_max), or None;
    - ``runtime_bounds``: phase 0's deflection and rate bounds are the runtime parameters
      ``delta_N_max``, ``delta_F_max``, ``rate_N_max``, ``rate_F_max`` (defaults: phase 0's
      bounds) for every spec, as they are for the dive preset (the guidance holds them a margin
      inside the vehicle's); single-phase specs only.

    With ``ParametricStart()`` the NLP is the fixed start's with its numbers moved into
    parameters: the same optimum (tests/manoeuvres/test_builder.py, 1e-9).
    """

    history: Callable | None = None
    parameters: Mapping[str, float] = field(default_factory=dict)
    correction: Callable | None = None
    state: Sequence[float] | None = None
    alpha_relax: Callable | None = None
    runtime_bounds: bool = False

    def defaults(self, fixed: Sequence[float]) -> dict[str, float]:
        """The start parameters' defaults: ``state`` or the fixed start ``fixed``."""
        x = list(fixed if self.state is None else self.state)
        if len(x) != len(fixed):
            raise ValueError(f"start.state: {len(fixed)} values needed, got {len(x)}")
        return {start_parameter(i): float(v) for i, v in enumerate(x)} | {
            str(k): float(v) for k, v in self.parameters.items()}


def problem_parameters(spec: ManoeuvreSpec, tr, stage: int = -1,
                       start: ParametricStart | None = None) -> dict:
    """The runtime parameters of ``build_problem(spec, tr, stage, start=start)`` with their
    values: :func:`dive_parameters` of the spec's base (+ the start's)."""
    p = dive_parameters(spec.base, tr, stage)
    if start is not None:
        p |= start.defaults(start_values(spec, start_trim(spec, tr)))
        if start.runtime_bounds:
            b = spec.phases[0].bounds
            p |= {"delta_N_max": b.delta_N_max, "delta_F_max": b.delta_F_max,
                  "rate_N_max": b.rate_N_max, "rate_F_max": b.rate_F_max}
    return p


def delayed_track(config, t, x, past):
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


def _dive_functions(config):
    """The dive's dynamics and history callables for the core (the only place the two halves
    meet; rate or box formulation); every number that may change between solves comes from the
    parameter mapping ``p``."""
    pv = config.params
    rate = config.formulation == "rate"

    def history(s, p):
        h = MODEL.level_history(p["speed"], config.y0)(s)
        return h + [p["delta_N_trim"] + 0.0 * s, p["delta_F_trim"] + 0.0 * s] if rate else h

    def dynamics(t, x, u, past, p):
        X, ages, track = delayed_track(config, t, x, past)
        control = ([x[State.DELTA_N], x[State.DELTA_F]] if rate
                   else [u[BoxControl.DELTA_N], u[BoxControl.DELTA_F]])
        contact = ContactModel(p["contact_width"])
        f = MODEL.derivative(X, control, track, ages, pv, p["thrust"], contact)
        return f + [u[Control.RATE_N], u[Control.RATE_F]] if rate else f

    return dynamics, history


def _corrected(dynamics, correction):
    """``dynamics`` plus the additive ``correction(t, x, u, p)`` on its first entries."""
    if correction is None:
        return dynamics

    def corrected(t, x, u, past, p):
        f = list(dynamics(t, x, u, past, p))
        for i, c in enumerate(correction(t, x, u, p)):
            f[i] = f[i] + c
        return f

    return corrected


def _functions(spec: ManoeuvreSpec, k: int, start: ParametricStart | None = None):
    """(dynamics, history, n_states) of phase k: the dive's (8 states; 6 in the box formulation);
    with thrust as a control the thrust T as a 9th state (T' = the THRUST_RATE control) that
    replaces the constant trim thrust in the loads; with a no-contact limit in any phase the
    contact integral z as the last state (same loads, plus h0). A parametric ``start`` may
    replace the past and add its correction to the derivatives."""
    dyn, hist, n = _plain_functions(spec, k, start)
    return _corrected(dyn, None if start is None else start.correction), hist, n


def _plain_functions(spec: ManoeuvreSpec, k: int, start: ParametricStart | None):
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

    if start is not None and start.history is not None:
        hist = start.history
    if not thr and not contact:
        return dyn, hist, n_states(spec)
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
        f = derivative_from_loads(X, ld, pv) + [u[Control.RATE_N], u[Control.RATE_F]]
        if thr:
            f.append(u[Control.THRUST_RATE])
        if not contact:
            return f
        if lim is None:
            return f + [0.0 * X[State.V]]
        e = ca.fmax(0.0, ld.h0_raw - lim) / CONTACT_SCALE
        return f + [e * e]

    return dynamics, history, n_states(spec)


def _path_rows(cfg, ph, b, y0: float, alpha_relax=None):
    """(path callable, path bounds) of a phase: the angle of attack (relaxed by
    ``alpha_relax(t, p)``, :class:`ParametricStart`), the floor / ceiling (kinks smoothed over
    _KINK_WIDTH) and the pointwise immersion limits (past-reading rows of the delayed cavity at
    the transom)."""
    floor = _pwl(ph.path.floor, _KINK_WIDTH) if ph.path.floor else None
    ceiling = _pwl(ph.path.ceiling, _KINK_WIDTH) if ph.path.ceiling else None
    lim = ph.path
    pw_max = lim.h0_max is not None and lim.contact_limit == "pointwise"
    pw_min = lim.h0_min is not None

    def rows(t, x, p=None):
        g = [alpha_row(x) if alpha_relax is None else
             alpha_row(x) * b.alpha_max / (b.alpha_max + alpha_relax(t, p))]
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
            g = rows(t, x, p)
            if pw_max:
                g += h
            if pw_min:
                g.append(h[side])
            return g
    else:
        def path(t, x, u, p):
            return rows(t, x, p)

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


def _y_range(spec: ManoeuvreSpec, k: int, depths) -> tuple[float, float]:
    """The y bounds of phase k: the end depths of its run of phases (the run's straight glide)
    widened by half their span (at least _MIN_SPAN) each way."""
    y0 = spec.base.y0
    grp = next(g for g in _groups(spec) if k in g)
    ya, yb = y0 - depths[grp[0]], y0 - depths[grp[-1] + 1]
    span = max(abs(ya - yb), _MIN_SPAN)
    return min(ya, yb) - 0.5 * span, max(ya, yb) + 0.5 * span


def _dive_rows(spec: ManoeuvreSpec, start: ParametricStart | None) -> dict:
    """The dive preset's boundary rows, all from the runtime parameters (``dive_problem``
    before issue 19): y in [y_f - depth/2, y0 + depth/2], level end at y0 - depth with the trim
    deflections, the deflection / rate bounds of ``p``; the box formulation without the
    deflection states."""
    cfg = spec.base
    b, y0 = spec.phases[0].bounds, cfg.y0
    rate = rate_formulation(spec)
    n = n_states(spec)

    def state_bounds(p):
        yf = y0 - p["depth"]
        return vehicle_bounds(b, yf - 0.5 * p["depth"], y0 + 0.5 * p["depth"],
                              (p["delta_N_max"], p["delta_F_max"]) if rate else None)

    def initial_state(p):
        if start is not None:
            return [p[start_parameter(i)] for i in range(n)]
        x0 = [0.0, y0, p["speed"], 0.0, 0.0, 0.0]
        return x0 + [p["delta_N_trim"], p["delta_F_trim"]] if rate else x0

    def final_state(p):
        xf = [None, y0 - p["depth"], cfg.final_speed, 0.0, 0.0, 0.0]
        return xf + [p["delta_N_trim"], p["delta_F_trim"]] if rate else xf

    def control_bounds(p):
        if rate:
            return [-p["rate_N_max"], -p["rate_F_max"]], [p["rate_N_max"], p["rate_F_max"]]
        return [-p["delta_N_max"], -p["delta_F_max"]], [p["delta_N_max"], p["delta_F_max"]]

    return {"n": n, "initial": initial_state, "final": final_state, "bounds": state_bounds,
            "controls": control_bounds,
            "scale": state_scale(cfg.speed, cfg.depth, b if rate else None),
            "u_scale": [b.rate_N_max, b.rate_F_max] if rate else [b.delta_N_max, b.delta_F_max]}


def _spec_rows(spec: ManoeuvreSpec, k: int, tr, depths, trims_end: dict | None,
               start: ParametricStart | None) -> dict:
    """Phase k's boundary rows from the spec: the y range of its run, the end conditions (trim
    values of the start / end trim), the start (phase 0: fixed, or the parameters ``x0_*`` of a
    parametric ``start``), the thrust state and the contact integral."""
    cfg, ph, th = spec.base, spec.phases[k], spec.thrust
    b, y0 = ph.bounds, cfg.y0
    n = n_states(spec)
    y_lo, y_hi = _y_range(spec, k, depths)
    lo, hi = vehicle_bounds(b, y_lo, y_hi, (b.delta_N_max, b.delta_F_max))
    final: list[Any] = [None] * n
    for idx, c in ph.end:
        if c.trim or c.end_trim:
            final[idx] = _trim_value(c, idx, tr, (trims_end or {}).get(k))
            continue
        lo_v, hi_v = (y0 - c.hi, y0 - c.lo) if idx == State.Y else (c.lo, c.hi)
        final[idx] = lo_v if lo_v == hi_v else (lo_v, hi_v)
    fixed = start_values(spec, tr)  # the vehicle states (+ the thrust)
    initial: list[Any] = fixed if k == 0 else [None] * len(fixed)
    extra_scale = []
    u_lo, u_hi = [-b.rate_N_max, -b.rate_F_max], [b.rate_N_max, b.rate_F_max]
    u_scale = [b.rate_N_max, b.rate_F_max]
    if th is not None:
        lo.append(th.min_N)
        hi.append(th.max_N)
        extra_scale.append(max(float(tr.thrust), 1.0))
        u_lo.append(-th.rate_max_N_s)
        u_hi.append(th.rate_max_N_s)
        u_scale.append(th.rate_max_N_s)
    if _has_contact(spec):
        lo.append(0.0)
        hi.append(None)
        final[n - 1] = (0.0, CONTACT_BUDGET)
        initial.append(0.0 if k == 0 else None)
        extra_scale.append(CONTACT_BUDGET)
    if k == 0 and start is not None:
        tail = initial[len(fixed):]

        def initial_p(p):
            return [p[start_parameter(i)] for i in range(len(fixed))] + tail
        initial = initial_p
    dmax = max(max(abs(d) for d in depths), 1.0)
    bounds, controls = (lo, hi), (u_lo, u_hi)
    if start is not None and start.runtime_bounds:
        bounds, controls = _runtime_bounds(spec, b, y_lo, y_hi, lo, hi, u_lo, u_hi)
    return {"n": n, "initial": initial, "final": final, "bounds": bounds,
            "controls": controls, "scale": state_scale(cfg.speed, dmax, b) + extra_scale,
            "u_scale": u_scale}


def _runtime_bounds(spec: ManoeuvreSpec, b, y_lo, y_hi, lo, hi, u_lo, u_hi):
    """(state bounds, control bounds) of a single-phase spec as callables of ``p``: the
    deflection and rate bounds the runtime parameters (``ParametricStart.runtime_bounds``), the
    other rows (``lo``, ``hi``, ``u_lo``, ``u_hi``: thrust, contact integral) as they are."""
    if len(spec.phases) != 1:
        raise ValueError("start.runtime_bounds: single-phase specs only")
    nv = len(vehicle_bounds(b, y_lo, y_hi, (0.0, 0.0))[0])

    def state_bounds(p):
        vlo, vhi = vehicle_bounds(b, y_lo, y_hi, (p["delta_N_max"], p["delta_F_max"]))
        return vlo + list(lo[nv:]), vhi + list(hi[nv:])

    def control_bounds(p):
        return ([-p["rate_N_max"], -p["rate_F_max"]] + list(u_lo[2:]),
                [p["rate_N_max"], p["rate_F_max"]] + list(u_hi[2:]))

    return state_bounds, control_bounds


def _costs(spec: ManoeuvreSpec, k: int):
    """(running, terminal) cost of phase k: time weight x t_f (the last phase), the normalised
    rate effort (+ the regularization) and J = -V(t_f) / V0 for max_final_speed."""
    b, th = spec.phases[k].bounds, spec.thrust
    last = k == len(spec.phases) - 1
    tw, ew = spec.time_weight, spec.effort_weight + spec.regularization
    running = None
    if ew > 0.0:
        def running(t, x, u, p):
            e = (u[Control.RATE_N] / b.rate_N_max) ** 2 + (u[Control.RATE_F] / b.rate_F_max) ** 2
            if th is not None:
                e = e + (u[Control.THRUST_RATE] / th.rate_max_N_s) ** 2
            return ew * e
    terminal = None
    if last and spec.objective == "max_final_speed":
        v_ref = spec.base.speed

        def terminal(t0_, xa, tf_, xb, p):
            return -xb[State.V] / v_ref  # J = -V(t_f) / V0: the largest final speed
    elif last and tw > 0.0:
        def terminal(t0_, xa, tf_, xb, p):
            return tw * tf_
    return running, terminal


def _phase_problem(spec: ManoeuvreSpec, k: int, tr, depths, stage: int,
                   trims_end: dict | None = None,
                   start: ParametricStart | None = None) -> OptimalControlProblem:
    cfg, ph = spec.base, spec.phases[k]
    dynamics, history, n = _functions(spec, k, start)
    rows = _dive_rows(spec, start) if is_dive(spec) else \
        _spec_rows(spec, k, tr, depths, trims_end, start)
    tmin = [q.bounds.tf_min for q in spec.phases]
    tmax = [q.bounds.tf_max for q in spec.phases]
    t0 = 0.0 if k == 0 else (sum(tmin[:k]), sum(tmax[:k]))
    tf = (sum(tmin[:k + 1]), sum(tmax[:k + 1]))
    path, path_bounds = _path_rows(cfg, ph, ph.bounds, cfg.y0,
                                   None if start is None or k else start.alpha_relax)
    running, terminal = _costs(spec, k)
    return OptimalControlProblem(
        n_states=n, n_controls=len(rows["u_scale"]), dynamics=dynamics, history=history,
        running_cost=running, terminal_cost=terminal, t0=t0, tf=tf,
        initial_state=rows["initial"], final_state=rows["final"],
        state_bounds=rows["bounds"], control_bounds=rows["controls"],
        path_constraints=path, path_bounds=path_bounds, state_scale=rows["scale"],
        control_scale=rows["u_scale"],
        parameters=problem_parameters(spec, tr, stage, start),
        duration=(ph.duration_min, math.inf) if ph.duration_min > 0.0 else None)


def build_problem(spec: ManoeuvreSpec, trim_result=None, stage: int = -1, *,
                  start: ParametricStart | None = None,
                  elastic: Mapping[int, float] | None = None):
    """The spec as a TDGPM problem: an OptimalControlProblem (one phase) or a MultiPhaseProblem;
    runtime parameters :data:`PARAMETERS` (the contact width of ``stage``) and, with a
    :class:`ParametricStart`, the start state ``x0_*`` and the start's own parameters.
    ``trim_result``: the level trim at the start speed (computed when None). ``elastic``
    ({state index: weight}, single-phase only): those end conditions as exact l1 elastic terms
    (:func:`supercav.manoeuvres.elastic.elastic_end`)."""
    if start is not None and not rate_formulation(spec):
        raise ValueError("start: a parametric start needs the rate formulation")
    tr = trim(spec.base.params, speed=spec.base.speed) if trim_result is None else trim_result
    tr = start_trim(spec, tr)
    depths = _end_depths(spec)
    te = end_trims(spec)
    probs = [_phase_problem(spec, k, tr, depths, stage, te, start)
             for k in range(len(spec.phases))]
    if elastic:
        if len(probs) != 1:
            raise ValueError("elastic: single-phase specs only")
        from .elastic import elastic_end

        return elastic_end(probs[0], elastic)
    return probs[0] if len(probs) == 1 else MultiPhaseProblem(tuple(probs))
