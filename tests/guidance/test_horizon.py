"""The receding-horizon problem (supercav.guidance.horizon): exact l1 elastic end conditions."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from supercav.guidance import GuidanceConfig, RecedingHorizon
from supercav.guidance.horizon import X0
from supercav.manoeuvres.dive import DiveConfig, DivePlanner
from supercav.vehicle.states import State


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


# ---------------------------------------------------- the horizon on the one problem builder
RECORD = Path(__file__).resolve().parents[1] / "data" / "horizon_d0f7e88.json"


def _cases(h):
    """The recorded cases' parameters: the nominal start; 0.3 m deeper, 0.2 m/s faster and
    pitched 0.05 deg (the level past moved with it) with a model correction and an alpha
    excess; the same with 5 % margined deflection bounds."""
    p0 = dict(h.defaults)
    p1 = dict(p0)
    for i, d in ((State.Y, -0.3), (State.V, 0.2), (State.PITCH, 0.05 * math.pi / 180.0)):
        p1[X0[i]] += d
        p1[f"c{i}_0"] += d
    p1.update(bias_omega=0.05, slope_Theta=0.01, alpha_excess=0.001)
    p2 = dict(p1, delta_N_max=0.95 * p1["delta_N_max"], delta_F_max=0.95 * p1["delta_F_max"])
    return [p0, p1, p2]


@pytest.mark.slow
def test_horizon_on_the_builder_is_the_old_horizon():
    """Issue 19 / 21 point 7: the horizon built by build_problem(spec, trim,
    start=ParametricStart(...)) is the NLP the old RecedingHorizon.__init__ built by itself
    (commit d0f7e88): the same optima to 1e-9 (recorded before the old constructor was
    deleted; at the time the two agreed bitwise) on the 20 m paper dive from the nominal start
    and a perturbed one, with and without margined deflection bounds."""
    ref = json.loads(RECORD.read_text())["cases"]
    dive = DiveConfig(depth=20.0, mesh="paper")
    nom = DivePlanner(dive).solve()
    g = GuidanceConfig()
    h = RecedingHorizon(dive, nom.trim, nom, nodes=g.nodes, history_degree=g.history_degree,
                        tol=1e-10, breaks=g.breaks, bound_points=g.bound_points, max_iter=500,
                        jit=False, bound_controls=g.bound_controls)
    h.set_limits(None, 500)
    for p, r in zip(_cases(h), ref, strict=True):
        sol = h.solve(p, nom.solution)
        assert sol.status == r["status"] == "Solve_Succeeded"
        assert abs(float(sol.tf) - r["tf"]) <= 1e-9
        assert np.max(np.abs(np.asarray(sol.x) - np.asarray(r["x"]))) <= 1e-9
        assert np.max(np.abs(np.asarray(sol.u) - np.asarray(r["u"]))) <= 1e-9


def test_runtime_bounds_hook_of_a_spec():
    """ParametricStart(runtime_bounds=True): a spec's deflection and rate bounds become the
    runtime parameters (defaults: the phase's bounds, so the NLP's bounds at the defaults are
    the fixed start's); a margined value moves exactly those rows."""
    from supercav.manoeuvres.builder import ParametricStart, build_problem
    from supercav.manoeuvres.spec import load_spec

    spec = load_spec(Path(__file__).resolve().parents[2] / "examples" / "manoeuvres"
                     / "climb.toml")
    fixed = build_problem(spec)
    para = build_problem(spec, start=ParametricStart(runtime_bounds=True))
    a, b = fixed.bounds_at(), para.bounds_at()
    assert a.x == b.x and a.u == b.u
    bn = spec.phases[0].bounds
    m = para.bounds_at({"delta_N_max": 0.9 * bn.delta_N_max, "rate_F_max": 0.5 * bn.rate_F_max})
    assert m.x[State.DELTA_N] == pytest.approx((-0.9 * bn.delta_N_max, 0.9 * bn.delta_N_max))
    assert m.x[State.DELTA_F] == a.x[State.DELTA_F] and m.x[State.Y] == a.x[State.Y]
    assert m.u[1] == pytest.approx((-0.5 * bn.rate_F_max, 0.5 * bn.rate_F_max))
    assert m.u[0] == a.u[0]
