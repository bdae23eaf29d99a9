"""The earned status (supercav.manoeuvres.report): "optimal" needs IPOPT's Solve_Succeeded AND a
forward replay within the thresholds; the false-"optimal" cases of issue 8 now exit 1."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json

import pytest

from supercav.cli import main
from supercav.manoeuvres.config import DiveConfig, ReplayThresholds
from supercav.manoeuvres.dive import solve_dive
from supercav.manoeuvres.report import assess, dive_record, summary_lines
from supercav.manoeuvres.verify import verify_dive


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def reduced(reduced_dive, reduced_replay):
    """A real reduced dive (10 m, nodes 4,6) and its real replay (this run's, tests/conftest.py)."""
    return reduced_dive, reduced_replay


def test_thresholds_defaults_and_checks():
    th = ReplayThresholds()
    assert (th.depth_m, th.pitch_deg, th.speed_rel) == (0.1, 0.2, 0.005)  # issue 8 bars
    for kw in ({"depth_m": 0.0}, {"pitch_deg": -1.0}, {"speed_rel": True}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            ReplayThresholds(**kw)


@pytest.mark.slow
def test_converged_and_replayed_is_optimal(reduced):
    result, v = reduced
    assert result.solver_status == "converged" and result.status == "Solve_Succeeded"
    a = assess(result, v)
    # independent of assess: the replay's own numbers against the default bars
    within = v.depth_error_m < 0.1 and v.pitch_error_deg < 0.2 and v.speed_error_rel < 0.005
    assert within
    assert a.status == "optimal" and a.exit_code == 0
    assert result.summary()["status"] == "converged"  # the DiveResult never says "optimal"


@pytest.mark.slow
def test_tight_thresholds_make_the_same_dive_unverified(reduced):
    result, v = reduced
    th = ReplayThresholds(depth_m=v.depth_error_m / 2)  # half the measured miss
    a = assess(result, v, th)
    assert a.status == "unverified" and a.exit_code == 1
    assert "depth by" in a.reason and "\n" not in a.reason
    assert a.checks["depth_error_m"]["ok"] is False and a.checks["pitch_error_deg"]["ok"]


@pytest.mark.slow
def test_no_replay_is_unverified(reduced):
    result, _ = reduced
    a = assess(result, None)
    assert a.status == "unverified" and a.exit_code == 1 and "not run" in a.reason
    a = assess(result, None, replay_error="integrator step size too small")
    assert a.status == "unverified" and "replay failed" in a.reason


@pytest.mark.slow
def test_record_and_table_carry_the_assessment(reduced):
    result, v = reduced
    a = assess(result, v)
    record = dive_record(result, v, a)
    json.dumps(record, allow_nan=False)  # strict JSON
    assert record["status"] == "optimal" and record["solver_status"] == "converged"
    assert record["acceptance"]["thresholds"] == ReplayThresholds().as_dict()
    assert record["config"]["acceptance"] == ReplayThresholds().as_dict()
    text = "\n".join(summary_lines(record))
    assert "optimal" in text and "limits 0.1 m, 0.2 deg, 0.005" in text


@pytest.mark.slow
def test_failed_solver_is_failed():
    result = solve_dive(DiveConfig(depth=10.0, nodes=(4,),
                                   ipopt_options=(("ipopt.max_iter", 2),)))
    assert result.solver_status == "failed"
    a = assess(result, None)
    assert a.status == "failed" and a.exit_code == 1
    assert "Maximum_Iterations_Exceeded" in a.reason and "stage N = 4" in a.reason


def test_acceptance_table_in_config(tmp_path):
    from supercav.manoeuvres.config import load_config

    f = tmp_path / "c.toml"
    f.write_text("[acceptance]\ndepth_m = 0.05\npitch_deg = 0.1\n")
    cfg = load_config(f)
    assert cfg.acceptance == ReplayThresholds(depth_m=0.05, pitch_deg=0.1)
    # the thresholds of the config are the ones assess uses
    assert dataclasses.replace(cfg).acceptance.depth_m == 0.05


# ----------------------------------------------------------------------------------------
# the false-"optimal" cases of issue 8, through the CLI
# ----------------------------------------------------------------------------------------
FALSE_OPTIMAL = [
    # (config TOML, vehicle TOML, CLI options, words of the reason) - issue 8's measurements
    ("depth = 20.0\ncontact_width = 0.01\n", None, [], ["depth by", "local check misses"]),
    ("depth = 40.0\ncontact_width = 0.01\n", None, [], ["depth by", "local check misses"]),
    # paper mode, one N = 5 stage (issue: 0.61 m; the default 'segments' mesh refines it)
    ("depth = 20.0\nmesh = \"paper\"\n", None, ["--nodes", "5"], ["depth by"]),
    # the 1 kg vehicle (issue: 0.28 m / 0.41 deg), its inertia scaled with its mass (the paper's
    # 3.956 kg m^2 on 1 kg over 1.8 m is refused: I_z > m L^2 / 4)
    ("depth = 10.0\n", "m = 1.0\nI_z = 0.174\n", [], []),
    # Solved_To_Acceptable_Level was printed as "optimal"
    ("depth = 10.0\n[ipopt]\ntol = 1e-30\nacceptable_iter = 0\n", None, ["--nodes", "4"], []),
]


@pytest.mark.slow
@pytest.mark.parametrize("config, vehicle, options, words", FALSE_OPTIMAL)
def test_false_optimal_cases_are_not_optimal(tmp_path, config, vehicle, options, words):
    cfg = tmp_path / "c.toml"
    cfg.write_text(config)
    argv = ["dive", "--config", str(cfg), "--out", str(tmp_path / "o"), "--json", *options]
    if vehicle is not None:
        (tmp_path / "v.toml").write_text(vehicle)
        argv += ["--vehicle", str(tmp_path / "v.toml")]
    code, stdout, stderr = _run(argv)
    record = json.loads(stdout)
    v = record["verification"]
    if code == 0:  # fixed: then the replay really is within the bars (checked here, not by assess)
        assert record["status"] == "optimal"
        assert v["depth_error_m"] < 0.1 and v["pitch_error_deg"] < 0.2
        assert v["speed_error_rel"] < 0.005
        assert not words, "this case was expected to miss"
        return
    assert code == 1
    assert record["status"] in ("acceptable", "unverified", "failed")
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"supercav: {record['status']}: ")
    for w in words:
        assert w in lines[0], lines[0]
    if v is not None and record["solver_status"] == "converged":
        misses = (v["depth_error_m"] >= 0.1 or v["pitch_error_deg"] >= 0.2
                  or v["speed_error_rel"] >= 0.005)
        assert misses  # the independent numbers agree that it is not within the bars


@pytest.mark.slow
def test_open_loop_growth_is_named_as_such():
    """20 m at 70 m/s: refused by the CLI since issue 18 (the trim leaves 2.4 % of the delta_N
    bound, config.TRIM_AUTHORITY_MARGIN), solved here through the library for its replay: the
    plan's replay misses by growth (measured 0.125 m, 0.088/s), the local check is within."""
    from supercav.manoeuvres.dive import DiveConfig, solve_dive
    from supercav.manoeuvres.report import assess as assess_

    result = solve_dive(DiveConfig(depth=20.0, speed=70.0))
    a = assess_(result, verify_dive(result))
    assert a.status == "unverified"
    assert "depth by" in a.reason and "open-loop plan is unstable" in a.reason
