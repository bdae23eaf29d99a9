"""What a spec says about its phases before any problem is built (issue 19: one place for the
builder, the planner and the guess): the runs of phases up to a given end depth, their guessed
depths and durations, the state count, the start state / trim and the plain initial guess.

The dive preset (``spec.preset == "dive"``, :func:`supercav.manoeuvres.spec.dive_spec`) keeps
the dive's own guess rule (``2 sqrt(depth / 7.4)`` or ``tf_guess``, not clipped; the straight
guess and the box formulation) so that its NLP is the dive's to the last bit.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..vehicle import trim
from ..vehicle.states import VEHICLE_STATES, State
from .spec import THRUST, ManoeuvreSpec
from .terms import _trim_value

__all__ = ["n_states", "end_trims", "check_start", "start_trim", "start_values", "plain_guess",
           "is_dive", "rate_formulation"]

# the rule of the guessed duration of a depth change: 2 sqrt(depth / a), a bang-bang vertical
# acceleration a fitted to the 10 m optimum (dive.initial_guess's docstring)
GUESS_ACCELERATION = 7.4


def is_dive(spec: ManoeuvreSpec) -> bool:
    """Whether ``spec`` is the dive preset (``dive_spec``): one phase, a runtime depth."""
    return spec.preset == "dive"


def rate_formulation(spec: ManoeuvreSpec) -> bool:
    """The deflections are states driven by their rates (every spec; the dive preset may use
    the box formulation, deflections as the controls)."""
    return spec.base.formulation == "rate"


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
        d[grp[-1] + 1] = b  # the given depth itself (the line's end to the last bit)
    return d


def _durations(spec: ManoeuvreSpec) -> list[float]:
    """Guessed duration of each phase: x-distance / speed when an end x is given, else the
    dive's rule 2 sqrt(|depth change| / 7.4 m/s^2) (dive.initial_guess) over a run of phases
    up to a given end depth, shared equally (each at least its duration_min); base.tf_guess for
    a one-phase spec. Each is moved into its phase's duration window [tf_min, tf_max]: a glide
    guessed over the rule's 2.33 s sampled on a phase fixed at 3 s or 4 s failed the coarse
    stage (Restoration_Failed), the glide over the phase's own duration converges (10 m at
    minimum effort in 2.5 / 3.0 / 4.0 s: 22 / 18 / 23 coarse iterations; 2.5 s took 142)."""
    if is_dive(spec):
        return _rule_durations(spec)
    return [min(max(tau, ph.bounds.tf_min), ph.bounds.tf_max)
            for tau, ph in zip(_rule_durations(spec), spec.phases, strict=True)]


def _rule_durations(spec: ManoeuvreSpec) -> list[float]:
    if len(spec.phases) == 1 and spec.base.tf_guess is not None:
        return [spec.base.tf_guess]
    if is_dive(spec):  # the dive's own rule (dive.initial_guess), not clipped
        return [2.0 * math.sqrt(spec.base.depth / GUESS_ACCELERATION)]
    out = [0.0] * len(spec.phases)
    x_prev, d_prev = 0.0, 0.0
    for grp in _groups(spec):
        c = spec.phases[grp[-1]].end_of(State.Y)
        d_end = d_prev if c is None else 0.5 * (c.lo + c.hi)
        share = 2.0 * math.sqrt(max(abs(d_end - d_prev), 1.0) / GUESS_ACCELERATION) / len(grp)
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
    """States of the spec's problem: the dive's 8, the thrust (State.THRUST) with
    ``[controls] thrust``, then the contact integral z with a no-contact limit."""
    if not rate_formulation(spec):
        return VEHICLE_STATES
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


def plain_guess(spec: ManoeuvreSpec, tr) -> dict:
    """Straight glides between the phase end depths (dive.initial_guess per phase: positions on
    the line at the trim speed, path angle and pitch of the line, trim deflections, zero rates).
    With thrust as a control the speed goes linearly to a phase's given end speed (the middle
    of a range) and the thrust linearly to its 'end_trim' / fixed end value (else it stays at
    the start trim thrust). The dive preset's guess is ``dive.initial_guess``'s (its rule of
    the final time, ``guess = "straight"``, the box formulation's trim deflections)."""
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
    rate = rate_formulation(spec)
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
        if cfg.guess == "glide":  # "straight": the literal line, angles zero (dive preset)
            x[:, State.GAMMA] = gamma
            x[:, State.PITCH] = gamma
        if rate:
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
    u = (np.zeros((t.size, 3 if thr else 2)) if rate
         else np.tile([tr.delta_N, tr.delta_F], (t.size, 1)))  # box: the trim deflections
    g = {"t": t, "x": np.concatenate(xs), "u": u}
    if len(taus) == 1:
        g["tf"] = float(T[-1])
    else:
        g["T"] = T
    return g


