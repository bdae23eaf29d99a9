"""hp-adaptive mesh refinement (supercav.tdgpm.adaptive): accuracy against known optima, the
error estimate and the between-node feasibility check against independent computations."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from supercav.tdgpm import Mesh, OptimalControlProblem, solve
from supercav.tdgpm.adaptive import (
    AdaptiveResult,
    ProblemEvaluator,
    adaptive_solve,
    assess,
)

# the bang-bang minimum-time problem and its closed form (switch BB_T1, time BB_T)
from supercav.tdgpm.problems import BANG_BANG_T as BB_T
from supercav.tdgpm.problems import BANG_BANG_T1 as BB_T1
from supercav.tdgpm.problems import bang_bang


def test_bang_bang_closed_form():
    # the closed form above: the u = -1 arc then the u = +1 arc reach the origin at T*
    x1 = 1.0 + 0.5 * BB_T1 - BB_T1**2 / 2
    v1 = 0.5 - BB_T1
    d = BB_T - BB_T1
    assert abs(x1 + v1 * d + d**2 / 2) < 1e-14
    assert abs(v1 + d) < 1e-14


# ------------------------------------------------------------------------------------ accuracy
def test_problem_a_to_1e9(R):
    r = adaptive_solve(R.make_problem_a(), tolerance=1e-8, delays=[1.0])
    assert isinstance(r, AdaptiveResult)
    assert r.success and r.status == "mesh tolerance met", r.message
    # J* = 4.79679868772 (method of steps; conftest reproduces it with solve_bvp)
    assert abs(r.solution.objective - R.J_A) / R.J_A < 1e-9
    assert r.history[0].breaks[1] == pytest.approx(1.0, abs=1e-15)  # t0 + tau
    assert r.history[-1].max_error <= 1e-8
    assert r.history[0].max_error > 1e3 * r.history[-1].max_error


def test_problem_c_free_time_to_1e6(R):
    r = adaptive_solve(R.make_problem_c(), tolerance=1e-6, delays=[0.5])
    assert r.success, r.message
    sol = r.solution
    # T* = 0.6851869460255, J* = 0.8539402549029 (closed form, conftest)
    assert abs(sol.tf - R.T_C) / R.T_C < 1e-6
    assert abs(sol.objective - R.J_C) / R.J_C < 1e-6
    # breaks at t0 + tau (the state's kink) and at tf - tau (the control's kink), re-aligned
    assert np.min(np.abs(sol.breaks - 0.5)) < 1e-12
    assert np.min(np.abs(sol.breaks - (sol.tf - 0.5))) < 1e-6 * sol.tf
    assert r.history[-1].delay_misalignment <= 1e-6


def test_bang_bang_minimum_time_to_1e5():
    r = adaptive_solve(bang_bang(), tolerance=1e-6)
    assert r.success, r.message
    sol = r.solution
    assert abs(sol.tf - BB_T) / BB_T < 1e-5
    # a break was put at the switch (equal-impulse estimate, then moved onto it)
    assert np.min(np.abs(sol.breaks - BB_T1)) < 1e-5
    # the between-node violation was reported and refinement removed it
    first, last = r.history[0], r.history[-1]
    assert first.max_violation_rel > 1e-2 and first.violation_where.startswith("u[0]")
    assert last.max_violation_rel <= 1e-6
    # and the control stays within its bounds on a fine grid of the final solution
    t = np.linspace(sol.t0, sol.tf, 5001)
    assert np.max(np.abs(sol.control(t))) <= 1.0 + 1e-5


# ------------------------------------------------------------------ the error estimate
def _true_state_errors(R, ref_a, history):
    """Relative state error against the solve_bvp reference of the solve on each recorded mesh."""
    t = np.linspace(0.0, 2.0, 401)
    x_ref, _u = R.mos_state(ref_a, t)
    out = []
    for h in history:
        mesh = (Mesh(breaks=h.breaks[1:-1], nodes=h.nodes, absolute=True) if h.absolute else
                Mesh(breaks=np.array(h.breaks) / 2.0, nodes=h.nodes))
        sol = solve(R.make_problem_a(), mesh=mesh)
        out.append(np.max(np.abs(sol.state(t)[:, 0] - x_ref)) / (1 + np.max(np.abs(x_ref))))
    return np.array(out)


def test_estimate_tracks_true_error_on_delay_consistent_meshes(R, ref_a):
    """Breaks at 0.3 T, 0.7 T miss the kink at t = 1; the delay (found in the dynamics) adds
    t0 + tau and the images b +- tau of every break, so every segment sees one smooth past."""
    r = adaptive_solve(R.make_problem_a(), tolerance=1e-9,
                       initial_mesh=Mesh(breaks=[0.0, 0.3, 0.7, 1.0], nodes=4))
    assert r.success, r.message
    np.testing.assert_allclose(r.history[0].breaks, [0.0, 0.4, 0.6, 1.0, 1.4, 1.6, 2.0],
                               atol=1e-12)
    est = np.array([h.max_error for h in r.history])
    true = _true_state_errors(R, ref_a, r.history)
    # measured: estimates 1.3e-5, 2.6e-13 against true errors 1.3e-5, 2.2e-13
    assert np.all(est / true < 5) and np.all(true / est < 5), (est, true)
    assert np.all(np.diff(est) < 0)
    assert abs(r.solution.objective - R.J_A) / R.J_A < 1e-9


def test_estimate_decreases_without_delay_breaks(R, ref_a):
    """The same start with delays=(): algebraic convergence, and the limit of the estimate."""
    mesh0 = Mesh(breaks=[0.0, 0.3, 0.7, 1.0], nodes=4)
    r = adaptive_solve(R.make_problem_a(), tolerance=1e-6, initial_mesh=mesh0, delays=())
    assert r.success, r.message
    est = np.array([h.max_error for h in r.history])
    assert len(est) >= 4
    assert np.all(est[1:] <= 1.1 * est[:-1]), est  # (10 % slack) decreases every iteration
    assert est[-1] < est[0] / 1e3
    # the kink at t = 1 made the ph rule bisect a segment whose degree raise did not pay
    assert any("nonsmooth" in h.action for h in r.history)
    # the estimate measures how well the collocated state satisfies the dynamics along the
    # collocated control; it does not see that the control itself is off where the delayed
    # values straddle a break (measured: estimate 6.6e-7, true state error 2.3e-5)
    true = _true_state_errors(R, ref_a, r.history[-1:])
    assert true[0] > 10 * est[-1]


@pytest.mark.parametrize("mesh", [Mesh(breaks=[0.0, 0.25, 0.5, 0.75, 1.0], nodes=4),
                                  Mesh(nodes=20)])
def test_violation_reported_matches_a_dense_check(mesh):
    ocp = bang_bang()
    sol = solve(ocp, mesh=mesh)
    segs = assess(ocp, sol)
    reported = max(s.violation for s in segs)
    dense = 0.0
    for a, b in zip(sol.breaks[:-1], sol.breaks[1:], strict=True):
        t = np.linspace(a, b - 1e-12 * (b - a), 4001)
        dense = max(dense, float(np.max(np.abs(sol.control(t))) - 1.0))
    assert dense > 1e-2  # the control polynomial overshoots its bound between the nodes
    assert 0.8 * dense <= reported <= dense + 1e-9
    # relative to the bound's magnitude (|1|)
    assert max(s.violation_rel for s in segs) == pytest.approx(reported, rel=1e-12)


def test_evaluator_against_hand_dynamics(R):
    ocp = R.make_problem_a()
    sol = solve(ocp, mesh=Mesh(breaks=[0.0, 0.5, 1.0], nodes=6))
    ev = ProblemEvaluator(ocp)
    t = np.linspace(0.0, 2.0, 37)
    x, u = sol.state(t), sol.control(t)
    past = np.where(t >= 1.0, sol.state(np.maximum(t - 1.0, 0.0))[:, 0], 1.0)
    f = ev.dynamics(t, x, u, sol)
    np.testing.assert_allclose(f[:, 0], t * x[:, 0] + past + u[:, 0], rtol=0, atol=1e-13)


def test_evaluator_delayed_control_and_control_history():
    ocp = OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [-x[0] + past.control(t - 0.3)[0] * ca.cos(t)],
        control_history=lambda s: [0.5 + s],
        running_cost=lambda t, x, u: x[0] ** 2 + u[0] ** 2,
        t0=0.0, tf=1.0, initial_state=[1.0],
    )
    sol = solve(ocp, mesh=Mesh(breaks=[0.3], nodes=5, absolute=True))
    ev = ProblemEvaluator(ocp)
    t = np.linspace(0.0, 1.0, 23)
    x, u = sol.state(t), sol.control(t)
    s = t - 0.3
    ud = np.where(s >= 0.0, sol.control(np.maximum(s, 0.0))[:, 0], 0.5 + s)
    np.testing.assert_allclose(ev.dynamics(t, x, u, sol)[:, 0], -x[:, 0] + ud * np.cos(t),
                               rtol=0, atol=1e-13)


# --------------------------------------------------------------------------- limits and input
def test_iteration_limit_is_a_status_not_an_exception():
    heard: list[str] = []
    r = adaptive_solve(bang_bang(), tolerance=1e-6, max_iterations=2, progress=heard.append)
    # progress hears each mesh iteration with what its record says
    assert [h.split(":")[0] for h in heard] == ["mesh iteration 1/2", "mesh iteration 2/2"]
    for h, rec in zip(heard, r.history, strict=True):
        assert f"{rec.n_segments} segments, {sum(rec.nodes)} nodes" in h
        assert f"max error {rec.max_error:.1e}" in h and h.endswith(rec.status)
    assert not r.success
    assert r.status == "mesh tolerance not met"
    assert "after 2 iterations" in r.message
    assert len(r.history) == 2
    assert r.solution.success  # IPOPT itself converged; its status is unchanged
    assert r.solution.status == r.history[-1].status == "Solve_Succeeded"


def test_node_limit(R):
    r = adaptive_solve(R.make_problem_a(), tolerance=1e-10, max_nodes=30,
                       initial_mesh=Mesh(breaks=[0.0, 0.3, 0.7, 1.0], nodes=4))
    assert not r.success and "max_nodes=30" in r.message
    assert sum(r.history[-1].nodes) <= 30


def test_solve_fn_is_used_and_warm_started(R):
    calls = []

    def my_solve(ocp, mesh, guess=None, options=None):
        calls.append((mesh, guess, options))
        return solve(ocp, mesh, guess=guess, options=options)

    opts = {"ipopt.tol": 1e-12}
    r = adaptive_solve(R.make_problem_c(), tolerance=1e-6, delays=[0.5], solve_fn=my_solve,
                       options=opts)
    assert len(calls) == len(r.history) >= 2
    assert calls[0][1] is None
    for (_m, g, o), prev in zip(calls[1:], r.history[:-1], strict=True):
        assert g is not None and g.tf == prev.tf  # the previous Solution is the guess
        assert o == opts
    assert all(isinstance(m, Mesh) for m, _g, _o in calls)


def test_history_records(R):
    r = adaptive_solve(R.make_problem_c(), tolerance=1e-6, delays=[0.5])
    for h in r.history:
        assert len(h.breaks) == h.n_segments + 1 == len(h.nodes) + 1 == len(h.errors) + 1
        assert h.breaks[0] == h.t0 and h.breaks[-1] == pytest.approx(h.tf, rel=1e-15)
        assert h.max_error == max(h.errors)
        assert h.wall_time > 0 and h.ipopt_iterations >= 0
    assert all(h.action for h in r.history[:-1]) and r.history[-1].action == ""
    table = r.history_table()
    assert table.count("\n") == len(r.history) + 1


@pytest.mark.parametrize("kw, field", [
    ({"tolerance": 0.0}, "tolerance"),
    ({"tolerance": -1e-6}, "tolerance"),
    ({"tolerance": float("nan")}, "tolerance"),
    ({"tolerance": "small"}, "tolerance"),
    ({"delays": [0.0]}, "delays"),
    ({"delays": [-1.0]}, "delays"),
    ({"max_iterations": 0}, "max_iterations"),
    ({"max_nodes_per_segment": 3, "min_nodes": 3}, "max_nodes_per_segment"),
    ({"initial_mesh": "fine"}, "mesh"),
])
def test_bad_input(R, kw, field):
    with pytest.raises(ValueError, match=field):
        adaptive_solve(R.make_problem_a(), **kw)


def test_path_constraint_violation_is_checked_between_nodes():
    """|u| <= 1 written as a path constraint instead of control bounds: the same NLP, and the
    same between-node violation reported under "path[0]"."""
    mesh = Mesh(breaks=[0.0, 0.25, 0.5, 0.75, 1.0], nodes=4)
    ocp_u = bang_bang()
    ocp_g = OptimalControlProblem(
        n_states=2, n_controls=1,
        dynamics=lambda t, x, u, past: [x[1], u[0]],
        terminal_cost=lambda t0, x0, tf, xf: tf,
        t0=0.0, tf=(1.0, 5.0), initial_state=[1.0, 0.5], final_state=[0.0, 0.0],
        path_constraints=lambda t, x, u: [u[0]], path_bounds=([-1.0], [1.0]),
    )
    a = assess(ocp_u, solve(ocp_u, mesh=mesh))
    b = assess(ocp_g, solve(ocp_g, mesh=mesh))
    va = max(s.violation for s in a)
    vb = max(b, key=lambda s: s.violation)
    assert va > 1e-2
    assert vb.violation == pytest.approx(va, rel=1e-4)
    assert vb.violation_where.startswith("path[0]")


def test_path_constraints_of_a_delay_problem_are_evaluated_between_nodes():
    """With delayed calls in the dynamics (a constant delay and a state-dependent one) the
    between-node path values are the constraint's own, x + u computed here from the solution's
    polynomials (the delay detection once overwrote them with its Jacobian)."""
    ocp = OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [-0.5 * past(t - 0.5)[0]
                                        - 0.2 * past(t - (1 + x[0] ** 2) / 4)[0] + u[0]],
        history=lambda s: [1.0], running_cost=lambda t, x, u: x[0] ** 2 + u[0] ** 2,
        t0=0.0, tf=1.0, initial_state=[1.0],
        path_constraints=lambda t, x, u: [x[0] + u[0]], path_bounds=([-1.0], [0.4]),
    )
    sol = solve(ocp, mesh=Mesh(breaks=[0.0, 0.5, 1.0], nodes=5))
    assert sol.success
    ev = ProblemEvaluator(ocp)
    assert ev.constant_delays == (0.5,)
    t = np.linspace(0.0, 1.0, 2001)
    X, U = np.asarray(sol.state(t)).reshape(-1, 1), np.asarray(sol.control(t)).reshape(-1, 1)
    G = ev.path(t, X, U, sol)
    assert G.shape == (t.size, 1)
    np.testing.assert_allclose(G[:, 0], X[:, 0] + U[:, 0], rtol=0, atol=1e-12)
    # the bound 0.4 is active (held at the nodes): the reported between-node violation is the
    # overshoot of x + u itself on a dense grid
    over = float(np.max(X[:, 0] + U[:, 0])) - 0.4
    assert over > 1e-4
    worst = max(assess(ocp, sol, ev), key=lambda s: s.violation)
    assert worst.violation_where.startswith("path[0] > 0.4")
    assert worst.violation == pytest.approx(over, rel=2e-2)


def test_constant_delays_are_found_in_the_dynamics(R):
    assert ProblemEvaluator(R.make_problem_a()).constant_delays == (1.0,)
    assert ProblemEvaluator(R.make_problem_c()).constant_delays == (0.5,)
    # a state-dependent delay t - (1 + x^2) / 4 and an undelayed problem: none
    ocp = OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [-past(t - (1 + x[0] ** 2) / 4)[0] + u[0]],
        history=lambda s: [1.0], running_cost=lambda t, x, u: u[0] ** 2,
        t0=0.0, tf=1.0, initial_state=[1.0])
    assert ProblemEvaluator(ocp).constant_delays == ()
    assert ProblemEvaluator(bang_bang()).constant_delays == ()
    # two constant delays, one of them used twice
    ocp2 = OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [past(t - 0.3)[0] + past(t - 0.7)[0] * past(t - 0.3)[0]
                                        + u[0]],
        history=lambda s: [1.0], running_cost=lambda t, x, u: u[0] ** 2,
        t0=0.0, tf=1.0, initial_state=[1.0])
    assert ProblemEvaluator(ocp2).constant_delays == (0.3, 0.7)


def test_solver_failure_is_a_status():
    r = adaptive_solve(bang_bang(), tolerance=1e-6, options={"ipopt.max_iter": 2})
    assert not r.success and r.status == "solver failed"
    assert "iteration 0" in r.message and "Maximum_Iterations_Exceeded" in r.message
    assert len(r.history) == 1 and not r.history[0].success
    assert r.solution.status == "Maximum_Iterations_Exceeded"
