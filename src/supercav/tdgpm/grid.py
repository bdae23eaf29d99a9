"""The grid: plain index data of a mesh on one or more phases (no CasADi, no problem functions).

Segments (their LG nodes, weights, differentiation and Legendre coefficient matrices, and their
edges as linear functions of the phase boundary times T), the point layout (T_0; per segment its
LG nodes then its end; a phase's last end is the next phase's start), the LG-node arrays and the
decision-vector layout ``w = [T, vec(X), vec(U), Z]`` (docs/tdgpm.md). The transcription adds
the kernels on top of it; the solver, the guess and the solution read it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .nodes import differentiation_matrix, legendre_coefficient_matrix, lg_nodes

__all__ = ["Grid", "Segment", "TIME_GAP", "lin"]

TIME_GAP = 1e-9  # scaled lower bound of a phase's duration when free; dimensionless, our choice


@dataclass
class Segment:
    N: int
    tau: np.ndarray
    w: np.ndarray
    D: np.ndarray
    C: np.ndarray  # Legendre coefficients of the state on {-1, tau}, (N+1) x (N+1)
    Cu: np.ndarray  # Legendre coefficients of the control on {tau}, N x N
    a: np.ndarray  # start edge = a[:-1] . T + a[-1] (T: the phase boundary times)
    b: np.ndarray  # the same for the end edge
    phase: int = 0


def lin(c, T):
    """c[:-1] . T + c[-1]: a time linear in the phase boundary times T (floats or symbols)."""
    out = c[-1]
    for j in range(len(c) - 1):
        if not (isinstance(c[j], (float, int)) and c[j] == 0.0):  # numbers: skip zeros
            out = out + c[j] * T[j]
    return out


class Grid:
    """Index data of ``meshes`` (one per phase) for problems of ``n`` states and ``m`` controls:
    ``segs`` (:class:`Segment`), ``phase_segments``, ``n_points``, ``n_lg``, the LG-node arrays
    ``node_seg``, ``node_phase``, ``node_point``, ``node_tau``, ``node_w`` and, after
    :meth:`layout`, the decision-vector indices ``ix`` (n x points), ``iu`` (m x nodes), ``iz``
    (per node) and ``n_w``. ``phases`` give the absolute-break checks (their t0 / tf bounds)."""

    def __init__(self, phases, meshes, n: int, m: int):
        self.phases = tuple(phases)
        self.meshes = tuple(meshes)
        self.n_phases = len(self.phases)
        self.nT = self.n_phases + 1
        self.n, self.m = n, m
        self._setup_segments()
        idx = self.point_index()
        self.node_seg = np.concatenate([[k] * s.N for k, s in enumerate(self.segs)]).astype(int)
        self.node_phase = np.array([self.segs[k].phase for k in self.node_seg], dtype=int)
        self.node_point = np.concatenate([nodes for (_s, nodes, _e, _l) in idx]).astype(int)
        self.node_tau = np.concatenate([s.tau for s in self.segs])
        self.node_w = np.concatenate([s.w for s in self.segs])

    def layout(self, n_z_of_phase) -> None:
        """The decision-vector layout with ``n_z_of_phase[k]`` lifted values per node of phase k."""
        n, m, P, M, nT = self.n, self.m, self.n_points, self.n_lg, self.nT
        self.ix = nT + np.arange(n * P).reshape(P, n).T  # ix[r, j]: X[r, point j]
        self.iu = nT + n * P + np.arange(m * M).reshape(M, m).T
        base = nT + n * P + m * M
        self.n_base = base
        self.iz = []  # per node: indices of its lifted delayed values
        for i in range(M):
            nz = int(n_z_of_phase[self.node_phase[i]])
            self.iz.append(base + np.arange(nz))
            base += nz
        self.n_w = base

    def _setup_segments(self):
        segs = []
        nT = self.nT
        self.phase_segments = []
        for k, (ocp, mesh) in enumerate(zip(self.phases, self.meshes, strict=True)):
            T0 = np.zeros(nT + 1)
            T0[k] = 1.0
            TF = np.zeros(nT + 1)
            TF[k + 1] = 1.0
            if mesh.absolute:
                for bk in mesh.breaks:
                    if not (ocp.t0_bounds[1] < bk < ocp.tf_bounds[0]):
                        raise ValueError(f"Mesh absolute break {bk} must lie strictly inside "
                                         f"(t0 max {ocp.t0_bounds[1]}, tf min "
                                         f"{ocp.tf_bounds[0]})")
                const = []
                for bk in mesh.breaks:
                    c = np.zeros(nT + 1)
                    c[-1] = float(bk)
                    const.append(c)
                edges = [T0, *const, TF]
            else:
                edges = [T0 if f == 0.0 else TF if f == 1.0 else (1.0 - f) * T0 + f * TF
                         for f in mesh.breaks]
            first = len(segs)
            for j, N in enumerate(mesh.nodes):
                tau, w = lg_nodes(N)
                pts = np.concatenate(([-1.0], tau))
                segs.append(Segment(N=N, tau=tau, w=w, D=differentiation_matrix(N),
                                 C=legendre_coefficient_matrix(pts),
                                 Cu=legendre_coefficient_matrix(tau), a=edges[j],
                                 b=edges[j + 1], phase=k))
            self.phase_segments.append(list(range(first, len(segs))))
        self.segs = segs
        self.n_points = 1 + sum(s.N + 1 for s in segs)
        self.n_lg = sum(s.N for s in segs)

    def seg_edges(self, T):
        """(a_k, b_k) of every segment for the phase boundary times T."""
        return [(lin(s.a, T), lin(s.b, T)) for s in self.segs]

    def point_times(self, T):
        """Numeric times of all points (layout above) and of the LG nodes."""
        t_all = [float(T[0])]
        t_lg = []
        for s, (a, b) in zip(self.segs, self.seg_edges(T), strict=True):
            tl = (b - a) / 2 * s.tau + (a + b) / 2
            t_lg.extend(tl)
            t_all.extend(tl)
            t_all.append(b)
        return np.array(t_all), np.array(t_lg)

    def point_index(self):
        """For each segment: indices (in the point layout) of its start, LG nodes and end."""
        out = []
        p = 0
        lg0 = 0
        for s in self.segs:
            start = p
            nodes = list(range(p + 1, p + 1 + s.N))
            end = p + 1 + s.N
            out.append((start, nodes, end, list(range(lg0, lg0 + s.N))))
            p = end
            lg0 += s.N
        return out

    def phase_points(self, k: int):
        """(first point, last point, LG node indices) of phase k."""
        idx = self.point_index()
        ks = self.phase_segments[k]
        lg = [i for j in ks for i in idx[j][3]]
        return idx[ks[0]][0], idx[ks[-1]][2], lg

    def node_time_coef(self, i: int) -> np.ndarray:
        """c of t_i = c[:-1] . T + c[-1]."""
        s = self.segs[self.node_seg[i]]
        tau = self.node_tau[i]
        return (1 - tau) / 2 * s.a + (1 + tau) / 2 * s.b

    def time_bounds(self, bds):
        """(lo, hi) of every boundary time T_k: the intersection of the adjacent phases' t0 / tf
        bounds."""
        out = []
        for k in range(self.nT):
            lo, hi = -math.inf, math.inf
            if k < self.n_phases:
                lo, hi = max(lo, bds[k].t0[0]), min(hi, bds[k].t0[1])
            if k > 0:
                lo, hi = max(lo, bds[k - 1].tf[0]), min(hi, bds[k - 1].tf[1])
            out.append((lo, hi))
        return out

    _time_bounds = time_bounds  # the old private name

    def segment_of(self, s, T) -> np.ndarray:
        """Index of the segment containing each time s (-1 before T_0)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        edges = self.seg_edges(T)
        inner = np.array([b for _a, b in edges[:-1]])
        k = np.searchsorted(inner, s, side="right")
        return np.where(s < T[0], -1, k)
