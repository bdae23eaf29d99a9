"""Minimum-time diving manoeuvre (paper eq. 11-18, section 4): the paper's dive as the preset
spec :func:`~supercav.manoeuvres.spec.dive_spec` of the one pipeline (issue 19).

States ``[x, y, V, Theta, theta, omega]`` (plus ``[delta_N, delta_F]`` in the rate formulation),
controls ``[delta_N, delta_F]`` (box formulation) or their rates (rate formulation). Thrust is
held at its trim value. The vehicle starts in level trim flight at ``y0`` and must end level
(``Theta = theta = omega = 0``) ``depth`` metres deeper, in minimum time (eq. 13, ``J = t_f``).
The past before ``t0`` is the trim flight (a straight level line at ``V0``). With
``cavity="quasi-steady"`` the past is replaced by a straight-line track along the current
cavitator path (no memory), to show what the delay does; ``supercav.manoeuvres.verify``
replays the result with the exact contact model.

What is left here is the dive's vocabulary over the one builder, planner and result:
:func:`dive_problem` is ``builder.build_problem(dive_spec(config))``, :class:`DivePlanner` the
one ``planner.Planner`` built from a DiveConfig, :func:`solve_dive` one solve of it,
:func:`initial_guess` ``phases.plain_guess`` of the dive, and ``DiveResult`` the one result
class (``result.ManoeuvreResult``). All bound choices and their reasons are in
``docs/reproduction.md``.
"""

from __future__ import annotations

from ..tdgpm import OptimalControlProblem
from .builder import MODEL as MODEL  # the old names stay importable from here
from .builder import PARAMETERS, build_problem, dive_parameters
from .builder import _dive_functions as _dive_functions
from .builder import delayed_track as delayed_track
from .config import DiveBounds, DiveConfig, config_from_dict, load_config
from .phases import plain_guess
from .planner import AUTO_BOUND_POINTS as AUTO_BOUND_POINTS
from .planner import AUTO_MAX_ITERATIONS as AUTO_MAX_ITERATIONS
from .planner import RETRY_OPTIONS as RETRY_OPTIONS
from .planner import Planner as Planner
from .result import DiveResult
from .result import StagedStatus as StagedStatus
from .result import segment_grid as segment_grid
from .spec import dive_spec

__all__ = [
    "DiveBounds",
    "DiveConfig",
    "DiveResult",
    "DivePlanner",
    "PARAMETERS",
    "dive_parameters",
    "dive_problem",
    "solve_dive",
    "load_config",
    "config_from_dict",
    "initial_guess",
]


def dive_problem(config: DiveConfig, trim_result=None, stage: int = -1) -> OptimalControlProblem:
    """The minimum-time dive as an OptimalControlProblem (paper eq. 12-18):
    ``build_problem(dive_spec(config), ...)``, runtime parameters :data:`PARAMETERS` with their
    defaults from ``config``, its trim and the contact width of solve stage ``stage``."""
    return build_problem(dive_spec(config), trim_result, stage)


def initial_guess(config: DiveConfig, trim_result) -> dict:
    """The plain initial guess of the dive (``phases.plain_guess`` of ``dive_spec(config)``):
    a straight glide from the initial to the final depth.

    Positions move on the straight line between the end points at the trim speed, with the
    path angle and the pitch of that line (so the guessed cavity follows the guessed track) and
    trim deflections. The plain state-space straight line (Theta = theta = 0 while y falls) puts
    the past cavitator ~0.15 m above the hull and IPOPT fails from it (docs/reproduction.md).
    The final time guess is the same rule for every depth, unless ``config.tf_guess`` is set:
    ``2 sqrt(depth / a)`` with a = 7.4 m/s^2, the time of a bang-bang vertical acceleration
    through ``depth``, a fitted to the 10 m optimum (2.33 s). It is within 12 % of the optimum from
    1 m to 100 m (0.74 vs 0.83 s, 7.35 vs 6.97 s); the earlier 5-degree-glide rule
    (depth / (V sin 5 deg)) gave 0.13 s and 13.5 s there and both dives failed (docs/config.md).
    With ``config.guess == "straight"`` the angles stay zero (the literal straight line between
    the end states); the planner then first solves the quasi-steady-cavity problem from it.
    """
    return plain_guess(dive_spec(config), trim_result)


class DivePlanner(Planner):
    """The dive built once, re-solved many times (do-mpc style: one model, compiled once): the
    one :class:`~supercav.manoeuvres.planner.Planner` of ``dive_spec(config)``.

    ``DivePlanner(config)`` builds one :class:`~supercav.tdgpm.Solver` per stage mesh of
    ``config.nodes`` (paper mode: N = 5 then N = 20) on one parametric problem
    (:func:`dive_problem`); ``planner.solve(depth=..., speed=..., bounds=..., guess=...)``
    re-solves for a new depth change, initial speed (the trim and the past are recomputed) and
    deflection / rate bounds with no symbolic work. ``guess`` may be a :class:`DiveResult` of
    this planner: the final stage is then warm-started from it directly (primal and dual
    values), skipping the coarse stage; if that warm start does not converge, the staged solve
    from the plain guess runs instead. Everything else in ``config`` is structure: a new value
    needs a new planner (``config_for`` says which).
    """

    def __init__(self, config: DiveConfig | None = None, *, progress=None):
        super().__init__(dive_spec(DiveConfig() if config is None else config),
                         progress=progress)

    def config_for(self, depth=None, speed=None, bounds: DiveBounds | None = None) -> DiveConfig:
        """The config of one solve (the planner's with the runtime values replaced); ValueError
        when ``bounds`` changes a bound that is structure (not a runtime parameter)."""
        return self.spec_for(depth, speed, bounds).base


def solve_dive(config: DiveConfig | None = None, trim_result=None, *,
               progress=None) -> DiveResult:
    """Solve the dive in stages (paper section 4: N = 5 from a plain guess, then N = 20 warm-started
    from it): ``library.plan(dive_spec(config))``. A stage that fails stops the sequence; the
    result says so (never raises for non-convergence). The first stage's ``timings["build"]``
    carries the planner's build time."""
    from .library import plan

    return plan(dive_spec(DiveConfig() if config is None else config), trim_result,
                progress=progress)
