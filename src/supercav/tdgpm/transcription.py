"""Transcription of an :class:`OptimalControlProblem` into an NLP assembled from kernels.

Gauss pseudospectral method (Benson et al., JGCD 29(6) 2006; paper section 3.2, eq. 15-18) on a
mesh of segments, delays through the ``past(s)`` accessor (docs/tdgpm.md). The NLP is written as a
few small kernels (``supercav.tdgpm.kernels``):

* ``collocation`` one per LG node: the defect sum_k D_ik X_k - h f(t_i, x_i, u_i, z_i, p) (eq. 15)
  and the path constraints;
* ``past``       one per LG node and window of candidate segments: z_i - past(s_i) = 0, every
  delayed value the node's dynamics read (lifted delayed values), taken from the segment that
  contains s (or the history before t0) among the node's *window* of segments;
* ``quadrature`` one per segment: the final-state row (eq. 16), linear in the points;
* ``running`` / ``terminal``  the objective terms; ``time`` keeps tf > t0 when both are free.

Windows: a delayed time s = t - tau(x) is looked up only in the segments of the node's window
(a few consecutive segments ending at the node's own), so a delayed value couples only those
points and the derivatives stay block-sparse however long the mesh is. The window is chosen from
the guess (the segments its delayed times fall in, widened by ``margin`` segments) and checked
after every solve (:meth:`Transcription.windows_hold`); :class:`~supercav.tdgpm.Solver` rebuilds
with wider windows when a delayed time left its window.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .between import BetweenNodes, check_bound_states
from .grid import TIME_GAP, Grid, Segment, lin
from .guess import initial_guess
from .kernels import Assembled, Block, assemble
from .problem import Mesh, MultiPhaseProblem, OptimalControlProblem
from .trace import Trace, as_column, recording_past, trace_of
from .values import TAU_CLAMP, TranscriptionValues

__all__ = ["Transcription", "build_transcription", "as_column", "recording_past", "TIME_GAP",
           "TAU_CLAMP"]

# old private names, kept for code that imported them
_Trace, _trace_of, _Seg, _lin = Trace, trace_of, Segment, lin


class Transcription(Grid, TranscriptionValues, BetweenNodes):
    """The kernels and index layout of one (problem, mesh, scaling) triple.

    Decision vector (scaled: physical = scale * variable)::

        w = [T_0 .. T_P, vec(X) (n x points), vec(U) (m x M), Z (lifted delayed values)]

    with the phase boundary times T (one phase: T = [t0, tf]), the state points (T_0; per segment
    its LG nodes then its end; the end of a phase's last segment is the next phase's start), the
    M LG nodes and, per node, the delayed values its phase's functions read. A fixed time is a
    variable with equal bounds (IPOPT removes it). ``build(windows)`` assembles the NLP Functions
    for given windows.
    """

    def __init__(self, problem, mesh, scaling: dict | None = None, bound_points: int = 0,
                 bound_controls: bool = False, bound_path: bool = False,
                 bound_states=()):
        if isinstance(bound_points, bool) or not isinstance(bound_points, int) or \
                bound_points < 0:
            raise ValueError(f"bound_points must be an integer >= 0, got {bound_points!r}")
        if not isinstance(bound_controls, bool):
            raise ValueError(f"bound_controls must be True or False, got {bound_controls!r}")
        if not isinstance(bound_path, bool) and not (
                isinstance(bound_path, int) and bound_path >= 1):
            raise ValueError(f"bound_path must be True, False or an integer >= 1 (points per "
                             f"segment), got {bound_path!r}")
        self.bound_points = bound_points
        self.bound_controls = bound_controls
        self.bound_states = check_bound_states(bound_states, problem)
        # the path constraints at path_points interior points per segment: True = the
        # bound_points, an integer = that many (fewer for costly path constraints)
        self.path_points = (bound_points if bound_path is True else
                            0 if bound_path is False else int(bound_path))
        self.bound_path = self.path_points > 0
        if isinstance(problem, MultiPhaseProblem):
            phases = problem.phases
            meshes = tuple(mesh) if isinstance(mesh, (list, tuple)) else None
            if meshes is None or len(meshes) != len(phases):
                raise ValueError(f"mesh must be a list of {len(phases)} meshes, one per phase")
        elif isinstance(problem, OptimalControlProblem):
            phases, meshes = (problem,), (mesh,)
        else:
            raise ValueError("problem must be an OptimalControlProblem or a MultiPhaseProblem")
        self.problem = problem
        self.ocp = phases[0]
        meshes = tuple(Mesh.coerce(mq) for mq in meshes)
        Grid.__init__(self, phases, meshes, self.ocp.n_states, self.ocp.n_controls)
        self.mesh = self.meshes[0] if len(self.meshes) == 1 else self.meshes
        scaling = dict(scaling or {})
        unknown = set(scaling) - {"state", "control", "time", "objective"}
        if unknown:
            raise ValueError(f"scaling: unknown keys {sorted(unknown)}; allowed state, control, "
                             f"time, objective")
        self._setup_scales(scaling)
        self.traces = tuple(trace_of(q) for q in phases)
        self.trace = self.traces[0]
        self.n_past_calls = sum(t.n_calls for t in self.traces)
        self.has_delays = any(t.n_z for t in self.traces)
        self.layout([t.n_z for t in self.traces])
        self.zscales = []  # per phase: the scales of a node's lifted delayed values
        for tr in self.traces:
            zs = []
            for ctl, rows in tr.lifted:
                zs += [float((self.su if ctl else self.sx)[r]) for r in rows]
            self.zscales.append(np.array(zs, dtype=float))
        self.zscale = self.zscales[0]
        self._kernel_cache: dict = {}
        self.jit = False  # compiled kernels (kernels.assemble); set by the Solver
        self.windows: tuple | None = None
        self.nlp: Assembled | None = None

    # ----------------------------------------------------------------------------------- scales
    def _setup_scales(self, scaling):
        ph, n, m = self.phases, self.n, self.m

        def mag(vals):
            vals = [abs(v) for v in vals if math.isfinite(v) and v != 0.0]
            return max(vals) if vals else None

        if "state" in scaling:
            sx = np.atleast_1d(np.asarray(scaling["state"], dtype=float)).ravel()
        elif self.ocp.state_scale is not None:
            sx = np.asarray(self.ocp.state_scale, dtype=float)
        else:
            sx = np.ones(n)
            for i in range(n):
                s = mag([v for q in ph for v in list(q.x0_bounds[i]) + list(q.xf_bounds[i])])
                if s is None:
                    s = mag([v for q in ph for v in q.x_bounds[i]])
                sx[i] = 1.0 if s is None else s
        if "control" in scaling:
            su = np.atleast_1d(np.asarray(scaling["control"], dtype=float)).ravel()
        elif self.ocp.control_scale is not None:
            su = np.asarray(self.ocp.control_scale, dtype=float)
        else:
            su = np.ones(m)
            for j in range(m):
                s = mag([v for q in ph for v in q.u_bounds[j]])
                su[j] = 1.0 if s is None else s
        for name, arr, k in (("state", sx, n), ("control", su, m)):
            if arr.size != k or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ValueError(f"scaling['{name}'] must be {k} finite values > 0")
        st = scaling.get("time", mag([v for q in ph for v in list(q.tf_bounds)
                                      + list(q.t0_bounds)]) or 1.0)
        sj = scaling.get("objective", 1.0)
        for name, v in (("time", st), ("objective", sj)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"scaling['{name}'] must be a finite number > 0, got {v!r}")
        self.sx, self.su, self.st, self.sj = sx, su, float(st), float(sj)

    # ---------------------------------------------------------------------------------- kernels
    def _syms(self, k: int):
        """Scaled symbols of a node of phase k: T, xs, us, zs and the physical T."""
        Ts = ca.SX.sym("Ts", self.nT)
        xs, us = ca.SX.sym("xs", self.n), ca.SX.sym("us", self.m)
        zs = ca.SX.sym("zs", self.traces[k].n_z)
        return Ts, xs, us, zs, [Ts[j] * self.st for j in range(self.nT)]

    def _node_eval(self, k, t, xs, us, zs, p):
        return self.traces[k].node(t, ca.DM(self.sx) * xs, ca.DM(self.su) * us,
                                   ca.DM(self.zscales[k]) * zs, p)

    def _collocation_kernel(self, N: int, k: int) -> ca.Function:
        """v = [T, xs, us, zs, vec(Xs_seg) (n x (N+1): start and LG nodes)],
        d = [t coef, a coef, b coef, row i of D (N+1)] -> [defect (eq. 15) scaled by the state
        scale, path constraints] of a node of phase k."""
        n, q, c = self.n, self.phases[k].n_path, self.nT + 1
        Ts, xs, us, zs, T = self._syms(k)
        Xs = ca.SX.sym("Xs", n, N + 1)
        d, p = ca.SX.sym("d", 3 * c + N + 1), ca.SX.sym("p", self.ocp.n_parameters)
        t = lin([d[j] for j in range(c)], T)
        a = lin([d[c + j] for j in range(c)], T)
        b = lin([d[2 * c + j] for j in range(c)], T)
        f, _L, g, _S = self._node_eval(k, t, xs, us, zs, p)
        defect = ca.mtimes(Xs, d[3 * c:]) - (b - a) / 2 * f / ca.DM(self.sx)
        out = ca.vertcat(defect, g) if q else defect
        v = ca.vertcat(Ts, xs, us, zs, ca.vec(Xs))
        return ca.Function(f"k_collocation{N}_{k}", [v, d, p], [out])

    def _collocation_hess_kernel(self, k: int) -> ca.Function:
        """The nonlinear part of the collocation kernel of phase k (its Hessian is the
        kernel's): v = [T, xs, us, zs], d = [t coef, a coef, b coef] -> [-h f / state scale,
        path constraints]; it does not depend on the segment's degree N."""
        q, c = self.phases[k].n_path, self.nT + 1
        Ts, xs, us, zs, T = self._syms(k)
        d, p = ca.SX.sym("d", 3 * c), ca.SX.sym("p", self.ocp.n_parameters)
        t = lin([d[j] for j in range(c)], T)
        a = lin([d[c + j] for j in range(c)], T)
        b = lin([d[2 * c + j] for j in range(c)], T)
        f, _L, g, _S = self._node_eval(k, t, xs, us, zs, p)
        rhs = -((b - a) / 2 * f / ca.DM(self.sx))
        out = ca.vertcat(rhs, g) if q else rhs
        return ca.Function(f"k_collocation_nl{k}", [ca.vertcat(Ts, xs, us, zs), d, p], [out])

    def _running_kernel(self, k: int) -> ca.Function:
        """v = [T, xs, us, zs], d = [t coef, a coef, b coef, w_i] -> h w_i L / objective scale."""
        c = self.nT + 1
        Ts, xs, us, zs, T = self._syms(k)
        d, p = ca.SX.sym("d", 3 * c + 1), ca.SX.sym("p", self.ocp.n_parameters)
        t = lin([d[j] for j in range(c)], T)
        a = lin([d[c + j] for j in range(c)], T)
        b = lin([d[2 * c + j] for j in range(c)], T)
        _f, L, _g, _S = self._node_eval(k, t, xs, us, zs, p)
        v = ca.vertcat(Ts, xs, us, zs)
        return ca.Function(f"k_running{k}", [v, d, p], [(b - a) / 2 * d[3 * c] * L / self.sj])

    def _quadrature_kernel(self, N: int) -> ca.Function:
        """v = vec(Xs_seg) (n x (N+2): start, LG nodes, end) -> X_f - X_0 - X D^T w (eq. 16
        minus sum_k w_k eq. 15_k: the same feasible set, linear), scaled by the state scale."""
        n = self.n
        s = next(sg for sg in self.segs if sg.N == N)
        Xs = ca.SX.sym("Xs", n, N + 2)
        d, p = ca.SX.sym("d", 0), ca.SX.sym("p", self.ocp.n_parameters)
        quad = Xs[:, N + 1] - Xs[:, 0] - ca.mtimes(Xs[:, :N + 1], ca.DM(s.D.T @ s.w))
        return ca.Function(f"k_quadrature{N}", [ca.vec(Xs), d, p], [quad])

    def _window(self, k: int, window: tuple[int, ...], d, o: int, T):
        """Symbols of the window segments' state points (the rows phase k reads) and LG controls
        (``vin``) and their polynomials, the segment edges from ``d[o:]`` (a coef, b coef per
        segment)."""
        tr = self.traces[k]
        rx, ru = tr.rows_x, tr.rows_u
        c = self.nT + 1
        vin, polys = [], []
        for j, sk in enumerate(window):
            s = self.segs[sk]
            Xp = ca.SX.sym(f"X{j}", len(rx), s.N + 1)
            Up = ca.SX.sym(f"U{j}", len(ru), s.N)
            vin += [ca.vec(Xp), ca.vec(Up)]
            oj = o + 2 * c * j
            a = lin([d[oj + i] for i in range(c)], T)
            b = lin([d[oj + c + i] for i in range(c)], T)
            Xphys = ca.DM(self.sx[list(rx)]) * Xp if rx else None
            Uphys = ca.DM(self.su[list(ru)]) * Up if ru else None
            polys.append((a, b, s, Xphys, Uphys, Xp, Up))
        return vin, polys

    def _delayed(self, k: int, polys, S, hist: bool, T, p) -> ca.SX:
        """The lifted delayed values (physical, in the trace's order) of phase k at the delayed
        times S: the polynomial of the window segment containing each s, the first phase's
        history before T_0 (``hist``: the window starts at the first segment)."""
        tr = self.traces[k]
        h0 = self.traces[0]  # the history before T_0 is the first phase's
        rx, ru = tr.rows_x, tr.rows_u

        def seg_value(j, sv, ctl):
            # Lagrange basis values l(tau) = C^T P(tau) (Legendre recurrence, then the constant
            # coefficient matrix), shared by every row: value = X l(tau)
            a, b, s, Xphys, Uphys, _X, _U = polys[j]
            tau = ca.fmin(ca.fmax((2 * sv - (a + b)) / (b - a), -TAU_CLAMP), TAU_CLAMP)
            C = s.Cu if ctl else s.C
            Pl = [1.0, tau]
            for q in range(1, C.shape[0] - 1):
                Pl.append(((2 * q + 1) * tau * Pl[q] - q * Pl[q - 1]) / (q + 1))
            Pl = ca.vertcat(*[ca.SX(v) for v in Pl[:C.shape[0]]])
            basis = ca.mtimes(ca.DM(C).T, Pl)
            return ca.mtimes(Uphys if ctl else Xphys, basis)

        def history(sv, ctl):
            fn = h0.hist_u if ctl else h0.hist_x
            rows = ru if ctl else rx
            if fn is not None:
                return fn(sv, p)[list(rows)]
            # default history: the initial state / the first LG control (window starts at seg 0)
            _a, _b, _s, _Xphys, _Uphys, X0, U0 = polys[0]
            sc = self.su[list(rows)] if ctl else self.sx[list(rows)]
            return ca.DM(sc) * (U0[:, 0] if ctl else X0[:, 0])

        out = []
        for q, (ctl, rows) in enumerate(tr.lifted):
            sv = S[q]
            res = seg_value(len(polys) - 1, sv, ctl)
            for j in range(len(polys) - 2, -1, -1):
                res = ca.if_else(sv < polys[j][1], seg_value(j, sv, ctl), res)
            if hist:
                res = ca.if_else(sv < T[0], history(sv, ctl), res)
            pos = [(ru if ctl else rx).index(r) for r in rows]
            out.append(res[pos])
        return ca.vertcat(*out)

    def _past_kernel(self, k: int, window: tuple[int, ...], hist: bool) -> ca.Function:
        """z rows of a node of phase k: v = [T, xs, us, zs, per window segment its state points
        (the rows phase k reads) and LG controls], d = [t coef, per segment a coef, b coef]."""
        c = self.nT + 1
        Ts, xs, us, zs, T = self._syms(k)
        p = ca.SX.sym("p", self.ocp.n_parameters)
        d = ca.SX.sym("d", c + 2 * c * len(window))
        t = lin([d[j] for j in range(c)], T)
        vw, polys = self._window(k, window, d, c, T)
        _f, _L, _g, S = self._node_eval(k, t, xs, us, zs, p)
        z_row = zs - self._delayed(k, polys, S, hist, T, p) / ca.DM(self.zscales[k])
        segs = [self.segs[j] for j in window]
        name = f"k_past{k}_{'h' if hist else ''}{'_'.join(str(s.N) for s in segs)}"
        return ca.Function(name, [ca.vertcat(Ts, xs, us, zs, *vw), d, p], [z_row])

    def _terminal_kernel(self, k: int) -> ca.Function:
        """v = [T_k, T_{k+1}, x at the phase start, x at its end] -> terminal cost of phase k."""
        n = self.n
        t0s, tfs = ca.SX.sym("t0s"), ca.SX.sym("tfs")
        x0, xf = ca.SX.sym("x0", n), ca.SX.sym("xf", n)
        d, p = ca.SX.sym("d", 0), ca.SX.sym("p", self.ocp.n_parameters)
        val = self.traces[k].terminal(t0s * self.st, ca.DM(self.sx) * x0, tfs * self.st,
                                      ca.DM(self.sx) * xf, p) / self.sj
        return ca.Function(f"k_terminal{k}", [ca.vertcat(t0s, tfs, x0, xf), d, p], [val])

    def _time_kernel(self) -> ca.Function:
        v, d, p = ca.SX.sym("v", 2), ca.SX.sym("d", 0), ca.SX.sym("p", self.ocp.n_parameters)
        return ca.Function("k_time", [v, d, p], [v[1] - v[0]])

    def _kernel(self, key, make):
        if key not in self._kernel_cache:
            self._kernel_cache[key] = make()
        return self._kernel_cache[key]

    # ------------------------------------------------------------------------------------ build
    def _time_rows(self):
        """Phases whose duration needs a row T_{k+1} - T_k >= gap (free ends that may cross)."""
        tb = self.time_bounds([q.bounds_at() for q in self.phases])
        return [k for k in range(self.n_phases)
                if ((tb[k][0] < tb[k][1] or tb[k + 1][0] < tb[k + 1][1])
                    and tb[k + 1][0] <= tb[k][1]) or self.phases[k].duration_bounds is not None]

    def build(self, windows) -> Assembled:
        """Assemble the NLP for ``windows`` (per LG node, a tuple of segment indices ending at its
        own segment; ignored when the problem has no delayed values)."""
        n, nT = self.n, self.nT
        M = self.n_lg
        Tidx = list(range(nT))
        blocks: list[Block] = []
        idx = self.point_index()
        # quadrature rows, one per segment, grouped by N
        groups_n: dict[int, list[int]] = {}
        for k, sg in enumerate(self.segs):
            groups_n.setdefault(sg.N, []).append(k)
        self.quad_rows = [None] * len(self.segs)
        row = 0
        for N, ks in groups_n.items():
            rows_idx = []
            for k in ks:
                start, nodes, end, _lgi = idx[k]
                rows_idx.append(self.ix[:, [start, *nodes, end]].T.ravel())
                self.quad_rows[k] = np.arange(row, row + n)
                row += n
            blocks.append(Block(f"quadrature{N}",
                                self._kernel(("quad", N), lambda N=N: self._quadrature_kernel(N)),
                                np.array(rows_idx), np.zeros((len(ks), 0))))
        tcoef = np.array([self.node_time_coef(i) for i in range(M)]).reshape(M, nT + 1)
        # collocation rows, one per LG node, grouped by (N, phase)
        self.node_row = np.zeros(M, dtype=np.int64)
        self.defect_rows = [None] * len(self.segs)
        groups_c: dict[tuple, list[int]] = {}
        for k, sg in enumerate(self.segs):
            groups_c.setdefault((sg.N, sg.phase), []).append(k)
        for (N, ph), ks in groups_c.items():
            q = self.phases[ph].n_path
            rows_idx, data = [], []
            for k in ks:
                sg = self.segs[k]
                start, nodes, _end, lgi = idx[k]
                pts = self.ix[:, [start, *nodes]].T.ravel()
                drows = []
                for j, i in enumerate(lgi):
                    rows_idx.append(np.concatenate([Tidx, self.ix[:, self.node_point[i]],
                                                    self.iu[:, i], self.iz[i], pts]))
                    data.append(np.concatenate([tcoef[i], sg.a, sg.b, sg.D[j]]))
                    self.node_row[i] = row
                    drows.append(np.arange(row, row + n))
                    row += n + q
                self.defect_rows[k] = np.array(drows)
            n_loc = nT + n + self.m + self.traces[ph].n_z  # [T, x_i, u_i, z_i] lead v
            hpart = (self._kernel(("col_nl", ph),
                                  lambda ph=ph: self._collocation_hess_kernel(ph)),
                     np.arange(n_loc), np.arange(3 * (nT + 1)))
            blocks.append(Block(f"collocation{N}_{ph}",
                                self._kernel(("col", N, ph),
                                             lambda N=N, ph=ph: self._collocation_kernel(N, ph)),
                                np.array(rows_idx).astype(np.int64), np.array(data),
                                hess_part=hpart))
        # state bounds between the nodes (bound_points per segment), grouped by N
        self.bound_rows = {}
        if self.bound_points:
            for N, ks in groups_n.items():
                rows_idx = []
                for k in ks:
                    start, nodes, _end, _lgi = idx[k]
                    rows_idx.append(self.ix[:, [start, *nodes]].T.ravel())
                    self.bound_rows[k] = row
                    row += n * self.bound_points
                blocks.append(Block(f"bound{N}",
                                    self._kernel(("bound", N), lambda N=N: self._bound_kernel(N)),
                                    np.array(rows_idx), np.zeros((len(ks), 0))))
        # path constraints between the nodes (bound_points per segment), grouped by (N, phase);
        # path constraints that read the past: one instance per point, grouped by window shape
        self.path_bound_rows = {}
        if self.bound_path:
            K = self.path_points
            for (N, ph), ks in groups_c.items():
                q = self.phases[ph].n_path
                if not q or self.traces[ph].path_past:
                    continue
                rows_idx, data = [], []
                for k in ks:
                    start, nodes, _end, lgi = idx[k]
                    rows_idx.append(np.concatenate([Tidx, self.ix[:, [start, *nodes]].T.ravel(),
                                                    self.iu[:, lgi].T.ravel()]))
                    data.append(np.concatenate([self.segs[k].a, self.segs[k].b]))
                    self.path_bound_rows[k] = np.arange(row, row + q * K)
                    row += q * K
                blocks.append(Block(f"gbound{N}_{ph}",
                                    self._kernel(("gbound", N, ph),
                                                 lambda N=N, ph=ph: self._path_bound_kernel(N, ph)),
                                    np.array(rows_idx).astype(np.int64), np.array(data)))
            if any(tr.path_past for tr in self.traces):  # one trace per phase
                row = self._path_past_blocks(blocks, windows, row, idx, Tidx)
        # control bounds on the interpolant's Bernstein coefficients, grouped by N
        self.control_bound_rows = {}
        if self.bound_controls and self.m:
            for N, ks in groups_n.items():
                rows_idx = []
                for k in ks:
                    rows_idx.append(self.iu[:, idx[k][3]].T.ravel())
                    self.control_bound_rows[k] = row
                    row += self.m * N
                blocks.append(Block(f"ubound{N}",
                                    self._kernel(("ubound", N),
                                                 lambda N=N: self._control_bound_kernel(N)),
                                    np.array(rows_idx), np.zeros((len(ks), 0))))
        # state bounds on the state polynomial's interior Bernstein coefficients, grouped by N
        self.state_bound_rows = {}
        if self.bound_states:
            ns = len(self.bound_states)
            rx = np.array(self.bound_states, dtype=np.int64)
            for N, ks in groups_n.items():
                if N < 2:  # degree 1: the polynomial is between its end points' bounds
                    continue
                rows_idx = []
                for k in ks:
                    start, nodes, _end, _lgi = idx[k]
                    rows_idx.append(self.ix[rx][:, [start, *nodes]].T.ravel())
                    self.state_bound_rows[k] = row
                    row += ns * (N - 1)
                blocks.append(Block(f"xbound{N}",
                                    self._kernel(("xbound", N),
                                                 lambda N=N: self._state_bound_kernel(N)),
                                    np.array(rows_idx), np.zeros((len(ks), 0))))
        # past rows: nodes grouped by (phase, window shape, history branch)
        self.past_rows = np.full(M, -1, dtype=np.int64)
        if self.has_delays:
            if windows is None or len(windows) != M:
                raise ValueError("build: one window per LG node is required")
            groups: dict[tuple, list[int]] = {}
            for i, win in enumerate(windows):
                if not self.traces[self.node_phase[i]].n_z:
                    continue
                key = (int(self.node_phase[i]), tuple(self.segs[k].N for k in win), win[0] == 0)
                groups.setdefault(key, []).append(i)
            for (ph, Ns, hist), nodes_i in groups.items():
                tr = self.traces[ph]
                rows_idx, data = [], []
                for i in nodes_i:
                    win = windows[i]
                    parts = [Tidx, self.ix[:, self.node_point[i]], self.iu[:, i], self.iz[i]]
                    dat = list(tcoef[i])
                    for k in win:
                        start, nodes, _end, lgi = idx[k]
                        parts.append(self.ix[list(tr.rows_x)][:, [start, *nodes]].T.ravel())
                        parts.append(self.iu[list(tr.rows_u)][:, lgi].T.ravel())
                        dat += list(self.segs[k].a) + list(self.segs[k].b)
                    rows_idx.append(np.concatenate([np.asarray(q, dtype=np.int64).ravel()
                                                    for q in parts]))
                    data.append(dat)
                    self.past_rows[i] = row
                    row += tr.n_z
                win0 = windows[nodes_i[0]]
                fn = self._kernel(("past", ph, Ns, hist),
                                  lambda ph=ph, w=win0, h=hist: self._past_kernel(ph, w, h))
                blocks.append(Block(fn.name(), fn, np.array(rows_idx), np.array(data)))
        self.time_rows = {}
        trows = self._time_rows()
        if trows:
            for k in trows:
                self.time_rows[k] = row
                row += 1
            blocks.append(Block("time", self._kernel("time", self._time_kernel),
                                np.array([[k, k + 1] for k in trows]), np.zeros((len(trows), 0))))
        # objective
        for ph, ocp in enumerate(self.phases):
            nodes_p = np.flatnonzero(self.node_phase == ph)
            if ocp.running_cost is not None and nodes_p.size:
                d = np.column_stack([tcoef[nodes_p],
                                     np.array([self.segs[k].a for k in self.node_seg[nodes_p]]),
                                     np.array([self.segs[k].b for k in self.node_seg[nodes_p]]),
                                     self.node_w[nodes_p]])
                ridx = np.array([np.concatenate([Tidx, self.ix[:, self.node_point[i]],
                                                 self.iu[:, i], self.iz[i]]) for i in nodes_p],
                                dtype=np.int64)
                blocks.append(Block(f"running{ph}",
                                    self._kernel(("run", ph),
                                                 lambda ph=ph: self._running_kernel(ph)),
                                    ridx, d, objective=True))
            if self.traces[ph].terminal is not None:
                first, last, _lg = self.phase_points(ph)
                tidx = np.concatenate([[ph, ph + 1], self.ix[:, first], self.ix[:, last]])
                blocks.append(Block(f"terminal{ph}",
                                    self._kernel(("term", ph),
                                                 lambda ph=ph: self._terminal_kernel(ph)),
                                    tidx[None, :], np.zeros((1, 0)), objective=True))
        if not any(b.objective for b in blocks):
            blocks.append(Block("zero", ca.Function("k_zero", [ca.SX.sym("v", 1),
                                                               ca.SX.sym("d", 0),
                                                               ca.SX.sym("p",
                                                                         self.ocp.n_parameters)],
                                                    [ca.SX(0)]),
                                np.array([[0]]), np.zeros((1, 0)), objective=True))
        order = [b for b in blocks if not b.objective] + [b for b in blocks if b.objective]
        self.blocks = tuple(order)  # kept: the sensitivities re-assemble them as SX when jit
        self.nlp = assemble(order, self.n_w, self.ocp.n_parameters, jit=self.jit)
        if self.nlp.n_g != row:
            raise RuntimeError("transcription: constraint layout mismatch")
        self.n_g = row
        self.windows = None if windows is None else tuple(tuple(w) for w in windows)
        return self.nlp

def build_transcription(problem, mesh, scaling=None, windows=None,
                        guess=None) -> Transcription:
    """The transcription of ``problem`` on ``mesh`` (one mesh per phase for a multi-phase
    problem), assembled for ``windows`` (None: from the default guess, or from ``guess``)."""
    tr = Transcription(problem, mesh, scaling)
    if windows is None and tr.has_delays:
        T, X, U = initial_guess(tr, guess)
        p = tr._p(None)
        Z = tr.lifted_values(T, X, U, p)
        windows = tr.windows_for(T, X, U, Z, p)
    tr.build(windows)
    return tr
