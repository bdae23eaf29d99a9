"""What the loop flies when a step has no new plan: the previous plan with feedback.

A failed or late re-solve must not leave the loop open on an open-loop-unstable vehicle. The
fallback (:class:`PlanFeedback`, ``fallback = "lqr"``, the default) flies the last converged
plan with a sampled-data, time-varying LQR correction on a delay-aware linearisation of that
plan, with a Kalman filter of the deviation and of the unmodelled forcing (docs/guidance.md
"3. Never open loop"; all of it ours):

- **Linearisation** (:class:`Linearisation`) of the planner's own dynamics (the horizon
  problem's ``dynamics``, with the model correction that plan was made with) along the plan,
  with the past it reads: the dynamics read the state at ages ``a_j(x)`` (the cavity window,
  ``2L/V j/(m-1)``); each read ``past(t - a_j)`` is replaced by a symbolic sample ``P_j`` minus
  the plan's own slope times the change of the age, ``P_j - xdot_ref(t - a_ref) (a_j(x) -
  a_ref)``, so that one CasADi jacobian gives A0 = df/dx (through the state now, with the ages'
  dependence on V), A_j = df/dP_j (the sensitivity to the past's deviation) and B = df/du. Only
  the reads that enter are kept (the dive: samples 3-5 of 12, the cavity's bracketing samples
  at the fins and the transom, ages 15-23 ms at 85 m/s). The plan's past before its start is
  its history (the measured past it was planned on).
- **Discrete delay chain.** Sub-step h <= SUB_STEP_S (10 ms, a whole fraction of the feedback
  period); state xi = [e(t_k) (8), e6(t_k - h), ..., e6(t_k - N h)] with e6 the 6 rigid-body
  deviations and N h covering the longest age read along the plan. Over a sub-step the delayed
  deviations are held at their midpoint value e6(t_k + h/2 - a_j), interpolated linearly
  between the chain's samples (h/2 below the smallest age read, so the read is in the chain's
  past), A0, A_j, B at the midpoint; exact discretisation of e' = A0 e + sum_j A_j e6(.) + B v
  (+ a forcing d on V', Theta', omega') over h with those inputs held (matrix exponential),
  then the chain shifts by one sample. Checked against the DDE integrator:
  tests/guidance/test_fallback_linearisation.py (second order in the perturbation).
- **Sampled-data TV-LQR.** The correction is a constant rate v over each feedback period
  (``fallback_period``, default 10 ms, the loop's inner rate): the sub-step maps composed over a
  period give [xi; d]_{K+1} = Phi_K [xi; d]_K + Gamma_K v_K (d' = 0); the gains from the
  backward Riccati recursion over the plan's remaining periods with Q = diag(1/s^2) on the
  deviations now (s: 1 cm, 0.1 m/s, 0.05 deg, 0.05 deg, 0.5 deg/s, 0.1 deg, 0.1 deg; none on x,
  on the chain and on d) and R = diag(1/r^2), r the rate bounds; terminal weight 10 Q. The
  gain on d is its feedforward.
- **Kalman filter** (``ESTIMATE = "kalman"``) of [xi; d] on the same period maps: it starts at
  the plan's start (deviation zero to the measurement noise, d unknown), predicts with the v
  flown, updates with each measured deviation (all but x) with the noise KF_NOISE (the issue's
  documented noise); d is a random walk (KF_FORCING per 10 ms). Reason (measured): the
  acceptance mismatch is an omega' forcing of about 1.5 rad/s^2 that changes sign within 0.1 s
  (the plan's model correction lags it); without its estimate the LQR did not beat the held plan.
- **Commands.** Over the period the deflection command is the plan's plus the deviation the fins
  have now plus v tau (continuous with the flown deflection), with v limited so that the rate
  stays inside its bound and the deflection inside its bound (the actuator would saturate it
  anyway; the command itself respects them). In the plan's last END_S (0.15 s) v only brings
  the fins back onto the plan by its end (the plan ends on trim near the rate bound).

The quasi-steady variant of before (the cavity's past replaced by a straight line, no forcing;
measured in docs/guidance.md section 3) was removed after the comparison: it is in the history
(``QuasiSteadyLinearisation`` / ``QuasiSteadyFeedback``, commit 2f00581).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from scipy.linalg import expm

_DEG = math.pi / 180.0
#: deviation scales of the LQR's state weight (y, V, Theta, theta, omega, delta_N, delta_F)
Q_SCALE = np.array([0.01, 0.1, 0.05 * _DEG, 0.05 * _DEG, 0.5 * _DEG, 0.1 * _DEG, 0.1 * _DEG])
TERMINAL_WEIGHT = 10.0
#: s, in the plan's last END_S the delay-aware fallback only brings the fins back onto the plan
#: by its end (the plan ends on trim, near the rate bound: a correction's lag there cannot be
#: caught up; measured, docs/guidance.md section 3)
END_S = 0.15
#: the control weight R = diag(1 / (R_SCALE x rate bound)^2)
R_SCALE = 1.0
#: s, the largest sub-step of the delay-aware model (the feedback period is cut into whole ones)
SUB_STEP_S = 0.01
#: states of the linearisation: [x, y, V, Theta, theta, omega, delta_N, delta_F]
N_LIN = 8
#: the rows of the unmodelled forcing the fallback estimates (V', Theta', omega': the rows of
#: the loop's model correction)
DIST_ROWS = (2, 3, 5)
#: the fallback's Kalman filter: measurement noise std of the deviations (y [m], V [m/s], Theta,
#: theta [rad], omega [rad/s] -- the issue's documented noise -- and the fins' positions, read
#: back exactly) and the forcing's random walk per 10 ms (V' [m/s^2], Theta' [rad/s], omega'
#: [rad/s^2]; ours: the acceptance case's forcing changes by about 1.5 rad/s^2 in omega' per
#: 0.1 s)
KF_NOISE = np.array([0.001, 0.01, 0.01 * _DEG, 0.01 * _DEG, 0.05 * _DEG, 1e-8, 1e-8])
KF_FORCING = np.array([0.02, 0.002, 0.2])
#: how the fallback estimates its state and the forcing: "kalman" (the filter on the chain
#: augmented with the forcing), "lstsq" (the chain from the measurements, the forcing from the
#: last period's prediction error) or "none" (no forcing)
ESTIMATE = "kalman"


class Linearisation:
    """The delay-aware linearisation of a problem's dynamics (module docstring): built once from
    ``horizon.problem`` (or an OptimalControlProblem), evaluated along any plan.

    ``cols``: the past's components the dynamics read (structurally nonzero A_j columns);
    ``reads``: the indices of the past reads that enter at all (the cavity's bracketing samples
    at the fins and the transom)."""

    def __init__(self, horizon, n: int = N_LIN):
        prob = getattr(horizon, "problem", horizon)
        self.problem, self.n = prob, int(n)
        names = tuple(prob.param_names)
        self.names = names
        ns, nu = int(prob.n_states), int(prob.n_controls)
        self.ns, self.nu = ns, nu
        ps = ca.SX.sym("p", len(names))
        p = {k: ps[i] for i, k in enumerate(names)}
        t, x, u = ca.SX.sym("t"), ca.SX.sym("x", ns), ca.SX.sym("u", nu)
        reads = []

        def past(s):
            j = len(reads)
            P, D, ab = ca.SX.sym(f"P{j}", ns), ca.SX.sym(f"D{j}", ns), ca.SX.sym(f"a{j}")
            a = t - s
            reads.append((P, D, ab, a))
            v = P - D * (a - ab)
            return [v[i] for i in range(ns)]

        extra = (p,) if names else ()
        f = ca.vertcat(*list(prob.dynamics(t, x, u, past, *extra))[:self.n])
        used, cols = [], set()
        for j, (P, _D, _ab, _a) in enumerate(reads):
            c = set(ca.jacobian(f, P).sparsity().get_col())
            if c:
                used.append(j)
                cols |= c
        self.reads = tuple(used)
        self.cols = np.array(sorted(cols), dtype=int)
        if len(self.cols) and self.cols.max() >= self.n:
            raise ValueError("the dynamics read past states beyond the linearised ones")
        Ps = ca.vertcat(*[reads[j][0] for j in used]) if used else ca.SX(0, 1)
        Ds = ca.vertcat(*[reads[j][1] for j in used]) if used else ca.SX(0, 1)
        abs_ = ca.vertcat(*[reads[j][2] for j in used]) if used else ca.SX(0, 1)
        ages = ca.vertcat(*[reads[j][3] for j in used]) if used else ca.SX(0, 1)
        for j, (P, D, ab, _a) in enumerate(reads):  # reads that do not enter: any value
            if j not in used:
                f = ca.substitute(f, ca.vertcat(P, D, ab), ca.DM.zeros(2 * ns + 1))
        A0 = ca.jacobian(f, x)[:, :self.n]
        B = ca.jacobian(f, u)
        Aj = [ca.jacobian(f, reads[j][0])[:, list(self.cols)] for j in used]
        self.ages_fn = ca.Function("lin_ages", [t, x, ps], [ages])
        self.jac_fn = ca.Function("lin_jac", [t, x, u, Ps, Ds, abs_, ps],
                                  [A0, B, ca.horzcat(*Aj) if Aj else ca.DM.zeros(self.n, 0)])
        s = ca.SX.sym("s")
        hist = prob.history(s, *extra) if prob.history is not None else [0.0] * ns
        self.hist_fn = ca.Function("lin_hist", [s, ps], [ca.vertcat(*list(hist)[:ns])])

    def pvec(self, params: dict) -> np.ndarray:
        """The parameter vector in the problem's order (a missing one: its default)."""
        d = dict(zip(self.problem.param_names, self.problem.param_defaults, strict=True))
        return np.array([float(params.get(k, d[k])) for k in self.names], dtype=float)

    def reference(self, plan, pv, tau) -> np.ndarray:
        """The plan's states (len(tau), ns) at its local times ``tau``: its own trajectory from
        its start (up to its end), its history (the past it was planned on) before."""
        tau = np.atleast_1d(np.asarray(tau, dtype=float))
        out = np.empty((tau.size, self.ns))
        pos = tau >= 0.0
        if pos.any():
            tf = float(plan.tf)
            tp = tau[pos]
            out[pos] = np.asarray(plan.state(np.minimum(tp, tf)), dtype=float).reshape(-1, self.ns)
            late = tp > tf
            if late.any():  # continued along the end's slope
                xs = np.asarray(plan.state(np.array([tf - 1e-4, tf])), dtype=float)
                out[np.flatnonzero(pos)[late]] += (tp[late] - tf)[:, None] \
                    * (xs[1] - xs[0])[None, :] / 1e-4
        if (~pos).any():
            neg = tau[~pos]
            h = self.hist_fn.map(neg.size)(neg[None, :], np.tile(pv[:, None], (1, neg.size)))
            out[~pos] = np.asarray(h, dtype=float).T
        return out

    def slope(self, plan, pv, tau, dt: float = 1e-5) -> np.ndarray:
        """d/dtau of :meth:`reference` (central difference, one-sided at the plan's start)."""
        tau = np.atleast_1d(np.asarray(tau, dtype=float))
        lo, hi = tau - dt, tau + dt
        cross = (lo < 0.0) & (hi >= 0.0)
        lo = np.where(cross & (tau >= 0.0), tau, lo)
        hi = np.where(cross & (tau < 0.0), np.minimum(tau, -1e-12), hi)
        return (self.reference(plan, pv, hi) - self.reference(plan, pv, lo)) \
            / (hi - lo)[:, None]

    def along(self, plan, params: dict, tau_mid) -> tuple:
        """(A0 (K, n, n), B (K, n, nu), Aj (K, n, len(reads) * len(cols)), ages (K, reads)) at
        the plan's local times ``tau_mid``."""
        tau = np.atleast_1d(np.asarray(tau_mid, dtype=float))
        K, pv = tau.size, self.pvec(params)
        tc = np.minimum(tau, float(plan.tf))
        X = np.asarray(plan.state(tc), dtype=float).reshape(K, self.ns)
        U = np.asarray(plan.control(_inside(plan, tc)), dtype=float).reshape(K, self.nu)
        Pm = np.tile(pv[:, None], (1, K))
        nr = len(self.reads)
        ages = np.asarray(self.ages_fn.map(K)(tau[None, :], X.T, Pm), dtype=float).reshape(nr, K).T
        tq = (tau[:, None] - ages).ravel()
        Pv = self.reference(plan, pv, tq).reshape(K, nr * self.ns)
        Dv = self.slope(plan, pv, tq).reshape(K, nr * self.ns)
        A0, B, Aj = self.jac_fn.map(K)(tau[None, :], X.T, U.T, Pv.T, Dv.T, ages.T, Pm)
        n, c = self.n, len(self.cols)
        A0 = np.asarray(A0, dtype=float).reshape(n, K, n).transpose(1, 0, 2)
        B = np.asarray(B, dtype=float).reshape(n, K, self.nu).transpose(1, 0, 2)
        Aj = np.asarray(Aj, dtype=float).reshape(n, K, nr * c).transpose(1, 0, 2)
        return A0, B, Aj, ages

    def chain_model(self, plan, params: dict, tau0: float, h: float, K: int) -> ChainModel:
        """The discrete delay-chain model over K sub-steps of h from the plan's local time tau0
        (module docstring)."""
        tau_k = tau0 + h * np.arange(K)
        # after the plan's end: its end point (the last period may reach past it)
        A0, B, Aj, ages = self.along(plan, params, np.minimum(tau_k + 0.5 * h, float(plan.tf)))
        n, c, nr = self.n, len(self.cols), len(self.reads)
        lag = np.maximum(ages - 0.5 * h, 0.0) / h  # in sub-steps behind t_k
        idx = np.floor(lag).astype(int)
        w = lag - idx
        N = int(max(1, (idx.max() + 1) if idx.size else 1))
        I = np.eye(n)
        F = np.empty((K, n, n))
        Gz = np.zeros((K, n, N * c))
        Gb = np.empty((K, n, self.nu))
        Gd = np.empty((K, n, len(DIST_ROWS)))
        M = np.zeros((K, 2 * n, 2 * n))
        M[:, :n, :n], M[:, :n, n:] = A0 * h, I * h
        E = expm(M)  # batched over the sub-steps
        for k in range(K):
            Phi0, Psi = E[k, :n, :n], E[k, :n, n:]
            G = np.zeros((n, (N + 1) * c))  # on [e6(t_k), e6(t_k - h), ..., e6(t_k - N h)]
            for r in range(nr):
                Ar = Aj[k][:, r * c:(r + 1) * c]
                i0 = idx[k, r]
                G[:, i0 * c:(i0 + 1) * c] += (1.0 - w[k, r]) * Ar
                G[:, (i0 + 1) * c:(i0 + 2) * c] += w[k, r] * Ar
            PG = Psi @ G
            F[k] = Phi0
            F[k][:, self.cols] += PG[:, :c]
            Gz[k] = PG[:, c:]
            Gb[k] = Psi @ B[k]
            Gd[k] = Psi[:, list(DIST_ROWS)]
        return ChainModel(F, Gz, Gb, self.cols, N, h, Gd)


class ChainModel:
    """The sub-step maps of the delay chain: xi_{k+1} = Phi_k xi_k + Gamma_k v with
    xi = [e (n), e6(t - h), ..., e6(t - N h)] (the past's components ``cols``), stored by parts:
    the new e = F_k e + Gz_k zeta + Gb_k v, the chain shifted by one sample."""

    def __init__(self, F, Gz, Gb, cols, N: int, h: float, Gd=None):
        self.F, self.Gz, self.Gb, self.cols, self.N, self.h = F, Gz, Gb, cols, int(N), float(h)
        self.Gd = np.zeros(F.shape[:2] + (0,)) if Gd is None else Gd
        self.n, self.c = F.shape[1], len(cols)
        self.dim = self.n + self.N * self.c

    def apply(self, k: int, M: np.ndarray) -> np.ndarray:
        """Phi_k @ M (M: dim x r)."""
        n, c = self.n, self.c
        out = np.empty_like(M)
        out[:n] = self.F[k] @ M[:n] + self.Gz[k] @ M[n:]
        out[n:n + c] = M[:n][self.cols]
        out[n + c:] = M[n:self.dim - c]
        return out

    def step(self, k: int, xi: np.ndarray, v: np.ndarray, d=None) -> np.ndarray:
        """xi_{k+1} for the rate correction v (and the forcing d on DIST_ROWS)."""
        out = self.apply(k, xi[:, None])[:, 0]
        out[:self.n] += self.Gb[k] @ v
        if d is not None:
            out[:self.n] += self.Gd[k] @ d
        return out

    def lifted(self, k0: int, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi, Gamma, Gamma_d) over sub-steps k0 .. k0 + steps - 1 with v (and the forcing
        d) held."""
        Phi = np.eye(self.dim)
        Gam = np.zeros((self.dim, self.Gb.shape[2]))
        Gd = np.zeros((self.dim, self.Gd.shape[2]))
        for k in range(k0, min(k0 + steps, self.F.shape[0])):
            Phi = self.apply(k, Phi)
            Gam = self.apply(k, Gam)
            Gam[:self.n] += self.Gb[k]
            Gd = self.apply(k, Gd)
            Gd[:self.n] += self.Gd[k]
        return Phi, Gam, Gd


def discretise(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) of x' = A x + B v with v held constant over T (exact, matrix exponential)."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * T)
    return E[:n, :n], E[:n, n:]


def tvlqr_gains(Phis, Gammas, Q, R, Qf) -> list[np.ndarray]:
    """Gains K_k (v_k = -K_k e_k) of the finite-horizon discrete LQR by the backward Riccati
    recursion."""
    P = Qf
    gains = []
    for Phi, Gam in zip(reversed(Phis), reversed(Gammas), strict=True):
        S = R + Gam.T @ P @ Gam
        K = np.linalg.solve(S, Gam.T @ P @ Phi)
        P = Q + Phi.T @ P @ (Phi - Gam @ K)
        P = 0.5 * (P + P.T)
        gains.append(K)
    return gains[::-1]


class PlanFeedback:
    """The time-varying LQR of one plan (a horizon solution started at loop time ``t0`` with the
    parameters ``params``) on its delay-aware linearisation, its gains on the feedback periods
    from ``t_start`` to the plan's end. :meth:`piece` is the corrected command over one
    period.

    ``estimate`` (default :data:`ESTIMATE`): "kalman" (the module docstring), "lstsq" (the
    chain from the measured deviations, the forcing d on V', Theta', omega' from the chain's own
    prediction error over the last period, the first from the plan's start) or "none" (no
    forcing). The forcing is fed forward: the LQR is that of the chain augmented with d (d' = 0,
    unweighted)."""

    def __init__(self, lin: Linearisation, plan, t0: float, params: dict, period: float,
                 t_start: float, bounds, estimate: str | None = None):
        self.lin, self.plan, self.t0, self.T = lin, plan, float(t0), float(period)
        self.params, self.b = dict(params), bounds
        self.estimate = ESTIMATE if estimate is None else estimate
        self.nsub = max(1, int(math.ceil(self.T / SUB_STEP_S - 1e-9)))
        self.h = h = self.T / self.nsub
        self.tl0 = tl0 = max(0.0, t_start - t0)
        self.k0 = int(round(tl0 / h))
        n = max(1, int(math.ceil((float(plan.tf) - tl0) / self.T - 1e-9)))
        # from the plan's start: the first estimate reads the flight before t_start
        self.model = lin.chain_model(plan, params, 0.0, h, self.k0 + n * self.nsub)
        dim, nl = self.model.dim, lin.n
        nd = len(DIST_ROWS) if self.estimate != "none" else 0
        Phis, Gams = [], []
        for k in range(n):
            Phi, Gam, Gd = self.model.lifted(self.k0 + k * self.nsub, self.nsub)
            if nd:
                Phi = np.block([[Phi, Gd], [np.zeros((nd, dim)), np.eye(nd)]])
                Gam = np.vstack([Gam, np.zeros((nd, Gam.shape[1]))])
            Phis.append(Phi)
            Gams.append(Gam)
        q = np.zeros(dim + nd)
        q[1:nl] = 1.0 / Q_SCALE[:nl - 1] ** 2
        Q = np.diag(q * self.T / 0.05)
        R = np.diag(1.0 / (R_SCALE * np.array([bounds.rate_N_max, bounds.rate_F_max])) ** 2
                    * self.T / 0.05)
        self.K = tvlqr_gains(Phis, Gams, Q, R, TERMINAL_WEIGHT * np.diag(q))
        self.d = np.zeros(nd)
        self._w = np.concatenate([[0.0], 1.0 / Q_SCALE[:nl - 1]])  # the residual's weights
        self._rec_t: list = []
        self._rec_e: list = []
        self._x_off = None
        self._prev = None  # (sub-step, chain state, v) of the last call

    def gain(self, t: float) -> np.ndarray:
        k = int(np.clip(np.floor((t - self.t0 - self.tl0) / self.T + 1e-6), 0,
                        len(self.K) - 1))
        return self.K[k]

    def deviation(self, t: float, x_est6, delta_flown) -> np.ndarray:
        """e = the state (x, y, V, Theta, theta, omega, delta_N, delta_F) minus the plan's at
        loop time t (x: in the plan's frame, aligned at the first call)."""
        tl = float(np.clip(t - self.t0, 0.0, float(self.plan.tf)))
        xp = np.asarray(self.plan.state(tl), dtype=float).reshape(-1)[:N_LIN]
        x6 = np.asarray(x_est6, dtype=float).reshape(-1)
        if self._x_off is None:
            self._x_off = float(x6[0] - xp[0])
        return np.concatenate([[x6[0] - self._x_off - xp[0]], x6[1:6] - xp[1:6],
                               np.asarray(delta_flown, dtype=float) - xp[6:8]])

    def _start_record(self, t: float, e: np.ndarray, past, past_t) -> None:
        cols = self.lin.cols
        if past is not None:
            past = np.asarray(past, dtype=float).reshape(-1, 6)
            pt = np.asarray(past_t, dtype=float).reshape(-1)
            ref = self.lin.reference(self.plan, self.lin.pvec(self.params), pt - self.t0)
            ep = past.copy()
            ep[:, 0] += e[0] + float(np.asarray(self.plan.state(
                float(np.clip(t - self.t0, 0, float(self.plan.tf)))), dtype=float
            ).reshape(-1)[0])  # x relative to now -> the plan's frame
            ep = ep - ref[:, :6]
            order = np.argsort(pt)
            self._rec_t = [float(v) for v in pt[order] if v < t - 1e-12]
            self._rec_e = [ep[i][cols] for i, v in zip(order, pt[order], strict=True)
                           if v < t - 1e-12]
        else:  # zero at the plan's start (and before), x as now
            z = np.zeros(len(cols))
            z[cols == 0] = e[0]
            if t - self.t0 > 1e-9:
                self._rec_t, self._rec_e = [self.t0], [z]
            else:
                self._rec_t, self._rec_e = [], []

    def chain(self, t: float, e: np.ndarray) -> np.ndarray:
        """The delay chain's state at t: e and the recorded deviations at t - h, .., t - N h."""
        if not len(self.lin.cols):  # dynamics without a past (the quasi-steady cavity)
            return e.copy()
        ts = np.asarray(self._rec_t + [t])
        es = np.asarray(self._rec_e + [e[self.lin.cols]])
        m = self.model
        tq = t - m.h * np.arange(1, m.N + 1)
        z = np.column_stack([np.interp(tq, ts, es[:, i]) for i in range(es.shape[1])])
        return np.concatenate([e, z.ravel()])

    def _update_forcing(self, k: int, e: np.ndarray) -> None:
        """d += the weighted least-squares forcing that explains the chain's prediction error
        from the last call (or the plan's start) to sub-step k."""
        if self._prev is None:
            return
        k1, xi, v = self._prev
        gd = np.zeros((self.model.dim, self.d.size))
        for j in range(k1, min(k, self.model.F.shape[0])):
            xi = self.model.step(j, xi, v, self.d)
            gd = self.model.apply(j, gd)
            gd[:self.model.n] += self.model.Gd[j]
        r = (e - xi[:self.model.n]) * self._w
        G = gd[:self.model.n] * self._w[:, None]
        if k > k1 and np.linalg.matrix_rank(G) == G.shape[1]:
            self.d = self.d + np.linalg.lstsq(G, r, rcond=None)[0]

    def _kf_start(self, xi0: np.ndarray) -> None:
        """The Kalman filter of [chain state; forcing] at the plan's start: the deviation the
        record gives (the measurement's error), the forcing unknown."""
        m, nl = self.model, self.lin.n
        sd = np.full(m.dim, 1e-6)
        sd[1:nl] = KF_NOISE[:nl - 1]
        cs = np.concatenate([[1e-6], KF_NOISE[:5]])[self.lin.cols]
        sd[nl:] = np.tile(cs, m.N)
        self._z = np.concatenate([xi0, np.zeros(self.d.size)])
        self._P = np.diag(np.concatenate([sd, 30.0 * KF_FORCING[:self.d.size]]) ** 2)

    def _kf(self, k: int, e: np.ndarray) -> np.ndarray:
        """Predict the filter from the last call (its v held) to sub-step k, update it with the
        measured deviation e (all but x); its forcing is self.d. Returns the chain state."""
        m, nl, nd = self.model, self.lin.n, self.d.size
        k1, _xi, v = self._prev
        steps = min(k, m.F.shape[0]) - k1
        if steps > 0:
            Phi, Gam, Gd = m.lifted(k1, steps)
            Pa = np.block([[Phi, Gd], [np.zeros((nd, m.dim)), np.eye(nd)]])
            self._z = Pa @ self._z
            self._z[:m.dim] += Gam @ v
            Qw = np.zeros(m.dim + nd)
            Qw[m.dim:] = KF_FORCING[:nd] ** 2 * (steps * m.h / 0.01)
            self._P = Pa @ self._P @ Pa.T + np.diag(Qw)
        H = np.zeros((nl - 1, m.dim + nd))
        H[:, 1:nl] = np.eye(nl - 1)
        S = H @ self._P @ H.T + np.diag(KF_NOISE[:nl - 1] ** 2)
        G = np.linalg.solve(S, H @ self._P).T
        self._z = self._z + G @ (e[1:nl] - H @ self._z)
        self._P = (np.eye(m.dim + nd) - G @ H) @ self._P
        self._P = 0.5 * (self._P + self._P.T)
        self.d = self._z[m.dim:].copy()
        return self._z[:m.dim].copy()

    def piece(self, t: float, x_est6, delta_flown, past=None, past_t=None
              ) -> tuple[_CorrectedPlan, np.ndarray]:
        """The command from loop time t for one period: (a plan-like piece for the loop's
        command, whose ``state(tl)[:, 6:8]`` are the deflections at t + tl, and the rate
        correction v). ``past``: the plant's measured past (k, 6; x relative to now) at loop
        times ``past_t`` (first call only; see the module docstring)."""
        tl = float(np.clip(t - self.t0, 0.0, float(self.plan.tf)))
        k = int(round(tl / self.h))
        first = self._x_off is None
        e = self.deviation(t, x_est6, delta_flown)
        if first:
            self._start_record(t, e, past, past_t)
            if self.estimate != "none":  # the plan's start: its deviation zero but the past's
                e0 = np.zeros_like(e)
                e0[self.lin.cols] = np.array([np.interp(self.t0, self._rec_t + [t], np.asarray(
                    self._rec_e + [e[self.lin.cols]])[:, i]) for i in range(len(self.lin.cols))])
                self._prev = (0, self.chain(self.t0, e0), np.zeros(2))
                if self.estimate == "kalman":
                    self._kf_start(self._prev[1])
        if self.estimate == "kalman":
            xi = self._kf(k, e)
        else:
            xi = self.chain(t, e)
            if self.estimate == "lstsq":
                self._update_forcing(k, e)
        if not self._rec_t or t > self._rec_t[-1] + 1e-12:
            self._rec_t.append(float(t))
            self._rec_e.append(e[self.lin.cols].copy())
        Kt = self.gain(t)
        v = -Kt[:, :xi.size] @ xi - Kt[:, xi.size:] @ self.d
        left = float(self.plan.tf) - tl
        if left <= END_S:  # the fins back onto the plan by its end (its end is trim)
            v = -e[6:8] / max(left, self.T)
        v = _limit(self.plan, self.b, tl, self.T, e[6:8], v)
        self._prev = (k, xi, v)
        return _CorrectedPlan(self.plan, tl, e[6:8], v), v


def _inside(plan, tau):
    """Local times moved inside the plan (its controls are not defined at its end point)."""
    return np.clip(tau, 0.0, float(plan.tf) * (1.0 - 1e-9))


def _limit(plan, b, tl: float, T: float, d0, v, points: int = 11) -> np.ndarray:
    """v limited so that the plan's rate + v stays inside the rate bound over the period (at
    ``points`` points; a plan already at its rate bound gets no correction there) and the
    command at the period's end (the plan's deflection + d0 + v T) inside the deflection
    bound."""
    rmax = np.array([b.rate_N_max, b.rate_F_max])
    dmax = np.array([b.delta_N_max, b.delta_F_max])
    tt = np.linspace(tl, min(tl + T, float(plan.tf)), points)
    ur = np.asarray(plan.control(_inside(plan, tt)), dtype=float).reshape(-1, 2)
    v = np.clip(v, -rmax - ur.min(axis=0), rmax - ur.max(axis=0))
    v = np.where(np.abs(v) > rmax, 0.0, v)  # a plan already at its rate bound: no room
    end = np.asarray(plan.state(tt[-1]), dtype=float).reshape(-1)[6:8] + d0 + v * (tt[-1] - tl)
    over = np.abs(end) > dmax
    if over.any() and tt[-1] > tl:  # cut v so that the deflection ends on its bound
        lim = (np.sign(end) * dmax - (end - v * (tt[-1] - tl))) / (tt[-1] - tl)
        v = np.where(over, lim, v)
    return v


class _CorrectedPlan:
    """A command piece: the plan's deflections from its local time ``tl0`` on, plus the offset
    ``d0`` and the rate ``v`` times the time since the piece started (``state(tau)[:, 6:8]``)."""

    def __init__(self, plan, tl0: float, d0, v):
        self.plan, self.tl0 = plan, float(tl0)
        self.d0, self.v = np.asarray(d0, dtype=float), np.asarray(v, dtype=float)
        self.tf = max(float(plan.tf) - self.tl0, 0.0)
        br = np.asarray(plan.breaks, dtype=float) - self.tl0
        self.breaks = np.concatenate([[0.0], br[(br > 0) & (br < self.tf)], [self.tf]])

    def state(self, tau) -> np.ndarray:
        tau = np.atleast_1d(np.asarray(tau, dtype=float))
        xs = np.asarray(self.plan.state(np.clip(tau + self.tl0, 0.0, float(self.plan.tf))),
                        dtype=float).reshape(-1, 8).copy()
        xs[:, 6:8] += self.d0[None, :] + tau[:, None] * self.v[None, :]
        return xs
