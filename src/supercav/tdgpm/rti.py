"""A real-time iteration (RTI) on a :class:`~supercav.tdgpm.Solver`'s NLP: ONE sequential
quadratic programming (SQP) step per call, warm from the previous primal-dual point.

Each call linearises the NLP at the given point (w, lam_g, lam_x) -- the objective gradient c,
the constraints g and their Jacobian A, the exact Hessian H of the Lagrangian f + lam_g^T g --
and solves the QP

    min_d  1/2 d^T H d + c^T d    s.t.  lbg - g <= A d <= ubg - g,   lbw - w <= d <= ubw - w,

takes the full step w + d and the QP's multipliers as the new ones (Diehl, Bock, Schloeder
2005, "A real-time iteration scheme for nonlinear optimization in optimal feedback control";
iterated, this is the full-step exact-Hessian SQP method: locally quadratic convergence where
the active set is settled and second-order sufficiency holds). The QP is solved by a
primal-dual active-set method (Hintermueller, Ito, Kunisch 2003, equivalently a semismooth
Newton method) started from the active set of the given multipliers: per iteration one sparse
KKT system of the free variables and the active rows, factorised by SuperLU
(``scipy.sparse.linalg.splu``), which needs no convexity of H (only of H on the null space of
the active constraints -- the second-order condition at a strict local optimum); a tiny
``hessian_regularisation`` (default 1e-10, scaled units) keeps a flat direction solvable. A
warm start from the previous step's active set settles in one or two QP iterations.

The Gauss pseudospectral NLP's Hessian is indefinite (on the dive's N = 5 NLP the smallest
eigenvalue of H is -3e6, of H on the null space of the equality rows -1.5), so the convex QP
solvers shipped with CasADi (osqp, proxqp, hpipm: convex by design) would need a
convexification that changes the step; measured and compared in benchmarks/README.md
("Real-time iteration").

Public API: :class:`RealTimeIteration` (``Solver.rti`` makes and keeps one); a step returns a
:class:`~supercav.tdgpm.Solution` of the solver (so it warm-starts the next step, a
:meth:`Solver.solve` or :meth:`Solver.with_primal` shift) whose ``stats["rti"]`` holds the
:class:`RTIStats` of the step.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spl

__all__ = ["RealTimeIteration", "RTIStats", "qp_active_set"]

RTI_STEP = "RTI_Step"  # the QP was solved and its step taken
RTI_QP_FAILED = "RTI_QP_Failed"  # the QP's active-set iteration did not settle: point kept
RTI_DEADLINE = "RTI_Deadline"  # the step was predicted not to fit the deadline: not started
RTI_CONVERGED = "RTI_Converged"  # iterate(): the KKT residual met the tolerance
# condensed QPs up to this many variables + rows are solved on dense blocks (LAPACK); ours,
# from the 12-node horizon-sized NLP (138 + 103 after the condensing)
DENSE_MAX = 600


@dataclass(frozen=True)
class RTIStats:
    """What one real-time iteration did (all residuals in the solver's scaled NLP units).

    ``kkt_residual`` = max(``stationarity``, ``infeasibility``) at the point the step was
    linearised at (the INPUT point: the next step reports its output's); ``stationarity`` the
    largest entry of grad f + A^T lam_g + lam_x over the variables that are not fixed by their
    bounds, ``infeasibility`` the largest bound or
    constraint violation; ``step`` the largest entry of the step d; ``qp_iterations`` /
    ``qp_status`` the active-set iterations and "solved" / "max_iter" / "singular";
    ``n_active`` the active constraint rows and variable bounds of the QP's solution;
    ``cpu`` / ``cpu_eval`` / ``cpu_qp`` CPU seconds of the call, of the derivative evaluation
    and of the QP; ``windows_ok`` False when a delayed time of the new point left its window
    (the NLP would need rebuilding: :meth:`Solver.solve` does that, a step does not)."""

    kkt_residual: float
    stationarity: float
    infeasibility: float
    step: float
    qp_iterations: int
    qp_status: str
    n_active: int
    cpu: float
    cpu_eval: float
    cpu_qp: float
    windows_ok: bool

    def as_dict(self) -> dict:
        return asdict(self)


def qp_active_set(H, c, A, lba, uba, lbx, ubx, lam_a=None, lam_x=None, *, max_iter: int = 60,
                  hessian_regularisation: float = 1e-10, dual_regularisation: float = 1e-12,
                  refinement: int = 2, ordering: str = "COLAMD",
                  pivot_threshold: float = 1.0, cpu_limit: float | None = None,
                  log: list | None = None):
    """Solve min 1/2 d^T H d + c^T d s.t. lba <= A d <= uba, lbx <= d <= ubx by a primal-dual
    active-set method (module docstring), started from the active set of the multipliers
    ``lam_a`` / ``lam_x`` (CasADi's signs: negative at a lower bound, positive at an upper
    one; a multiplier counts when it exceeds the slack of its row at d = 0, so an interior
    point's tiny multipliers do not). ``H`` (symmetric, both triangles) and ``A`` SciPy sparse.
    ``cpu_limit``: CPU seconds after which no further active-set iteration is started
    (status "max_iter"). The KKT systems are factorised with the small regularisations on
    their diagonal (a flat direction or a redundant active row stays solvable) and solved to
    the unregularised
    system by ``refinement`` steps of iterative refinement (without them the step is off by
    ~ regularisation x multiplier: 6e-10 in a row, 6e-7 relative in the objective, measured
    on the dive). Returns (d, lam_a, lam_x, iterations, status) with status "solved",
    "max_iter" or "singular"."""
    n, m = H.shape[0], A.shape[0]
    lba, uba = np.asarray(lba, dtype=float), np.asarray(uba, dtype=float)
    lbx, ubx = np.asarray(lbx, dtype=float), np.asarray(ubx, dtype=float)
    lam_a = np.zeros(m) if lam_a is None else np.asarray(lam_a, dtype=float)
    lam_x = np.zeros(n) if lam_x is None else np.asarray(lam_x, dtype=float)
    eq_a, eq_x = lba == uba, lbx == ubx
    # state: 0 inactive, -1 at the lower bound, +1 at the upper bound
    sa = np.zeros(m, dtype=np.int8)
    sa[(lam_a < 0) & np.isfinite(lba) & (-lam_a > -lba)] = -1
    sa[(lam_a > 0) & np.isfinite(uba) & (lam_a > uba)] = 1
    sa[eq_a] = -1
    sx = np.zeros(n, dtype=np.int8)
    sx[(lam_x < 0) & np.isfinite(lbx) & (-lam_x > -lbx)] = -1
    sx[(lam_x > 0) & np.isfinite(ubx) & (lam_x > ubx)] = 1
    sx[eq_x] = -1
    dense = isinstance(H, np.ndarray) and isinstance(A, np.ndarray)
    if dense:  # small condensed QPs: LAPACK on dense blocks, no sparse bookkeeping
        A_csr = A_csc = A
    else:
        H = sp.csc_matrix(H)
        A_csr = sp.csr_matrix(A)
        A_csc = sp.csc_matrix(A)
    tol = 1e-11
    cautious_after = max_iter // 3
    d = np.zeros(n)
    ya, yx = np.zeros(m), np.zeros(n)
    status = "max_iter"
    it = 0
    cpu0 = time.process_time()
    for it in range(1, max_iter + 1):  # noqa: B007 (it is returned)
        if cpu_limit is not None and it > 1 and time.process_time() - cpu0 > cpu_limit:
            break
        fix = np.flatnonzero(sx != 0)
        free = np.flatnonzero(sx == 0)
        act = np.flatnonzero(sa != 0)
        d = np.zeros(n)
        d[fix] = np.where(sx[fix] < 0, lbx[fix], ubx[fix])
        nf, na = free.size, act.size
        regv = np.concatenate([np.full(nf, hessian_regularisation),
                               np.full(na, -dual_regularisation)])
        if dense:
            Af = A[np.ix_(act, free)]
            K0 = np.zeros((nf + na, nf + na))
            K0[:nf, :nf] = H[np.ix_(free, free)]
            K0[nf:, :nf] = Af
            K0[:nf, nf:] = Af.T
            K = K0 + np.diag(regv)
            Hfx = H[np.ix_(free, fix)]
            Afx = A[np.ix_(act, fix)]
        else:
            Af = A_csr[act][:, free]
            Hff = H[free][:, free]
            K0 = sp.bmat([[Hff, Af.T], [Af, None]], format="csc") if na else \
                sp.csc_matrix(Hff)
            K = (K0 + sp.diags(regv)).tocsc()
            Hfx = H[free][:, fix]
            Afx = A_csr[act][:, fix]
        ba = np.where(sa[act] < 0, lba[act], uba[act])
        rhs = np.concatenate([-c[free] - (Hfx @ d[fix] if fix.size else 0.0),
                              ba - (Afx @ d[fix] if fix.size else 0.0)])
        try:
            if K.shape[0]:
                if dense:
                    lu = sla.lu_factor(K, check_finite=False)

                    def solve(b, lu=lu):
                        return sla.lu_solve(lu, b, check_finite=False)
                else:
                    solve = spl.splu(K, permc_spec=ordering,
                                     diag_pivot_thresh=pivot_threshold).solve
                sol = solve(rhs)
                for _ in range(refinement):  # iterative refinement against the exact KKT
                    sol = sol + solve(rhs - K0 @ sol)
            else:
                sol = np.zeros(0)
        except (RuntimeError, ValueError, np.linalg.LinAlgError):  # exactly singular
            status = "singular"
            break
        if not np.all(np.isfinite(sol)):
            status = "singular"
            break
        d[free] = sol[:nf]
        ya = np.zeros(m)
        ya[act] = sol[nf:]
        # the bound multipliers from stationarity: H d + c + A^T ya + yx = 0
        yx = np.zeros(n)
        if fix.size:
            yx[fix] = -(H[fix] @ d + c[fix] + A_csc[:, fix].T @ ya)
        r = A_csr @ d
        # releases: active rows whose multiplier has the wrong sign (never equalities)
        rel_a = ((sa == -1) & (ya > 0) | (sa == 1) & (ya < 0)) & ~eq_a
        rel_x = ((sx == -1) & (yx > 0) | (sx == 1) & (yx < 0)) & ~eq_x
        # additions: inactive rows the step violates
        lo_a = (sa == 0) & (r < lba - tol * (1 + np.abs(lba)))
        hi_a = (sa == 0) & (r > uba + tol * (1 + np.abs(uba)))
        lo_x = (sx == 0) & (d < lbx - tol * (1 + np.abs(lbx)))
        hi_x = (sx == 0) & (d > ubx + tol * (1 + np.abs(ubx)))
        if log is not None:
            log.append((int(rel_a.sum()), int(rel_x.sum()), int(lo_a.sum() + hi_a.sum()),
                        int(lo_x.sum() + hi_x.sum())))
        if not (rel_a.any() or rel_x.any() or lo_a.any() or hi_a.any() or lo_x.any()
                or hi_x.any()):
            status = "solved"
            break
        if it > cautious_after and (lo_a.any() or hi_a.any() or lo_x.any() or hi_x.any()):
            # anti-cycling (after cautious_after full exchanges): add, do not release
            rel_a[:], rel_x[:] = False, False
        elif it > cautious_after:
            # nothing to add: release only the most wrong-signed multiplier
            wa = np.where(rel_a, np.abs(ya), 0.0)
            wx = np.where(rel_x, np.abs(yx), 0.0)
            if wa.max(initial=0.0) >= wx.max(initial=0.0):
                j = int(np.argmax(wa))
                rel_a[:], rel_x[:] = False, False
                rel_a[j] = True
            else:
                j = int(np.argmax(wx))
                rel_a[:], rel_x[:] = False, False
                rel_x[j] = True
        sa, sx = sa.copy(), sx.copy()
        sa[rel_a], sx[rel_x] = 0, 0
        sa[lo_a], sa[hi_a], sx[lo_x], sx[hi_x] = -1, 1, -1, 1
    return d, ya, yx, it, status


def _condensed_qp(elim, H, c, A, lba, uba, lbx, ubx, lam_a, lam_x, **kw):
    """The QP of :func:`qp_active_set` with the lifted delayed values eliminated: their rows
    R (z - past(points) = 0, equalities; Jacobian J_RE in z block-diagonal per node) give
    d_E = e0 + M d_F with M = -J_RE^-1 J_RF, and the QP in d_F alone has the reduced Hessian
    [M; I]^T H [M; I], gradient and rows (exact: the same QP, a smaller KKT system -- on the
    dive's nodes 18 of 28 variables are lifted values). The multipliers of R follow from the
    stationarity of E. Falls back to the full QP when J_RE is singular."""
    E, R, F, O = elim
    Ac = sp.csr_matrix(A)
    AR = Ac[R]
    JRE = AR[:, E].tocsc()
    lba, uba = np.asarray(lba, dtype=float), np.asarray(uba, dtype=float)
    lbx, ubx = np.asarray(lbx, dtype=float), np.asarray(ubx, dtype=float)
    diag = JRE.diagonal()
    if JRE.nnz == E.size and np.all(diag != 0.0):
        # the rows read z_i with the coefficient 1 (z_i - past(...)): J_RE is diagonal, M =
        # -J_RE^-1 J_RF keeps the sparsity of J_RF (a node's window), and every product of
        # the condensing stays sparse (on the 8 x 5 dive, M dense was 720 x 474 and its dense
        # products ~50 ms of a 60-76 ms QP; benchmarks/README.md, "Issue 20, third session")
        Dinv = sp.diags(1.0 / diag)
        e0 = lba[R] / diag
        M = -(Dinv @ AR[:, F]).tocsr()

        def solve_t(b):  # J_RE^T y = b
            return b / diag
    else:
        try:
            luE = spl.splu(JRE)
        except RuntimeError:
            return qp_active_set(H, c, A, lba, uba, lbx, ubx, lam_a, lam_x, **kw)
        e0 = luE.solve(lba[R])
        M = sp.csr_matrix(-luE.solve(AR[:, F].toarray()))

        def solve_t(b):
            return luE.solve(b, trans="T")
    small = F.size + O.size <= DENSE_MAX
    # a small QP is condensed on dense blocks (SciPy's per-operation overhead of sparse
    # products dominates there: the 12-node horizon's QP 3.1 ms sparse), a large one sparse
    dense = (lambda X: X.toarray()) if small else (lambda X: X)  # noqa: E731
    Hc = sp.csr_matrix(H)
    HE = Hc[E]
    H_EE = dense(HE[:, E])
    H_EF = dense(HE[:, F])
    H_FF = dense(Hc[F][:, F])
    M = dense(M)
    MtH_EF = M.T @ H_EF
    Hr = M.T @ (H_EE @ M) + MtH_EF + MtH_EF.T + H_FF
    Hr = 0.5 * (Hr + Hr.T)
    cE = c[E] + H_EE @ e0
    cr = M.T @ cE + c[F] + H_EF.T @ e0
    AO = Ac[O]
    AOE = AO[:, E]
    Ar = AOE @ M + dense(AO[:, F])
    shift = AOE @ e0
    dF, yO, yxF, it, status = qp_active_set(
        np.asarray(Hr) if small else sp.csc_matrix(Hr), cr,
        np.asarray(Ar) if small else sp.csr_matrix(Ar),
        lba[O] - shift, uba[O] - shift, lbx[F],
        ubx[F], np.asarray(lam_a)[O], np.asarray(lam_x)[F], **kw)
    n, m = A.shape[1], A.shape[0]
    d = np.zeros(n)
    d[F] = dF
    d[E] = e0 + M @ dF
    ya, yx = np.zeros(m), np.zeros(n)
    ya[O], yx[F] = yO, yxF
    # stationarity in E: H_E. d + c_E + J_RE^T y_R + A_OE^T y_O = 0
    rhs = -(HE @ d + c[E] + AOE.T @ yO)
    ya[R] = solve_t(rhs)
    return d, ya, yx, it, status


class RealTimeIteration:
    """One SQP step per call on ``solver``'s NLP (module docstring).

    ``rti = RealTimeIteration(solver)`` (or ``solver.rti(...)``, which keeps one) builds once
    the CasADi Function of the derivatives (objective gradient, constraints, their Jacobian,
    the Lagrangian's Hessian). ``rti.step(parameters, guess, deadline_cpu_s=None)``: ``guess``
    a Solution of the solver (its primal-dual point: a previous step, a solve, or
    :meth:`Solver.with_primal` of one shifted by the caller) or anything :meth:`Solver.pack`
    takes (multipliers zero); returns a Solution at the new point, ``status`` "RTI_Step" (or
    "RTI_QP_Failed" with the input point kept, or "RTI_Deadline" when the step was predicted
    not to finish within ``deadline_cpu_s``: the largest CPU time of the last steps exceeds
    it; a QP still unsettled at the deadline is abandoned, "RTI_QP_Failed"), ``iterations`` 1,
    ``stats["rti"]`` an :class:`RTIStats`. ``success`` means the QP was
    solved, NOT that the NLP converged (``stats["rti"].kkt_residual``, or :meth:`iterate`).
    """

    def __init__(self, solver, *, hessian_regularisation: float = 1e-10,
                 qp_max_iter: int = 60, condense: bool = True):
        self.solver = solver
        self.condense = bool(condense)
        self._elim_cache = None
        self.hessian_regularisation = float(hessian_regularisation)
        self.qp_max_iter = int(qp_max_iter)
        self._built_for = None
        self._history: list[float] = []  # CPU s of the last steps (the predictive cap)

    # ------------------------------------------------------------------------------ build
    def _build(self):
        S = self.solver
        tr = S.transcription
        if self._built_for is tr.nlp:
            return
        nlp = tr.nlp
        w = ca.MX.sym("w", tr.n_w)
        p = ca.MX.sym("p", S.ocp.n_parameters)
        lam = ca.MX.sym("lam_g", tr.n_g)
        f, grad = nlp.grad_f(w, p)
        g, J = nlp.jac_g(w, p)
        Hu = nlp.hess_lag(w, p, 1.0, lam)  # upper triangle
        Hs = Hu + Hu.T - ca.diag(ca.diag(Hu))  # both triangles, a fixed pattern
        self._eval = ca.Function("tdgpm_rti_eval", [w, p, lam], [f, grad, g, J, Hs])
        # the fixed sparsity patterns of J and H as SciPy CSC index arrays: each step fills in
        # the values only (DM.sparse() rebuilt them: a quarter of a 12-node step)
        self._patterns = tuple(
            (np.asarray(sp_.colind(), dtype=np.int32), np.asarray(sp_.row(), dtype=np.int32),
             sp_.shape) for sp_ in (self._eval.sparsity_out(3), self._eval.sparsity_out(4)))
        self._built_for = tr.nlp

    def _elimination(self, lbw, ubw, lbg, ubg):
        """(E, R, F, O): the lifted delayed values E (unbounded variables) and their rows R
        (equalities, one block per LG node whose Jacobian in E is square), the other variables
        F and rows O; None when there are none or a bound forbids the elimination."""
        tr = self.solver.transcription
        key = (id(tr.nlp),)
        if self._elim_cache is not None and self._elim_cache[0] == key:
            return self._elim_cache[1]
        out = None
        if tr.has_delays and np.any(tr.past_rows >= 0):
            E, R = [], []
            for i in range(tr.n_lg):
                nz = tr.iz[i].size
                if nz and tr.past_rows[i] >= 0:
                    E.extend(int(v) for v in tr.iz[i])
                    R.extend(range(int(tr.past_rows[i]), int(tr.past_rows[i]) + nz))
            E, R = np.asarray(E, dtype=np.int64), np.asarray(R, dtype=np.int64)
            if E.size and E.size == R.size and np.all(np.isinf(lbw[E])) and \
                    np.all(np.isinf(ubw[E])) and np.all(lbg[R] == ubg[R]):
                F = np.setdiff1d(np.arange(tr.n_w), E)
                O = np.setdiff1d(np.arange(tr.n_g), R)
                out = (E, R, F, O)
        self._elim_cache = (key, out)
        return out

    # --------------------------------------------------------------------------- one step
    def predicted_cpu(self) -> float:
        """The CPU seconds a step is predicted to take: the largest of the last 5 steps
        (0 before the first)."""
        return max(self._history[-5:]) if self._history else 0.0

    def _point(self, parameters, guess):
        S = self.solver
        pvec = S.ocp.parameter_values(parameters)
        lbw, ubw, lbg, ubg, _b = S.transcription.bounds(pvec)
        if S.owns(guess):
            w = np.array(guess._extra["w"], dtype=float)
            lx, lg = (np.array(guess._extra["lam_x"], dtype=float),
                      np.array(guess._extra["lam_g"], dtype=float))
        else:
            w = np.asarray(S.pack(guess, parameters), dtype=float)
            lx, lg = np.zeros(w.size), np.zeros(S.transcription.n_g)
        return pvec, (lbw, ubw, lbg, ubg), w, lg, lx

    def step(self, parameters: dict | None = None, guess=None,
             deadline_cpu_s: float | None = None):
        """One real-time iteration (class docstring); never raises for a failed QP."""
        cpu0 = time.process_time()
        S = self.solver
        tr = S.transcription
        self._build()
        pvec, (lbw, ubw, lbg, ubg), w, lg, lx = self._point(parameters, guess)
        if deadline_cpu_s is not None and self.predicted_cpu() > float(deadline_cpu_s):
            return self._result(w, lg, lx, pvec, RTI_DEADLINE, False, math.nan, math.nan,
                                math.nan, None, 0, "not started", 0, cpu0, 0.0, 0.0, None)
        c0 = time.process_time()
        f, grad, g, J, Hu = self._eval(w, pvec, lg)
        c = np.array(grad).ravel()
        gv = np.array(g).ravel()
        A, H = (sp.csc_matrix((np.asarray(M.nonzeros(), dtype=float), row, colind),
                              shape=shape)
                for M, (colind, row, shape) in zip((J, Hu), self._patterns, strict=True))
        cpu_eval = time.process_time() - c0
        # stationarity; a fixed variable's bound multiplier is free (any sign, any size): its
        # row does not count
        r_st = c + A.T @ lg + lx
        stat = np.abs(r_st[lbw != ubw]).max(initial=0.0)
        infeas = max(np.maximum(np.maximum(lbg - gv, gv - ubg), 0.0).max(initial=0.0),
                     np.maximum(np.maximum(lbw - w, w - ubw), 0.0).max(initial=0.0))
        c1 = time.process_time()
        qp_cap = None if deadline_cpu_s is None else \
            max(float(deadline_cpu_s) - (time.process_time() - cpu0), 0.0)
        elim = self._elimination(lbw, ubw, lbg, ubg) if self.condense else None
        if elim is None:
            d, ya, yx, qit, qst = qp_active_set(
                H, c, A, lbg - gv, ubg - gv, lbw - w, ubw - w, lg, lx,
                max_iter=self.qp_max_iter, hessian_regularisation=self.hessian_regularisation,
                cpu_limit=qp_cap)
        else:
            d, ya, yx, qit, qst = _condensed_qp(
                elim, H, c, A, lbg - gv, ubg - gv, lbw - w, ubw - w, lg, lx,
                max_iter=self.qp_max_iter, hessian_regularisation=self.hessian_regularisation,
                cpu_limit=qp_cap)
        cpu_qp = time.process_time() - c1
        if qst != "solved":
            return self._result(w, lg, lx, pvec, RTI_QP_FAILED, False, stat, infeas, math.nan,
                                float(f), qit, qst, 0, cpu0, cpu_eval, cpu_qp, None)
        w_new = w + d
        n_act = int(np.count_nonzero(ya) + np.count_nonzero(yx))
        return self._result(w_new, ya, yx, pvec, RTI_STEP, True, stat, infeas,
                            float(np.abs(d).max(initial=0.0)), None, qit, qst, n_act, cpu0,
                            cpu_eval, cpu_qp, tr)

    def iterate(self, parameters: dict | None = None, guess=None, *, tol: float = 1e-9,
                max_steps: int = 20, deadline_cpu_s: float | None = None):
        """Steps from ``guess`` until the KKT residual of a step's input point is <= ``tol``
        (the point is then returned unchanged, status "RTI_Converged"), ``max_steps`` steps
        were taken, a QP failed, or the next step is predicted not to finish within what is
        left of ``deadline_cpu_s`` (a predictive iteration cap: a step that cannot finish is
        never started). ``stats["rti_steps"]`` lists every step's :class:`RTIStats`."""
        cpu0 = time.process_time()
        sol, steps = guess, []
        for _ in range(max_steps + 1):
            left = None if deadline_cpu_s is None else \
                float(deadline_cpu_s) - (time.process_time() - cpu0)
            nxt = self.step(parameters, sol, deadline_cpu_s=left)
            st = nxt.stats["rti"]
            if nxt.status == RTI_DEADLINE or not nxt.success:
                if sol is guess:
                    sol = nxt
                break
            steps.append(st)
            if st.kkt_residual <= tol:
                # the input point already met the tolerance: keep it (not the extra step)
                sol = _with_status(sol if sol is not guess else nxt, RTI_CONVERGED, steps)
                return sol
            sol = nxt
            if len(steps) >= max_steps:
                break
        return _with_status(sol, sol.status, steps)

    # ------------------------------------------------------------------------------ result
    def _result(self, w, lam_g, lam_x, pvec, status, success, stat, infeas, step, f, qit, qst,
                n_act, cpu0, cpu_eval, cpu_qp, tr):
        S = self.solver
        trn = S.transcription
        windows_ok = True
        if tr is not None and trn.has_delays:
            T, X, U = trn.unpack(w)
            windows_ok = bool(trn.windows_hold(T, X, U, trn.unpack_z(w), pvec, trn.windows))
        if f is None:
            f = self._objective(w, pvec)
        cpu = time.process_time() - cpu0
        if status == RTI_STEP:
            self._history.append(cpu)
        st = RTIStats(kkt_residual=max(stat, infeas) if np.isfinite(stat) else math.nan,
                      stationarity=float(stat), infeasibility=float(infeas), step=float(step),
                      qp_iterations=int(qit), qp_status=qst, n_active=n_act, cpu=cpu,
                      cpu_eval=cpu_eval, cpu_qp=cpu_qp, windows_ok=windows_ok)
        stats = {"backend": "rti", "return_status": status, "success": success,
                 "iter_count": 1 if status == RTI_STEP else 0, "rti": st}
        res = {"f": f, "lam_x": lam_x, "lam_g": lam_g}
        return S._solution(res, w, np.asarray(lam_g, dtype=float), stats, status, success,
                           pvec, 0.0, cpu)

    def _objective(self, w, pvec) -> float:
        if not hasattr(self, "_f"):
            nlp = self.solver.transcription.nlp
            ww = ca.MX.sym("w", self.solver.transcription.n_w)
            pp = ca.MX.sym("p", self.solver.ocp.n_parameters)
            self._f = ca.Function("tdgpm_rti_f", [ww, pp], [nlp.f(ww, pp)])
            self._f_for = nlp
        if self._f_for is not self.solver.transcription.nlp:
            del self._f
            return self._objective(w, pvec)
        return float(self._f(w, pvec))

    def cpu_median(self) -> float:
        """Median CPU seconds of the steps taken so far (nan before the first)."""
        return statistics.median(self._history) if self._history else math.nan


def _with_status(sol, status, steps):
    from dataclasses import replace
    stats = dict(sol.stats)
    stats["rti_steps"] = tuple(steps)
    stats["return_status"] = status
    return replace(sol, status=status, stats=stats)
