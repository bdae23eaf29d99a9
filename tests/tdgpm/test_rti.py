"""The real-time iteration (supercav.tdgpm.rti): one exact-Hessian SQP step per call, warm from
a primal-dual point. Iterated from a nearby point it converges to IPOPT's optimum (solved here
with a tight tolerance and no bound relaxation) on the validation problems, a time-delay problem
with a free final time and the dive's first stage, superlinearly; a linear-quadratic problem is
solved by one step; the deadline and the QP's active set are checked."""

import numpy as np
import pytest
import scipy.sparse as sp

from supercav.tdgpm import Mesh, RealTimeIteration, Solver
from supercav.tdgpm import problems as P
from supercav.tdgpm.rti import RTI_CONVERGED, RTI_DEADLINE, RTI_STEP, qp_active_set

TIGHT = {"ipopt.tol": 1e-12, "ipopt.bound_relax_factor": 0.0}


def _near(sol, scale_x=1.01, scale_u=0.99, scale_tf=1.01):
    """A dict guess near ``sol``: its states, controls and final time scaled."""
    t = np.linspace(sol.t0, sol.tf, 200)
    g = {"t": t, "x": sol.state(t) * scale_x, "u": sol.control(t) * scale_u}
    if scale_tf != 1.0:
        g["tf"] = sol.tf * scale_tf
    return g


def _iterate(S, start, parameters=None, steps=8):
    sol, res = start, []
    for _ in range(steps):
        sol = S.rti(parameters, guess=sol)
        assert sol.status == RTI_STEP and sol.success, sol.stats["rti"]
        res.append(sol.stats["rti"].kkt_residual)
    return sol, np.array(res)


CASES = {
    "brachistochrone": (P.brachistochrone, Mesh(breaks=(0, .25, .5, .75, 1), nodes=6)),
    "delay_a": (P.delay_problem_a, Mesh(breaks=(0, .5, 1), nodes=8)),
    "delay_b": (P.delay_problem_b, Mesh(breaks=(0, .5, 1), nodes=8)),
    "delay_c": (P.delay_problem_c, Mesh(breaks=(0, .5, 1), nodes=8)),
    "bang_bang": (P.bang_bang, Mesh(breaks=tuple(np.linspace(0, 1, 5)), nodes=5)),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_iterated_rti_converges_to_the_ipopt_optimum(name):
    make, mesh = CASES[name]
    S = Solver(make(), mesh)
    ref = S.solve(options=TIGHT)
    assert ref.success
    # the multipliers of the optimum, the primal point moved (a shifted plan)
    start = S.with_primal(ref, _near(ref))
    sol, res = _iterate(S, start)
    assert sol.objective == pytest.approx(ref.objective, rel=1e-8)
    assert res[-1] < 1e-9
    np.testing.assert_allclose(sol.x, ref.x, atol=1e-6 * (1 + np.abs(ref.x).max()))


@pytest.mark.parametrize("name", ["brachistochrone", "delay_c", "bang_bang"])
def test_the_contraction_is_superlinear(name):
    """Full-step exact-Hessian SQP: the KKT residual's ratios fall step by step (superlinear,
    measured 9e-4 -> 8e-4 -> 6e-7 on the brachistochrone) until the floor (~1e-14)."""
    make, mesh = CASES[name]
    S = Solver(make(), mesh)
    ref = S.solve(options=TIGHT)
    _sol, res = _iterate(S, S.with_primal(ref, _near(ref)), steps=6)
    live = res[res > 1e-10]
    assert live.size >= 3
    ratios = live[1:] / live[:-1]
    assert np.all(np.diff(ratios) < 0)  # the rate improves every step
    assert ratios[-1] < 1e-3


@pytest.mark.parametrize("name", ["brachistochrone", "delay_c", "bang_bang"])
def test_the_contraction_is_quadratic(name):
    """e_{k+1} <= C e_k^2 with one constant C = 50 for every step above the floor (measured
    e_{k+1} / e_k^2: brachistochrone 0.014, 13, 12; delay C 19, 0.003, 11; bang-bang 0.04,
    0.07, 0.5)."""
    make, mesh = CASES[name]
    S = Solver(make(), mesh)
    ref = S.solve(options=TIGHT)
    _sol, res = _iterate(S, S.with_primal(ref, _near(ref)), steps=4)
    for a, b in zip(res[:-1], res[1:], strict=True):
        if a > 1e-10:
            assert b <= 50.0 * a * a


def test_a_linear_quadratic_problem_is_solved_by_one_step():
    """Delay problem B is linear-quadratic (x' = x(t - 1) + u, J = int x^2 + u^2): its QP is the
    NLP, so one step from ANY point with zero multipliers lands on the optimum."""
    make, mesh = CASES["delay_b"]
    S = Solver(make(), mesh)
    ref = S.solve(options=TIGHT)
    sol = S.rti(guess=_near(ref, 1.3, 0.5, 1.0))
    assert sol.success
    assert sol.objective == pytest.approx(ref.objective, rel=1e-10)
    assert sol.objective == pytest.approx(P.DELAY_B_J, rel=1e-6)


def test_rti_follows_a_parameter_change_on_the_dive_first_stage():
    """The paper's 10 m dive, N = 5 stage: from the 10 m optimum, RTI steps at 10.5 m reach the
    10.5 m optimum of IPOPT (tight) to 1e-8, the delayed reads inside their windows."""
    from supercav.manoeuvres.dive import DiveConfig, dive_parameters, dive_problem, initial_guess
    from supercav.vehicle import trim

    cfg = DiveConfig(depth=10.0)
    tr = trim()
    prob = dive_problem(cfg, tr)
    g0 = initial_guess(cfg, tr)
    p0 = dive_parameters(cfg, tr, 0)
    S = Solver(prob, cfg.nodes[0], guess=g0, parameters=p0)
    ref = S.solve(p0, guess=g0, options=TIGHT)
    q = dict(p0, depth=10.5)
    target = S.solve(q, guess=ref, options=TIGHT)
    assert ref.success and target.success
    sol, res = _iterate(S, ref, q, steps=5)
    assert sol.objective == pytest.approx(target.objective, rel=1e-8)
    assert sol.stats["rti"].windows_ok
    assert res[3] < 1e-6 < res[1]


def test_iterate_stops_at_the_tolerance_and_the_deadline():
    make, mesh = CASES["brachistochrone"]
    S = Solver(make(), mesh)
    ref = S.solve(options=TIGHT)
    rti = RealTimeIteration(S)
    sol = rti.iterate(guess=S.with_primal(ref, _near(ref)), tol=1e-9)
    assert sol.status == RTI_CONVERGED
    steps = sol.stats["rti_steps"]
    assert 3 <= len(steps) <= 6 and steps[-1].kkt_residual <= 1e-9
    assert sol.objective == pytest.approx(ref.objective, rel=1e-9)
    # a deadline below the predicted step time: the step is not started, the point is kept
    assert rti.predicted_cpu() > 0
    late = rti.step(guess=sol, deadline_cpu_s=0.0)
    assert late.status == RTI_DEADLINE and not late.success
    np.testing.assert_array_equal(late.primal, sol.primal)
    # the result of a step warm-starts an IPOPT solve of the same solver
    assert S.owns(sol)
    again = S.solve(guess=sol)
    assert again.success and again.iterations <= 3


def test_the_qp_active_set_solves_an_indefinite_qp_with_a_convex_reduced_hessian():
    """min x0^2 - x1^2 s.t. x1 = 1 + x0 / 2, -1 <= x0 <= 0.1: H indefinite, positive on the
    constraint's null space (reduced f = 3/4 x0^2 - x0 - 1, minimum at x0 = 2/3), so the
    optimum is on the upper bound x0 = 0.1 with multipliers lam_g = 2.1, lam_x0 = +0.85
    (closed form; CasADi's sign: positive at an upper bound)."""
    H = sp.csc_matrix(np.diag([2.0, -2.0]))
    A = sp.csc_matrix(np.array([[-0.5, 1.0]]))
    d, la, lx, it, status = qp_active_set(H, np.zeros(2), A, [1.0], [1.0], [-1.0, -np.inf],
                                          [0.1, np.inf])
    assert status == "solved" and it == 2  # x0 = 2/3 first, then the bound is added
    np.testing.assert_allclose(d, [0.1, 1.05], atol=1e-12)
    np.testing.assert_allclose(la, [2.1], atol=1e-9)
    np.testing.assert_allclose(lx, [0.85, 0.0], atol=1e-9)


@pytest.mark.parametrize("name", ["delay_a", "delay_c"])
def test_the_condensed_qp_gives_the_full_qps_step(name):
    """The lifted delayed values eliminated (sparse condensing, J_RE diagonal) or kept in the
    QP: the same step and multipliers, from the same moved optimum (issue 20 point 4)."""
    make, mesh = CASES[name]
    S = Solver(make(), mesh)
    ref = S.solve(options=TIGHT)
    start = S.with_primal(ref, _near(ref))
    a = RealTimeIteration(S).step(guess=start)
    b = RealTimeIteration(S, condense=False).step(guess=start)
    assert a.success and b.success
    wa, wb = a._extra["w"], b._extra["w"]
    np.testing.assert_allclose(wa, wb, rtol=0, atol=1e-10 * (1 + np.abs(wb).max()))
    la, lb = a._extra["lam_g"], b._extra["lam_g"]
    np.testing.assert_allclose(la, lb, rtol=0, atol=1e-8 * (1 + np.abs(lb).max()))
