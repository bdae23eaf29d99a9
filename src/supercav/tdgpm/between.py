"""The kernels of the bounds between the nodes (``bound_points``, ``bound_controls``,
``bound_states``, ``bound_path``; docs/tdgpm.md, "Bounds between the nodes"): the state
polynomial at interior points, the Bernstein coefficients of the control interpolant and of
chosen states' polynomials, the path constraints at interior
points (with the past read straight from the window's polynomials). A mixin of
:class:`~supercav.tdgpm.transcription.Transcription` (it uses the transcription's symbols,
windows and delayed-value polynomials)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from .grid import lin
from .kernels import Block
from .nodes import bernstein_from_nodes, legendre_basis

__all__ = ["BetweenNodes", "check_bound_states"]


def check_bound_states(bound_states, problem) -> tuple:
    """``bound_states`` as a sorted tuple of distinct state indices of ``problem`` (an
    OptimalControlProblem or a MultiPhaseProblem); ValueError naming the allowed range."""
    n = (problem.phases[0] if hasattr(problem, "phases") else problem).n_states
    if bound_states is None:
        return ()
    if isinstance(bound_states, (bool, str)) or not hasattr(bound_states, "__iter__"):
        raise ValueError(f"bound_states must be a sequence of state indices in [0, {n - 1}], "
                         f"got {bound_states!r}")
    out = []
    for i in bound_states:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < n:
            raise ValueError(f"bound_states must be state indices in [0, {n - 1}], got {i!r}")
        out.append(int(i))
    if len(set(out)) != len(out):
        raise ValueError(f"bound_states must be distinct state indices, got {tuple(out)}")
    return tuple(sorted(out))


class BetweenNodes:
    """Kernels and blocks of the bounds between the nodes."""

    def _bound_taus(self, K: int | None = None) -> np.ndarray:
        """tau of the ``bound_points`` (or K) equally spaced interior points of a segment."""
        K = self.bound_points if K is None else K
        return -1.0 + 2.0 * (np.arange(K) + 0.5) / K

    def _bound_kernel(self, N: int) -> ca.Function:
        """v = vec(Xs_seg) (n x (N+1)) -> the state polynomial at ``bound_points`` equally spaced
        interior points of the segment (n per point, scaled): the state bounds hold there too."""
        s = next(sg for sg in self.segs if sg.N == N)
        Xs = ca.SX.sym("Xs", self.n, N + 1)
        d, p = ca.SX.sym("d", 0), ca.SX.sym("p", self.ocp.n_parameters)
        L = legendre_basis(self._bound_taus(), N + 1) @ s.C  # (K, N+1): Lagrange basis there
        return ca.Function(f"k_bound{N}", [ca.vec(Xs), d, p], [ca.vec(ca.mtimes(Xs, ca.DM(L).T))])

    def _control_bound_kernel(self, N: int) -> ca.Function:
        """v = vec(Us_seg) (m x N, the LG controls) -> the N Bernstein coefficients of each
        control's interpolant on the segment (m x N, scaled). A polynomial lies in the convex
        hull of its Bernstein coefficients, so bounding them bounds the interpolant EVERYWHERE
        in the segment, ends included (the LG interpolant extrapolates beyond the outer nodes);
        the map from the N node values to the N coefficients is invertible, so the rows are
        independent (no degenerate active set, unlike sampled points) and replace the node
        bounds of the controls. For a state driven by its rate (x' = u) this bounds the flown
        rate: the derivative of the degree-N state polynomial is the degree-(N-1) interpolant
        of u on the LG nodes."""
        s = next(sg for sg in self.segs if sg.N == N)
        Us = ca.SX.sym("Us", self.m, N)
        d, p = ca.SX.sym("d", 0), ca.SX.sym("p", self.ocp.n_parameters)
        return ca.Function(f"k_ubound{N}", [ca.vec(Us), d, p],
                           [ca.vec(ca.mtimes(Us, ca.DM(bernstein_from_nodes(s.tau)).T))])

    def _state_bound_kernel(self, N: int) -> ca.Function:
        """v = vec(Xs_seg) (the ``bound_states`` rows x (N+1): start and LG nodes) -> the
        interior Bernstein coefficients 1..N-1 of each chosen state's degree-N polynomial on
        the segment ((N-1) per state, scaled). With the bounds of the segment's start and end
        points (coefficients 0 and N: the polynomial's values at tau = -1 and +1, the end point
        equal to it at every feasible point by the quadrature row) the polynomial lies in its
        bounds EVERYWHERE in the segment (convex hull). The map is invertible, so the rows are
        independent, and the LG-node bounds of those states are dropped (implied)."""
        s = next(sg for sg in self.segs if sg.N == N)
        ns = len(self.bound_states)
        Xs = ca.SX.sym("Xs", ns, N + 1)
        d, p = ca.SX.sym("d", 0), ca.SX.sym("p", self.ocp.n_parameters)
        B = bernstein_from_nodes(np.concatenate([[-1.0], s.tau]))[1:N]  # (N-1, N+1)
        return ca.Function(f"k_xbound{N}", [ca.vec(Xs), d, p],
                           [ca.vec(ca.mtimes(Xs, ca.DM(B).T))])

    def _path_bound_kernel(self, N: int, k: int) -> ca.Function:
        """v = [T, vec(Xs_seg) (n x (N+1)), vec(Us_seg) (m x N)], d = [a coef, b coef] -> the
        path constraints of phase k at the ``bound_points`` interior points of the segment
        (the state polynomial, the control interpolant and the time there; q per point), for
        path constraints of (t, x, u) only (those that read the past: :meth:`_path_past_kernel`)."""
        s = next(sg for sg in self.segs if sg.N == N)
        n, m, c = self.n, self.m, self.nT + 1
        Ts = ca.SX.sym("Ts", self.nT)
        T = [Ts[j] * self.st for j in range(self.nT)]
        Xs, Us = ca.SX.sym("Xs", n, N + 1), ca.SX.sym("Us", m, N)
        d, p = ca.SX.sym("d", 2 * c), ca.SX.sym("p", self.ocp.n_parameters)
        a = lin([d[j] for j in range(c)], T)
        b = lin([d[c + j] for j in range(c)], T)
        taus = self._bound_taus(self.path_points)
        Lx = legendre_basis(taus, N + 1) @ s.C
        Lu = legendre_basis(taus, N) @ s.Cu
        z0 = ca.DM.zeros(self.traces[k].n_z)
        g = []
        for j, tau in enumerate(taus):
            xj = ca.mtimes(Xs, ca.DM(Lx[j]))
            uj = ca.mtimes(Us, ca.DM(Lu[j])) if m else ca.SX(0, 1)
            tj = (b - a) / 2 * float(tau) + (a + b) / 2
            g.append(self._node_eval(k, tj, xj, uj, z0, p)[2])
        v = ca.vertcat(Ts, ca.vec(Xs), ca.vec(Us))
        return ca.Function(f"k_gbound{N}_{k}", [v, d, p], [ca.vertcat(*g)])

    def _path_past_kernel(self, k: int, window: tuple[int, ...], hist: bool) -> ca.Function:
        """The path constraints of phase k at ONE point inside a segment (the last of
        ``window``) when they read the past: v = [T, vec(Xs_seg) (n x (N+1)), vec(Us_seg)
        (m x N), the window as in the past kernel], d = [a coef, b coef, tau, the Lagrange basis
        of the state (N+1) and of the control (N) at tau, per window segment a coef, b coef];
        the delayed values come straight from the window's polynomials (not lifted), one pass
        per delayed call when a delayed time reads another delayed value."""
        tr = self.traces[k]
        s = self.segs[window[-1]]
        N, n, m, c = s.N, self.n, self.m, self.nT + 1
        Ts = ca.SX.sym("Ts", self.nT)
        T = [Ts[j] * self.st for j in range(self.nT)]
        Xs, Us = ca.SX.sym("Xs", n, N + 1), ca.SX.sym("Us", m, N)
        o = 2 * c + 1 + (N + 1) + N
        d = ca.SX.sym("d", o + 2 * c * len(window))
        p = ca.SX.sym("p", self.ocp.n_parameters)
        a = lin([d[j] for j in range(c)], T)
        b = lin([d[c + j] for j in range(c)], T)
        t = (b - a) / 2 * d[2 * c] + (a + b) / 2
        x = ca.DM(self.sx) * ca.mtimes(Xs, d[2 * c + 1:2 * c + 2 + N])
        u = ca.DM(self.su) * ca.mtimes(Us, d[2 * c + 2 + N:o]) if m else ca.SX(0, 1)
        vw, polys = self._window(k, window, d, o, T)
        z = ca.SX.zeros(tr.n_z)
        for _ in range(len(tr.lifted) if tr.nested else 1):
            S = tr.node(t, x, u, z, p)[3]
            z = self._delayed(k, polys, S, hist, T, p)
        g = tr.node(t, x, u, z, p)[2]
        name = f"k_gpast{k}_{'h' if hist else ''}{'_'.join(str(self.segs[j].N) for j in window)}"
        return ca.Function(name, [ca.vertcat(Ts, ca.vec(Xs), ca.vec(Us), *vw), d, p], [g])

    def bound_windows(self, windows) -> list:
        """Per segment: the window of its bound points, the segments from the earliest window
        start of its LG nodes and of the previous segment's last node (a bound point before the
        first node reads further back than that node) to its own."""
        out, lg0 = [], 0
        for k, sg in enumerate(self.segs):
            nodes = list(range(max(lg0 - 1, 0), lg0 + sg.N))
            out.append(tuple(range(min(windows[i][0] for i in nodes), k + 1)))
            lg0 += sg.N
        return out

    def _path_past_blocks(self, blocks, windows, row, idx, Tidx) -> int:
        """Blocks of the path constraints that read the past at the bound points (one instance
        per point, grouped by (phase, window shape, history branch)); returns the next row."""
        if windows is None or len(windows) != self.n_lg:
            raise ValueError("build: one window per LG node is required")
        taus = self._bound_taus(self.path_points)
        groups: dict[tuple, list] = {}
        for k, win in enumerate(self.bound_windows(windows)):
            ph = self.segs[k].phase
            if not self.phases[ph].n_path or not self.traces[ph].path_past:
                continue
            key = (ph, tuple(self.segs[j].N for j in win), win[0] == 0)
            groups.setdefault(key, []).append((k, win))
        for (ph, _Ns, hist), items in groups.items():
            tr, q = self.traces[ph], self.phases[ph].n_path
            rows_idx, data = [], []
            for k, win in items:
                sg = self.segs[k]
                start, nodes, _end, lgi = idx[k]
                own = [Tidx, self.ix[:, [start, *nodes]].T.ravel(), self.iu[:, lgi].T.ravel()]
                for j in win:
                    sj, nj, _ej, lj = idx[j]
                    own.append(self.ix[list(tr.rows_x)][:, [sj, *nj]].T.ravel())
                    own.append(self.iu[list(tr.rows_u)][:, lj].T.ravel())
                vrow = np.concatenate([np.asarray(v, dtype=np.int64).ravel() for v in own])
                Lx = legendre_basis(taus, sg.N + 1) @ sg.C
                Lu = legendre_basis(taus, sg.N) @ sg.Cu
                wdat = np.concatenate([np.concatenate([self.segs[j].a, self.segs[j].b])
                                       for j in win])
                rows = []
                for jp, tau in enumerate(taus):
                    rows_idx.append(vrow)
                    data.append(np.concatenate([sg.a, sg.b, [tau], Lx[jp], Lu[jp], wdat]))
                    rows.append(np.arange(row, row + q))
                    row += q
                self.path_bound_rows[k] = np.concatenate(rows)
            win0 = items[0][1]
            fn = self._kernel(("gpast", ph, _Ns, hist),
                              lambda ph=ph, w=win0, h=hist: self._path_past_kernel(ph, w, h))
            blocks.append(Block(fn.name(), fn, np.array(rows_idx), np.array(data)))
        return row
