"""Parametric sensitivities of an optimum from the KKT system of its NLP.

At a KKT point (w*, lam*) of  min f(w, p)  s.t.  lbg(p) <= g(w, p) <= ubg(p),
lbw(p) <= w <= ubw(p), with the active set A (equalities, inequalities whose multiplier
dominates its distance to the bound, fixed and active variable bounds) held fixed, the implicit
function theorem gives dw/dp and dlam/dp from one linear system with the KKT matrix
(Fiacco 1976, "Sensitivity analysis for nonlinear programming using penalty methods", Math.
Programming 10; Büskens & Maurer 2001, "Sensitivity analysis and real-time optimization of
parametric nonlinear programming problems"):

    [ H    A_g^T  E^T ] [ dw    ]   [ -L_wp             ]
    [ A_g  0      0   ] [ dlam_g] = [ db_g/dp - g_p     ]   (active rows of g)
    [ E    0      0   ] [ dlam_x]   [ db_w/dp           ]   (active variable bounds)

with H the Hessian of the Lagrangian L = f + lam_g^T g, L_wp = d(grad_w L)/dp, g_p = dg/dp
(CasADi's AD of the assembled NLP, whose kernels are SX Functions), and b the active bound.
The objective's derivative is the envelope theorem's
dJ/dp = f_p + lam_A^T (g_p - db_g/dp) - lam_x,A^T db_w/dp. The bounds are numbers computed from
the problem's callables of p (``final_state=lambda p: ...``), so db/dp is taken by central
differences of those callables (step 1e-5 max(1, |p|); exact for bounds affine in p).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .kernels import assemble

__all__ = ["Sensitivity", "parametric_sensitivity"]

BOUND_STEP = 1e-5  # relative central-difference step of the bounds' callables; ours


@dataclass(frozen=True)
class Sensitivity:
    """d(.)/d(parameter) at an optimum, per parameter name: ``objective`` (float), ``T`` (the
    phase boundary times [t0, ..., tf]), ``x`` (points x n, the solution's state points), ``u``
    (LG nodes x m); ``w`` the scaled NLP vector's (n_w x n_p, columns in ``names`` order);
    ``active`` the numbers of active constraint rows and variable bounds used."""

    names: tuple[str, ...]
    objective: dict
    T: dict
    x: dict
    u: dict
    w: np.ndarray = field(repr=False)
    active: tuple[int, int] = (0, 0)

    @property
    def tf(self) -> dict:
        return {k: float(v[-1]) for k, v in self.T.items()}

    @property
    def t0(self) -> dict:
        return {k: float(v[0]) for k, v in self.T.items()}

    def as_dict(self) -> dict:
        """JSON-ready: {name: {"objective": .., "t0": .., "tf": .., "T": [..]}}."""
        return {k: {"objective": float(self.objective[k]), "t0": self.t0[k], "tf": self.tf[k],
                    "T": [float(v) for v in self.T[k]]} for k in self.names}


def _derivative_functions(solver):
    """(w, p, lam_g) -> (L_wp, f_p, g_p), built once per NLP (a rebuild makes a new one)."""
    tr = solver.transcription
    cached = getattr(solver, "_sens_fns", None)
    if cached is not None and cached[0] is tr.nlp:
        return cached[1]
    nlp = tr.nlp
    if nlp.n_compiled:  # compiled kernels have no derivatives: the same blocks as SX
        nlp = assemble(list(tr.blocks), tr.n_w, tr.ocp.n_parameters, jit=False)
    w = ca.MX.sym("w", tr.n_w)
    p = ca.MX.sym("p", tr.ocp.n_parameters)
    lg = ca.MX.sym("lam_g", tr.n_g)
    f = nlp.f(w, p)
    g = nlp.g(w, p)
    grad_l = ca.gradient(f + ca.dot(lg, g), w)
    fn = ca.Function("tdgpm_sens", [w, p, lg],
                     [ca.jacobian(grad_l, p), ca.jacobian(f, p), ca.jacobian(g, p)])
    solver._sens_fns = (tr.nlp, fn)
    return fn


def _bound_derivatives(tr, pvec, cols):
    """Central differences of (lbw, ubw, lbg, ubg) in the parameters ``cols``."""
    out = []
    for j in cols:
        h = BOUND_STEP * max(1.0, abs(pvec[j]))
        hi, lo = pvec.copy(), pvec.copy()
        hi[j] += h
        lo[j] -= h
        bh = tr.bounds(hi)[:4]
        bl = tr.bounds(lo)[:4]
        d = []
        for a, b in zip(bh, bl, strict=True):
            with np.errstate(invalid="ignore"):
                v = (a - b) / (2 * h)
            d.append(np.where(np.isfinite(a) & np.isfinite(b), v, 0.0))
        out.append(d)
    return [np.column_stack([o[k] for o in out]) for k in range(4)]


def parametric_sensitivity(solver, sol, names=None) -> Sensitivity:
    """The sensitivities of ``sol`` (a solution of ``solver``) w.r.t. the runtime parameters
    ``names`` (default all). ValueError when the solution is not this solver's, did not
    converge, or the KKT matrix is singular at it (no strict complementarity / LICQ)."""
    tr = solver.transcription
    if not solver.owns(sol):
        raise ValueError("sensitivity: the solution is not one of this solver's current NLP")
    if not sol.success:
        raise ValueError(f"sensitivity: the solve did not converge ({sol.status}); the KKT "
                         f"system holds only at an optimum")
    pnames = tuple(solver.ocp.param_names)
    names = pnames if names is None else tuple(names)
    for k in names:
        if k not in pnames:
            raise ValueError(f"sensitivity: unknown parameter {k!r}; the problem has "
                             f"{', '.join(pnames) or 'none'}")
    cols = [pnames.index(k) for k in names]
    params = sol.parameters
    pvec = np.array([params[k] for k in pnames], dtype=float)
    w = sol.primal
    lam_x, lam_g = sol.duals
    lbw, ubw, lbg, ubg, _b = tr.bounds(pvec)
    gval = np.array(solver._derivs["jac_g"](w, pvec)[0]).ravel()
    J = solver._derivs["jac_g"](w, pvec)[1].sparse()
    Hu = solver._derivs["hess_lag"](w, pvec, 1.0, lam_g).sparse()
    H = (Hu + Hu.T - sp.diags(Hu.diagonal())).tocsc()
    Lwp, fp, gp = (np.array(v) for v in _derivative_functions(solver)(w, pvec, lam_g))
    Lwp, fp, gp = Lwp[:, cols], fp.reshape(1, -1)[:, cols], gp[:, cols]
    dlbw, dubw, dlbg, dubg = _bound_derivatives(tr, pvec, cols)

    # active set: a multiplier that dominates its distance to the bound (at an interior-point
    # optimum the product of the two is the barrier parameter)
    def active(val, lo, hi, lam):
        eq = lo == hi
        up = (lam > 0) & (lam > hi - val) & np.isfinite(hi)
        dn = (lam < 0) & (-lam > val - lo) & np.isfinite(lo)
        return eq | up | dn, np.where(eq | dn, 0, 1)  # which bound: 0 lower, 1 upper

    ag, which_g = active(gval, lbg, ubg, lam_g)
    ax, which_x = active(w, lbw, ubw, lam_x)
    rows_g = np.flatnonzero(ag)
    rows_x = np.flatnonzero(ax)
    dbg = np.where(which_g[:, None] == 1, dubg, dlbg)
    dbx = np.where(which_x[:, None] == 1, dubw, dlbw)
    nw = tr.n_w
    E = sp.csr_matrix((np.ones(rows_x.size), (np.arange(rows_x.size), rows_x)),
                      shape=(rows_x.size, nw))
    A = sp.vstack([J.tocsr()[rows_g], E]).tocsc()
    K = sp.bmat([[H, A.T], [A, None]], format="csc")
    rhs = np.vstack([-Lwp, dbg[rows_g] - gp[rows_g], dbx[rows_x]])
    try:
        lu = spla.splu(K)
        sol_k = lu.solve(rhs)
    except RuntimeError as err:
        raise ValueError(f"sensitivity: the KKT matrix is singular at this optimum ({err}); "
                         f"{rows_g.size} active rows, {rows_x.size} active bounds") from None
    res = np.abs(K @ sol_k - rhs).max() if rhs.size else 0.0
    if not np.isfinite(res) or res > 1e-6 * max(1.0, np.abs(rhs).max()):
        raise ValueError(f"sensitivity: the KKT system is ill-conditioned at this optimum "
                         f"(residual {res:.2e})")
    dw = sol_k[:nw]
    lam_a = np.concatenate([lam_g[rows_g], lam_x[rows_x]])
    dcon = np.vstack([gp[rows_g] - dbg[rows_g], -dbx[rows_x]])
    dJ = (fp + lam_a @ dcon).ravel() * tr.sj
    obj, T, X, U = {}, {}, {}, {}
    for c, k in enumerate(names):
        d = dw[:, c]
        obj[k] = float(dJ[c])
        T[k] = d[:tr.nT] * tr.st
        X[k] = (d[tr.ix] * tr.sx[:, None]).T
        U[k] = (d[tr.iu] * tr.su[:, None]).T if tr.m else np.zeros((tr.n_lg, 0))
    return Sensitivity(names=names, objective=obj, T=T, x=X, u=U, w=dw,
                       active=(int(rows_g.size), int(rows_x.size)))
