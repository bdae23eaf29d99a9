"""The reusable Solver: parametric re-solves equal fresh builds, with no rebuild."""

from __future__ import annotations

import casadi as ca
import pytest

TIGHT = {"ipopt.tol": 1e-12}


def _problem_a(k: float | None = None):
    """Delay problem A with the coefficient of x(t - 1) as a runtime parameter ``k`` (None:
    the same number as a plain constant, no parameters)."""
    from supercav.tdgpm import OptimalControlProblem

    if k is None:
        return OptimalControlProblem(
            n_states=1, n_controls=1,
            dynamics=lambda t, x, u, past, p: [t * x[0] + p["k"] * past(t - 1.0)[0] + u[0]],
            history=lambda s, p: [1.0], running_cost=lambda t, x, u, p: x[0] ** 2 + u[0] ** 2,
            t0=0.0, tf=2.0, initial_state=lambda p: [p["x0"]],
            parameters={"k": 1.0, "x0": 1.0})
    return OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [t * x[0] + k * past(t - 1.0)[0] + u[0]],
        history=lambda s: [1.0], running_cost=lambda t, x, u: x[0] ** 2 + u[0] ** 2,
        t0=0.0, tf=2.0, initial_state=[1.0])


def test_defaults_reproduce_problem_a():
    from supercav.tdgpm import Mesh, Solver
    from supercav.tdgpm.problems import DELAY_A_J

    sol = Solver(_problem_a(), Mesh(breaks=[0, 0.5, 1], nodes=12)).solve()
    assert sol.success
    assert sol.objective == pytest.approx(DELAY_A_J, rel=1e-10)


def test_parametric_resolve_matches_fresh_build_without_rebuild():
    from supercav.tdgpm import Mesh, Solver, solve

    mesh = Mesh(breaks=[0, 0.5, 1], nodes=10)
    solver = Solver(_problem_a(), mesh, options=TIGHT)
    prev = None
    for k in (0.5, 1.0, 1.7, -0.3):
        sol = solver.solve(parameters={"k": k}, guess=prev)
        fresh = solve(_problem_a(k), mesh=mesh, options=TIGHT)
        assert sol.success and fresh.success
        assert sol.objective == pytest.approx(fresh.objective, rel=1e-8)
        assert sol.timings["build"] == 0.0
        prev = sol
    assert solver.rebuilds == 0
    # a parametric boundary value
    sol = solver.solve(parameters={"x0": 2.0})
    assert sol.initial_state[0] == pytest.approx(2.0)


def test_warm_start_from_own_solution_is_fast_and_equal():
    from supercav.tdgpm import Mesh, Solver

    solver = Solver(_problem_a(), Mesh(breaks=[0, 0.5, 1], nodes=10), options=TIGHT)
    a = solver.solve(parameters={"k": 1.0})
    b = solver.solve(parameters={"k": 1.05}, guess=a)
    c = solver.solve(parameters={"k": 1.05})
    assert b.success and c.success
    assert b.objective == pytest.approx(c.objective, rel=1e-9)
    assert b.iterations <= c.iterations
    assert b._extra["solver"] is solver  # the warm path (same NLP, primal + dual start)


def test_parameter_errors():
    from supercav.tdgpm import OptimalControlProblem, Solver

    ocp = _problem_a()
    solver = Solver(ocp, 6)
    with pytest.raises(ValueError, match="unknown parameter 'q'"):
        solver.solve(parameters={"q": 1.0})
    with pytest.raises(ValueError, match=r"parameters\['k'\] must be a number"):
        solver.solve(parameters={"k": True})
    with pytest.raises(ValueError, match="dynamics must accept 5 positional arguments"):
        OptimalControlProblem(n_states=1, n_controls=1,
                              dynamics=lambda t, x, u, past: [u[0]], parameters={"k": 1.0})
    with pytest.raises(ValueError, match="unknown parameter 'kk'"):
        OptimalControlProblem(n_states=1, n_controls=1,
                              dynamics=lambda t, x, u, past, p: [p["kk"] * u[0]],
                              parameters={"k": 1.0})


def test_future_and_non_finite_values_are_refused():
    from supercav.tdgpm import OptimalControlProblem, solve

    fut = OptimalControlProblem(n_states=1, n_controls=1,
                                dynamics=lambda t, x, u, past: [past(t + 0.1)[0] + u[0]],
                                running_cost=lambda t, x, u: u[0] ** 2, initial_state=[1.0])
    with pytest.raises(ValueError, match="s must not exceed t"):
        solve(fut, mesh=5)
    nan = OptimalControlProblem(n_states=1, n_controls=1,
                                dynamics=lambda t, x, u, past: [ca.log(x[0] - 5.0) + u[0]],
                                running_cost=lambda t, x, u: u[0] ** 2, initial_state=[1.0])
    with pytest.raises(ValueError, match="dynamics returned a non-finite value"):
        solve(nan, mesh=5)


def test_solve_mesh_auto_reports_history_and_meets_problem_a():
    """solve(mesh="auto"): the adaptive loop through the one-call entry point, with a runtime
    parameter passed through to the solves and to the error estimate."""
    from supercav.tdgpm import solve
    from supercav.tdgpm.problems import DELAY_A_J

    sol = solve(_problem_a(), mesh="auto", tolerance=1e-9, parameters={"k": 1.0})
    assert sol.success
    assert sol.objective == pytest.approx(DELAY_A_J, rel=1e-9)
    assert len(sol.mesh_history) >= 1
    assert sol.mesh_history[-1].max_error <= 1e-9
    assert sol.max_violation_rel <= 1e-9
    other = solve(_problem_a(), mesh="auto", tolerance=1e-8, parameters={"k": 0.5})
    fresh = solve(_problem_a(0.5), mesh="auto", tolerance=1e-8)
    assert other.objective == pytest.approx(fresh.objective, rel=1e-8)
    with pytest.raises(ValueError, match="mesh must be"):
        solve(_problem_a(), mesh="adaptive")


def test_per_solve_options_without_rebuild():
    """IPOPT options for one call (e.g. an iteration cap in a control loop): honoured, and the
    next call without them is back to the build's options; no rebuild."""
    from supercav.tdgpm import Solver
    from supercav.tdgpm.problems import brachistochrone

    solver = Solver(brachistochrone(), 12)
    capped = solver.solve(options={"ipopt.max_iter": 2})
    assert not capped.success and capped.status == "Maximum_Iterations_Exceeded"
    full = solver.solve()
    assert full.success and full.timings["build"] == 0.0
    with pytest.raises(ValueError, match="options must be a dict"):
        solver.solve(options=[("ipopt.max_iter", 2)])


def _free_time_delay_problem():
    """Minimum time x: 0 -> 1 with x' = u + x(t - 0.1) / 2, |u| <= 1 (history 0): a fixed delay
    with a free final time, so a solution far from the build guess's tf moves the delayed
    times into other segments (the windows must be widened)."""
    import numpy as np

    from supercav.tdgpm import Mesh, OptimalControlProblem

    ocp = OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [u[0] + 0.5 * past(t - 0.1)[0]],
        history=lambda s: [0.0], terminal_cost=lambda t0, xa, tf, xb: tf,
        t0=0.0, tf=(0.05, 10.0), initial_state=[0.0], final_state=[1.0],
        control_bounds=([-1.0], [1.0]))
    guess = {"t": np.array([0.0, 4.0]), "x": np.array([[0.0], [1.0]]),
             "u": np.array([[0.25], [0.25]]), "tf": 4.0}
    return ocp, Mesh(breaks=np.linspace(0, 1, 17), nodes=4), guess


def test_window_widening_respects_the_cpu_cap():
    """Without a cap (or with a generous one) the solve widens its windows once and converges
    to the same optimum; with a cap spent by the first IPOPT run it does not rebuild (the cap
    bounds the whole call) and says so, and the next uncapped solve still converges."""
    from supercav.tdgpm import Solver

    ocp, mesh, guess = _free_time_delay_problem()
    free = Solver(ocp, mesh, guess=guess, margin=0)
    ref = free.solve(guess=guess)
    assert ref.success and free.rebuilds == 1 and ref.timings["build"] > 0
    # independent check: the optimum is u = 1 throughout (x' > 0 grows with u), so t_f is
    # where x' = 1 + x(t - 0.1)/2, x = 0 before 0, reaches 1: method of steps, explicit Euler
    dt, lag = 1e-5, 10000
    xs = [0.0]
    while xs[-1] < 1.0:
        xs.append(xs[-1] + dt * (1.0 + 0.5 * (xs[-1 - lag] if len(xs) > lag else 0.0)))
    assert ref.tf == pytest.approx((len(xs) - 1) * dt, abs=1e-4)
    roomy = Solver(ocp, mesh, guess=guess, margin=0)
    sol = roomy.solve(guess=guess, options={"ipopt.max_cpu_time": 30.0})
    assert sol.success and roomy.rebuilds == 1
    assert sol.tf == pytest.approx(ref.tf, rel=1e-6)
    capped = Solver(ocp, mesh, guess=guess, margin=0)
    sol = capped.solve(guess=guess, options={"ipopt.max_cpu_time": 1e-4})
    assert not sol.success and capped.rebuilds == 0
    if sol.status == "Delayed_Time_Outside_Window":
        assert "CPU cap was spent" in sol.message
    again = capped.solve(guess=guess)
    assert again.success and again.tf == pytest.approx(ref.tf, rel=1e-6)
