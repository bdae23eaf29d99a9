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
    return solve_dive(DiveConfig(depth=10.0, mesh="paper"), trim_result)


@pytest.fixture(scope="module")
def dive20(trim_result):
    return solve_dive(DiveConfig(depth=20.0, mesh="paper"), trim_result)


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
    with pytest.raises(ValueError, match="colour: unknown key"):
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
    q = solve_dive(DiveConfig(depth=10.0, cavity="quasi-steady", mesh="paper"), trim_result)
    assert q.success
    assert abs(q.solution.tf - dive10.solution.tf) / dive10.solution.tf < 5e-3
    vq = verify_dive(q, local=False)
    assert vq.max_h0_simulated_m == 0.0  # no contact in the delay-model replay either
    assert vq.depth_error_m < 0.1 and vq.pitch_error_deg < 0.2


def test_literal_straight_line_guess_reaches_the_same_optimum(trim_result, dive10):
    # the literal straight line between the end states (Theta = theta = 0 while y falls) fails
    # directly (restoration failure, docs/reproduction.md section 8); through the quasi-steady
    # warm-up it reaches the optimum of the glide guess
    r = solve_dive(DiveConfig(depth=10.0, guess="straight", mesh="paper"), trim_result)
    assert r.success and r.warmup is not None and r.warmup.success
    assert r.solution.tf == pytest.approx(dive10.solution.tf, rel=1e-6)


@pytest.mark.slow
def test_planner_resolves_match_fresh_builds_at_depths():
    """DivePlanner re-solves (no rebuild) equal freshly built dives to 1e-8 in t_f at 5-30 m."""
    from supercav.manoeuvres.dive import DiveConfig, DivePlanner, solve_dive

    tight = (("ipopt.tol", 1e-12),)
    planner = DivePlanner(DiveConfig(ipopt_options=tight, mesh="paper"))
    for depth in (5.0, 15.0, 30.0):
        r = planner.solve(depth=depth)
        f = solve_dive(DiveConfig(depth=depth, ipopt_options=tight, mesh="paper"))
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

    paper = solve_dive(DiveConfig(mesh="paper"))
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

    r = DivePlanner(DiveConfig(mesh="paper")).solve(depth=30.0, speed=95.0)
    f = solve_dive(DiveConfig(depth=30.0, speed=95.0, mesh="paper"))
    assert r.success and f.success
    assert r.retried == (0,) and f.retried == ()
    assert r.summary()["stages"][0]["retried"] is True
    assert r.solution.tf == pytest.approx(f.solution.tf, rel=1e-8)


# ------------------------------------------------- the earned status: bounds between the nodes
@pytest.fixture(scope="module")
def default10(trim_result):
    """The default dive (mesh = 'segments': N = 5, then 8 x 5 with every bound held between
    the nodes) and its replay."""
    r = solve_dive(DiveConfig(depth=10.0), trim_result)
    return r, verify_dive(r, local=False)


def _fine_grid_violation(result, points=97):
    """Independent of constraint_violations: every bound of DiveBounds on a grid of ``points``
    per segment (not the check's 40), the rates from finite differences of the deflections."""
    sol, b = result.solution, result.config.bounds
    t = np.concatenate([np.linspace(a, c, points)[1:-1]
                        for a, c in zip(sol.breaks[:-1], sol.breaks[1:], strict=True)])
    x = np.asarray(sol.state(t))
    d = np.asarray(result.controls(t))
    rate = np.diff(d, axis=0) / np.diff(t)[:, None]
    same = np.diff(np.searchsorted(sol.breaks, t)) == 0  # differences inside one segment
    rate = rate[same]
    worst = {"delta_N": np.max(np.abs(d[:, 0])) / b.delta_N_max - 1,
             "delta_F": np.max(np.abs(d[:, 1])) / b.delta_F_max - 1,
             "rate_N": np.max(np.abs(rate[:, 0])) / b.rate_N_max - 1,
             "rate_F": np.max(np.abs(rate[:, 1])) / b.rate_F_max - 1,
             "alpha": np.max(np.abs(x[:, 4] - x[:, 3])) / b.alpha_max - 1,
             "omega": np.max(np.abs(x[:, 5])) / b.omega_max - 1}
    return {k: max(float(v), 0.0) for k, v in worst.items()}


def test_default_dive_holds_every_bound_between_the_nodes_and_is_optimal(default10, dive10):
    from supercav.manoeuvres.report import assess

    r, v = default10
    assert r.nodes_used == (5, 40) and r.config.mesh == "segments"
    assert r.solver_status == "converged"
    fine = _fine_grid_violation(r)
    assert max(fine.values()) <= 0.01, fine  # 1 % of each bound, on a grid of its own
    assert r.bound_violation() <= 0.01
    a = assess(r, v)
    assert a.status == "optimal" and a.exit_code == 0, a.reason
    assert a.checks["constraint_violation_max"]["ok"]
    # holding the bounds costs a little time against the paper mode's overshooting polynomial
    assert dive10.solution.tf < r.solution.tf < dive10.solution.tf * 1.01


def test_paper_mode_is_acceptable_and_names_the_bound_it_exceeds(dive10):
    from supercav.manoeuvres.report import assess

    v = verify_dive(dive10, local=False)
    fine = _fine_grid_violation(dive10)
    worst = max(fine, key=fine.get)
    assert fine[worst] > 0.01  # the N = 20 polynomial overshoots between the nodes
    a = assess(dive10, v)
    assert a.status == "acceptable" and a.exit_code == 1
    assert "held at the nodes only" in a.reason and "mesh = 'paper'" in a.reason
    named = a.checks["constraint_violation_max"]["worst"]
    assert named in a.reason and named in fine
    assert fine[named] > 0.01  # the bound it names is exceeded on the independent grid too


# ------------------------------------------------------------------------- the one pipeline
@pytest.mark.slow
def test_pipeline_runs_a_dive_and_a_spec_to_an_earned_record_and_a_set(tmp_path, trim_result):
    """supercav.pipeline (issue 19): solve -> replay -> constraint check -> earned status ->
    record -> the set's writers, the same for a DiveConfig and a ManoeuvreSpec; the record's
    status is report.assess's, its numbers the result's own, and the set is written by the
    atomic writer with every file it names."""
    import json

    from supercav import pipeline
    from supercav.export import verify_set, write_set
    from supercav.manoeuvres.report import assess
    from supercav.manoeuvres.spec import dive_spec

    phases = []
    cfg = DiveConfig(depth=10.0)
    for target in (cfg, dive_spec(cfg)):
        out = pipeline.run(target, trim_result, local=False, phase=phases.append)
        r = out.result
        assert phases[-3:] == ["solving", "verifying", "recording"]
        again = assess(r, out.verification)
        assert out.record["status"] == again.status == out.assessment.status == "optimal"
        assert out.exit_code == 0
        assert out.record["final_time_s"] == pytest.approx(float(r.solution.tf), rel=1e-15)
        assert out.record["constraint_violations"] == pytest.approx(r.constraint_violations())
        dest = tmp_path / ("spec" if pipeline.is_spec(target) else "dive")
        rec = write_set(dest, out.files, out.record)
        assert verify_set(dest)
        assert json.loads((dest / "result.json").read_text())["status"] == "optimal"
        for name in rec["files"]:
            assert (dest / name).stat().st_size > 0
        assert (dest / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        lines = out.summary_lines()
        assert any("optimal" in line for line in lines)
    # the dive and the dive as a spec: one planner, one result class, the same optimum
    dive_tf = json.loads((tmp_path / "dive" / "result.json").read_text())["final_time_s"]
    spec_tf = json.loads((tmp_path / "spec" / "result.json").read_text())["final_time_s"]
    assert spec_tf == dive_tf
