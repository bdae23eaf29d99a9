"""What the loop flies to and how a flight is judged, from the spec (issue 21 points 5 and 7):
the end the loop targets (the spec's end conditions), the end errors against it, the path
constraints held in flight (a floor / ceiling) and the plant's own minimum time (the oracle of
"reached": the Planner of the same spec with the plant's true parameters and start).

The dive (``dive_spec``) gives exactly the target and errors the loop had before (depth
y0 - depth, level, the trim deflections); a spec gives its own: every position within
``depth_tol_m`` (the end depth, an end x, the floor / ceiling along the flown path), the end
pitch within ``pitch_tol_deg`` and the deflections within ``deflection_tol_deg`` of their end
values, each measured as the distance outside the end condition's [lo, hi] (0 inside; a free
end is not judged).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..vehicle.states import State
from .config import _DEG, GuidanceConfig, plant_params

__all__ = ["flight_target", "end_errors", "path_violation", "plant_oracle", "oracle_target",
           "spec_plant_minimum_time"]


def flight_target(horizon, u_trim) -> dict:
    """The loop's target from the horizon's spec: ``y`` (the end height; the middle of a
    range), ``u`` (the planner's trim deflections, as before), ``ends`` ({state index: (lo,
    hi)} of every end condition, SI, absolute y), the start height ``y0`` and the phase's
    ``floor`` / ``ceiling`` points (depth below the start against x)."""
    ends = horizon.target()
    ylo, yhi = ends[State.Y]
    path = horizon.spec.phases[0].path
    return {"y": 0.5 * (ylo + yhi) if ylo != yhi else ylo,
            "u": np.asarray(u_trim, dtype=float), "ends": ends,
            "y0": float(horizon.spec.base.y0), "floor": tuple(path.floor),
            "ceiling": tuple(path.ceiling), "dive": horizon.x_relative}


def _outside(v: float, lo_hi) -> float:
    """v minus its nearest point of [lo, hi] (0 inside)."""
    lo, hi = lo_hi
    return float(v) - min(max(float(v), lo), hi)


def end_errors(x_end, u_end, target: dict, rate_max=float("nan")) -> dict:
    """The end errors of a flight against ``target`` (:func:`flight_target`; the old form
    ``{"y", "u"}`` of the dive is read as before): depth, path angle, pitch, pitch rate (each
    outside its end condition), the largest deflection error and, with an end x, ``x_m``."""
    if "ends" not in target or target.get("dive"):
        return {"depth_m": float(x_end[State.Y] - target["y"]),
                "path_angle_deg": float(x_end[State.GAMMA]) / _DEG,
                "pitch_deg": float(x_end[State.PITCH]) / _DEG,
                "pitch_rate_degps": float(x_end[State.OMEGA]) / _DEG,
                "deflection_deg": float(np.max(np.abs(np.asarray(u_end) - target["u"]))) / _DEG,
                "max_rate_degps": rate_max}
    ends = target["ends"]

    def err(i, v, f=1.0):
        return _outside(v, ends[i]) / f if i in ends else 0.0

    du = [abs(err(i, u_end[k])) for k, i in enumerate((State.DELTA_N, State.DELTA_F))]
    out = {"depth_m": err(State.Y, x_end[State.Y]),
           "path_angle_deg": err(State.GAMMA, x_end[State.GAMMA], _DEG),
           "pitch_deg": err(State.PITCH, x_end[State.PITCH], _DEG),
           "pitch_rate_degps": err(State.OMEGA, x_end[State.OMEGA], _DEG),
           "deflection_deg": max(du) / _DEG, "max_rate_degps": rate_max}
    if State.X in ends:
        out["x_m"] = err(State.X, x_end[State.X])
    return out


def path_violation(X, target: dict) -> float | None:
    """The largest distance [m] by which the flown states ``X`` (k, 6) went below the floor or
    above the ceiling (piecewise linear, constant beyond its points; 0: held), None when the
    spec has neither."""
    if not target.get("floor") and not target.get("ceiling"):
        return None
    X = np.asarray(X, dtype=float)
    if not X.size:
        return float("nan")
    x, d = X[:, State.X], target["y0"] - X[:, State.Y]
    worst = 0.0
    for pts, sign in ((target.get("floor"), 1.0), (target.get("ceiling"), -1.0)):
        if pts:
            lim = np.interp(x, [p[0] for p in pts], [p[1] for p in pts])
            worst = max(worst, float(np.max(sign * (d - lim))))
    return worst


def _oracle_default_mesh() -> str:
    """The dive's default mesh (DiveConfig's field default: "segments", bounds held between
    the nodes): the mesh of the dive's oracle."""
    from ..manoeuvres.config import DiveConfig

    return DiveConfig.__dataclass_fields__["mesh"].default


def oracle_target(target, g: GuidanceConfig):
    """What the oracle plans: for a DiveConfig the dive with the plant's TRUE parameters (its
    own trim) over the remaining depth (``depth - offset_depth_m``) from ``speed +
    offset_speed_mps`` on the dive's default mesh (not the loop's paper mesh: its optimum
    holds the bounds at the nodes only); for a spec the same spec from the plant's true start:
    deeper by ``offset_depth_m`` (the start point moved, every end depth and floor / ceiling
    point relative to it moved by the same amount: the same absolute end and obstacle) and
    faster by ``offset_speed_mps``, on the spec's own mesh. A pitch offset is not represented
    (the plan starts level)."""
    from ..manoeuvres.spec import ManoeuvreSpec

    off, dv = float(g.offset_depth_m), float(g.offset_speed_mps)
    if not isinstance(target, ManoeuvreSpec):
        return replace(target, params=plant_params(target, g), mesh=_oracle_default_mesh(),
                       depth=target.depth - off, speed=target.speed + dv)

    def moved(ph):
        end = tuple((i, replace(c, lo=c.lo - off, hi=c.hi - off) if i == State.Y else c)
                    for i, c in ph.end)
        path = replace(ph.path, floor=tuple((x, d - off) for x, d in ph.path.floor),
                       ceiling=tuple((x, d - off) for x, d in ph.path.ceiling))
        return replace(ph, end=end, path=path)

    base = replace(target.base, params=plant_params(target.base, g), y0=target.base.y0 - off,
                   speed=target.base.speed + dv)
    return replace(target, base=base, phases=tuple(moved(ph) for ph in target.phases))


def plant_oracle(target, g: GuidanceConfig) -> dict:
    """The oracle of "reached" (lead's decision, 20 Dec 2026): the plant's own minimum time is
    the plant's EARNED-optimal plan, :func:`oracle_target` through the one pipeline (solve,
    replay, every bound held between the nodes: ``report.assess``). Returns ``time_s`` (NaN
    unless the status is "optimal": the run then has no oracle and its time is not judged),
    ``mesh``, ``status`` and ``reason``."""
    from .. import pipeline

    tgt = oracle_target(target, g)
    mesh = getattr(tgt, "mesh", None)
    try:
        out = pipeline.run(tgt)
    except Exception as exc:  # noqa: BLE001 - no oracle: the run cannot be judged on time
        return {"time_s": float("nan"), "mesh": mesh, "status": "failed",
                "reason": " ".join(str(exc).split())}
    st = out.assessment.status
    ok = st == "optimal"
    return {"time_s": float(out.result.solution.tf) if ok else float("nan"), "mesh": mesh,
            "status": st, "reason": "" if ok else out.assessment.reason}


def spec_plant_minimum_time(spec, g: GuidanceConfig) -> float:
    """The plant's own minimum time of a spec (:func:`plant_oracle`'s ``time_s``)."""
    return plant_oracle(spec, g)["time_s"]
