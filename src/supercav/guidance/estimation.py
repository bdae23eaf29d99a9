"""State estimation and the model correction learned from the loop's prediction errors."""

from __future__ import annotations

import numpy as np

from .config import _DEG


class _ModelCorrection:
    """Recursive least squares (forgetting factor ``lam`` per sample) of the model correction
    z' += b_z + a_z alpha, z = (V, Theta, omega), from one sample per converged period:
    regressor (1, alpha / alpha_max) at the plan's mean angle of attack over the period, target
    the correction the plan used plus its prediction error / period. ``mode`` "bias" fits b
    only, "none" nothing. The covariance is capped (no wind-up while alpha sits still)."""

    P0 = 10.0  # initial covariance (normalised regressor): the first samples dominate the prior

    #: floors of the residuals' running standard deviation (V' [m/s^2], Theta' [rad/s],
    #: omega' [rad/s^2]) for the outlier test (ours: 1.2-2x the median one-period prediction
    #: error rates of the noise-free acceptance case, 0.01, 0.07 deg/s, 12 deg/s^2;
    #: docs/guidance.md)
    SCALE_FLOOR = np.array([0.02, 0.1 * _DEG, 15.0 * _DEG])
    WARMUP = 3  # samples always taken before the outlier test starts

    #: prior scale of the correction per output (V' [m/s^2], Theta' [rad/s], omega' [rad/s^2];
    #: ours, the size of the acceptance case's errors, docs/guidance.md): with measurement noise
    #: of per-sample standard deviation s_z, output z starts from the covariance
    #: min(P0, (PRIOR_z / s_z)^2) and is capped there (a Bayesian weighting of the noisy samples
    #: against the prior 0); without noise every output has P0 (unweighted least squares)
    PRIOR = np.array([1.0, 0.3 * _DEG, 500.0 * _DEG])

    def __init__(self, mode: str, lam: float, alpha_scale: float,
                 outlier_sigma: float | None = None, outlier_run: int = 6, noise_rate=None):
        self.mode, self.lam, self.scale = mode, float(lam), float(alpha_scale)
        k = 2 if mode == "affine" else 1
        self.theta = np.zeros((k, 3))
        nr = np.zeros(3) if noise_rate is None else np.asarray(noise_rate, dtype=float)
        self.noise_rate = nr
        self.p0 = np.array([self.P0 if v <= 0 else min(self.P0, (self.PRIOR[z] / v) ** 2)
                            for z, v in enumerate(nr)])
        self.P = np.stack([np.eye(k) * v for v in self.p0])
        self.samples = 0
        self.gate, self.run_max = outlier_sigma, int(outlier_run)
        self.var = np.zeros(3)  # running mean square of the residuals of the taken samples
        self.run = 0  # skipped samples in a row
        self.skipped = 0

    def _phi(self, alpha: float) -> np.ndarray:
        return np.array([1.0, alpha / self.scale]) if self.mode == "affine" else np.ones(1)

    def value(self, alpha: float) -> np.ndarray:
        """The correction (V' [m/s^2], Theta' [rad/s], omega' [rad/s^2]) at ``alpha``."""
        return self._phi(alpha) @ self.theta

    def update(self, alpha: float, error_rate, used) -> bool:
        """One sample at mean incidence ``alpha``: the plan's prediction error / period (3
        values) on top of the correction ``used`` by that plan (3 values). With an outlier
        threshold, a sample whose residual exceeds it (in running standard deviations, floored
        by SCALE_FLOOR) is skipped as a transient disturbance unless it is the ``outlier_run``-th
        in a row. Returns whether the sample was taken."""
        if self.mode == "none":
            return True
        phi = self._phi(alpha)
        innovation = np.asarray(used, dtype=float) + np.asarray(error_rate, dtype=float) \
            - phi @ self.theta
        if self.gate is not None and self.samples >= self.WARMUP:
            sd = np.sqrt(np.maximum(self.var, self.SCALE_FLOOR ** 2))
            if np.max(np.abs(innovation) / sd) > self.gate:
                self.run += 1
                if self.run < self.run_max:  # a transient: not learned
                    self.skipped += 1
                    return False
                self.var = innovation ** 2  # it persists: a new level, learned from now on
        self.run = 0
        self.var = innovation ** 2 if self.samples == 0 else \
            self.lam * self.var + (1.0 - self.lam) * innovation ** 2
        n = phi.size
        for z in range(3):  # one recursive least squares per output (own prior and cap)
            P = self.P[z]
            Pphi = P @ phi
            k = Pphi / (self.lam + phi @ Pphi)
            self.theta[:, z] += k * innovation[z]
            P = (P - np.outer(k, Pphi)) / self.lam
            tr = np.trace(P)
            if tr > self.p0[z] * n:
                P *= self.p0[z] * n / tr
            self.P[z] = P
        self.samples += 1
        return True

    def coefficients(self, shrink: bool | str = False) -> tuple[np.ndarray, np.ndarray]:
        """(biases b (3), slopes a per rad of alpha (3)) for :meth:`RecedingHorizon.parameters`.
        ``shrink``: each coefficient times s^2 / (s^2 + var), s = PRIOR of its output, var its
        estimate's variance (one sample's noise variance from the configured measurement noise
        times its covariance entry); no shrinking without measurement noise."""
        th = self.theta
        if shrink and np.any(self.noise_rate > 0) and self.samples:
            s2 = self.noise_rate ** 2  # per output: one sample's noise variance
            var = np.stack([np.diag(self.P[z]) for z in range(3)], axis=1) * s2[None, :]
            if shrink == "telescoped":
                # the samples' noise telescopes (the error of one period's measurement enters
                # that sample +, the next one -): over n_eff samples the estimate's variance
                # is the independent-noise one / n_eff (docs/guidance.md)
                var = var / max(1.0, min(float(self.samples), 1.0 / (1.0 - self.lam)))
            th = th * (self.PRIOR ** 2)[None, :] / ((self.PRIOR ** 2)[None, :] + var)
        b = th[0]
        a = th[1] / self.scale if self.mode == "affine" else np.zeros(3)
        return b, a


class _StateFilter:
    """One scalar Kalman filter per measured state (depth, speed, path angle, pitch, pitch
    rate; ours, a diagonal simplification): the prediction is the applied plan's state at the
    measurement time (the planner's corrected model from the previous estimate under the
    applied deflections), its variance grows by ``q**2`` per control period, the measurement's
    variance is ``r**2`` (the configured noise). With r = 0 the gain is 1: the estimate is the
    measurement. x (index 0) is not measured and not filtered."""

    def __init__(self, r, q):
        self.r2 = np.asarray(r, dtype=float) ** 2
        self.q2 = np.asarray(q, dtype=float) ** 2
        self.P = None
        self.x = None

    def update(self, y, prediction=None, periods: float = 1.0) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        if self.P is None or prediction is None:  # no prediction: the measurement
            self.P, self.x = self.r2.copy(), y.copy()
            return self.x.copy()
        pred = np.asarray(prediction, dtype=float)
        Pm = self.P + self.q2 * max(periods, 1e-6)
        gain = np.where(self.r2 > 0.0, Pm / np.where(self.r2 > 0, Pm + self.r2, 1.0), 1.0)
        self.x = pred + gain * (y - pred)
        self.x[0] = y[0]
        self.P = (1.0 - gain) * Pm
        self.gain = gain
        return self.x.copy()


