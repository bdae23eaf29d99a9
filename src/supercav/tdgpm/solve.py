"""The one-call entry point :func:`solve`: a fixed mesh goes to :func:`solver.solve_fixed`, ``mesh
= "auto"`` to the adaptive loop (:func:`adaptive.adaptive_solve`). This module sits above both
(solve -> adaptive -> solver -> transcription), so tdgpm has no import circle. ``Solver`` and
``initial_guess`` are re-exported for code that imported them from here."""

from __future__ import annotations

from dataclasses import replace

from .adaptive import adaptive_solve
from .guess import initial_guess
from .solver import Solver, solve_fixed

__all__ = ["solve", "Solver", "initial_guess"]


def solve(ocp, mesh=20, guess=None, options: dict | None = None,
          scaling: dict | None = None, parameters: dict | None = None,
          tolerance: float | None = None, bound_points: int = 0, bound_controls: bool = False,
          bound_path: bool = False, jit: bool | None = None, backend: str = "ipopt",
          bound_states=(), **adaptive):
    """Solve ``ocp`` by the (time-delay) Gauss pseudospectral method with IPOPT (one call: builds
    a :class:`Solver` and solves once; ``timings["build"]`` is its build time).

    Parameters
    ----------
    ocp : an :class:`OptimalControlProblem`, or a :class:`MultiPhaseProblem` (then ``mesh`` is a
        list of meshes, one per phase, and the result a :class:`PhasedSolution`).
    mesh : :class:`Mesh`, an int N (one segment with N LG nodes), or ``"auto"``: hp-adaptive mesh
        refinement to ``tolerance`` (default 1e-6; docs/adaptive.md); extra keyword arguments go
        to :func:`supercav.tdgpm.adaptive.adaptive_solve`. The result is the last mesh's
        Solution with ``mesh_history`` (one record per iteration) and ``max_violation_rel``;
        ``success`` only when IPOPT converged AND the mesh tolerance was met (else the status
        is ``Mesh_Tolerance_Not_Met``).
    guess : None (straight line / mid-bounds), a previous :class:`Solution` (any mesh; its
        polynomials and tf are used), or a dict with ``"t"`` (array) and ``"x"``/``"u"`` arrays of
        shape (len(t), n) / (len(t), m), or callables of t; optional ``"t0"``, ``"tf"``.
    options : nlpsol/IPOPT options overriding the defaults (e.g. ``{"ipopt.max_iter": 50}``).
    scaling : optional dict with ``state`` (n), ``control`` (m), ``time``, ``objective`` scales
        (x_phys = scale * x_nlp); defaults from the problem's bounds and boundary values.
    parameters : values of the problem's runtime parameters (defaults from the problem).
    bound_points : state bounds also at this many equally spaced points inside every segment.
    bound_controls : the control bounds on the Bernstein coefficients of the control
        interpolant of every segment (so they hold everywhere in it) instead of at the nodes.
    bound_states : state indices whose bounds are held on the Bernstein coefficients of their
        segment polynomials (so they hold everywhere in every segment; node bounds dropped).
    bound_path : the path constraints also at the ``bound_points`` interior points (an
        integer >= 1: at that many equally spaced points per segment).
    jit : compiled kernels (see :class:`Solver`; None: SUPERCAV_JIT, default off); with
        ``mesh="auto"`` every mesh iteration's solver.
    backend : "ipopt" (default) or "fatrop" (see :class:`Solver`).

    Never raises for non-convergence: check ``Solution.success`` / ``status``.
    """
    if isinstance(mesh, str):
        if mesh != "auto":
            raise ValueError(f"mesh must be a Mesh, an int N >= 1 or 'auto', got {mesh!r}")
        res = adaptive_solve(ocp, tolerance=1e-6 if tolerance is None else tolerance,
                             guess=guess, options=options, scaling=scaling,
                             parameters=parameters, bound_points=bound_points,
                             bound_controls=bound_controls, bound_path=bound_path, jit=jit,
                             backend=backend, bound_states=bound_states, **adaptive)
        sol = res.solution
        status = sol.status if res.success or not sol.success else "Mesh_Tolerance_Not_Met"
        return replace(sol, success=bool(res.success), status=status,
                       message=f"{sol.message}; {res.message}", mesh_history=res.history,
                       max_violation_rel=float(res.max_violation_rel))
    if adaptive or tolerance is not None:
        raise ValueError("tolerance and adaptive options need mesh='auto'")
    return solve_fixed(ocp, mesh, guess=guess, options=options, scaling=scaling,
                       parameters=parameters, bound_points=bound_points,
                       bound_controls=bound_controls, bound_path=bound_path, jit=jit,
                       backend=backend, bound_states=bound_states)
