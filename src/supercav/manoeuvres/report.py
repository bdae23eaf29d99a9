"""The earned status of a manoeuvre, its record (result.json) and its tables.

A dive or manoeuvre is "optimal" only when IPOPT reports ``Solve_Succeeded`` for the final stage
AND the forward replay (``supercav.manoeuvres.verify``) meets the :class:`ReplayThresholds`
(issue 8) AND every bound and path constraint holds between the nodes to CONSTRAINT_TOLERANCE
(1 %) of its limit on a fine grid (issue 19; ``result.constraint_violations()``). Otherwise:

- "acceptable": IPOPT stopped at ``Solved_To_Acceptable_Level`` (replay within the thresholds),
  or the mesh holds the bounds at the nodes only (paper mode) and a bound is exceeded between
  them by more than 1 % (the reason names it and by how much);
- "unverified": the solver converged but the replay was not run, failed, or misses a threshold,
  or a mesh that holds the bounds between the nodes still misses one by more than 1 %;
- "failed": IPOPT did not converge (including the wall-clock limit ``ipopt.max_wall_time``),
  or the adaptive mesh did not meet its tolerance.

Only "optimal" has exit code 0; each status comes with one line saying why.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..vehicle.states import State
from .config import ReplayThresholds

__all__ = ["ReplayThresholds", "Assessment", "assess", "dive_record", "config_record",
           "trajectory_table", "summary_lines", "json_safe", "STATUSES", "TRAJECTORY_POINTS",
           "CONSTRAINT_TOLERANCE"]

STATUSES = ("optimal", "acceptable", "unverified", "failed")
# largest constraint violation (relative to its limit, on the fine grid) of an "optimal"
# result (issue 11 / 19: 1 % of the limit)
CONSTRAINT_TOLERANCE = 0.01
TRAJECTORY_POINTS = 401  # -, points of the fine time grid of trajectory.csv (our choice)
# Units of the DiveBounds fields as written to result.json (angles and rates in degrees).
_BOUND_UNITS = {"delta_N_max": "deg", "delta_F_max": "deg", "alpha_max": "deg",
                "pitch_max": "deg", "rate_N_max": "degps", "rate_F_max": "degps",
                "omega_max": "degps", "speed_min": "mps", "speed_max": "mps",
                "tf_min": "s", "tf_max": "s"}
STATE_UNITS = ["x_m", "y_m", "V_mps", "Theta_rad", "theta_rad", "omega_radps"]


@dataclass(frozen=True)
class Assessment:
    """The earned status of one result: ``status`` in STATUSES, ``exit_code`` (0 only for
    "optimal"), ``reason`` (one line) and the replay checks against the thresholds."""

    status: str
    exit_code: int
    reason: str
    solver_status: str
    thresholds: ReplayThresholds
    checks: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def optimal(self) -> bool:
        return self.status == "optimal"

    def as_dict(self) -> dict[str, Any]:
        return {"status": self.status, "exit_code": self.exit_code, "reason": self.reason,
                "solver_status": self.solver_status, "thresholds": self.thresholds.as_dict(),
                "checks": self.checks}


def _stage_nodes(result: Any, k: int) -> int:
    nodes = result.config.nodes
    return int(nodes[min(k, len(nodes) - 1)])


def _stage_label(result: Any, k: int) -> str:
    """How a reason names stage k: its node count (a manoeuvre's ``nodes_used``, else the
    config's), the adaptive-mesh stage with its mesh count, or the warm-up solve."""
    stage = result.stages[k]
    if getattr(result, "warmup", None) is stage:
        return "the quasi-steady warm-up solve"
    used = getattr(result, "nodes_used", None)
    n = int(used[k]) if used else _stage_nodes(result, k)
    if getattr(stage, "mesh_history", ()):
        return f"the adaptive-mesh stage ({n} nodes after {len(stage.mesh_history)} meshes)"
    return f"stage N = {n}"


def _failure_reason(result: Any) -> str:
    k = result.failed_stage
    k = len(result.stages) - 1 if k is None else k
    stage = result.stages[k]
    label = _stage_label(result, k)
    status = str(stage.status)
    if status == "Maximum_WallTime_Exceeded":
        limit = dict(result.config.ipopt_options).get("ipopt.max_wall_time")
        return (f"IPOPT reached the wall-clock limit ipopt.max_wall_time = {limit:g} s in "
                f"{label} after {stage.iterations} iterations (raise it in [ipopt] or use a "
                f"coarser mesh)")
    history = getattr(stage, "mesh_history", ())
    if status == "Mesh_Tolerance_Not_Met" and history:
        h = history[-1]  # IPOPT converged on the last mesh; the mesh did not meet the tolerance
        return (f"the adaptive mesh did not meet its tolerance in {label}: IPOPT converged on "
                f"the last mesh, but its error estimate is {h.max_error:.2g} and its "
                f"between-node violation {h.max_violation_rel:.2g} (relative; loosen the "
                f"tolerance or allow more meshes)")
    retry = (" (and again with mu_strategy adaptive)"
             if k in getattr(result, "retried", ()) else "")
    return (f"IPOPT did not converge: {status} in {label} after {stage.iterations} "
            f"iterations{retry}")


def _bounds_status(result: Any, solver: str, th: ReplayThresholds, checks: dict) -> Assessment:
    """The status of a result whose replay is within the thresholds: the one rule of the bounds
    between the nodes. "optimal" needs IPOPT's Solve_Succeeded and every bound / path constraint
    held to CONSTRAINT_TOLERANCE of its limit on the fine grid (``constraint_violations()``);
    a mesh that holds the bounds at the nodes only (paper mode) is "acceptable" and names the
    worst bound; a mesh that claims them between the nodes and misses is "unverified"."""
    violations = result.constraint_violations() if hasattr(result, "constraint_violations") \
        else {}
    name, worst = max(violations.items(), key=lambda kv: kv[1]) if violations else ("", 0.0)
    checks["constraint_violation_max"] = {"value": worst, "limit": CONSTRAINT_TOLERANCE,
                                          "ok": bool(worst <= CONSTRAINT_TOLERANCE),
                                          "worst": name}
    replay = "the forward replay is within the thresholds"
    if worst > CONSTRAINT_TOLERANCE:
        pct = f"{100 * worst:.3g} %"
        if not getattr(result, "bounds_between_nodes", True):
            return Assessment("acceptable", 1, f"IPOPT {solver} and {replay}, but the bounds are "
                              f"held at the nodes only (mesh = 'paper'): {name} exceeds its "
                              f"bound by {pct} between them (limit "
                              f"{100 * CONSTRAINT_TOLERANCE:g} %)", solver, th, checks)
        return Assessment("unverified", 1, f"IPOPT {solver} and {replay}, but {name} is "
                          f"violated by {pct} of its limit between the nodes (limit "
                          f"{100 * CONSTRAINT_TOLERANCE:g} %)", solver, th, checks)
    if solver == "converged":
        return Assessment("optimal", 0, f"IPOPT Solve_Succeeded, {replay} and every bound "
                          f"holds between the nodes", solver, th, checks)
    return Assessment("acceptable", 1, "IPOPT stopped at Solved_To_Acceptable_Level (not "
                      f"Solve_Succeeded); {replay}", solver, th, checks)


def assess(result: Any, verification: Any = None,
           thresholds: ReplayThresholds | None = None, *,
           replay_error: str | None = None) -> Assessment:
    """The earned status of ``result`` (a DiveResult, or any result with ``solver_status``,
    ``stages`` and ``config``) given its ``verification`` (None: the replay was not run, or it
    raised with the message ``replay_error``). Thresholds default to ``config.acceptance``."""
    th = thresholds if thresholds is not None else getattr(result.config, "acceptance", None)
    th = th if th is not None else ReplayThresholds()
    solver = result.solver_status
    if solver == "failed":
        return Assessment("failed", 1, _failure_reason(result), solver, th)
    if verification is None and replay_error is not None:
        return Assessment("unverified", 1, f"IPOPT {solver} but the forward replay failed: "
                          f"{replay_error}", solver, th)
    if verification is None:
        return Assessment("unverified", 1, f"IPOPT {solver} ({result.status}) but the forward "
                          "replay was not run (--no-verify): not checked", solver, th)
    v = verification
    if not v.success:
        return Assessment("unverified", 1, f"IPOPT {solver} but the forward replay failed: "
                          f"{' '.join(str(v.message).split())}", solver, th)
    checks = {
        "depth_error_m": {"value": v.depth_error_m, "limit": th.depth_m,
                          "ok": bool(v.depth_error_m < th.depth_m)},
        "pitch_error_deg": {"value": v.pitch_error_deg, "limit": th.pitch_deg,
                            "ok": bool(v.pitch_error_deg < th.pitch_deg)},
        "speed_error_rel": {"value": v.speed_error_rel, "limit": th.speed_rel,
                            "ok": bool(v.speed_error_rel < th.speed_rel)},
    }
    misses = [k for k, c in checks.items() if not c["ok"]]
    if not misses:
        return _bounds_status(result, solver, th, checks)
    words = {"depth_error_m": ("depth", "m"), "pitch_error_deg": ("pitch", "deg"),
             "speed_error_rel": ("speed", "(rel.)")}
    missed = ", ".join(f"{words[k][0]} by {checks[k]['value']:.3g} {words[k][1]} (limit "
                       f"{checks[k]['limit']:g})" for k in misses)
    reason = f"IPOPT {solver} but the forward replay misses {missed}"
    local = tuple(getattr(v, "local_defect_max", ()) or ())
    growth = getattr(v, "growth_rate_per_s", float("nan"))
    if len(local) >= 5 and any(x > 0.0 for x in local):
        local_ok = local[State.Y] < th.depth_m and math.degrees(local[State.PITCH]) < th.pitch_deg
        checks["local_defect_y_m"] = local[State.Y]
        checks["local_defect_theta_deg"] = math.degrees(local[State.PITCH])
        checks["growth_rate_per_s"] = growth
        if local_ok and math.isfinite(growth) and growth > 0.0:
            reason += (f"; the node-to-node local check is within them (y {local[1]:.2g} m, "
                       f"theta {math.degrees(local[4]):.2g} deg) and the replay error grows at "
                       f"{growth:.2g}/s: the open-loop plan is unstable, so the miss is growth, "
                       "not the discretisation (see verification.local_defect_max)")
        elif not local_ok:
            reason += (f"; the node-to-node local check misses too (y {local[1]:.2g} m, theta "
                       f"{math.degrees(local[4]):.2g} deg): the collocated plan does not satisfy "
                       "the exact model (mesh too coarse or contact smoothing too wide)")
    return Assessment("unverified", 1, reason, solver, th, checks)


# ------------------------------------------------------------------------------------------
# records and tables
# ------------------------------------------------------------------------------------------
def json_safe(value: Any) -> Any:
    """Strict-JSON copy: non-finite floats (e.g. an unfitted growth rate) become null."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.floating):
        return json_safe(float(value))
    if isinstance(value, np.integer):
        return int(value)
    return value


def config_record(cfg: Any) -> dict[str, Any]:
    """The dive configuration as written to result.json (angles in degrees, labelled)."""
    bounds = {}
    for f in dataclasses.fields(cfg.bounds):
        unit = _BOUND_UNITS.get(f.name, "si")
        value = getattr(cfg.bounds, f.name)
        bounds[f"{f.name}_{unit}"] = math.degrees(value) if unit.startswith("deg") else value
    return {
        "depth_m": cfg.depth, "y0_m": cfg.y0, "speed_mps": cfg.speed, "nodes": list(cfg.nodes),
        "samples": cfg.samples, "formulation": cfg.formulation, "cavity": cfg.cavity,
        "contact_width_m": list(cfg.contact_width), "final_speed_mps": cfg.final_speed,
        "tf_guess_s": cfg.tf_guess, "guess": cfg.guess, "mesh": cfg.mesh,
        "tolerance": cfg.tolerance, "backend": cfg.backend, "bounds": bounds,
        "acceptance": cfg.acceptance.as_dict(),
        "ipopt_options": dict(cfg.ipopt_options),
        "vehicle": dataclasses.asdict(cfg.params),
    }


def dive_record(result: Any, verification: Any, assessment: Assessment) -> dict[str, Any]:
    """Everything result.json says about one dive (strict JSON: non-finite values are null)."""
    record: dict[str, Any] = result.summary()
    record["solver_status"] = record.pop("status")
    record["status"] = assessment.status
    record["exit_code"] = assessment.exit_code
    record["reason"] = assessment.reason
    record["failed"] = assessment.status != "optimal"
    record["acceptance"] = assessment.as_dict()
    if verification is not None:
        record["verification"] = verification.as_dict()
        record["verification"]["state_units"] = list(STATE_UNITS)
    else:
        record["verification"] = None
    record["trim"] = {"thrust_N": result.trim.thrust,
                      "delta_N_deg": math.degrees(result.trim.delta_N),
                      "delta_F_deg": math.degrees(result.trim.delta_F)}
    record["config"] = config_record(result.config)
    return json_safe(record)


def trajectory_table(result: Any, points: int = TRAJECTORY_POINTS
                     ) -> tuple[list[str], list[list[float]]]:
    """Fine-grid trajectory: t, states, deflections (and their rates), transom immersion."""
    from .snapshot import transom_immersion

    sol = result.solution
    t = np.linspace(float(sol.t0), float(sol.tf), points)
    x = np.asarray(sol.state(t), dtype=float)
    d = np.asarray(result.controls(t), dtype=float)
    header = ["t_s", "x_m", "y_m", "V_mps", "Theta_deg", "theta_deg", "omega_degps",
              "delta_N_deg", "delta_F_deg"]
    cols = [t, x[:, State.X], x[:, State.Y], x[:, State.V],
            *np.degrees(x[:, State.GAMMA:State.OMEGA + 1]).T, *np.degrees(d).T]
    if result.config.formulation == "rate":
        header += ["rate_N_degps", "rate_F_degps"]
        cols += list(np.degrees(np.asarray(sol.control(t), dtype=float)[:, :2]).T)
    header.append("h0_m")
    cols.append(transom_immersion(result, t))
    return header, np.column_stack(cols).tolist()


# The paper's published minimum-time dives (Lin et al., section 4): depth change [m] ->
# (t_f [s], horizontal distance [m]); docs/reproduction.md section 1
PAPER_DIVES = {10.0: (2.29, 193.8), 20.0: (3.27, 276.0)}


def paper_lines(record: dict[str, Any]) -> list[str]:
    """The paper comparison of a default dive at a published depth (10 m or 20 m from level
    trim at 85 m/s, the paper's vehicle): the paper's t_f and distance beside this run's."""
    c = record.get("config") or {}
    pub = PAPER_DIVES.get(float(c.get("depth_m", float("nan"))))
    from ..vehicle import DEFAULT

    if c.get("vehicle") not in (None, json_safe(dataclasses.asdict(DEFAULT))):
        return []
    if pub is None or c.get("speed_mps") != 85.0 or record.get("phases") is not None \
            or not math.isfinite(record.get("final_time_s", float("nan"))):
        return []
    tf, x = record["final_time_s"], record["horizontal_distance_m"]
    return [f"  paper (section 4)      t_f {pub[0]:g} s, distance {pub[1]:g} m; this run "
            f"{100 * (tf / pub[0] - 1):+.1f} %, {100 * (x / pub[1] - 1):+.1f} % "
            f"(mesh {c.get('mesh', 'paper')}; docs/reproduction.md)"]


def summary_lines(record: dict[str, Any]) -> list[str]:
    """The human-readable summary table of a dive record."""
    c = record["config"]
    lines = [f"Minimum-time dive of {c['depth_m']:g} m at {c['speed_mps']:g} m/s "
             f"({c['formulation']} formulation, {c['cavity']} cavity)",
             f"  status                 {record['status']} ({record['reason']})",
             f"  final time             {record['final_time_s']:.4f} s",
             f"  horizontal distance    {record['horizontal_distance_m']:.2f} m",
             f"  maximum pitch          {record['max_pitch_deg']:.3f} deg"]
    if record.get("bound_violation_rel") is not None:
        lines.append(f"  bounds between nodes   largest violation "
                     f"{100 * record['bound_violation_rel']:.2f} % of the bound (mesh "
                     f"{c.get('mesh', 'paper')})")
    for st in record["stages"]:
        k = st.get("segments", 1)
        mesh = (f"N = {st['nodes']}" if k == 1 or st["nodes"] % k
                else f"{k} x N = {st['nodes'] // k}")
        mesh_it = (f", {st['mesh_iterations']} mesh iterations"
                   if st.get("mesh_iterations") else "")
        lines.append(f"  stage {mesh:<15s} {st['iterations']} iterations, "
                     f"build {st['build_time_s']:.2f} s, solve {st['solve_time_s']:.2f} s, "
                     f"{st['status']}{mesh_it}")
    lines += paper_lines(record)
    v = record["verification"]
    th = record["acceptance"]["thresholds"]
    if v is None:
        lines.append("  verification           not run")
    else:
        lines.append(f"  verification (replay)  depth {v['depth_error_m']:.3g} m, pitch "
                     f"{v['pitch_error_deg']:.3g} deg, speed {v['speed_error_rel']:.3g} (rel.); "
                     f"limits {th['depth_m']:g} m, {th['pitch_deg']:g} deg, {th['speed_rel']:g}")
    return lines
