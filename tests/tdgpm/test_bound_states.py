"""``bound_states``: the bounds of chosen states held on the Bernstein coefficients of their
segment polynomials, so they hold everywhere between the nodes (exact and conservative), on a
jerk-limited rest-to-rest move with a velocity limit whose node-bounded optimum overshoots the
acceleration bound between the nodes by ~12 %; and on a delay problem through the FATROP stage
layout."""

from dataclasses import replace

import numpy as np
import pytest

from supercav.tdgpm import Mesh, OptimalControlProblem, Solver, solve
from supercav.tdgpm.nodes import bernstein_basis, bernstein_from_nodes, interpolate, lg_nodes
from supercav.tdgpm.problems import delay_problem_a, jerk_limited_move

A_MAX, J_MAX, V_MAX, DIST = 1.0, 4.0, 0.5, 1.0
X_MIN_A = 0.341  # above the free optimum's minimum 0.2412 of delay problem A
MESH = Mesh(breaks=tuple(np.linspace(0.0, 1.0, 7)), nodes=5)
EXACT = {"ipopt.bound_relax_factor": 0.0}  # IPOPT relaxes bounds by 1e-8 (relative) by default


def _problem() -> OptimalControlProblem:
    return jerk_limited_move(DIST, V_MAX, A_MAX, J_MAX)


def _fine(sol, k=20001):
    return sol.state(np.linspace(sol.t0, sol.tf, k))


def test_degree_n_state_coefficients_reproduce_the_polynomial():
    rng = np.random.default_rng(5)
    for N in (2, 5, 9):
        tau, _ = lg_nodes(N)
        pts = np.concatenate([[-1.0], tau])
        vals = rng.normal(size=N + 1)
        beta = bernstein_from_nodes(pts) @ vals
        t = np.linspace(-1.0, 1.0, 401)
        np.testing.assert_allclose(bernstein_basis(t, N + 1) @ beta, interpolate(pts, vals, t),
                                   atol=1e-10)
        # the end coefficients are the end values: the point bounds hold them
        assert beta[0] == pytest.approx(vals[0], abs=1e-12)
        assert beta[-1] == pytest.approx(interpolate(pts, vals, np.array([1.0]))[0], abs=1e-10)


def test_node_bounds_overshoot_between_the_nodes():
    sol = solve(_problem(), MESH)
    assert sol.success
    x = _fine(sol)
    assert np.abs(sol.x[:, 2]).max() <= A_MAX * (1 + 1e-7)  # at the nodes: held
    assert np.abs(x[:, 2]).max() > 1.1 * A_MAX  # between them: 11.9 % over


def test_bound_states_hold_everywhere():
    nodes = solve(_problem(), MESH, options=EXACT)
    held = solve(_problem(), MESH, bound_states=(1, 2), options=EXACT)
    assert nodes.success and held.success
    x = _fine(held)
    assert x[:, 1].max() <= V_MAX + 1e-9
    assert np.abs(x[:, 2]).max() <= A_MAX + 1e-9
    # a smaller feasible set on the same mesh: no faster; the hull is conservative but close
    # (2.7750 s against 2.7443 s at node bounds on 6 x 5; a 24 x 5 mesh gives 2.7519 s)
    assert held.tf >= nodes.tf - 1e-9
    assert held.tf < 1.02 * nodes.tf
    # only the chosen states: the acceleration is free between the nodes with (1,) alone
    vel_only = solve(_problem(), MESH, bound_states=(1,), options=EXACT)
    xv = _fine(vel_only)
    assert xv[:, 1].max() <= V_MAX + 1e-9 < np.abs(xv[:, 2]).max() - 0.05


def test_bound_states_converge_with_the_mesh():
    """The conservatism of the hull vanishes with the mesh: 24 x 5 is closer to the 24 x 5
    optimum with 16 sampled bound points per segment than 6 x 5 is."""
    fine = Mesh(breaks=tuple(np.linspace(0.0, 1.0, 25)), nodes=5)
    ref = solve(_problem(), fine, bound_points=16)
    a = solve(_problem(), fine, bound_states=(1, 2))
    b = solve(_problem(), MESH, bound_states=(1, 2))
    assert ref.success and a.success and b.success
    assert a.tf >= ref.tf - 1e-6  # sampling is weaker than the hull
    assert abs(a.tf - ref.tf) < 0.2 * abs(b.tf - ref.tf)


def test_bound_states_on_the_stage_layout_same_optimum():
    ipopt = Solver(_problem(), MESH, bound_states=(1, 2)).solve()
    fat = Solver(_problem(), MESH, bound_states=(1, 2), backend="fatrop")
    sol = fat.solve()
    assert fat.fallback_reason is None and sol.stats["backend"] == "fatrop"
    assert sol.objective == pytest.approx(ipopt.objective, rel=1e-8)


def test_bound_states_with_a_delay():
    """Delay problem A (x' = t x + x(t - 1) + u, J = int x^2 + u^2; free minimum x = 0.241)
    with x >= 0.341: at node bounds the optimum dips 7.8e-4 below it between the nodes, with
    bound_states it holds everywhere, at a slightly higher cost."""
    mesh = Mesh(breaks=(0.0, 0.25, 0.5, 0.75, 1.0), nodes=5)
    q = replace(delay_problem_a(), state_bounds=([X_MIN_A], [10.0]))
    nodes = solve(q, mesh, options=EXACT)
    held = solve(q, mesh, bound_states=(0,), options=EXACT)
    assert nodes.success and held.success
    assert _fine(nodes)[:, 0].min() < X_MIN_A - 5e-4
    assert _fine(held)[:, 0].min() >= X_MIN_A - 1e-9
    assert nodes.objective <= held.objective < nodes.objective * 1.001


@pytest.mark.parametrize("bad", [(3,), (-1,), (1, 1), 1, "1", (True,), (0.5,)])
def test_bound_states_must_be_distinct_state_indices(bad):
    with pytest.raises(ValueError, match="bound_states"):
        solve(_problem(), MESH, bound_states=bad)
