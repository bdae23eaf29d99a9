"""Parametric sensitivities from the KKT system (``Solution.sensitivity()``) against central
finite differences of re-solved NLPs (tight IPOPT tolerance, warm-started from the optimum),
on the validation problems made parametric and on the paper's 10 m dive (the dive problem is
built by supercav.manoeuvres.dive, used read-only)."""

import math

import casadi as ca
import numpy as np
import pytest

from supercav.tdgpm import Mesh, OptimalControlProblem, Solver

TIGHT = {"ipopt.tol": 1e-12}
REL = 1e-6  # agreement with the finite differences (relative)


def _fd(solver, sol, name, rel_step=1e-4):
    """Central differences of (objective, T, x) in one parameter, re-solving warm from sol."""
    p = dict(sol.parameters)
    h = rel_step * max(abs(p[name]), 1e-3)
    out = []
    for sign in (1, -1):
        q = dict(p)
        q[name] = p[name] + sign * h
        r = solver.solve(q, guess=sol)
        assert r.success, (name, sign, r.status)
        out.append(r)
    a, b = out
    return ((a.objective - b.objective) / (2 * h), (a.boundary_times - b.boundary_times) / (2 * h),
            (a.x - b.x) / (2 * h))


def _check(solver, sol, names, x_tol=REL):
    sens = sol.sensitivity(names)
    for k in names:
        dj, dT, dx = _fd(solver, sol, k)
        assert sens.objective[k] == pytest.approx(dj, rel=REL, abs=1e-9), k
        np.testing.assert_allclose(sens.T[k], dT, rtol=REL, atol=1e-9 * max(1, abs(dT).max()))
        scale = max(1.0, float(np.abs(dx).max()))
        assert np.abs(sens.x[k] - dx).max() <= x_tol * scale, (k, np.abs(sens.x[k] - dx).max())
    return sens


def brachistochrone_p():
    return OptimalControlProblem(
        n_states=3, n_controls=1,
        dynamics=lambda t, x, u, past, p: [x[2] * ca.sin(u[0]), -x[2] * ca.cos(u[0]),
                                           p["g"] * ca.cos(u[0])],
        terminal_cost=lambda t0, x0, tf, xf, p: tf, t0=0.0, tf=(0.5, 10.0),
        initial_state=[0.0, 10.0, 0.0], final_state=lambda p: [p["xf"], 5.0, None],
        control_bounds=([math.radians(0.01)], [math.radians(179.9)]),
        parameters={"g": 9.80665, "xf": 10.0})


def test_brachistochrone_sensitivity_is_the_closed_form_and_finite_differences():
    solver = Solver(brachistochrone_p(), Mesh(breaks=(0.0, 0.5, 1.0), nodes=10), options=TIGHT)
    sol = solver.solve()
    assert sol.success
    sens = _check(solver, sol, ["g", "xf"])
    # every time of the brachistochrone scales as 1 / sqrt(g): dT/dg = -T / (2 g)
    assert sens.tf["g"] == pytest.approx(-sol.tf / (2 * 9.80665), rel=1e-9)
    assert sens.objective["g"] == pytest.approx(sens.tf["g"], rel=1e-12)
    # the final position is the bound: d x_f / d xf = (1, 0, .)
    assert sens.x["xf"][-1, :2] == pytest.approx([1.0, 0.0], abs=1e-9)  # bound FD step
    assert sens.x["g"][0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)  # fixed start


def delay_a_p():
    """Delay problem A with the delayed term's coefficient c and the history value h0."""
    return OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past, p: [t * x[0] + p["c"] * past(t - 1.0)[0] + u[0]],
        history=lambda s, p: [p["h0"]],
        running_cost=lambda t, x, u, p: x[0] ** 2 + u[0] ** 2,
        t0=0.0, tf=2.0, initial_state=lambda p: [p["h0"]], parameters={"c": 1.0, "h0": 1.0})


def test_delay_problem_a_sensitivity_matches_finite_differences():
    from supercav.tdgpm.problems import DELAY_A_J

    solver = Solver(delay_a_p(), Mesh.delay_aligned(1.0, 0.0, 2.0, nodes=10), options=TIGHT)
    sol = solver.solve()
    assert sol.success and sol.objective == pytest.approx(DELAY_A_J, rel=1e-9)
    sens = _check(solver, sol, ["c", "h0"])
    # J is quadratic in the (linear) problem's data scale: J(h0) = h0^2 J(1), dJ/dh0 = 2 J
    assert sens.objective["h0"] == pytest.approx(2 * sol.objective, rel=1e-9)


def delay_c_p():
    """Delay problem C (free final time) with the delay tau and the target x_f."""
    return OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past, p: [-past(t - p["tau"])[0] + u[0]],
        history=lambda s, p: [1.0],
        running_cost=lambda t, x, u, p: u[0] ** 2,
        terminal_cost=lambda t0, x0, tf, xf, p: tf,
        t0=0.0, tf=(0.55, 2.0), initial_state=[1.0], final_state=lambda p: [p["xf"]],
        parameters={"tau": 0.5, "xf": 0.0})


def test_free_time_delay_problem_sensitivity_matches_finite_differences():
    from supercav.tdgpm.problems import DELAY_C_J, DELAY_C_T

    solver = Solver(delay_c_p(), Mesh(breaks=[0.5], nodes=16, absolute=True), options=TIGHT)
    sol = solver.solve()
    assert sol.success
    assert sol.tf == pytest.approx(DELAY_C_T, rel=1e-6)
    assert sol.objective == pytest.approx(DELAY_C_J, rel=1e-6)
    _check(solver, sol, ["tau", "xf"])


def bang_bang_p():
    """The minimum-time double integrator with the control bound a as a parameter (active at
    almost every node)."""
    return OptimalControlProblem(
        n_states=2, n_controls=1, dynamics=lambda t, x, u, past, p: [x[1], u[0]],
        terminal_cost=lambda t0, x0, tf, xf, p: tf, t0=0.0, tf=(1.0, 5.0),
        initial_state=[1.0, 0.5], final_state=[0.0, 0.0],
        control_bounds=lambda p: ([-p["a"]], [p["a"]]), parameters={"a": 1.0})


def test_active_control_bound_sensitivity_matches_finite_differences():
    solver = Solver(bang_bang_p(), Mesh(breaks=(0.0, 0.3, 0.6, 1.0), nodes=6), options=TIGHT)
    sol = solver.solve()
    assert sol.success
    sens = _check(solver, sol, ["a"])
    assert sens.active[1] > 6  # the bound is active at nodes: the envelope term carries dJ/da
    assert sens.tf["a"] < 0


def test_sensitivity_refuses_foreign_or_failed_solutions():
    solver = Solver(bang_bang_p(), Mesh(breaks=(0.0, 0.5, 1.0), nodes=5))
    sol = solver.solve()
    other = Solver(bang_bang_p(), Mesh(breaks=(0.0, 0.5, 1.0), nodes=5))
    with pytest.raises(ValueError, match="not one of this solver"):
        other.sensitivity(sol)
    with pytest.raises(ValueError, match="unknown parameter"):
        sol.sensitivity(["q"])
    failed = solver.solve(options={"ipopt.max_iter": 1})
    assert not failed.success
    with pytest.raises(ValueError, match="did not converge"):
        failed.sensitivity()


def test_dive_sensitivities_match_finite_differences():
    """The paper's 10 m dive (N = 5 then N = 20): dt_f / d depth, d speed (the trim's thrust and
    deflections held: they are parameters of their own) and d deflection bound."""
    from supercav.manoeuvres.dive import DiveConfig, DivePlanner

    planner = DivePlanner(DiveConfig(mesh="paper", ipopt_options=tuple(TIGHT.items())))
    sol = planner.solve(depth=10.0).solution
    assert sol.success
    solver = planner.solvers[-1]
    names = ["depth", "speed", "delta_N_max", "delta_F_max"]
    sens = sol.sensitivity(names)
    assert sens.objective == pytest.approx(sens.tf, rel=1e-9)  # the dive minimises t_f
    for k in names:
        dj, dT, _dx = _fd(solver, sol, k)
        assert sens.tf[k] == pytest.approx(dT[-1], rel=REL), k
    assert sens.tf["depth"] > 0 and sens.tf["delta_N_max"] < 0
