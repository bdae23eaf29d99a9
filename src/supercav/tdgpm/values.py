"""The numeric side of a transcription: bounds at a parameter vector, the lifted delayed values
and windows of a guess, packing and unpacking the decision vector. A mixin of
:class:`~supercav.tdgpm.transcription.Transcription` (it reads the grid's index data, the
scales and the traces)."""

from __future__ import annotations

import numpy as np

from .grid import TIME_GAP
from .nodes import legendre_basis
from .problem import ParameterValues

__all__ = ["TranscriptionValues", "TAU_CLAMP"]

TAU_CLAMP = 1.5  # |tau| clamp of a candidate segment's polynomial in past(); dimensionless, ours


class TranscriptionValues:
    """Numeric bounds, lifted values, windows and (un)packing of a transcription."""

    # --------------------------------------------------------------------------- bounds, p
    def phase_bounds(self, pvec) -> list:
        pv = ParameterValues(self.ocp.param_names, list(pvec))
        return [q._bounds_for(pv) for q in self.phases]

    def bounds(self, pvec: np.ndarray):
        """(lbw, ubw, lbg, ubg, per-phase Bounds) at the parameter vector (scaled)."""
        n, m = self.n, self.m
        bds = self.phase_bounds(pvec)
        Pn = self.n_points
        lbw = np.full(self.n_w, -np.inf)
        ubw = np.full(self.n_w, np.inf)
        for k, (lo, hi) in enumerate(self.time_bounds(bds)):
            if lo > hi:
                raise ValueError(f"phase boundary time T_{k}: bounds [{lo:g}, {hi:g}] are empty")
            lbw[k], ubw[k] = lo / self.st, hi / self.st
        xlo = np.full((n, Pn), -np.inf)
        xhi = np.full((n, Pn), np.inf)
        for k, bd in enumerate(bds):
            first, last, lg = self.phase_points(k)
            xb = np.array(bd.x, dtype=float).reshape(n, 2)
            xlo[:, first:last + 1] = np.maximum(xlo[:, first:last + 1], xb[:, :1])
            xhi[:, first:last + 1] = np.minimum(xhi[:, first:last + 1], xb[:, 1:])
            x0b = np.array(bd.x0, dtype=float).reshape(n, 2)
            xfb = np.array(bd.xf, dtype=float).reshape(n, 2)
            xlo[:, first] = np.maximum(xlo[:, first], x0b[:, 0])
            xhi[:, first] = np.minimum(xhi[:, first], x0b[:, 1])
            xlo[:, last] = np.maximum(xlo[:, last], xfb[:, 0])
            xhi[:, last] = np.minimum(xhi[:, last], xfb[:, 1])
            if m:
                ub = np.array(bd.u, dtype=float).reshape(m, 2)
                lbw[self.iu[:, lg]] = ub[:, :1] / self.su[:, None]
                ubw[self.iu[:, lg]] = ub[:, 1:] / self.su[:, None]
        bad = np.argwhere(xlo > xhi)
        if bad.size:
            r, j = bad[0]
            raise ValueError(f"state {r} at point {j}: the phases' bounds and boundary conditions "
                             f"there do not overlap ([{xlo[r, j]:g}, {xhi[r, j]:g}])")
        lbw[self.ix] = xlo / self.sx[:, None]
        ubw[self.ix] = xhi / self.sx[:, None]
        lbg = np.zeros(self.n_g)
        ubg = np.zeros(self.n_g)
        for i in range(self.n_lg):
            bd = bds[self.node_phase[i]]
            q = len(bd.g)
            if q:
                gb = np.array(bd.g, dtype=float).reshape(q, 2)
                r = self.node_row[i] + n
                lbg[r:r + q] = gb[:, 0]
                ubg[r:r + q] = gb[:, 1]
        for k, r in self.time_rows.items():
            lbg[r] = TIME_GAP
            ubg[r] = np.inf
            db = self.phases[k].duration_bounds
            if db is not None:
                lbg[r] = max(TIME_GAP, db[0] / self.st)
                ubg[r] = db[1] / self.st
        for k, r in self.bound_rows.items():
            xb = np.array(bds[self.segs[k].phase].x, dtype=float).reshape(n, 2)
            K = self.bound_points
            lbg[r:r + n * K] = np.tile(xb[:, 0] / self.sx, K)
            ubg[r:r + n * K] = np.tile(xb[:, 1] / self.sx, K)
        for k, r in self.path_bound_rows.items():  # r: the segment's q x K rows, point-major
            bd = bds[self.segs[k].phase]
            q = len(bd.g)
            gb = np.array(bd.g, dtype=float).reshape(q, 2)
            K = self.path_points
            lbg[r] = np.tile(gb[:, 0], K)
            ubg[r] = np.tile(gb[:, 1], K)
        idx = self.point_index() if self.control_bound_rows else None
        for k, r in self.control_bound_rows.items():
            ub = np.array(bds[self.segs[k].phase].u, dtype=float).reshape(m, 2)
            N = self.segs[k].N
            lbg[r:r + m * N] = np.tile(ub[:, 0] / self.su, N)
            ubg[r:r + m * N] = np.tile(ub[:, 1] / self.su, N)
            # implied by the coefficient rows (the node values are convex combinations of
            # them); kept as node bounds they would make every saturated node degenerate
            lgi = idx[k][3]
            lbw[self.iu[:, lgi]] = -np.inf
            ubw[self.iu[:, lgi]] = np.inf
        if self.bound_states:
            rx = np.array(self.bound_states, dtype=np.int64)
            ns = rx.size
            idx = self.point_index()
            for k, sg in enumerate(self.segs):
                xb = np.array(bds[sg.phase].x, dtype=float).reshape(n, 2)[rx]
                r = self.state_bound_rows.get(k)
                if r is not None:  # coefficient-major: state rows inner
                    K = sg.N - 1
                    lbg[r:r + ns * K] = np.tile(xb[:, 0] / self.sx[rx], K)
                    ubg[r:r + ns * K] = np.tile(xb[:, 1] / self.sx[rx], K)
                # the LG-node values are convex combinations of the coefficients (and of the
                # end points' values): implied, dropped to keep the active set regular
                nodes = idx[k][1]
                lbw[self.ix[np.ix_(rx, nodes)]] = -np.inf
                ubw[self.ix[np.ix_(rx, nodes)]] = np.inf
        return lbw, ubw, lbg, ubg, bds

    # ---------------------------------------------------------------------------- numerics
    def _poly_eval(self, T, X, U, s, ctl, pvec):
        """Numeric past(s) of the physical guess (T, X, U): the segment polynomial of the
        segment containing s, the first phase's history before T_0 (one value per s)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        k_of = self.segment_of(s, T)
        rows = self.m if ctl else self.n
        out = np.zeros((s.size, rows))
        edges = self.seg_edges(T)
        idx = self.point_index()
        for k in np.unique(k_of):
            sel = k_of == k
            if k < 0:
                fn = self.trace.hist_u if ctl else self.trace.hist_x
                if fn is None:
                    out[sel] = (U[:, 0] if ctl else X[:, 0])
                else:
                    vals = fn.map(int(sel.sum()))(s[sel][None, :], pvec)
                    out[sel] = np.asarray(vals).T
                continue
            sg = self.segs[k]
            a, b = edges[k]
            start, nodes, _e, lgi = idx[k]
            tau = (2 * s[sel] - (a + b)) / (b - a)
            if ctl:
                coef = sg.Cu @ U[:, lgi].T
            else:
                coef = sg.C @ X[:, [start, *nodes]].T
            out[sel] = legendre_basis(np.clip(tau, -TAU_CLAMP, TAU_CLAMP), coef.shape[0]) @ coef
        return out

    def _node_values(self, T, X, U, Z, pvec):
        """Per phase: (node indices, f, L, g, S) of the phase's node function at the guess."""
        _tp, t_lg = self.point_times(T)
        out = []
        for ph, tr in enumerate(self.traces):
            nodes = np.flatnonzero(self.node_phase == ph)
            if not nodes.size:
                continue
            node = tr.node.map(nodes.size)
            Xn = X[:, self.node_point[nodes]]
            Un = U[:, nodes] if self.m else np.zeros((0, nodes.size))
            Zn = (np.column_stack([Z[i] for i in nodes]) if tr.n_z
                  else np.zeros((0, nodes.size)))
            f, L, g, S = node(t_lg[None, nodes], Xn, Un, Zn, pvec)
            out.append((nodes, np.asarray(f).reshape(self.n, -1), np.asarray(L).reshape(1, -1),
                        np.asarray(g).reshape(-1, nodes.size),
                        np.asarray(S).reshape(-1, nodes.size)))
        return out

    def delayed_times(self, T, X, U, Z, pvec) -> list:
        """Per LG node: the delayed times it asks for (an array, empty without delays)."""
        S = [np.zeros(0)] * self.n_lg
        for nodes, _f, _L, _g, Sp in self._node_values(T, X, U, Z, pvec):
            for j, i in enumerate(nodes):
                S[i] = Sp[:, j]
        return S

    def lifted_values(self, T, X, U, pvec, check: bool = True):
        """Z (per node, its lifted delayed values) consistent with the physical guess; with
        ``check`` every delayed time is checked to be in the past and every value finite."""
        M = self.n_lg
        _tp, t_lg = self.point_times(T)
        Z = [np.zeros(self.traces[self.node_phase[i]].n_z) for i in range(M)]
        if self.has_delays:
            S = self.delayed_times(T, X, U, Z, pvec)
            tol = 1e-9 * max(1.0, abs(T[-1] - T[0]))
            for i in range(M):
                if check and S[i].size and np.any(S[i] - t_lg[i] > tol):
                    s_bad = float(S[i][np.argmax(S[i] - t_lg[i])])
                    raise ValueError(f"dynamics: past(s) asked for s = {s_bad:.6g} at "
                                     f"t = {t_lg[i]:.6g} (s must not exceed t: the future is "
                                     f"not known)")
            for ph, tr in enumerate(self.traces):
                nodes = np.flatnonzero(self.node_phase == ph)
                if not tr.n_z or not nodes.size:
                    continue
                Sp = np.column_stack([S[i] for i in nodes])
                r = 0
                Zp = np.zeros((tr.n_z, nodes.size))
                for q, (ctl, rows) in enumerate(tr.lifted):
                    vals = self._poly_eval(T, X, U, Sp[q], ctl, pvec)
                    Zp[r:r + len(rows)] = vals[:, list(rows)].T
                    r += len(rows)
                for j, i in enumerate(nodes):
                    Z[i] = Zp[:, j]
            if check and not all(np.all(np.isfinite(z)) for z in Z):
                raise ValueError("history (or the guess) gave a non-finite delayed value at the "
                                 "initial guess")
        if check:
            for nodes, f, L, g, _S in self._node_values(T, X, U, Z, pvec):
                for name, val in (("dynamics", f), ("running_cost", L), ("path_constraints", g)):
                    if not np.all(np.isfinite(val)):
                        j = int(np.argwhere(~np.isfinite(val))[0][1])
                        raise ValueError(f"{name} returned a non-finite value at the initial "
                                         f"guess (t = {t_lg[nodes[j]]:.6g})")
        return Z

    def windows_for(self, T, X, U, Z, pvec, margin: int = 1) -> tuple | None:
        """Per LG node: the segments its delayed times fall in (widened by ``margin`` segments
        towards the past), as a tuple of consecutive indices ending at the node's segment."""
        if not self.has_delays:
            return None
        S = self.delayed_times(T, X, U, Z, pvec)
        out = []
        for i in range(self.n_lg):
            own = int(self.node_seg[i])
            ks = self.segment_of(S[i], T) if S[i].size else np.array([own])
            lo = 0 if np.any(ks < 0) else int(min(ks.min(), own))
            lo = max(0, lo - margin)
            out.append(tuple(range(lo, own + 1)))
        return tuple(out)

    def windows_hold(self, T, X, U, Z, pvec, windows) -> bool:
        """True if every delayed time lies in its node's window (or in the history when the
        window starts at the first segment)."""
        if not self.has_delays or windows is None:
            return True
        S = self.delayed_times(T, X, U, Z, pvec)
        for i, win in enumerate(windows):
            if win[0] == 0 or not S[i].size:
                continue
            if np.any(self.segment_of(S[i], T) < win[0]):
                return False
        return True

    # ---------------------------------------------------------------------------- (un)packing
    def pack(self, T, X: np.ndarray, U: np.ndarray, pvec=None, check: bool = True,
             Z=None) -> np.ndarray:
        """Physical (T, X n x points, U m x M) -> scaled NLP vector (lifted values consistent);
        with ``check``, the delayed times and the problem's values at the guess are checked.
        ``Z``: the lifted values of this (T, X, U) from :meth:`lifted_values` (with its check),
        if already computed."""
        pvec = self._p(pvec)
        T = np.asarray(T, dtype=float).ravel()
        X = np.asarray(X, dtype=float).reshape(self.n, self.n_points)
        U = np.asarray(U, dtype=float).reshape(self.m, self.n_lg)
        if Z is None:
            Z = self.lifted_values(T, X, U, pvec, check=check)
        w = np.zeros(self.n_w)
        w[:self.nT] = T / self.st
        w[self.ix] = X / self.sx[:, None]
        if self.m:
            w[self.iu] = U / self.su[:, None]
        for i in range(self.n_lg):
            if self.iz[i].size:
                w[self.iz[i]] = Z[i] / self.zscales[self.node_phase[i]]
        return w

    def _p(self, pvec):
        if pvec is None:
            return np.asarray(self.ocp.param_defaults, dtype=float)
        return np.asarray(pvec, dtype=float).ravel()

    def unpack(self, wv: np.ndarray):
        """(T, X, U) physical from the NLP vector."""
        wv = np.asarray(wv, dtype=float).ravel()
        T = wv[:self.nT] * self.st
        X = wv[self.ix] * self.sx[:, None]
        U = wv[self.iu] * self.su[:, None] if self.m else np.zeros((0, self.n_lg))
        return T, X, U

    def unpack_z(self, wv: np.ndarray) -> list:
        wv = np.asarray(wv, dtype=float).ravel()
        return [wv[self.iz[i]] * self.zscales[self.node_phase[i]] for i in range(self.n_lg)]
