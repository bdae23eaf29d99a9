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
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .kernels import Assembled, Block, assemble
from .nodes import (
    bernstein_from_nodes,
    differentiation_matrix,
    legendre_basis,
    legendre_coefficient_matrix,
    lg_nodes,
)
from .problem import Mesh, MultiPhaseProblem, OptimalControlProblem, ParameterValues, same_call

__all__ = ["Transcription", "build_transcription", "as_column", "recording_past"]

TAU_CLAMP = 1.5  # |tau| clamp of a candidate segment's polynomial in past(); dimensionless, ours
TIME_GAP = 1e-9  # scaled lower bound of a phase's duration when free; dimensionless, our choice


def as_column(v, n: int, name: str) -> ca.SX:
    """Convert a list / array / CasADi value to an SX column of n entries (ValueError otherwise)."""
    if isinstance(v, (ca.SX, ca.DM, ca.MX)):
        if isinstance(v, ca.MX):
            raise ValueError(f"{name} returned an MX expression; use SX-compatible operations")
        col = ca.SX(v)
        if col.numel() != n:
            raise ValueError(f"{name} must return {n} values, got {col.numel()}")
        return ca.reshape(col, n, 1)
    if isinstance(v, np.ndarray):
        v = v.ravel().tolist()
    elif not isinstance(v, (list, tuple)):
        v = [v]
    if len(v) != n:
        raise ValueError(f"{name} must return {n} values, got {len(v)}")
    if n == 0:
        return ca.SX(0, 1)
    return ca.vertcat(*[ca.SX(e) if not isinstance(e, ca.SX) else e for e in v])


@dataclass
class _Seg:
    N: int
    tau: np.ndarray
    w: np.ndarray
    D: np.ndarray
    C: np.ndarray  # Legendre coefficients of the state on {-1, tau}, (N+1) x (N+1)
    Cu: np.ndarray  # Legendre coefficients of the control on {tau}, N x N
    a: np.ndarray  # start edge = a[:-1] . T + a[-1] (T: the phase boundary times)
    b: np.ndarray  # the same for the end edge
    phase: int = 0


def _lin(c, T):
    """c[:-1] . T + c[-1]: a time linear in the phase boundary times T (floats or symbols)."""
    out = c[-1]
    for j in range(len(c) - 1):
        if not (isinstance(c[j], (float, int)) and c[j] == 0.0):  # numbers: skip zeros
            out = out + c[j] * T[j]
    return out


def recording_past(n: int, m: int):
    """(past, calls): a ``past(s)`` / ``past.control(s)`` accessor for tracing a problem's
    functions on SX symbols. Each call returns a fresh SX symbol (n state or m control entries)
    and appends (s, symbol, is_control) to ``calls``; ValueError for an MX or non-scalar s and for
    ``past.control`` without controls."""
    calls: list[tuple[ca.SX, ca.SX, bool]] = []

    def lookup(sv, control):
        if isinstance(sv, ca.MX):
            raise ValueError("past(s): s must be a float or an SX expression, not MX")
        if control and m == 0:
            raise ValueError("past.control(s) called but n_controls = 0")
        sv = ca.SX(sv)
        if sv.numel() != 1:
            raise ValueError(f"past(s): s must be a scalar, got {sv.numel()} entries")
        z = same_call(calls, sv, bool(control))
        if z is not None:  # the same delayed value asked for again: one symbol
            return z
        z = ca.SX.sym(f"zp{len(calls)}", m if control else n)
        calls.append((sv, z, bool(control)))
        return z

    def past(sv):
        return lookup(sv, False)

    past.control = lambda sv: lookup(sv, True)
    return past, calls


class _Trace:
    """The user's functions traced once on SX symbols: node Function (t, x, u, z, p) ->
    (f, L, path, S), the lifted delayed entries (kind, rows) and the history Functions."""

    def __init__(self, ocp: OptimalControlProblem):
        n, m, q = ocp.n_states, ocp.n_controls, ocp.n_path
        pre = getattr(ocp, "_pretrace", None)
        if pre is not None and _pretrace_usable(pre, m):
            # the problem's own size checks already traced the user's functions: reuse that trace
            tp, xp, up = pre["t"], pre["x"], pre["u"]
            psym = ca.vertcat(*pre["p"]) if pre["p"] else ca.SX.sym("p", 0)
            pmap = ParameterValues(ocp.param_names, list(pre["p"]))
            calls = [(ca.SX(sv), z, ctl) for sv, z, ctl in pre["calls"]]
            f = as_column(pre["dynamics"], n, "dynamics")
            L = (as_column(pre["running_cost"], 1, "running_cost")
                 if ocp.running_cost is not None else ca.SX(0))
            g = (as_column(pre["path_constraints"], q, "path_constraints")
                 if q else ca.SX(0, 1))
        else:
            tp, xp, up = ca.SX.sym("t"), ca.SX.sym("x", n), ca.SX.sym("u", m)
            psym = ca.SX.sym("p", ocp.n_parameters)
            pmap = ParameterValues(ocp.param_names, [psym[k] for k in range(ocp.n_parameters)])
            past, calls = recording_past(n, m)
            f = as_column(ocp.call("dynamics", tp, xp, up, past, p=pmap), n, "dynamics")
            L = (as_column(ocp.call("running_cost", tp, xp, up, p=pmap), 1, "running_cost")
                 if ocp.running_cost is not None else ca.SX(0))
            g = (as_column(ocp.call_path(tp, xp, up, past, p=pmap), q,
                           "path_constraints") if q else ca.SX(0, 1))
        self.n_calls = len(calls)
        # a delayed value is lifted if an output or another delayed time (nested) reads it
        outs = ca.vertcat(f, L, g, *[ca.SX(sv) for sv, _z, _c in calls])
        lifted, zu, s_used = [], [], []
        for sv, z, ctl in calls:
            rows = [r for r in range(z.numel()) if ca.depends_on(outs, z[r])]
            if rows:
                lifted.append((ctl, tuple(rows)))
                zu += [z[r] for r in rows]
                s_used.append(sv)
        self.lifted = tuple(lifted)
        self.n_z = len(zu)
        zvec = ca.SX.sym("z", self.n_z)
        if zu:
            f, L, g, S = ca.substitute([f, L, g, ca.vertcat(*s_used)], [ca.vertcat(*zu)], [zvec])
        else:
            S = ca.SX(0, 1)
        self.node = ca.Function("tdgpm_node", [tp, xp, up, zvec, psym], [f, L, g, S])
        # the path constraints read delayed values (path_constraints(t, x, u, past)); a delayed
        # time that depends on another delayed value (nested delays) needs one pass per call
        self.path_past = bool(self.n_z and ca.depends_on(g, zvec))
        self.nested = bool(self.n_z and ca.depends_on(S, zvec))
        self.rows_x = tuple(sorted({r for c, rows in lifted if not c for r in rows}))
        self.rows_u = tuple(sorted({r for c, rows in lifted if c for r in rows}))
        # history Functions (s, p) -> value; None = the default (the initial state / control)
        sp = ca.SX.sym("s")
        self.hist_x = (ca.Function("tdgpm_hist", [sp, psym],
                                   [as_column(ocp.call("history", sp, p=pmap), n, "history(s)")])
                       if ocp.history is not None else None)
        self.hist_u = (ca.Function("tdgpm_uhist", [sp, psym],
                                   [as_column(ocp.call("control_history", sp, p=pmap), m,
                                              "control_history(s)")])
                       if ocp.control_history is not None else None)
        self.terminal = None
        if ocp.terminal_cost is not None:
            t0, tf = ca.SX.sym("t0"), ca.SX.sym("tf")
            x0, xf = ca.SX.sym("x0", n), ca.SX.sym("xf", n)
            val = as_column(ocp.call("terminal_cost", t0, x0, tf, xf, p=pmap), 1, "terminal_cost")
            self.terminal = ca.Function("tdgpm_terminal", [t0, x0, tf, xf, psym], [val])


def _pretrace_usable(pre: dict, m: int) -> bool:
    """The problem's size-check trace can stand for the transcription's: every past(s) call had
    a scalar SX-compatible s (else the fresh trace raises the proper error)."""
    for sv, _z, ctl in pre["calls"]:
        if isinstance(sv, ca.MX) or (ctl and m == 0):
            return False
        try:
            if ca.SX(sv).numel() != 1:
                return False
        except Exception:
            return False
    return True


def _trace_of(ocp: OptimalControlProblem) -> _Trace:
    """The problem's trace, made once per problem object and kept on it (every Solver of the same
    problem, e.g. the stages of a dive on different meshes, shares it)."""
    tr = getattr(ocp, "_tdgpm_trace", None)
    if tr is None:
        tr = _Trace(ocp)
        object.__setattr__(ocp, "_tdgpm_trace", tr)
    return tr


class Transcription:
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
                 bound_controls: bool = False, bound_path: bool = False):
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
        self.phases = tuple(phases)
        self.ocp = phases[0]
        self.meshes = tuple(Mesh.coerce(mq) for mq in meshes)
        self.mesh = self.meshes[0] if len(self.meshes) == 1 else self.meshes
        self.n_phases = len(phases)
        self.nT = self.n_phases + 1
        n, m = self.ocp.n_states, self.ocp.n_controls
        self.n, self.m = n, m
        scaling = dict(scaling or {})
        unknown = set(scaling) - {"state", "control", "time", "objective"}
        if unknown:
            raise ValueError(f"scaling: unknown keys {sorted(unknown)}; allowed state, control, "
                             f"time, objective")
        self._setup_scales(scaling)
        self._setup_segments()
        self.traces = tuple(_trace_of(q) for q in phases)
        self.trace = self.traces[0]
        self.n_past_calls = sum(t.n_calls for t in self.traces)
        self.has_delays = any(t.n_z for t in self.traces)
        self._layout()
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

    # --------------------------------------------------------------------------------- segments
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
                segs.append(_Seg(N=N, tau=tau, w=w, D=differentiation_matrix(N),
                                 C=legendre_coefficient_matrix(pts),
                                 Cu=legendre_coefficient_matrix(tau), a=edges[j],
                                 b=edges[j + 1], phase=k))
            self.phase_segments.append(list(range(first, len(segs))))
        self.segs = segs
        self.n_points = 1 + sum(s.N + 1 for s in segs)
        self.n_lg = sum(s.N for s in segs)

    def seg_edges(self, T):
        """(a_k, b_k) of every segment for the phase boundary times T."""
        return [(_lin(s.a, T), _lin(s.b, T)) for s in self.segs]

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

    # ----------------------------------------------------------------------------------- layout
    def _layout(self):
        n, m, P, M, nT = self.n, self.m, self.n_points, self.n_lg, self.nT
        self.ix = nT + np.arange(n * P).reshape(P, n).T  # ix[r, j]: X[r, point j]
        self.iu = nT + n * P + np.arange(m * M).reshape(M, m).T
        base = nT + n * P + m * M
        idx = self.point_index()
        self.node_seg = np.concatenate([[k] * s.N for k, s in enumerate(self.segs)]).astype(int)
        self.node_phase = np.array([self.segs[k].phase for k in self.node_seg], dtype=int)
        self.node_point = np.concatenate([nodes for (_s, nodes, _e, _l) in idx]).astype(int)
        self.node_tau = np.concatenate([s.tau for s in self.segs])
        self.node_w = np.concatenate([s.w for s in self.segs])
        self.zscales = []
        for tr in self.traces:
            zs = []
            for ctl, rows in tr.lifted:
                zs += [float((self.su if ctl else self.sx)[r]) for r in rows]
            self.zscales.append(np.array(zs, dtype=float))
        self.iz = []  # per node: indices of its lifted delayed values
        for i in range(M):
            nz = self.traces[self.node_phase[i]].n_z
            self.iz.append(base + np.arange(nz))
            base += nz
        self.n_w = base
        self.n_base = nT + n * P + m * M
        self.zscale = self.zscales[0]

    def _node_time_coef(self, i: int) -> np.ndarray:
        """c of t_i = c[:-1] . T + c[-1]."""
        s = self.segs[self.node_seg[i]]
        tau = self.node_tau[i]
        return (1 - tau) / 2 * s.a + (1 + tau) / 2 * s.b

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
        t = _lin([d[j] for j in range(c)], T)
        a = _lin([d[c + j] for j in range(c)], T)
        b = _lin([d[2 * c + j] for j in range(c)], T)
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
        t = _lin([d[j] for j in range(c)], T)
        a = _lin([d[c + j] for j in range(c)], T)
        b = _lin([d[2 * c + j] for j in range(c)], T)
        f, _L, g, _S = self._node_eval(k, t, xs, us, zs, p)
        rhs = -((b - a) / 2 * f / ca.DM(self.sx))
        out = ca.vertcat(rhs, g) if q else rhs
        return ca.Function(f"k_collocation_nl{k}", [ca.vertcat(Ts, xs, us, zs), d, p], [out])

    def _running_kernel(self, k: int) -> ca.Function:
        """v = [T, xs, us, zs], d = [t coef, a coef, b coef, w_i] -> h w_i L / objective scale."""
        c = self.nT + 1
        Ts, xs, us, zs, T = self._syms(k)
        d, p = ca.SX.sym("d", 3 * c + 1), ca.SX.sym("p", self.ocp.n_parameters)
        t = _lin([d[j] for j in range(c)], T)
        a = _lin([d[c + j] for j in range(c)], T)
        b = _lin([d[2 * c + j] for j in range(c)], T)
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
        a = _lin([d[j] for j in range(c)], T)
        b = _lin([d[c + j] for j in range(c)], T)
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
            a = _lin([d[oj + i] for i in range(c)], T)
            b = _lin([d[oj + c + i] for i in range(c)], T)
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
        t = _lin([d[j] for j in range(c)], T)
        vw, polys = self._window(k, window, d, c, T)
        _f, _L, _g, S = self._node_eval(k, t, xs, us, zs, p)
        z_row = zs - self._delayed(k, polys, S, hist, T, p) / ca.DM(self.zscales[k])
        segs = [self.segs[j] for j in window]
        name = f"k_past{k}_{'h' if hist else ''}{'_'.join(str(s.N) for s in segs)}"
        return ca.Function(name, [ca.vertcat(Ts, xs, us, zs, *vw), d, p], [z_row])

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
        a = _lin([d[j] for j in range(c)], T)
        b = _lin([d[c + j] for j in range(c)], T)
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
    def _time_bounds(self, bds):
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

    def _time_rows(self):
        """Phases whose duration needs a row T_{k+1} - T_k >= gap (free ends that may cross)."""
        tb = self._time_bounds([q.bounds_at() for q in self.phases])
        return [k for k in range(self.n_phases)
                if ((tb[k][0] < tb[k][1] or tb[k + 1][0] < tb[k + 1][1])
                    and tb[k + 1][0] <= tb[k][1]) or self.phases[k].duration_bounds is not None]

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
        tcoef = np.array([self._node_time_coef(i) for i in range(M)]).reshape(M, nT + 1)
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
        self.nlp = assemble(order, self.n_w, self.ocp.n_parameters, jit=self.jit)
        if self.nlp.n_g != row:
            raise RuntimeError("transcription: constraint layout mismatch")
        self.n_g = row
        self.windows = None if windows is None else tuple(tuple(w) for w in windows)
        return self.nlp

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
        for k, (lo, hi) in enumerate(self._time_bounds(bds)):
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

    def segment_of(self, s, T) -> np.ndarray:
        """Index of the segment containing each time s (-1 before T_0)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        edges = self.seg_edges(T)
        inner = np.array([b for _a, b in edges[:-1]])
        k = np.searchsorted(inner, s, side="right")
        return np.where(s < T[0], -1, k)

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


def build_transcription(problem, mesh, scaling=None, windows=None,
                        guess=None) -> Transcription:
    """The transcription of ``problem`` on ``mesh`` (one mesh per phase for a multi-phase
    problem), assembled for ``windows`` (None: from the default guess, or from ``guess``)."""
    from .solve import initial_guess

    tr = Transcription(problem, mesh, scaling)
    if windows is None and tr.has_delays:
        T, X, U = initial_guess(tr, guess)
        p = tr._p(None)
        Z = tr.lifted_values(T, X, U, p)
        windows = tr.windows_for(T, X, U, Z, p)
    tr.build(windows)
    return tr
