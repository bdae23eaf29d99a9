"""The FATROP backend on the stage layout (stages.py): the same optimum as IPOPT to 1e-8
(relative) where FATROP converges, and where it cannot take the NLP or does not converge the
engine says so and the result is IPOPT's."""

import math

import casadi as ca
import numpy as np
import pytest

from supercav.tdgpm import Mesh, OptimalControlProblem, Solver, problems

pytestmark = pytest.mark.skipif(not ca.has_nlpsol("fatrop"), reason="no fatrop plugin")
TOL = {"ipopt.tol": 1e-10}


def _both(ocp, mesh, **kw):
    out = {}
    for be in ("ipopt", "fatrop"):
        s = Solver(ocp, mesh, backend=be, options=TOL, **kw)
        out[be] = (s, s.solve())
    return out


CASES = {
    "brachistochrone, 4 x 6": (problems.brachistochrone, Mesh(breaks=(0, .25, .5, .75, 1),
                                                               nodes=6)),
    "delay A, aligned 2 x 8": (problems.delay_problem_a, Mesh.delay_aligned(1.0, 0.0, 2.0, 8)),
    "delay A, 3 x 6 (register)": (problems.delay_problem_a,
                                  Mesh(breaks=(0, 1 / 3, 2 / 3, 1), nodes=6)),
    "delay C, free tf": (problems.delay_problem_c, Mesh(breaks=[0.5], nodes=16, absolute=True)),
    "bang-bang, 3 x 6": (problems.bang_bang, Mesh(breaks=(0, .3, .6, 1), nodes=6)),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_fatrop_gives_the_ipopt_optimum(name):
    make, mesh = CASES[name]
    res = _both(make(), mesh)
    (_si, a), (sf, b) = res["ipopt"], res["fatrop"]
    assert sf.fallback_reason is None
    assert a.success and b.success
    assert b.stats["backend"] == "fatrop" and a.stats["backend"] == "ipopt"
    assert b.objective == pytest.approx(a.objective, rel=1e-8)
    assert b.tf == pytest.approx(a.tf, rel=1e-8)
    np.testing.assert_allclose(b.x, a.x, atol=1e-6 * max(1.0, np.abs(a.x).max()))
    # the multipliers mapped back from the stage layout give the same costates
    np.testing.assert_allclose(b.costate, a.costate, atol=1e-5 * max(1.0, np.abs(a.costate).max()))


def test_stage_layout_carries_the_delayed_segments_in_a_shift_register():
    from supercav.tdgpm.stages import stage_layout

    s = Solver(problems.delay_problem_a(), Mesh(breaks=(0, 1 / 3, 2 / 3, 1), nodes=6),
               backend="fatrop")
    lay = stage_layout(s.transcription)
    n, nT = 1, 2
    assert lay.N == 3
    # stage 0: the start point and the times; later stages also the register of the
    # segments their delayed values read (7 points of a 6-node segment each)
    assert lay.nx[0] == n + nT and lay.nx[1] > n + nT and lay.nx[-1] == n + nT
    assert all(nu == 6 * (1 + 1) + 6 * s.transcription.trace.n_z for nu in lay.nu[:-1])
    # the layout is a permutation plus copies: every original variable once, copies on top
    assert np.unique(lay.home).size == s.transcription.n_w
    assert lay.n_v == s.transcription.n_w + lay.n_copies
    w = np.random.default_rng(0).normal(size=s.transcription.n_w)
    assert np.array_equal(lay.to_v(w)[lay.home], w)


def test_a_terminal_cost_coupling_the_first_and_last_stage_falls_back_to_ipopt(capfd):
    ocp = OptimalControlProblem(
        n_states=1, n_controls=1, dynamics=lambda t, x, u, past: [u[0]],
        running_cost=lambda t, x, u: u[0] ** 2,
        terminal_cost=lambda t0, x0, tf, xf: (xf[0] - 2 * x0[0] - 1) ** 2 + x0[0] ** 2,
        t0=0.0, tf=1.0, initial_state=[None])
    s = Solver(ocp, Mesh(breaks=(0, .5, 1), nodes=4), backend="fatrop")
    assert s.fallback_reason is not None and "couples stages" in s.fallback_reason
    assert "backend fatrop cannot take this NLP" in capfd.readouterr().err
    sol = s.solve()
    ref = Solver(ocp, Mesh(breaks=(0, .5, 1), nodes=4)).solve()
    assert sol.success and sol.stats["backend"] == "ipopt"
    assert sol.objective == pytest.approx(ref.objective, rel=1e-12)


@pytest.mark.parametrize("make, mesh", [
    (problems.brachistochrone, 20),
    (problems.bryson_denham, 30)])
def test_a_solve_fatrop_does_not_converge_is_solved_by_ipopt(capfd, make, mesh):
    """The brachistochrone and Bryson-Denham on one segment: FATROP does not converge (return
    flag 1 after 1 and after its iteration cap; measured), so the solve falls back. (Delay
    problems A on two relative and B on two aligned segments, this test's cases before, were
    FATROP's missing-inequality failure: with the inactive wide bounds they converge,
    test_backend_equality.py.)"""
    s = Solver(make(), mesh, backend="fatrop", fatrop_options={"max_iter": 20})
    sol = s.solve()
    assert sol.success and sol.stats["backend"] == "ipopt"
    assert "did not converge" in sol.stats["fatrop_fallback"]
    assert "falls back to IPOPT" in capfd.readouterr().err
    ref = Solver(make(), mesh).solve()
    assert sol.objective == pytest.approx(ref.objective, rel=1e-12)


def test_fatrop_on_the_dive_coarse_stage():
    """The paper's 10 m dive, first stage (N = 5), both at the default tolerance 1e-8: the same
    t_f as IPOPT to 1e-8 (measured 2e-13; with tol 1e-10 IPOPT ends Solved_To_Acceptable_Level
    and FATROP does not converge)."""
    from supercav.manoeuvres.dive import DiveConfig, dive_parameters, dive_problem, initial_guess
    from supercav.vehicle import trim

    cfg = DiveConfig(depth=10.0)
    tr = trim()
    prob = dive_problem(cfg, tr)
    g0 = initial_guess(cfg, tr)
    pk = dive_parameters(cfg, tr, 0)
    out = {}
    for be in ("ipopt", "fatrop"):
        s = Solver(prob, cfg.nodes[0], guess=g0, parameters=pk, backend=be)
        out[be] = s.solve(pk, guess=g0)
    a, b = out["ipopt"], out["fatrop"]
    assert a.success and b.success and b.stats["backend"] == "fatrop"
    assert b.tf == pytest.approx(a.tf, rel=1e-8)
    assert math.isfinite(b.objective)


def test_an_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="backend must be one of ipopt, fatrop"):
        Solver(problems.bang_bang(), 5, backend="hpipm")
