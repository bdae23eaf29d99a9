"""What the loop flies when a step has no new plan: the previous plan with feedback.

A failed or late re-solve must not leave the loop open on an open-loop-unstable vehicle. The
fallback (:class:`PlanFeedback`) flies the last converged plan with a sampled-data,
time-varying LQR correction computed from that plan's linearisation (docs/guidance.md "When a
step has no plan"):

- **Linearisation** of the planner's own dynamics (the dive's, plus the model correction that
  plan was made with) along the plan, at the start of every control period: A = df/dx,
  B = df/du of the 8-state rate formulation (x position left out: nothing depends on it), with
  the cavity's past taken as the straight line through the current state (the quasi-steady
  cavity, ``cavity = "quasi-steady"`` of the dive): a deviation that is constant over the 60 ms
  cavity window moves the hull and its cavity together. (Ours; a modelling approximation of the
  delay for the gain only: the plan itself stays delay-aware.)
- **Sampled data.** Per period T the correction is a constant rate v added to the plan's rates:
  e_{k+1} = Phi_k e_k + Gamma_k v_k with [Phi Gamma] from the matrix exponential of
  [[A, B], [0, 0]] T; the gains from the backward Riccati recursion over the plan's remaining
  periods with Q = diag(1/s^2) on the deviations (s: 1 cm, 0.1 m/s, 0.05 deg, 0.05 deg,
  0.5 deg/s, 0.1 deg, 0.1 deg) and R = diag(1/r^2), r = the rate bounds; terminal weight 10 Q.
- **Commands.** Over the period the deflection command is the plan's plus the deviation the fins
  have now plus v tau (continuous with the flown deflection), with v limited so that the rate
  stays inside its bound and the deflection inside its bound (the actuator would saturate it
  anyway; the command itself respects them).
"""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
from scipy.linalg import expm

from ..manoeuvres.dive import _dive_functions

_DEG = math.pi / 180.0
#: deviation scales of the LQR's state weight (y, V, Theta, theta, omega, delta_N, delta_F)
Q_SCALE = np.array([0.01, 0.1, 0.05 * _DEG, 0.05 * _DEG, 0.5 * _DEG, 0.1 * _DEG, 0.1 * _DEG])
TERMINAL_WEIGHT = 10.0
#: the control weight R = diag(1 / (R_SCALE x rate bound)^2)
R_SCALE = 1.0


class Linearisation:
    """A(x, u, p), B(x, u, p) of the horizon's dynamics with the quasi-steady cavity, for the
    7 states y, V, Theta, theta, omega, delta_N, delta_F (x position dropped). One CasADi
    Function, built once per horizon."""

    def __init__(self, horizon):
        cfg = replace(horizon.config, cavity="quasi-steady")
        dyn, _ = _dive_functions(cfg)
        x = ca.SX.sym("x", 8)
        u = ca.SX.sym("u", 2)
        names = ("thrust", "contact_width", "bias_V", "bias_Theta", "bias_omega", "slope_V",
                 "slope_Theta", "slope_omega")
        ps = ca.SX.sym("p", len(names))
        p = {k: ps[i] for i, k in enumerate(names)}
        f = dyn(0.0, [x[i] for i in range(8)], [u[0], u[1]], None, p)
        alpha = x[4] - x[3] + x[7]
        f = list(f)
        f[2] = f[2] + p["bias_V"] + p["slope_V"] * alpha
        f[3] = f[3] + p["bias_Theta"] + p["slope_Theta"] * alpha
        f[5] = f[5] + p["bias_omega"] + p["slope_omega"] * alpha
        fv = ca.vertcat(*f)[1:]
        xs = x[1:]
        self.names = names
        self.fn = ca.Function("guidance_lin", [x, u, ps],
                              [ca.jacobian(fv, xs), ca.jacobian(fv, u)])

    def __call__(self, x8, u2, params: dict):
        pv = [float(params[k]) for k in self.names]
        A, B = self.fn(np.asarray(x8, dtype=float), np.asarray(u2, dtype=float), pv)
        return np.asarray(A, dtype=float), np.asarray(B, dtype=float)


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
    parameters ``params``), its gains on the control periods from ``t_start`` to the plan's end.
    :meth:`piece` is the corrected command over one period."""

    def __init__(self, lin: Linearisation, plan, t0: float, params: dict, period: float,
                 t_start: float, bounds):
        self.plan, self.t0, self.T = plan, float(t0), float(period)
        self.b = bounds
        tl0 = max(0.0, t_start - t0)
        n = max(1, int(math.ceil((float(plan.tf) - tl0) / period)))
        self.tl = tl0 + period * np.arange(n)
        Phis, Gams = [], []
        for tl in self.tl:
            tm = min(tl + 0.5 * period, float(plan.tf))
            xm = np.asarray(plan.state(tm), dtype=float).reshape(-1)
            um = np.asarray(plan.control(tm), dtype=float).reshape(-1)
            A, B = lin(xm, um, params)
            Phi, Gam = discretise(A, B, period)
            Phis.append(Phi)
            Gams.append(Gam)
        Q = np.diag(1.0 / Q_SCALE ** 2)
        R = np.diag(1.0 / (R_SCALE * np.array([bounds.rate_N_max, bounds.rate_F_max])) ** 2)
        self.K = tvlqr_gains(Phis, Gams, Q, R, TERMINAL_WEIGHT * Q)

    def gain(self, t: float) -> np.ndarray:
        k = int(np.clip(np.floor((t - self.t0 - self.tl[0]) / self.T + 1e-6), 0,
                        len(self.K) - 1))
        return self.K[k]

    def piece(self, t: float, x_est6, delta_flown) -> tuple[_CorrectedPlan, np.ndarray]:
        """The command from loop time t for one period: (a plan-like piece for the loop's
        command, whose ``state(tl)[:, 6:8]`` are the deflections at t + tl, and the rate
        correction v)."""
        tl = float(np.clip(t - self.t0, 0.0, float(self.plan.tf)))
        xp = np.asarray(self.plan.state(tl), dtype=float).reshape(-1)
        e = np.concatenate([np.asarray(x_est6, dtype=float)[1:6] - xp[1:6],
                            np.asarray(delta_flown, dtype=float) - xp[6:8]])
        v = -self.gain(t) @ e
        # the rate stays inside its bound over the period (plan rate + v), and the deflection
        # at the period's end inside its bound
        rmax = np.array([self.b.rate_N_max, self.b.rate_F_max])
        dmax = np.array([self.b.delta_N_max, self.b.delta_F_max])
        tt = np.linspace(tl, min(tl + self.T, float(self.plan.tf)), 6)
        ur = np.asarray(self.plan.control(tt), dtype=float).reshape(-1, 2)
        v = np.clip(v, -rmax - ur.min(axis=0), rmax - ur.max(axis=0))
        v = np.where(np.abs(v) > rmax, 0.0, v)  # a plan already at its rate bound: no room
        end = np.asarray(self.plan.state(tt[-1]), dtype=float).reshape(-1)[6:8] + e[5:7] \
            + v * (tt[-1] - tl)
        over = np.abs(end) > dmax
        if over.any() and tt[-1] > tl:  # cut v so that the deflection ends on its bound
            lim = (np.sign(end) * dmax - (end - v * (tt[-1] - tl))) / (tt[-1] - tl)
            v = np.where(over, lim, v)
        return _CorrectedPlan(self.plan, tl, e[5:7], v), v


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
