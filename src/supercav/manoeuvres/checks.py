"""Physical checks of a dive or a manoeuvre spec, before any solve (issue 18).

Each check is a necessary condition that costs nothing, so that an input that cannot be flown is
refused in one line naming the field, instead of failing after minutes of solving with a bare
IPOPT status (or, worse, being solved: a plan ending 10 m above the water was "optimal"):

- the start and every given end depth lie in the water: at least ``MIN_DEPTH_BELOW_SURFACE_M``
  under the surface (the cavity and the fins must stay submerged) and at most
  ``MAX_ABS_DEPTH_M`` deep (the model holds the cavitation number fixed, which is only
  meaningful near the design depth);
- the start speed lies inside [speed_min, speed_max] with ``SPEED_ROOM_MPS`` to spare (a start on
  the bound leaves no room to manoeuvre: 40 m at speed_max was Infeasible_Problem_Detected);
- a depth change is reachable in the time allowed: |change| <= speed_max sin(pitch_max) tf_max
  (the path angle is bounded by pitch_max);
- a given end x is reachable: between speed_min cos(pitch_max) and speed_max times the phases'
  shortest and longest durations;
- a phase's duration_min_s is at most its tf_max;
- a floor lies below its ceiling everywhere, the start point between them, and a given end
  depth is not below every point of the floor (or above every point of the ceiling);
- a given past is consistent with its own speed: the x and depth steps between its samples
  match the integral of V cos(Theta) and -V sin(Theta) to ``PAST_TOLERANCE``.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["check_dive_physics", "check_spec_physics", "MIN_DEPTH_BELOW_SURFACE_M",
           "MAX_ABS_DEPTH_M", "SPEED_ROOM_MPS"]

MIN_DEPTH_BELOW_SURFACE_M = 1.0  # m; the hull radius is 0.05 m, the cavity's ~0.07 m
MAX_ABS_DEPTH_M = 1000.0  # m
SPEED_ROOM_MPS = 1.0  # m/s between the start speed and either speed bound
PAST_TOLERANCE = 0.25  # relative, plus 1 cm


def _depth_reach(bounds_list) -> float:
    """Largest depth change the phases can make: speed_max sin(pitch_max) tf_max, summed."""
    return sum(b.speed_max * math.sin(b.pitch_max) * b.tf_max for b in bounds_list)


def _check_start(y0: float, speed: float, b, where: str) -> None:
    depth = -y0
    if depth < MIN_DEPTH_BELOW_SURFACE_M:
        above = "above" if depth < 0 else "below"
        raise ValueError(f"{where}: the start is {abs(depth):g} m {above} the water surface; it "
                         f"must be at least {MIN_DEPTH_BELOW_SURFACE_M:g} m below it (the "
                         "cavity and the fins must be submerged)")
    if depth > MAX_ABS_DEPTH_M:
        raise ValueError(f"{where}: the start is {depth:g} m deep; at most {MAX_ABS_DEPTH_M:g} m "
                         "(the model holds the cavitation number fixed)")
    if not b.speed_min + SPEED_ROOM_MPS <= speed <= b.speed_max - SPEED_ROOM_MPS:
        raise ValueError(f"speed: the start speed {speed:g} m/s must lie inside [speed_min, "
                         f"speed_max] = [{b.speed_min:g}, {b.speed_max:g}] m/s with at least "
                         f"{SPEED_ROOM_MPS:g} m/s to spare on each side (room to manoeuvre)")


def check_dive_physics(cfg: Any) -> None:
    """ValueError naming the field when the dive ``cfg`` (a DiveConfig) cannot be flown."""
    b = cfg.bounds
    _check_start(cfg.y0, cfg.speed, b, "y0")
    end = -cfg.y0 + cfg.depth
    if end > MAX_ABS_DEPTH_M:
        raise ValueError(f"depth: the dive ends {end:g} m deep (start {-cfg.y0:g} m + depth "
                         f"{cfg.depth:g} m); at most {MAX_ABS_DEPTH_M:g} m")
    reach = _depth_reach([b])
    if cfg.depth > reach:
        raise ValueError(f"depth: {cfg.depth:g} m cannot be reached within bounds.tf_max = "
                         f"{b.tf_max:g} s (at most speed_max sin(pitch_max) tf_max = "
                         f"{reach:.3g} m): raise tf_max, speed_max or pitch_max_deg")


def _pwl(points, x: float) -> float:
    """The piecewise-linear function through ``points`` (constant beyond them) at x."""
    pts = sorted(points)
    if x <= pts[0][0]:
        return pts[0][1]
    for (x0, y0), (x1, y1) in zip(pts, pts[1:], strict=False):
        if x <= x1:
            return y0 if x1 == x0 else y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    return pts[-1][1]


def _check_path(k: int, path, end_depth) -> None:
    floor, ceiling = path.floor, path.ceiling
    where = f"phase[{k}].path"
    if floor and ceiling:
        xs = sorted({p[0] for p in floor} | {p[0] for p in ceiling})
        for x in xs:
            f, c = _pwl(floor, x), _pwl(ceiling, x)
            if f <= c:
                raise ValueError(f"{where}: the floor (depth {f:g} m) is not below the ceiling "
                                 f"(depth {c:g} m) at x = {x:g} m: no depth lies between them")
    if k == 0:
        if floor and _pwl(floor, 0.0) < 0.0:
            raise ValueError(f"{where}.floor: the start point (x = 0, depth 0 relative to the "
                             f"start) lies below the floor ({_pwl(floor, 0.0):g} m there)")
        if ceiling and _pwl(ceiling, 0.0) > 0.0:
            raise ValueError(f"{where}.ceiling: the start point (x = 0, depth 0 relative to the "
                             f"start) lies above the ceiling ({_pwl(ceiling, 0.0):g} m there)")
    if end_depth is not None:
        if floor and end_depth.lo > max(p[1] for p in floor):
            raise ValueError(f"phase[{k}].end.depth = {end_depth.lo:g} m lies below every point "
                             f"of the floor (deepest {max(p[1] for p in floor):g} m)")
        if ceiling and end_depth.hi < min(p[1] for p in ceiling):
            raise ValueError(f"phase[{k}].end.depth = {end_depth.hi:g} m lies above every point "
                             f"of the ceiling (shallowest {min(p[1] for p in ceiling):g} m)")


def _check_past(past) -> None:
    t, x, d, v, th = past[0], past[1], past[2], past[3], past[4]
    for j in range(1, len(t)):
        dt = t[j] - t[j - 1]
        dx = 0.5 * dt * (v[j] * math.cos(th[j]) + v[j - 1] * math.cos(th[j - 1]))
        dd = -0.5 * dt * (v[j] * math.sin(th[j]) + v[j - 1] * math.sin(th[j - 1]))
        for name, got, want in (("x_m", x[j] - x[j - 1], dx), ("depth_m", d[j] - d[j - 1], dd)):
            if abs(got - want) > PAST_TOLERANCE * abs(dx) + 0.01:
                raise ValueError(
                    f"start.past.{name}[{j}]: the step {got:.4g} m from sample {j - 1} "
                    f"contradicts the samples' own speed and path angle ({want:.4g} m over "
                    f"{dt:g} s, tolerance {100 * PAST_TOLERANCE:g} %)")


def check_spec_physics(spec: Any) -> None:
    """ValueError naming the field when the manoeuvre ``spec`` (a ManoeuvreSpec) cannot be
    flown (the conditions in the module docstring)."""
    base, phases = spec.base, spec.phases
    _check_start(base.y0, base.speed, phases[0].bounds, "start.depth")
    start_depth = -base.y0
    for k, ph in enumerate(phases):
        b = ph.bounds
        if ph.duration_min > b.tf_max:
            raise ValueError(f"phase[{k}].duration_min_s = {ph.duration_min:g} s exceeds "
                             f"phase[{k}].bounds.tf_max = {b.tf_max:g} s")
        c = ph.end_of(1)
        if c is not None:
            lo_abs, hi_abs = start_depth + c.lo, start_depth + c.hi
            if lo_abs < MIN_DEPTH_BELOW_SURFACE_M:
                where = (f"{-lo_abs:g} m above" if lo_abs < 0 else f"only {lo_abs:g} m below")
                raise ValueError(
                    f"phase[{k}].end.depth = {c.lo:g} m (relative to the start, {start_depth:g} "
                    f"m deep) ends {where} the water surface; the end must be at least "
                    f"{MIN_DEPTH_BELOW_SURFACE_M:g} m below it (end.depth >= "
                    f"{MIN_DEPTH_BELOW_SURFACE_M - start_depth:g})")
            if hi_abs > MAX_ABS_DEPTH_M:
                raise ValueError(f"phase[{k}].end.depth = {c.hi:g} m ends {hi_abs:g} m deep; at "
                                 f"most {MAX_ABS_DEPTH_M:g} m")
        _check_path(k, ph.path, c)
    # depth and x reachable: between given values, over the phases in between
    last_d, last_x, since = 0.0, (0.0, 0.0), []
    since_x: list[Any] = []
    for k, ph in enumerate(phases):
        since.append(ph.bounds)
        since_x.append(ph)
        c = ph.end_of(1)
        if c is not None:
            change = max(c.lo - last_d, last_d - c.hi, 0.0)
            reach = _depth_reach(since)
            if change > reach:
                raise ValueError(f"phase[{k}].end.depth: a depth change of {change:g} m cannot "
                                 f"be made within the phases' bounds.tf_max (at most speed_max "
                                 f"sin(pitch_max) tf_max = {reach:.3g} m)")
            last_d, since = 0.5 * (c.lo + c.hi), []
        cx = ph.end_of(0)
        if cx is not None:
            far = sum(q.bounds.speed_max * q.bounds.tf_max for q in since_x)
            near = sum(q.bounds.speed_min * math.cos(q.bounds.pitch_max)
                       * max(q.bounds.tf_min, q.duration_min) for q in since_x)
            if cx.lo - last_x[1] > far:
                raise ValueError(f"phase[{k}].end.x = {cx.lo:g} m cannot be reached: at most "
                                 f"{last_x[1] + far:.4g} m (speed_max x tf_max)")
            if cx.hi - last_x[0] < near:
                raise ValueError(f"phase[{k}].end.x = {cx.hi:g} m is too short: the vehicle "
                                 f"covers at least {last_x[0] + near:.4g} m by then (speed_min "
                                 "cos(pitch_max) x the shortest duration)")
            last_x, since_x = (cx.lo, cx.hi), []
    if spec.start is not None and spec.start.past is not None:
        _check_past(spec.start.past)
