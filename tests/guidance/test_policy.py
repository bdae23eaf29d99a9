"""The fallback's building blocks (supercav.guidance.policy) against closed forms and SciPy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from supercav.guidance.policy import discretise, tvlqr_gains


def test_discretise_double_integrator():
    """x'' = v held over T: Phi = [[1, T], [0, 1]], Gamma = [T^2/2, T]."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    Phi, Gam = discretise(A, B, 0.05)
    assert Phi == pytest.approx(np.array([[1.0, 0.05], [0.0, 1.0]]), abs=1e-15)
    assert Gam.ravel() == pytest.approx([0.05 ** 2 / 2, 0.05], abs=1e-15)


def test_tvlqr_gains_converge_to_the_stationary_riccati_gain():
    """Over a long horizon the first gain of the backward recursion is the infinite-horizon
    one, from scipy's discrete algebraic Riccati solver; the closed loop is stable."""
    Phi, Gam = discretise(np.array([[0.0, 1.0], [0.72 ** 2, 0.0]]), np.array([[0.0], [1.0]]),
                          0.05)  # an unstable second-order mode (0.72 /s)
    Q, R = np.diag([100.0, 1.0]), np.array([[0.1]])
    K = tvlqr_gains([Phi] * 400, [Gam] * 400, Q, R, Q)[0]
    P = solve_discrete_are(Phi, Gam, Q, R)
    K_are = np.linalg.solve(R + Gam.T @ P @ Gam, Gam.T @ P @ Phi)
    assert K == pytest.approx(K_are, rel=1e-9)
    assert np.max(np.abs(np.linalg.eigvals(Phi - Gam @ K))) < 1.0
