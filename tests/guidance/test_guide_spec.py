"""``supercav guide SPEC.toml`` for a single-phase manoeuvre spec (issue 19's last acceptance,
issue 21 point 7): the horizon on the one builder, the loop's target, judge and oracle from the
spec, the CLI telling a manoeuvre spec from a campaign spec by its tables."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from supercav.cli import main
from supercav.guidance import GuidanceConfig
from supercav.guidance.config import plant_params
from supercav.manoeuvres.library import plan
from supercav.manoeuvres.spec import load_spec, spec_from_dict
from supercav.vehicle import trim
from supercav.vehicle.states import State

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "manoeuvres"
_DEG = math.pi / 180.0


@pytest.mark.parametrize("name, line", [
    ("s_manoeuvre.toml", "guide: single-phase specs only (s_manoeuvre.toml has 2 phases)"),
    ("speed_change.toml", "guide: specs with the 8 states of the fins' rate formulation only "
                          "(speed_change.toml has thrust control)"),
    ("no_contact.toml", "guide: specs with the 8 states of the fins' rate formulation only "
                        "(no_contact.toml has a contact integral state)")])
def test_cli_refuses_what_the_loop_cannot_fly(name, line, tmp_path, capsys):
    """One line, exit 2, before any work (no output folder made)."""
    code = main(["guide", str(EXAMPLES / name), "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"supercav: error: {line}"]
    assert not (tmp_path / "o").exists()


def test_cli_tells_the_spec_kinds_apart(tmp_path, capsys):
    climb = str(EXAMPLES / "climb.toml")
    assert main(["guide", climb, "--depth", "5", "--check"]) == 2
    assert "--depth belongs to the dive" in capsys.readouterr().err
    assert main(["guide", climb, "--monte-carlo", "3", "--check", "--out",
                 str(tmp_path / "mc")]) == 0
    assert "inputs OK (campaign of 3 flights" in capsys.readouterr().out
    other = tmp_path / "x.toml"
    other.write_text('name = "x"\n')
    assert main(["guide", str(other), "--check"]) == 2
    assert "neither a manoeuvre spec ([[phase]] tables) nor a campaign spec" in \
        capsys.readouterr().err
    assert main(["guide", climb, "--check", "--out", str(tmp_path / "c")]) == 0
    assert "guidance of the spec 'climb'" in capsys.readouterr().out


@pytest.mark.slow
def test_obstacle_horizon_holds_the_floor():
    """The obstacle's floor is a path row of the horizon the one builder makes: from the
    nominal start, and from a state 1 m deeper (farther below the obstacle's top), the re-solved
    plan keeps depth <= floor(x) at its nodes (x absolute: the floor is a function of x)."""
    from supercav.guidance.horizon import X0, RecedingHorizon
    from supercav.manoeuvres.planner import Planner

    spec = load_spec(EXAMPLES / "obstacle.toml")
    nom = Planner(spec).solve()
    assert nom.success
    g = GuidanceConfig()
    h = RecedingHorizon(spec, nom.trim, nom, nodes=g.nodes, breaks=g.breaks, max_iter=500)
    assert h.problem.n_path == 2 and not h.x_relative
    h.set_limits(None, 500)
    pts = spec.phases[0].path.floor
    p = dict(h.defaults)
    q = dict(p)
    q[X0[State.Y]] -= 1.0
    q["c1_0"] -= 1.0  # the level past moved with it
    guess = nom.solution
    for params in (p, q):  # the deeper start warm from the first (as the loop re-solves)
        sol = h.solve(params, guess)
        assert sol.success, sol.status
        guess = sol
        x = np.asarray(sol.x, dtype=float)
        depth = spec.base.y0 - x[:, State.Y]
        floor = np.interp(x[:, State.X], [a for a, _ in pts], [b for _, b in pts])
        assert np.max(depth - floor) < 0.06  # the NLP's floor: kinks smoothed over 5 cm
        assert float(np.asarray(sol.final_state)[State.X]) == pytest.approx(400.0, abs=1e-6)


@pytest.mark.slow
def test_cli_guide_flies_climb(tmp_path):
    """``supercav guide examples/manoeuvres/climb.toml`` with a small mismatch flies: the set
    of the dive's guide (atomic: every file's SHA-256 in result.json), the status earned
    (checked here against the flown trajectory and an independently planned oracle) and the
    exit code 0 exactly when "reached"."""
    out = tmp_path / "g"
    code = main(["guide", str(EXAMPLES / "climb.toml"), "--mismatch", "mass=+2%,sigma=+5%",
                 "--offset", "depth=0.1", "--out", str(out), "--quiet", "--json"])
    rec = json.loads((out / "result.json").read_text())
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["trajectory.csv", "guidance.png", "solve_times.png", "report.html", "result.json"])
    for name, digest in rec["sha256"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == digest, name
    assert rec["spec"] == "climb" and rec["status"] in ("reached", "missed", "failed")
    assert "<title>Closed-loop guidance of the spec climb</title>" in \
        (out / "report.html").read_text()
    assert code == (0 if rec["status"] == "reached" else 1)
    # the judge, again from the flown trajectory: end 10 m above the start depth, level, the
    # trim deflections at 85 m/s
    tab = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    t, x, u = tab[:, 0], tab[:, 1:7], tab[:, 7:9]
    tr = trim(load_spec(EXAMPLES / "climb.toml").base.params, speed=85.0)
    end_ok = (abs(x[-1, State.Y] - (-10.0)) <= 0.1 and abs(x[-1, State.PITCH]) <= 0.2 * _DEG
              and np.max(np.abs(u[-1] - [tr.delta_N, tr.delta_F])) <= 0.05 * _DEG)
    rates = np.abs(np.diff(u, axis=0)) / np.maximum(np.diff(t), 1e-12)[:, None]
    bounds_ok = (np.max(np.abs(u)) <= 1.01 * 1.34 * _DEG
                 and np.max(rates) <= 1.01 * 10.0 * _DEG)
    # the oracle: the climb from 20.1 m (the plant's start) to the same absolute end (10.1 m
    # above it), planned with the plant's parameters
    data = {"name": "climb", "start": {"depth": 20.1, "speed": 85.0},
            "phase": [{"end": {"depth": -10.1, "path_angle_deg": 0.0, "pitch_deg": 0.0,
                               "omega_degps": 0.0, "delta_N_deg": "trim",
                               "delta_F_deg": "trim"}}]}
    own = spec_from_dict(data)
    own = replace(own, base=replace(own.base, params=plant_params(
        own.base, GuidanceConfig(mass=0.02, sigma=0.05))))
    res = plan(own)
    assert res.success
    assert rec["plant_oracle"]["mesh"] == "segments"
    if rec["plant_oracle"]["status"] == "optimal":
        assert rec["plant_time_s"] == pytest.approx(float(res.solution.tf), abs=1e-9)
        time_ok = rec["final_time_s"] <= 1.05 * rec["plant_time_s"]
    else:
        time_ok = False  # no earned oracle: the time cannot be judged, never "reached"
        assert "time not judged" in rec["message"]
    assert rec["final_time_s"] == pytest.approx(t[-1], abs=1e-9)
    assert (rec["status"] == "reached") == (end_ok and bounds_ok and time_ok)


@pytest.mark.slow
def test_campaign_of_a_spec_flies_the_spec(tmp_path):
    """``supercav guide climb.toml --monte-carlo N``'s campaign (guidance.campaign.spec_campaign:
    the issue's distributions on the spec): each run starts at the spec's start depth plus its
    drawn offset and flies it (stopped after one period here), campaign.json holds the spec's
    text, and a rerun with the same seed gives the same rows."""
    from supercav.guidance.campaign import (
        TIMING_COLUMNS,
        read_campaign,
        run_campaign,
        spec_campaign,
    )

    text = (EXAMPLES / "climb.toml").read_text()
    spec = spec_campaign(text, runs=2, seed=3, guidance={"stop_at_s": 0.05})
    rows = []
    for name in ("a", "b"):
        run_campaign(spec, out=tmp_path / name, workers=0, figures=False)
        rows.append([{k: v for k, v in r.items() if k not in TIMING_COLUMNS}
                     for r in read_campaign(tmp_path / name).to_pylist()])
    assert repr(rows[0]) == repr(rows[1]) and len(rows[0]) == 2
    for r in rows[0]:
        assert r["status"] == "missed" and "stop_at_s" in r["message"], r["message"]
        assert r["traj_y_m"][0] == pytest.approx(-20.0 - r["offset_depth_m"], abs=1e-9)
    meta = json.loads((tmp_path / "a" / "campaign.json").read_text())
    assert meta["spec"]["manoeuvre"] == text
