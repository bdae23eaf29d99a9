"""Any vertical-plane manoeuvre from a :class:`~supercav.manoeuvres.spec.ManoeuvreSpec` (issue 11):
:func:`plan` solves it with the one planner (``planner.Planner``: coarse global mesh, then a
fine one, then the adaptive mesh with ``mesh = "auto"``) on the one problem builder
(``builder.build_problem``) and returns the one result (``result.ManoeuvreResult``); the
forward replay (``verify.verify_dive``) and the earned status (``report.assess``) read it.

The paper's dive is :func:`supercav.manoeuvres.spec.dive_spec`, and ``dive.solve_dive`` is
``plan(dive_spec(config))``. This module keeps the names the library had before issue 19.
"""

from __future__ import annotations

from .builder import ParametricStart, build_problem
from .phases import check_start, end_trims, n_states, plain_guess
from .planner import (
    BOUND_POINTS,
    FINE_NODES,
    FINE_SEGMENTS,
    PATH_POINTS,
    Planner,
)
from .report import CONSTRAINT_TOLERANCE
from .result import ManoeuvreResult, assess_manoeuvre, trajectory_table
from .spec import ManoeuvreSpec

__all__ = ["build_problem", "plan", "ManoeuvreResult", "plain_guess", "assess_manoeuvre",
           "check_start", "end_trims", "n_states", "trajectory_table", "ParametricStart",
           "Planner", "FINE_SEGMENTS", "FINE_NODES", "BOUND_POINTS", "PATH_POINTS",
           "CONSTRAINT_TOLERANCE"]


def plan(spec: ManoeuvreSpec, trim_result=None, *, progress=None) -> ManoeuvreResult:
    """Solve ``spec`` in stages (see ManoeuvreSpec.mesh), each warm-started from the previous;
    a failed stage is retried once (planner.RETRY_OPTIONS) and stops the sequence. Never raises
    for non-convergence; ValueError (the field named) for a start trim that fails or a start
    outside the thrust control's range. ``progress(text)`` hears each stage. The first stage's
    ``timings["build"]`` carries the planner's build time."""
    planner = Planner(spec, trim_result, progress=progress)
    res = planner.solve()
    if res.stages:
        res.stages[0].timings["build"] += planner.build_time
    return res
