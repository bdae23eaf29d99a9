"""The receding-horizon problem (supercav.guidance.horizon): exact l1 elastic end conditions."""

from __future__ import annotations

import numpy as np
import pytest

from supercav.guidance import GuidanceConfig, RecedingHorizon
from supercav.manoeuvres.dive import DiveConfig, DivePlanner


@pytest.fixture(scope="module")
def nominal5():
    dive = DiveConfig(depth=5.0)
    return dive, DivePlanner(dive).solve()


@pytest.mark.slow
def test_elastic_end_equals_the_hard_end_on_a_feasible_problem(nominal5):
    """From the nominal start the horizon problem is feasible: with exact l1 elastic end
    conditions (weights above the hard problem's end multipliers) its solution is the hard one:
    the same minimum time to 1e-8 and every slack zero to 1e-8."""
    dive, nom = nominal5
    g = GuidanceConfig()
    kw = dict(nodes=g.nodes, history_degree=g.history_degree, tol=1e-11, breaks=g.breaks,
              max_iter=500, jit=False)
    # no bound relaxation (IPOPT's default 1e-8 lets |x_i - e_i| exceed a_i by 1e-8 in each
    # path row: with the pitch's end multiplier ~17 s/rad that is 1.7e-7 s of t_f)
    exact = {"ipopt.bound_relax_factor": 0.0}
    hard = RecedingHorizon(dive, nom.trim, nom, **kw)
    hard.set_limits(None, 500, exact)
    sh = hard.solve(dict(hard.defaults), nom.solution)
    assert sh.success
    # the hard end multipliers (costates at tf) in the units of each scale
    scale = [1.0, max(dive.depth, 1.0), dive.speed, 0.05, 0.05, 0.5, dive.bounds.delta_N_max,
             dive.bounds.delta_F_max]
    nu = np.abs(np.asarray(sh.costate_tf, dtype=float).reshape(-1)[:8]) * np.array(scale)
    idx = (1, 3, 4, 5, 6, 7)
    weights = {i: 10.0 * max(float(nu[i]), 0.1) for i in idx}
    el = RecedingHorizon(dive, nom.trim, nom, elastic=weights, **kw)
    el.set_limits(None, 500, exact)
    se = el.solve(dict(el.defaults), el.augment(sh))
    assert se.success
    assert float(se.tf) == pytest.approx(float(sh.tf), abs=1e-8)
    for i, v in el.end_violation(se).items():
        assert abs(v["violation"]) < 1e-8, i
        assert abs(v["slack"]) < 1e-8, i
    xf_h = np.asarray(sh.final_state, dtype=float).reshape(-1)[:8]
    xf_e = np.asarray(se.final_state, dtype=float).reshape(-1)[:8]
    assert np.max(np.abs(xf_e[1:] - xf_h[1:])) < 1e-8
