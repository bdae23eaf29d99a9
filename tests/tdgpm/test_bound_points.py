"""Bounds between the LG nodes: ``bound_points`` (state polynomial at interior points) and
``bound_controls`` (the Bernstein coefficients of the control interpolant: bounded everywhere) on
a jerk-limited rest-to-rest move whose minimum time is known in closed form (bang-bang jerk,
acceleration on its bound)."""

import numpy as np
import pytest
from scipy.optimize import brentq

from supercav.tdgpm import Mesh, OptimalControlProblem, solve
from supercav.tdgpm.problems import jerk_limited_move

A_MAX, J_MAX, DIST = 1.0, 4.0, 1.0


def _s_curve_time() -> float:
    """Minimum time of x''' = j, |j| <= J_MAX, |x''| <= A_MAX, rest to rest over DIST: jerk
    +J, 0, -J, -J, 0, +J with ramps A_MAX / J_MAX and two holds T1 at +-A_MAX (distance
    integrated exactly, T1 by root finding)."""
    tr = A_MAX / J_MAX

    def dist(t1):
        x = v = a = 0.0
        for j, d in ((J_MAX, tr), (0.0, t1), (-J_MAX, tr), (-J_MAX, tr), (0.0, t1), (J_MAX, tr)):
            x += v * d + a * d * d / 2 + j * d ** 3 / 6
            v += a * d + j * d * d / 2
            a += j * d
        return x - DIST

    return 4 * tr + 2 * brentq(dist, 0.0, 10.0)


def _problem() -> OptimalControlProblem:
    return jerk_limited_move(DIST, 10.0, A_MAX, J_MAX)


MESH = Mesh(breaks=tuple(np.linspace(0.0, 1.0, 7)), nodes=5)


def _max_between(sol):
    t = np.linspace(sol.t0, sol.tf, 6001)
    acc = np.abs(sol.state(t)[:, 2]).max()
    jerk = np.abs(sol.control(t)[:, 0]).max()
    # the flown jerk: the slope of the acceleration polynomial (x' = u, the same polynomial)
    slope = np.abs(np.gradient(sol.state(t)[:, 2], t)).max()
    return acc, jerk, slope


def test_closed_form_time():
    assert _s_curve_time() == pytest.approx(2.2655644370746, rel=1e-12)


def test_nodes_only_overshoots_between_the_nodes():
    sol = solve(_problem(), MESH)
    assert sol.success
    acc, jerk, _ = _max_between(sol)
    assert jerk > 1.1 * J_MAX  # what bound_controls is for (acc: 1.0002, small here)


def test_state_and_control_bounds_between_the_nodes():
    t_star = _s_curve_time()
    states_only = solve(_problem(), MESH, bound_points=8)
    both = solve(_problem(), MESH, bound_points=16, bound_controls=True)
    assert states_only.success and both.success
    acc1, jerk1, _ = _max_between(states_only)
    acc2, jerk2, slope2 = _max_between(both)
    assert acc1 < 1.01 * A_MAX and jerk1 > 1.1 * J_MAX
    assert acc2 < 1.01 * A_MAX and jerk2 < J_MAX * (1 + 1e-6)  # Bernstein hull: everywhere
    assert slope2 == pytest.approx(jerk2, rel=1e-3)  # the flown rate is the interpolant
    # a smaller feasible set on the same mesh: no faster, and within 1 % of the closed form
    # (the hull is conservative: 2.2881 s on 6 x 5 nodes, 0.99 % over)
    assert both.tf >= states_only.tf - 1e-9
    assert t_star - 1e-3 < both.tf < 1.01 * t_star


def test_bound_controls_converges_to_the_closed_form():
    fine = Mesh(breaks=tuple(np.linspace(0.0, 1.0, 25)), nodes=5)
    sol = solve(_problem(), fine, bound_points=8, bound_controls=True)
    assert sol.success
    coarse = solve(_problem(), MESH, bound_points=8, bound_controls=True)
    t_star = _s_curve_time()
    assert abs(sol.tf - t_star) < 0.5 * abs(coarse.tf - t_star)
    assert _max_between(sol)[1] < J_MAX * (1 + 1e-6)


def test_bernstein_coefficients_reproduce_the_interpolant():
    from supercav.tdgpm.nodes import bernstein_basis, bernstein_from_nodes, interpolate, lg_nodes

    rng = np.random.default_rng(3)
    for n in (1, 4, 5, 12):
        tau, _ = lg_nodes(n)
        vals = rng.normal(size=n)
        beta = bernstein_from_nodes(tau) @ vals
        t = np.linspace(-1.0, 1.0, 301)
        p = bernstein_basis(t, n) @ beta
        np.testing.assert_allclose(p, interpolate(tau, vals, t), atol=1e-10)
        assert p.max() <= beta.max() + 1e-12 and p.min() >= beta.min() - 1e-12  # hull


def test_bound_controls_must_be_boolean():
    with pytest.raises(ValueError, match="bound_controls"):
        solve(_problem(), MESH, bound_points=2, bound_controls=1)


def test_path_constraints_between_the_nodes():
    """|x' + x''/4| <= 0.3 as a path constraint (reads x and u-driven states): with bound_path
    it holds between the nodes too, and the optimum is no faster."""
    def prob():
        p = _problem()
        return OptimalControlProblem(
            n_states=3, n_controls=1, dynamics=p.dynamics, terminal_cost=p.terminal_cost,
            t0=0.0, tf=(0.1, 10.0), initial_state=[0.0, 0.0, 0.0], final_state=[DIST, 0.0, 0.0],
            state_bounds=p.state_bounds, control_bounds=p.control_bounds,
            path_constraints=lambda t, x, u: [x[1] + 0.25 * x[2]], path_bounds=([-0.6], [0.6]))

    def g_max(sol):
        t = np.linspace(sol.t0, sol.tf, 6001)
        x = sol.state(t)
        return np.abs(x[:, 1] + 0.25 * x[:, 2]).max()

    nodes = solve(prob(), MESH, bound_points=16, bound_controls=True)
    between = solve(prob(), MESH, bound_points=16, bound_controls=True, bound_path=True)
    assert nodes.success and between.success
    assert g_max(between) < 0.6 * (1 + 2e-3) < g_max(nodes)
    assert between.tf >= nodes.tf - 1e-9
