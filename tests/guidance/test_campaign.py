"""Monte Carlo campaigns (supercav.guidance.campaign): the spec, the seeded draws, the
Clopper-Pearson bound against the binomial distribution, and (slow) a small campaign on a real
Dask LocalCluster whose rows are identical on a rerun, and a killed campaign that resumes with
every run once."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binom

from supercav.guidance.campaign import (
    COLUMNS,
    TIMING_COLUMNS,
    campaign_figures,
    campaign_spec_from_dict,
    clopper_pearson,
    dive_campaign,
    draw,
    read_campaign,
    run_campaign,
    summarise,
)

ROOT = Path(__file__).resolve().parents[2]


def test_clopper_pearson_against_the_binomial():
    """The exact interval's ends are where the binomial tail probabilities are 2.5 %
    (independent: scipy.stats.binom), and (0.025)^(1/n) for k = n."""
    for k, n in ((299, 300), (6, 8), (3, 8), (20, 20), (0, 10)):
        lo, hi = clopper_pearson(k, n)
        if k > 0:
            assert binom.sf(k - 1, n, lo) == pytest.approx(0.025, rel=1e-6)
        else:
            assert lo == 0.0
        if k < n:
            assert binom.cdf(k, n, hi) == pytest.approx(0.025, rel=1e-6)
        else:
            assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / n), rel=1e-9)
    # 300 of 300 reached: the rate is at least 98.78 % with 95 % confidence (two-sided)
    assert clopper_pearson(300, 300)[0] == pytest.approx(0.98778, abs=1e-5)


def test_draws_are_seeded_per_run_and_follow_the_distributions():
    a = dive_campaign(20.0, runs=10, seed=3)
    b = dive_campaign(20.0, runs=300, seed=3)
    # (repr: NaN, the start of a pulse that is not drawn, equals itself there)
    assert repr(draw(a, 7)) == repr(draw(b, 7))  # independent of the number of runs
    assert repr(draw(a, 7)) != repr(draw(a, 8))
    assert repr(draw(dive_campaign(20.0, runs=10, seed=4), 7)) != repr(draw(a, 7))
    d = [draw(b, i) for i in range(2000)]
    mass = np.array([x["mass"] for x in d])
    assert mass.min() >= -0.05 and mass.max() <= 0.05
    assert abs(mass.mean()) < 4 * 0.1 / np.sqrt(12 * 2000)  # uniform +-5 %: sd 0.1/sqrt(12)
    pitch = np.array([x["offset_pitch_deg"] for x in d])
    assert pitch.min() >= -0.3 and pitch.max() <= 0.3
    hit = np.array([np.isfinite(x["pulse_start_s"]) for x in d])
    assert abs(hit.mean() - 0.3) < 4 * np.sqrt(0.3 * 0.7 / 2000)
    starts = np.array([x["pulse_start_s"] for x in d])[hit]
    assert starts.min() >= 0.5 and starts.max() <= 2.5


@pytest.mark.parametrize("data, field", [
    ({"monte_carlo": {"runs": 0}}, "monte_carlo.runs"),
    ({"monte_carlo": {"mismatch": {"volume": 0.1}}}, "monte_carlo.mismatch.volume"),
    ({"monte_carlo": {"mismatch": {"mass": 0.9}}}, "monte_carlo.mismatch.mass"),
    ({"monte_carlo": {"offset": {"depth": -1}}}, "monte_carlo.offset.depth"),
    ({"monte_carlo": {"pulse": {"probability": 2}}}, "monte_carlo.pulse.probability"),
    ({"dive": {"depth": 0}}, "dive.depth"),
    ({"guidance": {"period": 0}}, "guidance.period"),
    ({"colour": {}}, "colour"),
])
def test_spec_errors_name_the_field(data, field):
    with pytest.raises(ValueError, match=rf"^{field}"):
        campaign_spec_from_dict(data)


def test_summary_counts_and_bound():
    rows = [{k: 0.0 for k in COLUMNS} | {"status": s, "failed_steps": 1, "fallback_steps": 1,
                                         "infeasible_steps": 0, "steps": 10,
                                         "max_command_deg_N": 1.0, "deflection_bound_deg_N": 1.34,
                                         "max_command_deg_F": 1.36,
                                         "deflection_bound_deg_F": 1.34,
                                         "rate_bound_degps_N": 10.0, "rate_bound_degps_F": 10.0}
            for s in ("reached", "reached", "missed", "failed")]
    s = summarise(rows)
    assert s["counts"] == {"reached": 2, "missed": 1, "failed": 1}
    assert s["success_rate"] == 0.5
    assert s["success_rate_ci95"] == pytest.approx(list(clopper_pearson(2, 4)))
    assert s["runs_with_a_command_over_its_bound"] == 4  # 1.36 > 1.01 x 1.34


# a cheap campaign: the 20 m dive's pre-launch plan and first control period of each run (a run
# stopped early has no oracle), SX kernels (no compile), 20 runs; a coarse horizon (3 segments of
# 3 nodes instead of 4 of 4-6: ~0.3 s of CPU a run instead of ~0.85 s, measured) - the rerun
# property is the horizon's and the draws', whatever its mesh
CHEAP = {"dive": {"depth": 20.0},
         "guidance": {"stop_at_s": 0.05, "jit": False, "nodes": [3, 3, 3],
                      "breaks": [0.0, 0.1, 0.4, 1.0]},
         "monte_carlo": {"runs": 20, "seed": 11,
                         "mismatch": {"mass": 0.05, "sigma": 0.1},
                         "offset": {"depth": 0.3, "pitch": 0.3},
                         "noise": {"depth_m": 0.001, "speed_mps": 0.01, "angle_deg": 0.01,
                                   "rate_degps": 0.05},
                         "pulse": {"probability": 0.5, "force_y_N": 200.0, "duration_s": 0.2,
                                   "window_s": [0.0, 0.04]}}}
#: the kill / resume test: 4 runs of the same
CHEAP4 = {**CHEAP, "monte_carlo": {**CHEAP["monte_carlo"], "runs": 4}}


def _results(table):
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in table.to_pylist()]


@pytest.mark.slow
def test_20_run_campaign_rows_identical_on_a_rerun(tmp_path):
    """20 runs, then the same campaign (same seed) again: the same rows (every column but the
    timings, which measure the machine); the draws differ between runs (the noise seed, the
    mismatch). And on a real 2-worker Dask LocalCluster: its first 4 runs (run i draws from
    (seed, i) whatever the number of runs) are the same rows as in one process."""
    spec = campaign_spec_from_dict(CHEAP)
    a = run_campaign(spec, out=tmp_path / "a", workers=0)
    b = run_campaign(spec, out=tmp_path / "b", workers=0)
    ta, tb = read_campaign(tmp_path / "a"), read_campaign(tmp_path / "b")
    assert ta.num_rows == tb.num_rows == 20
    assert repr(_results(ta)) == repr(_results(tb))  # (repr: NaN equals itself)
    run_campaign(campaign_spec_from_dict(CHEAP4), out=tmp_path / "cluster", workers=2)
    tc = read_campaign(tmp_path / "cluster")
    assert tc.num_rows == 4
    assert repr(_results(tc)) == repr(_results(ta)[:4])
    rows = ta.to_pylist()
    assert [r["index"] for r in rows] == list(range(20))
    assert len({r["noise_seed"] for r in rows}) == 20 and len({r["mass"] for r in rows}) == 20
    assert all(r["status"] == "missed" and "stop_at_s" in r["message"] for r in rows)
    assert all(r["steps"] == 1 and r["final_time_s"] == 0.05 for r in rows)  # it flew
    assert all(r["failed_steps"] == 0 for r in rows)  # on plans the coarse horizon solved
    # each row keeps its trajectory, downsampled (the dispersion figure): from the plant's start
    # (the drawn depth offset below the nominal start) to the run's end
    for r in rows:
        assert len(r["traj_t_s"]) == len(r["traj_y_m"]) == len(r["traj_pitch_deg"]) == 41
        assert r["traj_t_s"][0] == 0.0 and r["traj_t_s"][-1] == pytest.approx(0.05)
        assert r["traj_y_m"][0] == pytest.approx(-10.0 - r["offset_depth_m"], abs=1e-9)
    trim = {round(r["traj_pitch_deg"][0] - r["offset_pitch_deg"], 9) for r in rows}
    assert len(trim) == 1  # every run starts at the trim pitch plus its drawn offset
    figs = campaign_figures(tmp_path / "a")
    assert [p.name for p in figs] == ["end_errors.png", "time_ratio.png", "step_times.png",
                                      "trajectories.png"]
    assert all(p.stat().st_size > 1000 for p in figs)
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["runs"] == 20 and sum(summary["counts"].values()) == 20
    assert a["counts"] == b["counts"]
    with pytest.raises(ValueError, match="^out: .* already holds campaign results"):
        run_campaign(spec, out=tmp_path / "a", workers=0)


@pytest.mark.slow
def test_killed_campaign_resumes_with_every_run_once(tmp_path):
    """SIGKILL a campaign after its first run is written; the resumed campaign keeps that run,
    computes the others, and holds every run exactly once (a part each)."""
    out = tmp_path / "c"
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(CHEAP4))
    code = ("import json, sys; from supercav.guidance.campaign import campaign_spec_from_dict, "
            "run_campaign; run_campaign(campaign_spec_from_dict(json.load(open(sys.argv[1]))), "
            "out=sys.argv[2], workers=0)")
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    proc = subprocess.Popen([sys.executable, "-c", code, str(spec_file), str(out)], env=env)
    try:
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((out / "results").glob("part-*.parquet"))) >= 1:
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the campaign ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    before = read_campaign(out).to_pylist()
    assert 1 <= len(before) < 4
    kept = {r["index"]: r for r in before}
    res = run_campaign(campaign_spec_from_dict(CHEAP4), out=out, resume=True, workers=0)
    after = read_campaign(out).to_pylist()
    assert [r["index"] for r in after] == [0, 1, 2, 3]
    assert len(list((out / "results").glob("part-*.parquet"))) == 4  # none written twice
    for i, r in kept.items():  # the runs written before the kill are kept as they were
        assert repr(after[i]) == repr(r)
    assert res["runs"] == 4
