"""The immutable result of :func:`supercav.tdgpm.solve`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .nodes import interpolate, legendre_basis
from .problem import Mesh

__all__ = ["Solution", "PhasedSolution"]


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


class _NlpPoint:
    """The public read API of what a solve leaves behind (``_extra``, private, stays as it was):
    the :class:`~supercav.tdgpm.Solver` that produced the solution, its parameter values, the
    NLP size and the scaled primal-dual point (for warm starts and sensitivities)."""

    @property
    def solver(self):
        """The :class:`~supercav.tdgpm.Solver` whose NLP this is a solution of (None if none)."""
        extra = self._extra
        return extra.get("solver") if isinstance(extra, dict) else None

    def _get(self, key, default=None):
        extra = self._extra
        return extra.get(key, default) if isinstance(extra, dict) else default

    @property
    def parameters(self) -> dict:
        """The runtime parameter values it was solved for (name -> float)."""
        return dict(self._get("parameters", {}) or {})

    @property
    def nlp_size(self) -> tuple[int, int]:
        """(variables, constraints) of its NLP."""
        return tuple(self._get("nlp_size", (0, 0)))

    @property
    def windows(self):
        """The delay windows (per LG node, its segments) the NLP was built with (None: no
        delays)."""
        return self._get("windows")

    @property
    def primal(self) -> np.ndarray | None:
        """The scaled NLP vector w of the solution (a copy), None without one."""
        w = self._get("w")
        return None if w is None else np.array(w, dtype=float)

    @property
    def duals(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(lam_x, lam_g): the multipliers of the variable bounds and of the constraints."""
        lx, lg = self._get("lam_x"), self._get("lam_g")
        return None if lx is None or lg is None else (np.array(lx), np.array(lg))

    def sensitivity(self, names=None, **kw):
        """d(objective)/d(parameter) and d(solution)/d(parameter) at this optimum, from the KKT
        system of its NLP (:meth:`supercav.tdgpm.Solver.sensitivity`)."""
        solver = self.solver
        if solver is None:
            raise ValueError("sensitivity: this solution has no solver (it was not produced by "
                             "a Solver, or was re-made)")
        return solver.sensitivity(self, names, **kw)


@dataclass(frozen=True)
class Solution(_NlpPoint):
    """Result of a TDGPM solve. All values are unscaled (SI as given by the problem).

    Node sets
    ---------
    ``t``, ``x``, ``costate``: the *state points*: t0 (tau_0 = -1 of the first segment), then for
    every segment its LG nodes followed by its final point (the segment's right break; the last
    one is tf). Interior breaks appear once (they are shared between segments). Length
    ``1 + sum(N_k + 1)``; ``x[0]`` is the initial state, ``x[-1]`` the final state X_f (eq. 16).
    ``t_lg``, ``x_lg``, ``u``, ``costate_lg``: the LG nodes only (length ``sum(N_k)``); controls
    exist only there.

    Interpolants
    ------------
    ``state(t)``: the degree-N state polynomial of the segment containing t (the one used by the
    collocation and by ``past``), ``control(t)``: the degree N-1 Lagrange polynomial through the
    segment's LG controls (extrapolated to the segment ends). Both are vectorised: a scalar t gives
    shape (n,), an array of shape S gives S + (n,).

    Costates (Garg et al. 2010 / Benson et al. 2006 covector mapping, sign for H = L + lambda^T f)
    are exact for undelayed problems; with delays they are the multipliers of the discretised
    dynamics and omit the advanced (delay) terms of the true adjoint.
    """

    success: bool
    status: str
    message: str
    objective: float
    t0: float
    tf: float
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    t_lg: np.ndarray
    x_lg: np.ndarray
    costate: np.ndarray
    costate_lg: np.ndarray
    costate_t0: np.ndarray
    costate_tf: np.ndarray
    initial_state: np.ndarray
    final_state: np.ndarray
    mesh: Mesh
    iterations: int
    timings: dict
    stats: dict
    breaks: np.ndarray = field(repr=False)  # absolute segment edges, length n_segments + 1
    _segments: tuple = field(repr=False, default=())
    _extra: Any = field(repr=False, default=None)
    # mesh="auto": one record per adaptive iteration (supercav.tdgpm.adaptive.MeshRecord) and
    # the largest between-node bound/path violation (relative to the bound) on the last mesh
    mesh_history: tuple = field(repr=False, default=())
    max_violation_rel: float = field(repr=False, default=float("nan"))

    @property
    def n_states(self) -> int:
        return self.x.shape[1]

    @property
    def boundary_times(self) -> np.ndarray:
        """[t0, tf] (the phase boundary times of a one-phase problem)."""
        return np.array([self.t0, self.tf])

    @property
    def n_controls(self) -> int:
        return self.u.shape[1]

    def _segment_of(self, t: np.ndarray) -> np.ndarray:
        k = np.searchsorted(self.breaks[1:-1], t, side="right")
        return np.clip(k, 0, len(self._segments) - 1)

    def state(self, t) -> np.ndarray:
        """State interpolant (piecewise per segment), vectorised over t."""
        tt = np.asarray(t, dtype=float)
        flat = tt.ravel()
        out = np.empty((flat.size, self.n_states))
        seg = self._segment_of(flat)
        for k, (a, b, coef, _tau, _ulg) in enumerate(self._segments):
            sel = seg == k
            if np.any(sel):
                tau = (2 * flat[sel] - (a + b)) / (b - a)
                out[sel] = legendre_basis(tau, coef.shape[0]) @ coef
        return out.reshape(tt.shape + (self.n_states,))

    def control(self, t) -> np.ndarray:
        """Control interpolant (piecewise per segment), vectorised over t."""
        tt = np.asarray(t, dtype=float)
        flat = tt.ravel()
        out = np.empty((flat.size, self.n_controls))
        if self.n_controls:
            seg = self._segment_of(flat)
            for k, (a, b, _coef, tau_lg, ulg) in enumerate(self._segments):
                sel = seg == k
                if np.any(sel):
                    tau = (2 * flat[sel] - (a + b)) / (b - a)
                    out[sel] = interpolate(tau_lg, ulg, tau)
        return out.reshape(tt.shape + (self.n_controls,))

    @staticmethod
    def make(**kw) -> Solution:
        for key in ("t", "x", "u", "t_lg", "x_lg", "costate", "costate_lg", "costate_t0",
                    "costate_tf", "initial_state", "final_state", "breaks"):
            kw[key] = _frozen(kw[key])
        kw["_segments"] = tuple((float(a), float(b), _frozen(c), _frozen(tl), _frozen(ul))
                                for a, b, c, tl, ul in kw["_segments"])
        return Solution(**kw)


@dataclass(frozen=True)
class PhasedSolution(_NlpPoint):
    """Result of a multi-phase solve: ``phases[k]`` is the :class:`Solution` of phase k on
    [T_k, T_{k+1}] (its ``objective`` is nan: the objective belongs to the whole problem);
    ``state(t)`` / ``control(t)`` read the phase that contains t."""

    phases: tuple
    success: bool
    status: str
    message: str
    objective: float
    iterations: int
    timings: dict
    stats: dict
    _extra: Any = field(repr=False, default=None)
    mesh_history: tuple = field(repr=False, default=())
    max_violation_rel: float = field(repr=False, default=float("nan"))

    @property
    def boundary_times(self) -> np.ndarray:
        return np.array([self.phases[0].t0] + [ph.tf for ph in self.phases])

    @property
    def t0(self) -> float:
        return self.phases[0].t0

    @property
    def tf(self) -> float:
        return self.phases[-1].tf

    @property
    def n_states(self) -> int:
        return self.phases[0].n_states

    @property
    def n_controls(self) -> int:
        return self.phases[0].n_controls

    @property
    def initial_state(self) -> np.ndarray:
        return self.phases[0].initial_state

    @property
    def final_state(self) -> np.ndarray:
        return self.phases[-1].final_state

    def _phase_of(self, t: np.ndarray) -> np.ndarray:
        inner = self.boundary_times[1:-1]
        return np.searchsorted(inner, t, side="right")

    def _piecewise(self, t, attr: str, k: int) -> np.ndarray:
        tt = np.asarray(t, dtype=float)
        flat = tt.ravel()
        out = np.empty((flat.size, k))
        ph = self._phase_of(flat)
        for j, sol in enumerate(self.phases):
            sel = ph == j
            if np.any(sel):
                out[sel] = getattr(sol, attr)(flat[sel])
        return out.reshape(tt.shape + (k,))

    def state(self, t) -> np.ndarray:
        return self._piecewise(t, "state", self.n_states)

    def control(self, t) -> np.ndarray:
        return self._piecewise(t, "control", self.n_controls)
