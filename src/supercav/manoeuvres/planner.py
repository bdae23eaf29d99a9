"""The stages of a manoeuvre solve, one definition for the dive planner (``dive.DivePlanner``)
and the manoeuvre library (``library.plan``): which mesh each stage uses and where its bounds
are held.

``mesh`` modes (``DiveConfig.mesh`` / ``ManoeuvreSpec.mesh``):

- ``"paper"``: one global segment of ``nodes[k]`` LG nodes per stage (paper section 4: N = 5,
  then N = 20); the bounds hold at the nodes only, and the N = 20 polynomial overshoots them
  between the nodes (docs/reproduction.md): the earned status says so ("acceptable");
- ``"segments"``: ``nodes[0]`` global, then ``fine_segments`` x FINE_NODES per phase with the
  state bounds and the path rows also at BOUND_POINTS points inside every segment and the
  control bounds on the Bernstein coefficients of every segment's control interpolant (held
  everywhere);
- ``"auto"``: the first stage(s), then the hp-adaptive mesh (``supercav.tdgpm.adaptive``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ..tdgpm import Mesh

__all__ = ["Stage", "stage_meshes", "solver_bounds", "holds_between_nodes",
           "FINE_SEGMENTS", "FINE_NODES", "BOUND_POINTS", "PATH_POINTS", "MESH_MODES"]

MESH_MODES = ("paper", "segments", "auto")
# mesh = "segments": the fine stage has fine_segments (default FINE_SEGMENTS) x FINE_NODES per
# phase, the bounds and path constraints also at BOUND_POINTS points inside every segment
FINE_SEGMENTS = 8
FINE_NODES = 5
BOUND_POINTS = 20
# pointwise immersion limits (path constraints that read the delayed cavity) at PATH_POINTS
# points inside every segment instead: their Hessian is dense in the points of the delay window
# (measured at 3 phases x 8 x 5 nodes: the Lagrangian Hessian 0.05 s without, 0.91 s with 20
# points per segment); ours
PATH_POINTS = 5


class Stage(NamedTuple):
    """One fixed-mesh stage: the mesh (an int = one global segment of that many nodes, or a
    Mesh), the bound points inside every segment (0: bounds at the nodes only) and the total
    nodes per phase (for the records)."""

    mesh: Any
    bound_points: int
    nodes: int


def stage_meshes(mode: str, nodes, fine_segments: int = FINE_SEGMENTS,
                 auto_fine: bool = True) -> list[Stage]:
    """The fixed-mesh stages of ``mode`` (see the module docstring). ``auto`` runs the
    "segments" stages before its adaptive loop when ``auto_fine`` (the library), else only the
    first stage (the dive: its adaptive loop starts from 8 x 5 itself)."""
    if mode == "paper":
        return [Stage(int(n), 0, int(n)) for n in nodes]
    first = Stage(int(nodes[0]), 0, int(nodes[0]))
    if mode == "auto" and not auto_fine:
        return [first]
    fine = Mesh(breaks=tuple(np.linspace(0.0, 1.0, fine_segments + 1)), nodes=FINE_NODES)
    return [first, Stage(fine, BOUND_POINTS, fine_segments * FINE_NODES)]


def solver_bounds(stage: Stage, pointwise: bool = False) -> dict[str, Any]:
    """The Solver keywords that hold a stage's bounds between the nodes: none for a
    nodes-only stage; else the states and path rows at ``bound_points`` (past-reading
    pointwise immersion rows at PATH_POINTS) and the controls everywhere."""
    bp = stage.bound_points
    if bp <= 0:
        return {"bound_points": 0, "bound_controls": False, "bound_path": False}
    return {"bound_points": bp, "bound_controls": True,
            "bound_path": PATH_POINTS if pointwise else True}


def holds_between_nodes(mode: str) -> bool:
    """Whether a mesh mode holds the bounds between the nodes by construction (the earned
    status of ``report.assess`` names a nodes-only mode's violation instead)."""
    return mode != "paper"
