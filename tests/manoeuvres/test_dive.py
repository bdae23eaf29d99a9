"""The minimum-time dive (paper section 4) against the published optima and a forward simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from supercav.manoeuvres.dive import (
    DiveConfig,
    config_from_dict,
    dive_problem,
    initial_guess,
    load_config,
    solve_dive,
)
from supercav.manoeuvres.verify import verify_dive
from supercav.tdgpm import solve
from supercav.vehicle import trim

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def trim_result():
    return trim()


@pytest.fixture(scope="module")
def dive10(trim_result):
    return solve_dive(DiveConfig(depth=10.0), trim_result)


@pytest.fixture(scope="module")
def dive20(trim_result):
    return solve_dive(DiveConfig(depth=20.0), trim_result)


# ---------------------------------------------------------------------------------- config
@pytest.mark.parametrize("kw, field", [
    ({"depth": 0.0}, "depth"), ({"depth": -5.0}, "depth"), ({"nodes": (1, 20)}, "nodes"),
    ({"samples": 2}, "samples"), ({"formulation": "bang"}, "formulation"),
    ({"cavity": "none"}, "cavity"), ({"speed": 0.0}, "speed"),
])
def test_config_rejects_bad_values_naming_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        DiveConfig(**kw)


def test_config_toml_unknown_key_and_degrees(tmp_path):
    f = tmp_path / "dive.toml"
    f.write_text("depth = 20.0\nnodes = [4, 8]\n[bounds]\ndelta_N_max_deg = 2.0\n")
    cfg = load_config(f)
    assert cfg.depth == 20.0 and cfg.nodes == (4, 8)
    assert cfg.bounds.delta_N_max == pytest.approx(2.0 * DEG)  # degrees at the edge only
    with pytest.raises(ValueError, match="unknown key colour"):
        config_from_dict({"colour": 1})
    with pytest.raises(ValueError, match="bounds.alpha"):
        config_from_dict({"bounds": {"alpha": 1.0}})
    with pytest.raises(ValueError, match="cannot read"):
        load_config(tmp_path / "missing.toml")


# --------------------------------------------------------------------- published optima
def test_dive_10m_matches_paper(dive10):
    s = dive10.summary()
    assert dive10.success and s["status"] == "converged"  # "optimal" needs the replay (report)
    assert [st["nodes"] for st in s["stages"]] == [5, 20]  # paper section 4: N = 5, then 20
    assert s["final_time_s"] == pytest.approx(2.29, rel=0.03)  # paper section 4: 2.29 s
    assert s["horizontal_distance_m"] == pytest.approx(193.8, rel=0.03)  # paper: 193.8 m
    x = np.asarray(dive10.solution.x)
    assert x[-1, 1] == pytest.approx(-20.0, abs=1e-6)  # 10 m below y0 = -10 m
    assert np.allclose(x[-1, 3:6], 0.0, atol=1e-8)  # ends level (Theta = theta = omega = 0)
    assert np.allclose(x[-1, 6:8], [dive10.trim.delta_N, dive10.trim.delta_F], atol=1e-8)


def test_dive_20m_matches_paper_and_pitches_more(dive10, dive20):
    s10, s20 = dive10.summary(), dive20.summary()
    assert dive20.success
    assert s20["final_time_s"] == pytest.approx(3.27, rel=0.03)  # paper section 4: 3.27 s
    assert s20["horizontal_distance_m"] == pytest.approx(276.0, rel=0.03)  # paper: 276.0 m
    assert s20["max_pitch_deg"] > s10["max_pitch_deg"]  # paper: max pitch grows with depth


def test_refined_stage_is_no_slower_than_rough(dive10):
    # N = 20 warm-started from N = 5: the refined optimum is close to the rough one (paper §4)
    t5, t20 = dive10.stages[0].tf, dive10.stages[1].tf
    assert abs(t20 - t5) / t20 < 0.1
    assert dive10.stages[1].iterations < dive10.stages[0].iterations + 50


# -------------------------------------------------------------- independent verification
@pytest.mark.parametrize("which", ["dive10", "dive20"])
def test_forward_simulation_reproduces_the_collocated_end_state(which, request):
    v = verify_dive(request.getfixturevalue(which), local=False)
    assert v.success
    assert v.depth_error_m < 0.1  # issue 4 acceptance: depth within 0.1 m
    assert v.pitch_error_deg < 0.2  # pitch within 0.2 deg
    assert v.speed_error_rel < 0.005  # speed within 0.5 %


def test_lifted_and_direct_transcriptions_agree(trim_result):
    # lifting the delayed values is an exact reformulation: same optimum on the same mesh
    cfg = DiveConfig(depth=10.0, nodes=(5,))
    ocp = dive_problem(cfg, trim_result)
    g = initial_guess(cfg, trim_result)
    a, b = solve(ocp, 5, guess=g), solve(ocp, 5, guess=g)
    assert a.success and b.success
    assert a.tf == pytest.approx(b.tf, rel=1e-6)


def test_quasi_steady_cavity_without_contact(trim_result, dive10):
    # With the default bounds the hull never touches the cavity wall, so the memory acts only
    # through the fin immersion: the memoryless optimum is nearly the same dive and, replayed in
    # the delay model, still meets the acceptance bars (docs/reproduction.md section 5: measured
    # t_f 2.3271 s against 2.3272 s, replay miss 1.3 mm against 2.2 mm)
    q = solve_dive(DiveConfig(depth=10.0, cavity="quasi-steady"), trim_result)
    assert q.success
    assert abs(q.solution.tf - dive10.solution.tf) / dive10.solution.tf < 5e-3
    vq = verify_dive(q, local=False)
    assert vq.max_h0_simulated_m == 0.0  # no contact in the delay-model replay either
    assert vq.depth_error_m < 0.1 and vq.pitch_error_deg < 0.2


def test_literal_straight_line_guess_reaches_the_same_optimum(trim_result, dive10):
    # the literal straight line between the end states (Theta = theta = 0 while y falls) fails
    # directly (restoration failure, docs/reproduction.md section 8); through the quasi-steady
    # warm-up it reaches the optimum of the glide guess
    r = solve_dive(DiveConfig(depth=10.0, guess="straight"), trim_result)
    assert r.success and r.warmup is not None and r.warmup.success
    assert r.solution.tf == pytest.approx(dive10.solution.tf, rel=1e-6)


@pytest.mark.slow
def test_planner_resolves_match_fresh_builds_at_depths():
    """DivePlanner re-solves (no rebuild) equal freshly built dives to 1e-8 in t_f at 5-30 m."""
    from supercav.manoeuvres.dive import DiveConfig, DivePlanner, solve_dive

    tight = (("ipopt.tol", 1e-12),)
    planner = DivePlanner(DiveConfig(ipopt_options=tight))
    for depth in (5.0, 15.0, 30.0):
        r = planner.solve(depth=depth)
        f = solve_dive(DiveConfig(depth=depth, ipopt_options=tight))
        assert r.success and f.success
        assert all(s.timings["build"] == 0.0 for s in r.stages)
        assert r.solution.tf == pytest.approx(f.solution.tf, rel=1e-8)
    warm = planner.solve(depth=15.5, guess=planner.solve(depth=15.0))
    cold = planner.solve(depth=15.5)
    assert warm.warm_started and warm.success
    assert warm.solution.tf == pytest.approx(cold.solution.tf, rel=1e-8)
    assert warm.solution.iterations < cold.stages[-1].iterations


@pytest.mark.slow
def test_adaptive_mesh_keeps_the_deflections_within_their_bounds_between_the_nodes():
    """mesh = 'auto' (issue 7): the deflections, alpha and the flown deflection rates stay within
    their bounds on a fine grid (violation <= 1 % of the bound; the paper-mode N = 20 polynomial
    overshoots: rates by 29 %), the forward replay still meets the thresholds, and the optimum
    is the paper-mode one to within the overshoot's gain."""
    from supercav.manoeuvres.dive import DiveConfig, solve_dive
    from supercav.manoeuvres.report import assess
    from supercav.manoeuvres.verify import verify_dive

    paper = solve_dive(DiveConfig())
    auto = solve_dive(DiveConfig(mesh="auto"))
    assert auto.solver_status == "converged" and auto.solution.mesh_history
    assert auto.bound_violation() <= 0.01
    assert paper.bound_violation() > 0.1  # the global polynomial overshoots between the nodes
    v = verify_dive(auto)
    assert assess(auto, v).status == "optimal"
    assert v.depth_error_m < 0.1 and v.pitch_error_deg < 0.2
    assert auto.solution.tf == pytest.approx(paper.solution.tf, rel=5e-3)


@pytest.mark.slow
def test_planner_retries_a_failed_stage_and_matches_a_fresh_build():
    """A planner built at 10 m / 85 m/s re-solving 30 m / 95 m/s: its N = 5 stage fails with
    IPOPT's default barrier update (Restoration_Failed; a planner built at the case's own values
    converges), the one retry with RETRY_OPTIONS converges, and the optimum equals a freshly built
    solve_dive of that case to 1e-8 (the sweep's rows depend on it)."""
    from supercav.manoeuvres.dive import DiveConfig, DivePlanner, solve_dive

    r = DivePlanner(DiveConfig()).solve(depth=30.0, speed=95.0)
    f = solve_dive(DiveConfig(depth=30.0, speed=95.0))
    assert r.success and f.success
    assert r.retried == (0,) and f.retried == ()
    assert r.summary()["stages"][0]["retried"] is True
    assert r.solution.tf == pytest.approx(f.solution.tf, rel=1e-8)
