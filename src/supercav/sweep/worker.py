"""The worker side of a sweep: one case (a plain dict) in, one row (a plain dict) out.

A dive case is re-solved by a :class:`~supercav.manoeuvres.dive.DivePlanner` built once per
structure in the worker process (its depth, speed and deflection / rate bounds are runtime
parameters); a spec case is planned by ``library.plan`` like ``supercav plan``. Both then go
through the one pipeline (``supercav.pipeline``): the replay, the earned status of
``report.assess`` (the same rules as ``supercav dive`` / ``plan``, the bounds between the nodes
included) and the row.
"""

from __future__ import annotations

import json
import math
import os
import time
from typing import Any

from .keys import _RUNTIME_KEYS, build_config

__all__ = ["solve_case", "run_case", "empty_row", "structure_key", "CACHE"]

_DEG = math.pi / 180.0
CACHE: dict[str, dict] = {}  # per worker process: structure key -> reusable objects


def structure_key(flat: dict[str, Any]) -> str:
    """Everything of a case that is not a runtime parameter of the planner (issue 7)."""
    return json.dumps({k: v for k, v in flat.items() if k not in _RUNTIME_KEYS},
                      sort_keys=True)


def case_status(result, verification, replay_error: str | None = None) -> tuple[str, str]:
    """(status, message) of a solved case: the earned status of
    :func:`supercav.manoeuvres.report.assess` (the same rules as ``supercav dive``)."""
    from ..manoeuvres.report import assess

    a = assess(result, verification, replay_error=replay_error)
    return a.status, a.reason


def empty_row(case: dict) -> dict[str, Any]:
    nan = float("nan")
    row = {"case_id": case["case_id"], "index": case["index"]}
    row.update(case["values"])
    row.update({
        "status": "failed", "message": "", "final_time_s": nan, "horizontal_distance_m": nan,
        "max_pitch_deg": nan, "max_immersion_m": nan, "transom_clearance_m": nan,
        "planed": None, "iterations": 0, "build_s": nan, "solve_s": nan, "verify_s": nan,
        "depth_error_m": nan, "pitch_error_deg": nan, "speed_error_rel": nan,
        "max_immersion_replay_m": nan, "trim_delta_N_deg": nan, "trim_delta_F_deg": nan,
        "constraint_violation_max": nan, "stage_status": "", "worker": "", "attempts": 1,
        "config": json.dumps(case["config"], sort_keys=True),
    })
    return row


def _fill_row(row: dict, result, verify: bool, build_s: float) -> dict:
    """The row's results of a solved DiveResult / ManoeuvreResult: solver numbers, the replay
    (``pipeline.replay``, without the node-to-node check), the bounds between the nodes and
    the earned status."""
    import numpy as np

    from ..manoeuvres.snapshot import transom_immersion
    from ..pipeline import replay

    stages = list(result.stages)
    row["iterations"] = int(sum(s.iterations for s in stages))
    row["build_s"] = float(build_s + sum(s.timings.get("build", 0.0) for s in stages))
    row["solve_s"] = float(sum(s.timings.get("solve", 0.0) for s in stages))
    row["stage_status"] = ",".join(str(s.status) for s in stages)
    verification, error = None, None
    if result.success:
        s = result.flight_summary()
        row["final_time_s"] = s["final_time_s"]
        row["horizontal_distance_m"] = s["horizontal_distance_m"]
        row["max_pitch_deg"] = s["max_pitch_deg"]
        sol = result.solution
        h = transom_immersion(result, np.linspace(sol.t0, sol.tf, 201), raw=True)
        row["max_immersion_m"] = float(max(0.0, np.max(h)))
        row["transom_clearance_m"] = float(-np.max(h))
        row["planed"] = bool(np.max(h) > 0.0)
        row["constraint_violation_max"] = float(max(result.constraint_violations().values(),
                                                    default=0.0))
        if verify:
            tic = time.perf_counter()
            verification, error = replay(result, True, local=False)
            row["verify_s"] = time.perf_counter() - tic
            if verification is not None:
                row["depth_error_m"] = verification.depth_error_m
                row["pitch_error_deg"] = verification.pitch_error_deg
                row["speed_error_rel"] = verification.speed_error_rel
                row["max_immersion_replay_m"] = verification.max_h0_simulated_m
    row["status"], row["message"] = case_status(result, verification, error)
    return row


def _solve_spec_case(case: dict) -> dict[str, Any]:
    """One case of a spec sweep: the spec built from the shipped table, planned as
    ``supercav plan`` plans it (``library.plan``, the start checks first)."""
    from ..manoeuvres.library import check_start, plan
    from ..manoeuvres.spec import spec_from_dict
    from ..vehicle.trim import trim

    row = empty_row(case)
    spec = spec_from_dict(case["spec"]["data"], name=case["spec"]["name"])
    cfg = spec.base
    tr = trim(cfg.params, speed=cfg.speed)
    if not getattr(tr, "success", True):
        row["message"] = f"trim at speed {cfg.speed:g} m/s did not converge"
        return row
    row["trim_delta_N_deg"] = tr.delta_N / _DEG
    row["trim_delta_F_deg"] = tr.delta_F / _DEG
    check_start(spec, tr)
    return _fill_row(row, plan(spec, tr), case["verify"], 0.0)


def _refusal(cfg) -> str:
    """What `supercav dive` refuses before solving (its physics, its trim), as a row's message
    ("" when the case may be solved)."""
    from ..manoeuvres.checks import check_dive_physics
    from ..manoeuvres.config import check_trim
    from ..vehicle.trim import trim

    try:
        check_dive_physics(cfg)
        check_trim(cfg, trim(cfg.params, speed=cfg.speed))
    except ValueError as exc:
        return f"refused before solving: {' '.join(str(exc).split())}"
    return ""


def solve_case(cache: dict[str, dict], case: dict) -> dict[str, Any]:
    """Solve, replay and assess one case; return its row (never raises for non-convergence).

    ``cache`` (one per worker process) is keyed by the problem structure: a
    :class:`~supercav.manoeuvres.dive.DivePlanner` built once per structure re-solves every case
    of that structure for its depth, speed and deflection/rate bounds (no rebuild).
    """
    from ..manoeuvres.dive import DivePlanner

    if case.get("spec") is not None:
        return _solve_spec_case(case)
    row = empty_row(case)
    cfg = build_config(case["config"])
    refused = _refusal(cfg)
    if refused:
        row["message"] = refused
        return row
    entry = cache.setdefault(structure_key(case["config"]), {})
    build_s = 0.0
    if "planner" not in entry:
        entry["planner"] = DivePlanner(cfg)
        build_s = entry["planner"].build_time
    planner = entry["planner"]
    try:
        tr = planner.trim(cfg.speed)
    except ValueError:
        row["message"] = f"trim at speed {cfg.speed:g} m/s did not converge"
        return row
    row["trim_delta_N_deg"] = tr.delta_N / _DEG
    row["trim_delta_F_deg"] = tr.delta_F / _DEG
    result = planner.solve(depth=cfg.depth, speed=cfg.speed, bounds=cfg.bounds)
    return _fill_row(row, result, case["verify"], build_s)


def run_case(case: dict) -> dict[str, Any]:
    """The task shipped to a worker: a plain dict in, a plain dict out (never raises)."""
    try:
        from distributed import get_worker

        worker = str(get_worker().address)
    except (ImportError, ValueError):
        worker = f"local pid {os.getpid()}"
    try:
        row = solve_case(CACHE, case)
    except Exception as exc:  # a bad case is a row, never a crash of the sweep
        row = empty_row(case)
        row["message"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    row["worker"] = worker
    return row
