"""Legendre-Gauss nodes, the GPM differentiation matrix and polynomial interpolation.

Plain NumPy, except :func:`legendre_eval`, which also accepts CasADi symbols.

References
----------
- Benson, Thorvaldsen, Rao & Huntington, "Direct trajectory optimization and costate estimation
  via an orthogonal collocation method", JGCD 29(6), 2006 (the N x (N+1) matrix D).
- Berrut & Trefethen, "Barycentric Lagrange interpolation", SIAM Review 46(3), 2004.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "lg_nodes",
    "differentiation_matrix",
    "barycentric_weights",
    "interpolate",
    "legendre_coefficient_matrix",
    "legendre_eval",
    "legendre_basis",
    "bernstein_basis",
    "bernstein_from_nodes",
]


def _check_n(N: int) -> int:
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
        raise ValueError(f"N (number of Legendre-Gauss nodes) must be an integer >= 1, got {N!r}")
    return int(N)


def lg_nodes(N: int) -> tuple[np.ndarray, np.ndarray]:
    """Legendre-Gauss points ``tau`` (ascending, in (-1, 1)) and quadrature weights ``w``.

    The rule integrates polynomials of degree <= 2N-1 exactly on [-1, 1].
    """
    N = _check_n(N)
    tau, w = np.polynomial.legendre.leggauss(N)
    return tau, w


def barycentric_weights(points) -> np.ndarray:
    """Barycentric weights ``lambda_j = 1 / prod_{k != j} (x_j - x_k)`` (B&T eq. 3.2).

    The weights are normalised by their largest magnitude (the interpolant is invariant under a
    common factor), which avoids overflow for many points.
    """
    x = np.asarray(points, dtype=float).ravel()
    if x.size < 1:
        raise ValueError("points must contain at least one point")
    diff = x[:, None] - x[None, :]
    np.fill_diagonal(diff, 1.0)
    if np.any(diff == 0.0):
        raise ValueError("points must be distinct")
    # product of logs would be safer for huge n; for n <= a few hundred the scaled product is fine
    lam = 1.0 / np.prod(diff * (2.0 / (x.max() - x.min() if x.size > 1 else 1.0)), axis=1)
    return lam / np.max(np.abs(lam))


def _lagrange_derivative_matrix(x: np.ndarray) -> np.ndarray:
    """Square matrix Dfull[i, j] = l_j'(x_i) of the Lagrange basis on the points ``x``."""
    lam = barycentric_weights(x)
    n = x.size
    diff = x[:, None] - x[None, :]
    np.fill_diagonal(diff, 1.0)
    Dm = (lam[None, :] / lam[:, None]) / diff  # Berrut & Trefethen eq. 9.4, off-diagonal
    np.fill_diagonal(Dm, 0.0)
    Dm[np.arange(n), np.arange(n)] = -Dm.sum(axis=1)  # rows sum to zero (derivative of 1)
    return Dm


def differentiation_matrix(N: int) -> np.ndarray:
    """GPM differentiation matrix, shape (N, N+1).

    Column k is the Lagrange basis polynomial on the N+1 points {-1, tau_1..tau_N} (the initial
    point plus the LG nodes); row i is its derivative at the LG node tau_i (Benson et al. 2006,
    eq. 20). ``D @ p(points) == p'(tau)`` exactly for every polynomial p of degree <= N.
    """
    N = _check_n(N)
    tau, _ = lg_nodes(N)
    pts = np.concatenate(([-1.0], tau))
    return _lagrange_derivative_matrix(pts)[1:, :]


def interpolate(points, values, tau_eval) -> np.ndarray:
    """Barycentric Lagrange interpolation (second form, Berrut & Trefethen eq. 4.2).

    ``values`` has shape (n,) or (n, m) for n points; the result has shape ``tau_eval.shape`` or
    ``tau_eval.shape + (m,)``. Exact at the nodes (returns the nodal value there).
    """
    x = np.asarray(points, dtype=float).ravel()
    v = np.asarray(values, dtype=float)
    if v.shape[0] != x.size:
        raise ValueError(f"values must have {x.size} rows (one per point), got shape {v.shape}")
    te = np.asarray(tau_eval, dtype=float)
    shape = te.shape
    te = te.ravel()
    vv = v.reshape(x.size, -1)
    if x.size == 1:
        out = np.repeat(vv, te.size, axis=0)
    else:
        lam = barycentric_weights(x)
        diff = te[:, None] - x[None, :]
        exact = diff == 0.0
        hit = exact.any(axis=1)
        diff[exact] = 1.0
        k = lam[None, :] / diff
        k[hit] = 1.0  # rows at a node are overwritten below; avoid 0/0 there
        out = (k @ vv) / k.sum(axis=1, keepdims=True)
        if np.any(hit):
            rows, cols = np.nonzero(exact)
            out[rows] = vv[cols]
    if v.ndim == 1:
        return out.reshape(shape)
    return out.reshape(shape + (v.shape[1],))


def legendre_coefficient_matrix(points) -> np.ndarray:
    """Matrix C mapping nodal values to Legendre coefficients: ``c = C @ values``.

    For n points, ``p(tau) = sum_{k<n} c_k P_k(tau)`` is the degree n-1 interpolant. C is the
    inverse of the Legendre-Vandermonde matrix, well conditioned for Gauss-type points.
    """
    x = np.asarray(points, dtype=float).ravel()
    V = np.polynomial.legendre.legvander(x, x.size - 1)
    return np.linalg.solve(V, np.eye(x.size))


def legendre_basis(tau, n: int) -> np.ndarray:
    """P_0..P_{n-1} at the points tau, shape (len(tau), n), by the three-term recurrence
    (k+1) P_{k+1} = (2k+1) tau P_k - k P_{k-1}; plain floats for one point (the simulator's
    replays call the interpolant point by point, where NumPy's per-call overhead dominates)."""
    tau = np.atleast_1d(np.asarray(tau, dtype=float)).ravel()
    if tau.size == 1:
        x = float(tau[0])
        row = [1.0, x][:n]
        for k in range(1, n - 1):
            row.append(((2 * k + 1) * x * row[k] - k * row[k - 1]) / (k + 1))
        return np.array([row])
    return np.polynomial.legendre.legvander(tau, n - 1)


def bernstein_basis(tau, n: int) -> np.ndarray:
    """The n Bernstein polynomials of degree n-1 on [-1, 1] at the points tau, shape
    (len(tau), n): b_j(tau) = C(n-1, j) s^j (1 - s)^(n-1-j), s = (1 + tau) / 2 (Farouki 2012,
    "The Bernstein polynomial basis: a centennial retrospective", eq. 1)."""
    s = (1.0 + np.atleast_1d(np.asarray(tau, dtype=float)).ravel()) / 2.0
    d = n - 1
    j = np.arange(n)
    binom = np.array([math.comb(d, k) for k in j], dtype=float)
    return binom * s[:, None] ** j * (1.0 - s[:, None]) ** (d - j)


def bernstein_from_nodes(points) -> np.ndarray:
    """Matrix B mapping nodal values to the Bernstein coefficients of their degree n-1
    interpolant on [-1, 1]: ``beta = B @ values``. The interpolant lies in the convex hull of
    beta (Bernstein basis: non-negative, sums to 1), so ``lo <= beta <= hi`` bounds it on the
    whole interval; B is the inverse of the Bernstein-Vandermonde matrix at the points."""
    x = np.asarray(points, dtype=float).ravel()
    return np.linalg.solve(bernstein_basis(x, x.size), np.eye(x.size))


def legendre_eval(coeffs, tau):
    """Evaluate ``sum_k coeffs[k] P_k(tau)`` by the three-term recurrence, O(n) per point.

    ``coeffs`` is a sequence of n coefficients, or of n rows (each a list/array/CasADi column of m
    entries, e.g. the rows of ``C @ X``); ``tau`` is a float, a NumPy array or a CasADi scalar
    expression. Safe for symbolic tau (no division by tau - tau_j). For a NumPy ``tau`` and 2-D
    coefficients the result has shape ``tau.shape + (m,)``.
    Recurrence: (k+1) P_{k+1} = (2k+1) tau P_k - k P_{k-1} (Abramowitz & Stegun 22.7.10).
    """
    n = len(coeffs)
    if isinstance(tau, np.ndarray) and not isinstance(coeffs, list):
        c = np.asarray(coeffs, dtype=float)
        p_prev = np.ones_like(tau)
        acc = np.multiply.outer(p_prev, c[0]) if c.ndim > 1 else p_prev * c[0]
        if n == 1:
            return acc
        p = tau.copy()
        for k in range(1, n):
            acc = acc + (np.multiply.outer(p, c[k]) if c.ndim > 1 else p * c[k])
            if k + 1 < n:
                p, p_prev = ((2 * k + 1) * tau * p - k * p_prev) / (k + 1), p
        return acc
    acc = coeffs[0] * 1.0
    if n == 1:
        return acc
    p_prev = 1.0
    p = tau
    for k in range(1, n):
        acc = acc + p * coeffs[k]
        if k + 1 < n:
            p, p_prev = ((2 * k + 1) * tau * p - k * p_prev) / (k + 1), p
    return acc
