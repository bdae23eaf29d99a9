"""What the loop flies to and how a flight is judged, from the spec (issue 21 points 5 and 7):
the end the loop targets (the spec's end conditions), the end errors against it, the path
constraints held in flight (a floor / ceiling), the plant's own minimum time (the oracle of
"reached": the same spec planned with the plant's true parameters and start, through the one
pipeline, earned "optimal") and the judge (:func:`judge`, the status of a run).

The dive (``dive_spec``) gives exactly the target and errors the loop had before (depth
y0 - depth, level, the trim deflections); a spec gives its own: every position within
``depth_tol_m`` (the end depth, an end x, the floor / ceiling along the flown path), the end
pitch within ``pitch_tol_deg`` and the deflections within ``deflection_tol_deg`` of their end
values, each measured as the distance outside the end condition's [lo, hi] (0 inside; a free
end is not judged).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..manoeuvres.config import DiveConfig
from ..manoeuvres.phases import is_dive
from ..manoeuvres.spec import ManoeuvreSpec
from ..vehicle.states import State
from .config import _DEG, GuidanceConfig, plant_params

__all__ = ["flight_target", "end_errors", "path_violation", "plant_oracle", "oracle_target",
           "plant_minimum_time", "flight_spec", "judge"]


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


def flight_spec(target) -> tuple[ManoeuvreSpec | None, DiveConfig]:
    """(the spec flown or None for the dive, the loop's DiveConfig) of ``run_guidance``'s
    first argument: a DiveConfig is the dive; a dive preset spec its base; another spec its
    base with phase 0's bounds (the actuators', the margin's and the judge's)."""
    if not isinstance(target, ManoeuvreSpec):
        return None, target
    if is_dive(target):
        return None, target.base
    if target.start is not None:
        raise ValueError(f"guide: a spec that starts from level trim only ({target.name} gives "
                         f"[start] state / past: the plant does not fly a given start yet)")
    return target, replace(target.base, bounds=target.phases[0].bounds)


def plant_minimum_time(dive: DiveConfig | ManoeuvreSpec, g: GuidanceConfig) -> float:
    """The oracle of "reached": the plant's own minimum time, the plant's EARNED-optimal plan
    of the same manoeuvre (:func:`~supercav.guidance.target.plant_oracle`: the dive with the
    plant's TRUE parameters over the remaining depth from its true speed on the dive's default
    mesh, or the same spec from the plant's true start on its own mesh; solve, replay and
    every bound between the nodes). NaN when that plan is not "optimal"."""
    spec, dive = flight_spec(dive)
    return plant_oracle(dive if spec is None else spec, g)["time_s"]


def judge(g: GuidanceConfig, err: dict, extremes: dict, t_end: float, tf_nom: float,
          plant_time: float | None, status: str, message: str, any_plan: bool,
          oracle_note: str = ""):
    """The run's status and message: "failed" without any converged re-solve or when the plant
    failed; "missed" when the loop did not end or a tolerance of "reached" is exceeded (end
    depth, pitch, deflections, a spec's end x and floor / ceiling; every command within
    ``command_tol`` of its bound; time against the plant's own optimum, or the nominal one);
    else "reached". Without an oracle (``plant_time`` None or NaN: the plant's own plan did not
    earn "optimal", ``oracle_note`` says why) the time cannot be judged: the run is "missed"
    (never an unearned "reached", the lead's decision of 20 Dec 2026) and the message says so:
    "... time not judged: no plant oracle (...)"."""
    if not any_plan:
        return "failed", "no re-solve converged: " + (message or "no plan")
    if status != "reached":
        return status, message
    checks = [("depth", abs(err["depth_m"]), g.depth_tol_m, "m"),
              ("pitch", abs(err["pitch_deg"]), g.pitch_tol_deg, "deg"),
              ("deflection", err["deflection_deg"], g.deflection_tol_deg, "deg")]
    # a spec's other positions: an end x, the floor / ceiling along the flown path
    if err.get("x_m") is not None:
        checks.append(("end x", abs(err["x_m"]), g.depth_tol_m, "m"))
    if err.get("path_m") is not None:
        checks.append(("floor / ceiling", err["path_m"], g.depth_tol_m, "m"))
    for k, name in ((0, "delta_N"), (1, "delta_F")):
        checks.append((f"{name} command", extremes["max_command_deg"][k]
                       / extremes["deflection_bound_deg"][k] - 1.0, g.command_tol,
                       "(relative, over bound)"))
        checks.append((f"{name} rate command", extremes["max_command_rate_degps"][k]
                       / extremes["rate_bound_degps"][k] - 1.0, g.command_tol,
                       "(relative, over bound)"))
    unjudged = ""
    if g.time_reference == "plant":
        if plant_time is not None and math.isfinite(plant_time):
            checks.append(("time vs the plant's own optimum", t_end / plant_time - 1.0,
                           g.plant_time_tol, "(relative)"))
        else:
            unjudged = "; time not judged: no plant oracle" + \
                (f" ({oracle_note})" if oracle_note else "")
    else:
        checks.append(("time", abs(t_end / tf_nom - 1.0), g.time_tol, "(relative)"))
    bad = [c for c in checks if not c[1] <= c[2]]
    if bad:
        return "missed", "; ".join(f"{n} error {v:.4g} {u} > {tol:.4g}"
                                   for n, v, tol, u in bad) + unjudged
    if unjudged:
        return "missed", "end conditions reached within tolerance, but" + unjudged[1:]
    return "reached", "end conditions reached within tolerance"
