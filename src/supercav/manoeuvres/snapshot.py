"""The cavity and the body at one moment of a dive, in the inertial frame (for figures).

The cavity outline follows the paper's eq. 4: every section formed ``age`` seconds ago is centred on
the cavitator position at that time (eq. 14), has radius ``R(age)`` (eq. 2, with ``t_m`` from the
cavitator speed at that time) and is normal to the cavitator path angle ``Theta_N`` then; its
upper and lower boundary points are ``C +- R (-sin Theta_N, cos Theta_N)``. The past comes from the
collocated solution (``result.solution.state(s)`` for ``s >= t0``) and, before ``t0``, from the trim
level flight the dive starts from (as in ``supercav.manoeuvres.dive``).

The body outline is drawn as the paper's Figure 1 suggests: a cone from the cavitator disk (radius
``R_N``) to the hull radius ``R`` over the first third of the length ``L``, then a cylinder of
radius ``R`` to the transom, along the current pitch ``theta``, with the cavitator ``l_MC`` ahead of
the mass centre. The cone length ``L/3`` is a drawing choice (the model only uses R at the fins and
at the transom).
"""

from __future__ import annotations

import math

import numpy as np

from ..vehicle import (
    EXACT,
    cavitator_track,
    cavitator_velocity,
    cavity_radius,
    level_flight_history,
    sample_ages,
)
from ..vehicle.states import VEHICLE_STATES, State

__all__ = ["cavity_snapshot", "transom_immersion", "time_of_max_immersion"]

_CONE_FRACTION = 1.0 / 3.0  # -, cone length / L: drawing choice (paper Fig. 1 shape, no number)


def _past_function(result):
    """s -> physical state (6 entries) at time s: the collocated solution, trim flight before t0."""
    cfg, sol = result.config, result.solution
    t0 = float(sol.t0)
    x_start = float(np.asarray(sol.initial_state, dtype=float)[State.X])
    level = level_flight_history(cfg.speed, cfg.y0, x0=x_start, t0=t0)
    given = getattr(result, "past_history", None)  # a manoeuvre's given start and its past
    if callable(given) and given() is not None:
        level = given()

    def past(s: float) -> list[float]:
        if s < t0:
            return [float(v) for v in level(s)]
        return [float(v) for v in np.asarray(sol.state(s), dtype=float).ravel()[:6]]

    return past


def _check_time(result, t) -> float:
    sol = result.solution
    t0, tf = float(sol.t0), float(sol.tf)
    if not isinstance(t, (int, float)) or isinstance(t, bool) or not math.isfinite(t) \
            or not t0 <= t <= tf:
        raise ValueError(f"t must be a time in [{t0:g}, {tf:g}] s, got {t!r}")
    return float(t)


def cavity_snapshot(result, t: float, m: int = 60) -> dict:
    """Cavity boundaries and body outline at time ``t`` [s] of ``result`` (a DiveResult).

    ``m`` sections (``m >= 2``) of ages uniformly in ``[0, 2L/V(t)]`` (the window of paper
    section 3.2). Returns a dict of numpy arrays (SI units, radians, inertial frame, y up):

    - ``ages`` (m,): section ages [s]; ``radius`` (m,): R(age) [m] (eq. 2);
    - ``centre_x``, ``centre_y``, ``path_angle`` (m,): past cavitator position and path angle;
    - ``upper_x``, ``upper_y``, ``lower_x``, ``lower_y`` (m,): boundary points (eq. 4);
    - ``body_x``, ``body_y``: the closed body outline polygon (cavitator disk, cone, cylinder,
      transom);
    - ``cavitator`` (2,): current cavitator position; ``state`` (6,): the state at t;
      ``t``: the time.
    """
    if isinstance(m, bool) or not isinstance(m, int) or m < 2:
        raise ValueError(f"m must be an integer >= 2, got {m!r}")
    t = _check_time(result, t)
    p = result.config.params
    past = _past_function(result)
    X = past(t)
    ages = [float(a) for a in sample_ages(X[State.V], p, m)]
    cx, cy, th_n, rad = (np.empty(m) for _ in range(4))
    for j, a in enumerate(ages):
        sj = past(t - a)
        xN, yN, ThN = cavitator_track(sj, p)
        VN, _ = cavitator_velocity(sj, p)
        cx[j], cy[j], th_n[j] = float(xN), float(yN), float(ThN)
        rad[j] = float(cavity_radius(a, p, float(VN)))  # eq. 2
    nx, ny = -np.sin(th_n), np.cos(th_n)  # eq. 4: normal of the past cavitator path
    # Body: stations s behind the cavitator along the current axis, radius r(s).
    th = X[State.PITCH]
    tx, ty = math.cos(th), math.sin(th)
    bx, by = -ty, tx
    xN, yN = X[State.X] + p.l_MC * tx, X[State.Y] + p.l_MC * ty  # eq. 14 (cavitator at +l_MC)
    s_cone = _CONE_FRACTION * p.L
    stations = np.array([0.0, s_cone, p.L, p.L, s_cone, 0.0, 0.0])
    radii = np.array([p.R_N, p.R, p.R, -p.R, -p.R, -p.R_N, p.R_N])
    return {
        "t": t,
        "state": np.asarray(X, dtype=float),
        "ages": np.asarray(ages),
        "radius": rad,
        "centre_x": cx,
        "centre_y": cy,
        "path_angle": th_n,
        "upper_x": cx + rad * nx,
        "upper_y": cy + rad * ny,
        "lower_x": cx - rad * nx,
        "lower_y": cy - rad * ny,
        "body_x": xN - stations * tx + radii * bx,
        "body_y": yN - stations * ty + radii * by,
        "cavitator": np.array([xN, yN]),
    }


def transom_immersion(result, t, raw: bool = False) -> np.ndarray:
    """Transom immersion h0 [m] (``supercav.vehicle.forces.loads``, exact contact) at times ``t``.

    With ``raw=True`` the signed value before the positive part (negative = gap to the cavity
    wall), so that the closest approach is defined even when the hull never touches the wall.
    The cavity is sampled with the dive's own ``config.samples`` (as in the optimiser).
    """
    from ..vehicle.compiled import compiled_vehicle

    cfg, sol = result.config, result.solution
    p, thrust, m = cfg.params, result.trim.thrust, cfg.samples
    times = np.atleast_1d(np.asarray(t, dtype=float))
    t0 = float(sol.t0)
    level = level_flight_history(cfg.speed, cfg.y0,
                                 x0=float(np.asarray(sol.initial_state, dtype=float)[State.X]),
                                 t0=t0)
    given = getattr(result, "past_history", None)  # a manoeuvre's given start and its past
    if callable(given) and given() is not None:
        level = given()
    cv = compiled_vehicle(p, m, EXACT)  # the loads of all times in one mapped call

    def states(s: np.ndarray) -> np.ndarray:
        out = np.asarray(sol.state(np.maximum(s, t0)), dtype=float).reshape(s.size, -1)[:, :6]
        before = s < t0
        if before.any():
            out = out.copy()
            out[before] = np.asarray(level(s[before]), dtype=float).T
        return out

    X = states(times)
    ages = cv.ages(X[:, State.V])  # (k, m)
    past = states((times[:, None] - ages).ravel()).reshape(times.size, m, VEHICLE_STATES)
    past[:, 0] = X
    controls = np.asarray(result.controls(times), dtype=float).reshape(times.size, 2)
    loads_k = cv.evaluate_loads(X, controls, past, ages, thrust)
    return np.asarray(loads_k["h0_raw" if raw else "h0"], dtype=float)


def time_of_max_immersion(result, n: int = 201) -> float:
    """Time [s] of the largest transom immersion on ``n`` uniform points of ``[t0, tf]``.

    Ranked by the signed immersion (``transom_immersion(..., raw=True)``), which equals h0 where
    the hull planes and is the (negative) gap where it does not; ties go to the earliest time.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 2:
        raise ValueError(f"n must be an integer >= 2, got {n!r}")
    sol = result.solution
    t = np.linspace(float(sol.t0), float(sol.tf), n)
    return float(t[int(np.argmax(transom_immersion(result, t, raw=True)))])
