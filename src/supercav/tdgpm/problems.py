"""Benchmark optimal control problems with known optima, for tests, examples and users.

Each function returns an :class:`OptimalControlProblem`; the constants beside them are the
published or closed-form optima (docs/tdgpm_validation.md re-derives every one independently).
"""

from __future__ import annotations

import math

import casadi as ca

from .problem import OptimalControlProblem

__all__ = [
    "G_STANDARD",
    "BRACHISTOCHRONE_TF",
    "DELAY_A_J",
    "DELAY_B_J",
    "DELAY_C_T",
    "DELAY_C_J",
    "brachistochrone",
    "delay_problem_a",
    "delay_problem_b",
    "delay_problem_c",
    "jerk_limited_move",
    "bryson_denham",
    "lq_free_end",
    "lq_fixed_end",
    "BRYSON_DENHAM_J",
]

G_STANDARD = 9.80665  # m/s^2, standard gravity (Dymos brachistochrone example)
BRACHISTOCHRONE_TF = 1.8016031  # s, Dymos brachistochrone example (cycloid: 1.80160312245)
DELAY_A_J = 4.79679868772  # method-of-steps optimum of problem A (PROPT 4.7961085: not converged)
DELAY_B_J = 3.295748385666  # exact optimum of problem B
DELAY_C_T = 0.6851869460255  # s, optimal final time of problem C (closed form)
DELAY_C_J = 0.8539402549029  # optimum of problem C (closed form)


def brachistochrone(g: float = G_STANDARD) -> OptimalControlProblem:
    """Minimum time from (0, 10) to x = 10, y = 5 under gravity, final speed free (Dymos data):
    x' = v sin(theta), y' = -v cos(theta), v' = g cos(theta), theta in [0.01, 179.9] deg."""
    return OptimalControlProblem(
        n_states=3, n_controls=1,
        dynamics=lambda t, x, u, past: [x[2] * ca.sin(u[0]), -x[2] * ca.cos(u[0]),
                                        g * ca.cos(u[0])],
        terminal_cost=lambda t0, x0, tf, xf: tf,
        t0=0.0, tf=(0.5, 10.0),
        initial_state=[0.0, 10.0, 0.0], final_state=[10.0, 5.0, None],
        control_bounds=([math.radians(0.01)], [math.radians(179.9)]),
    )


def delay_problem_a() -> OptimalControlProblem:
    """x' = t x + x(t - 1) + u, x = 1 for t <= 0, J = int_0^2 (x^2 + u^2): J* = DELAY_A_J."""
    return OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [t * x[0] + past(t - 1.0)[0] + u[0]],
        history=lambda s: [1.0],
        running_cost=lambda t, x, u: x[0] ** 2 + u[0] ** 2,
        t0=0.0, tf=2.0, initial_state=[1.0],
    )


def delay_problem_b() -> OptimalControlProblem:
    """x' = x(t - 1) + u, x = 1 on [-1, 0], J = int_0^2 (x^2 + u^2): J* = DELAY_B_J."""
    return OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [past(t - 1.0)[0] + u[0]],
        history=lambda s: [1.0],
        running_cost=lambda t, x, u: x[0] ** 2 + u[0] ** 2,
        t0=0.0, tf=2.0, initial_state=[1.0],
    )


def delay_problem_c() -> OptimalControlProblem:
    """Free final time: minimise T + int_0^T u^2, x' = -x(t - 1/2) + u, x = 1 for t <= 0,
    x(T) = 0: T* = DELAY_C_T, J* = DELAY_C_J."""
    return OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [-past(t - 0.5)[0] + u[0]],
        history=lambda s: [1.0],
        running_cost=lambda t, x, u: u[0] ** 2,
        terminal_cost=lambda t0, x0, tf, xf: tf,
        t0=0.0, tf=(0.55, 2.0), initial_state=[1.0], final_state=[0.0],
    )


# Double integrator x'' = u, |u| <= 1, from (x, v) = (1, 1/2) to (0, 0) in minimum time.
# Closed form (u = -1 then +1): switch t1 = v0 + sqrt(v0^2/2 + x0), T* = 2 t1 - v0, so
# t1 = 1/2 + sqrt(9/8) = 1.5606601717798212 and T* = 1/2 + 3/sqrt(2) = 2.6213203435596424.
# (x0, v0) = (1, 0) would switch at exactly T/2, on a break of any even uniform mesh.
BANG_BANG_T1 = 0.5 + math.sqrt(9.0 / 8.0)  # s, switch time
BANG_BANG_T = 0.5 + 3.0 / math.sqrt(2.0)  # s, minimum time


def bang_bang() -> OptimalControlProblem:
    """x'' = u, |u| <= 1, (x, v) from (1, 1/2) to (0, 0), minimise tf: T* = BANG_BANG_T, one
    switch at BANG_BANG_T1."""
    return OptimalControlProblem(
        n_states=2, n_controls=1,
        dynamics=lambda t, x, u, past: [x[1], u[0]],
        terminal_cost=lambda t0, x0, tf, xf: tf,
        t0=0.0, tf=(1.0, 5.0), initial_state=[1.0, 0.5], final_state=[0.0, 0.0],
        control_bounds=([-1.0], [1.0]),
    )


def jerk_limited_move(dist: float = 1.0, v_max: float = 10.0, a_max: float = 1.0,
                      j_max: float = 4.0) -> OptimalControlProblem:
    """x''' = j, |j| <= j_max, |x'| <= v_max, |x''| <= a_max, rest to rest over ``dist``,
    minimise tf: the bang-bang jerk move whose acceleration rides its bound (the between-node
    bound tests' problem; its minimum time in closed form in tests/tdgpm/test_bound_points.py)."""
    return OptimalControlProblem(
        n_states=3, n_controls=1,
        dynamics=lambda t, x, u, past: [x[1], x[2], u[0]],
        terminal_cost=lambda t0, x0, tf, xf: tf, t0=0.0, tf=(0.1, 10.0),
        initial_state=[0.0, 0.0, 0.0], final_state=[dist, 0.0, 0.0],
        state_bounds=([-10.0, -v_max, -a_max], [10.0, v_max, a_max]),
        control_bounds=([-j_max], [j_max]))


BRYSON_DENHAM_J = 4.0  # J* = 4 / (9 l) for l = 1/9 (Bryson & Ho, Applied Optimal Control, 3.11)


def bryson_denham(ell: float = 1.0 / 9.0) -> OptimalControlProblem:
    """x' = v, v' = u, (x, v) from (0, 1) to (0, -1) on [0, 1], x <= ell, J = 1/2 int u^2:
    J* = 4 / (9 ell) for ell <= 1/6 (boundary arc on [3 ell, 1 - 3 ell])."""
    return OptimalControlProblem(
        n_states=2, n_controls=1,
        dynamics=lambda t, x, u, past: [x[1], u[0]],
        running_cost=lambda t, x, u: 0.5 * u[0] ** 2,
        t0=0.0, tf=1.0, initial_state=[0.0, 1.0], final_state=[0.0, -1.0],
        state_bounds=([None, None], [ell, None]))


def lq_free_end() -> OptimalControlProblem:
    """min 1/2 int_0^1 (x^2 + u^2), x' = u, x(0) = 1, x(1) free: J* = tanh(1) / 2,
    costate sinh(1 - t) / cosh(1)."""
    return OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [u[0]],
        running_cost=lambda t, x, u: 0.5 * (x[0] ** 2 + u[0] ** 2),
        t0=0.0, tf=1.0, initial_state=[1.0])


def lq_fixed_end() -> OptimalControlProblem:
    """min 1/2 int_0^1 (x^2 + u^2), x' = -x + u, x(0) = 1, x(1) = 0 (closed form by the matrix
    exponential, tests/tdgpm/test_classic.py)."""
    return OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [-x[0] + u[0]],
        running_cost=lambda t, x, u: 0.5 * (x[0] ** 2 + u[0] ** 2),
        t0=0.0, tf=1.0, initial_state=[1.0], final_state=[0.0])
