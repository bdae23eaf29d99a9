"""supercav.tdgpm: a generic time-delay Gauss pseudospectral method (TDGPM) on CasADi + IPOPT.

See docs/tdgpm.md for the method. Public API::

    OptimalControlProblem(...)          # problem statement (frozen dataclass)
    Mesh(breaks=[0, 0.5, 1], nodes=8)   # segments (fractions of [t0, tf]) and LG nodes per segment
    Solver(ocp, mesh)                   # built once: .solve(parameters=..., guess=..., warm=True)
    solve(ocp, mesh=20, guess=None, options=None, scaling=None, parameters=None) -> Solution
    solver.rti(parameters, guess)       # one real-time iteration (exact-Hessian SQP step), rti.py
    RecedingHorizon(...)                # measured state and past as parameters, receding.py
"""

from .adaptive import AdaptiveResult, MeshRecord, adaptive_solve
from .nodes import (
    barycentric_weights,
    differentiation_matrix,
    interpolate,
    legendre_coefficient_matrix,
    legendre_eval,
    lg_nodes,
)
from .problem import Mesh, MultiPhaseProblem, OptimalControlProblem, ParameterValues
from .receding import HorizonStep, RecedingHorizon
from .rti import RealTimeIteration, RTIStats
from .solution import PhasedSolution, Solution
from .solve import solve
from .solver import Solver
from .transcription import Transcription, build_transcription

__all__ = [
    "OptimalControlProblem",
    "Mesh",
    "solve",
    "Solver",
    "RealTimeIteration",
    "RTIStats",
    "RecedingHorizon",
    "HorizonStep",
    "adaptive_solve",
    "AdaptiveResult",
    "MeshRecord",
    "ParameterValues",
    "Solution",
    "PhasedSolution",
    "MultiPhaseProblem",
    "Transcription",
    "build_transcription",
    "lg_nodes",
    "differentiation_matrix",
    "barycentric_weights",
    "interpolate",
    "legendre_coefficient_matrix",
    "legendre_eval",
]
