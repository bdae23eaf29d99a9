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

import time
from typing import Any, NamedTuple

import numpy as np

from ..tdgpm import Mesh

__all__ = ["Planner", "Stage", "stage_meshes", "solver_bounds", "holds_between_nodes",
           "RETRY_OPTIONS", "AUTO_BOUND_POINTS", "AUTO_MAX_ITERATIONS", "PARAMETRIC_BOUNDS",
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


# mesh = "auto" of the dive preset: the adaptive loop starts from 8 x 5 after the coarse stage,
# the state bounds at 10 points inside every segment (measured on the 10 m dive: the
# between-node deflection violation falls from 7-13 % to 0.1-0.4 % of the bound on 16 x 4/5
# meshes) and at most 8 mesh iterations (docs/reproduction.md, "Adaptive mesh")
AUTO_BOUND_POINTS = 10
AUTO_MAX_ITERATIONS = 8
# A stage whose IPOPT run fails is solved once more from the same guess with the adaptive
# (Mehrotra-type) barrier update instead of IPOPT's monotone default. Found by the sweep: a planner
# built at 10 m / 85 m/s re-solving 30 m / 95 m/s ended its N = 5 stage in Restoration_Failed
# after 1510 iterations, while planners built at 30 m / 85, 10 m / 95, 20 m / 95, 30 m / 90 m/s
# converged (the NLP scaling follows the build values); with this option it converges in 20
# iterations to the same optimum (3.1236768261663 s, 1e-15). benchmarks/README.md, "Sweep".
RETRY_OPTIONS = (("ipopt.mu_strategy", "adaptive"),)
# the bounds that are runtime parameters of the dive preset (the others are structure)
PARAMETRIC_BOUNDS = ("delta_N_max", "delta_F_max", "rate_N_max", "rate_F_max")


def _quiet(text: str) -> None:
    """The default progress callback: says nothing."""


class Planner:
    """One planner for every spec (issue 19): the problem built once per structure
    (``builder.build_problem``), one :class:`~supercav.tdgpm.Solver` per stage of
    ``spec.mesh`` (coarse -> fine -> adaptive, module docstring), re-solved with new runtime
    parameter values without symbolic work.

    ``solve(depth=, speed=, bounds=)`` re-solves the dive preset for a new depth change, start
    speed (the trim and the past are recomputed) and deflection / rate bounds (a spec's other
    values are structure: a new value needs a new planner; ValueError). ``parameters`` sets
    runtime parameters directly (a :class:`~supercav.manoeuvres.builder.ParametricStart`'s
    ``x0_*`` and its own). ``guess`` may be a result of this planner: the final stage is then
    warm-started from it (primal and dual values), skipping the coarse stage; if that warm start
    does not converge the staged solve from the plain guess runs instead. A stage whose IPOPT
    run fails is retried once with RETRY_OPTIONS (no rebuild). ``progress(text)`` hears each
    stage start and end (the CLI prints it on stderr, supercav.progress).

    The fixed stages' solvers are built with the plain guess (their delay windows follow it),
    except a spec's fine stage, built at its first solve from the coarse solution (as
    ``library.plan`` always did); ``guess = "straight"`` adds a quasi-steady-cavity warm-up.
    """

    def __init__(self, spec, trim_result=None, *, start=None, progress=None):
        from ..tdgpm import Solver
        from .builder import build_problem, problem_parameters
        from .phases import check_start, is_dive, plain_guess, start_trim

        self.spec = spec
        self.start = start
        self.progress = progress or _quiet
        self.dive = is_dive(spec)
        cfg = spec.base
        self._trims: dict[float, Any] = {}
        if trim_result is not None:
            if not getattr(trim_result, "success", True):
                raise ValueError(f"{'speed' if self.dive else 'start.speed'}: trim at "
                                 f"{cfg.speed:g} m/s did not converge")
            self._trims[float(cfg.speed)] = trim_result
        tic = time.perf_counter()
        tr = self.trim(cfg.speed)
        check_start(spec, tr)
        self.problem = build_problem(spec, tr, start=start)
        self.options = dict(cfg.ipopt_options) or None
        self.jit = True if cfg.jit else None  # None: the environment variable SUPERCAV_JIT
        self.backend = cfg.backend  # "ipopt" or "fatrop" (tdgpm.Solver; IPOPT where it cannot)
        self.pointwise = any(ph.path.pointwise for ph in spec.phases)
        self.stages = stage_meshes(spec.mesh, cfg.nodes, spec.fine_segments,
                                   auto_fine=not self.dive)
        trs = start_trim(spec, tr)
        guess0 = plain_guess(spec, trs)
        self.solvers: list[Any] = []
        for k in range(len(self.stages)):
            eager = k == 0 or self.dive or spec.mesh == "paper"
            self.solvers.append(self._solver(k, guess0, problem_parameters(
                spec, trs, k, start)) if eager else None)
        self._warmup = None
        if cfg.guess == "straight" and cfg.cavity == "delayed":
            q = self._quasi_steady(spec)
            self._warmup = Solver(build_problem(q, tr, 0, start=start), cfg.nodes[0],
                                  guess=plain_guess(q, trs), options=self.options,
                                  parameters=problem_parameters(q, trs, 0, start), jit=self.jit,
                                  backend=self.backend)
        self.build_time = time.perf_counter() - tic

    @property
    def config(self):
        """The spec's base DiveConfig (the dive's config)."""
        return self.spec.base

    @staticmethod
    def _quasi_steady(spec):
        from dataclasses import replace

        return replace(spec, base=replace(spec.base, cavity="quasi-steady"))

    def _solver(self, k: int, guess, parameters: dict):
        from ..tdgpm import Solver

        stage = self.stages[k]
        n_ph = len(self.spec.phases)
        mesh = [stage.mesh] * n_ph if n_ph > 1 else stage.mesh
        return Solver(self.problem, mesh, guess=guess, options=self.options,
                      parameters=parameters, jit=self.jit, backend=self.backend,
                      **solver_bounds(stage, self.pointwise))

    def trim(self, speed: float):
        """The level trim at ``speed`` (cached); ValueError naming the field if it fails."""
        from ..vehicle import trim

        key = float(speed)
        if key not in self._trims:
            tr = trim(self.spec.base.params, speed=key)
            if not getattr(tr, "success", True):
                field_name = "speed" if self.dive else "start.speed"
                raise ValueError(f"{field_name}: trim at {key:g} m/s did not converge")
            self._trims[key] = tr
        return self._trims[key]

    def spec_for(self, depth=None, speed=None, bounds=None):
        """The spec of one solve: the planner's with the runtime values replaced (the dive
        preset only); ValueError when a value is structure."""
        from dataclasses import fields, replace

        if depth is None and speed is None and bounds is None:
            return self.spec
        if not self.dive:
            raise ValueError("depth / speed / bounds change between solves only for the dive "
                             "(dive_spec); a spec's values are its structure: build a planner")
        from .config import DiveBounds
        from .spec import dive_spec

        cfg = self.spec.base
        kw: dict[str, Any] = {}
        if depth is not None:
            kw["depth"] = depth
        if speed is not None:
            kw["speed"] = speed
        if bounds is not None:
            if not isinstance(bounds, DiveBounds):
                raise ValueError("bounds must be a DiveBounds")
            fixed = [f.name for f in fields(DiveBounds) if f.name not in PARAMETRIC_BOUNDS
                     and getattr(bounds, f.name) != getattr(cfg.bounds, f.name)]
            if fixed:
                raise ValueError(f"bounds.{fixed[0]} is built into the planner; only "
                                 f"{', '.join(PARAMETRIC_BOUNDS)} change between solves")
            kw["bounds"] = bounds
        return dive_spec(replace(cfg, **kw))

    def solve(self, depth=None, speed=None, bounds=None, guess=None, *,
              parameters: dict | None = None, progress=None):
        """Solve for new runtime values (see the class docstring); a result
        (``result.ManoeuvreResult``); never raises for non-convergence."""
        from .builder import problem_parameters
        from .phases import end_trims, plain_guess, start_trim
        from .result import ManoeuvreResult

        say = progress or self.progress
        spec = self.spec_for(depth, speed, bounds)
        tr = start_trim(spec, self.trim(spec.base.speed))
        extra = dict(parameters or {})

        def params(k: int) -> dict:
            return problem_parameters(spec, tr, k, self.start) | extra

        def result(stages, **kw):
            return ManoeuvreResult(spec=spec, trim=tr, stages=tuple(stages),
                                   end_trims=end_trims(spec), **kw)

        last = self.solvers[-1]
        if isinstance(guess, ManoeuvreResult) and guess.stages and last is not None and \
                getattr(guess.raw_solution, "_extra", {}).get("solver") is last:
            say(f"warm start of the final stage ({self.stages[-1].nodes} nodes)")
            sol = last.solve(params(len(self.stages) - 1), guess=guess.raw_solution)
            if sol.success:
                return result([sol], warm_started=True)
            guess = None  # too far for a warm start: the full staged solve from the plain guess
        g: Any = plain_guess(spec, tr) if guess is None else guess
        warmup = None
        if self._warmup is not None and guess is None:
            q = self._quasi_steady(spec)
            say("quasi-steady warm-up")
            warmup = self._warmup.solve(problem_parameters(q, tr, 0, self.start) | extra,
                                        guess=plain_guess(q, tr))
            if not warmup.success:
                return result([warmup], warmup=warmup)
            g = warmup
        stages, retried = self._stages(g, params, say)
        if spec.mesh == "auto" and stages and stages[-1].success:
            say("adaptive mesh")
            stages.append(self._adaptive(spec, tr, stages[-1], params, say))
        return result(stages, warmup=warmup, retried=tuple(retried))

    def _stages(self, g, params, say):
        """The fixed-mesh stages from guess ``g``, each warm-started from the previous, a
        failed stage retried once with RETRY_OPTIONS and, if it still fails, the last."""
        stages, retried = [], []
        n = len(self.stages)
        for k, stage in enumerate(self.stages):
            pk = params(k)
            if self.solvers[k] is None:  # a spec's fine stage: built from the coarse solution
                self.solvers[k] = self._solver(k, g, pk)
            solver = self.solvers[k]
            say(f"stage {k + 1}/{n}: {stage.nodes} nodes")
            sol = solver.solve(pk, guess=g)
            if not sol.success and "ipopt.mu_strategy" not in dict(self.spec.base.ipopt_options):
                say(f"stage {k + 1}/{n}: {sol.status}; again with mu_strategy adaptive")
                retry = solver.solve(pk, guess=g, options=dict(RETRY_OPTIONS))
                retried.append(k)
                if retry.success:  # the stage's time counts both attempts
                    retry.timings["solve"] += sol.timings["solve"]
                    sol = retry
            say(f"stage {k + 1}/{n}: {sol.status} in {sol.iterations} iterations")
            stages.append(sol)
            if not sol.success:
                break
            g = sol
        return stages, retried

    def _adaptive(self, spec, tr, guess, params, say=_quiet):
        """mesh = "auto": the hp-adaptive mesh (supercav.tdgpm.adaptive). The dive preset: from
        8 x 5 after the coarse stage, the state bounds and the angle of attack also at
        AUTO_BOUND_POINTS points inside every segment, the control bounds on the Bernstein
        coefficients, to ``config.tolerance`` in at most AUTO_MAX_ITERATIONS solves. A spec:
        from the fine stage's mesh with its between-node bounds (BOUND_POINTS, the path rows at
        PATH_POINTS / BOUND_POINTS) to ``spec.tolerance`` in at most ``spec.mesh_iterations``.
        Its success needs IPOPT's convergence AND the mesh tolerance met."""
        from ..tdgpm import solve

        cfg = spec.base
        if self.dive:
            return solve(self.problem, mesh="auto", tolerance=cfg.tolerance, guess=guess,
                         options=self.options, parameters=params(len(cfg.contact_width)),
                         initial_mesh=Mesh(breaks=np.linspace(0.0, 1.0, 9), nodes=5),
                         bound_points=AUTO_BOUND_POINTS, bound_controls=True, bound_path=True,
                         max_iterations=AUTO_MAX_ITERATIONS, jit=self.jit, backend=self.backend,
                         progress=say)
        return solve(self.problem, mesh="auto", tolerance=spec.tolerance, guess=guess,
                     options=self.options, parameters=params(len(self.stages) - 1),
                     initial_mesh=guess.mesh, bound_points=BOUND_POINTS, bound_controls=True,
                     bound_path=PATH_POINTS if self.pointwise else True,
                     max_iterations=spec.mesh_iterations, jit=self.jit, backend=self.backend,
                     progress=say)
