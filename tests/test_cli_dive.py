"""Tests of ``supercav dive`` (supercav.cli.main) with a reduced dive (nodes 4,6: about 1 s)."""

import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import stat
import time

import numpy as np
import pytest

from supercav.cli import main
from supercav.export import verify_set
from supercav.manoeuvres.config import WALL_TIME_DEFAULT_S
from supercav.manoeuvres.dive import DiveBounds, DiveConfig, solve_dive

REDUCED = ["--nodes", "4,6", "--depth", "10"]
PNGS = ("trajectory.png", "states.png", "controls.png", "cavity.png")
CSV_HEADER = ["t_s", "x_m", "y_m", "V_mps", "Theta_deg", "theta_deg", "omega_degps",
              "delta_N_deg", "delta_F_deg", "rate_N_degps", "rate_F_degps", "h0_m"]


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def success(tmp_path_factory):
    """One reduced dive through the CLI with --json (verification included)."""
    out = tmp_path_factory.mktemp("dive") / "out"
    code, stdout, stderr = _run(["dive", *REDUCED, "--json", "--out", str(out)])
    return code, stdout, stderr, out


@pytest.fixture(scope="module")
def reference(reduced_dive):
    """The same dive through the library directly (solved in this run, tests/conftest.py)."""
    return reduced_dive


def _one_error_line(err, *words):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("supercav: error: ")
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def _read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


@pytest.mark.slow
def test_json_is_one_object_with_the_summary(success, reference):
    code, stdout, stderr, _ = success
    assert code == 0, stderr
    record = json.loads(stdout)  # exactly one JSON object (json.loads rejects trailing data)
    for key in ("final_time_s", "horizontal_distance_m", "max_pitch_deg", "status", "stages",
                "verification"):
        assert key in record
    assert record["status"] == "optimal" and record["failed"] is False
    # Independent path: the library's solve_dive for the same configuration.
    ref = reference.summary()
    assert record["final_time_s"] > 0.0
    assert record["final_time_s"] == pytest.approx(ref["final_time_s"], rel=1e-9)
    assert record["horizontal_distance_m"] == pytest.approx(ref["horizontal_distance_m"],
                                                            rel=1e-9)
    # the default mesh 'segments': N = 4 on one segment, then 8 segments x 5 nodes
    assert [s["nodes"] for s in record["stages"]] == [4, 40]
    for stage in record["stages"]:
        assert stage["iterations"] > 0 and stage["solve_time_s"] >= 0.0
    v = record["verification"]
    for key in ("depth_error_m", "pitch_error_deg", "speed_error_rel"):
        assert math.isfinite(v[key]) and v[key] >= 0.0
    # Measured 0.017 m; 0.1 m = 1 % of the depth change is our acceptance level for the replay.
    assert v["depth_error_m"] < 0.1


@pytest.mark.slow
def test_files_are_written(success):
    _, stdout, _, out = success
    # the set: a run_id, the SHA-256 of every other file, the usual modes (umask)
    saved = json.loads((out / "result.json").read_text())
    assert len(saved["run_id"]) == 32
    assert verify_set(out)
    for p in out.iterdir():
        assert hashlib.sha256(p.read_bytes()).hexdigest() == saved["sha256"].get(
            p.name, hashlib.sha256(p.read_bytes()).hexdigest())
    mask = os.umask(0o022)
    os.umask(mask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~mask
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask for p in out.iterdir())
    assert saved["acceptance"]["thresholds"] == {"depth_m": 0.1, "pitch_deg": 0.2,
                                                 "speed_rel": 0.005, "max_wall_s": 300.0}
    assert saved["acceptance"]["checks"]["depth_error_m"]["ok"] is True
    for name in PNGS:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 1000  # PNG signature (spec 5.2)
    saved = json.loads((out / "result.json").read_text())
    assert saved["status"] == "optimal" and saved["failed"] is False
    assert saved["final_time_s"] == json.loads(stdout)["final_time_s"]
    assert sorted(saved["files"]) == sorted([*PNGS, "trajectory.csv", "report.html",
                                             "result.json"])
    # Bounds in degrees, labelled: the DiveBounds defaults (radians) converted here.
    b, ref = saved["config"]["bounds"], DiveBounds()
    assert b["delta_N_max_deg"] == pytest.approx(math.degrees(ref.delta_N_max), rel=1e-12)
    assert b["rate_F_max_degps"] == pytest.approx(math.degrees(ref.rate_F_max), rel=1e-12)
    assert b["alpha_max_deg"] == pytest.approx(math.degrees(ref.alpha_max), rel=1e-12)
    assert b["speed_min_mps"] == ref.speed_min
    assert len(b) == len(dataclasses.fields(DiveBounds))  # every bound is written
    assert saved["config"]["nodes"] == [4, 6] and saved["config"]["depth_m"] == 10.0


@pytest.mark.slow
def test_csv_is_the_trajectory_in_degrees(success):
    _, stdout, _, out = success
    record = json.loads(stdout)
    header, data = _read_csv(out / "trajectory.csv")
    assert header == CSV_HEADER
    col = {h: data[:, i] for i, h in enumerate(header)}
    # End conditions of the dive (DiveConfig: y0 = -10 m, depth 10 m, level at both ends).
    assert col["t_s"][0] == 0.0
    assert col["t_s"][-1] == pytest.approx(record["final_time_s"], rel=1e-12)
    assert col["y_m"][0] == pytest.approx(-10.0, abs=1e-9)
    assert col["y_m"][-1] == pytest.approx(-20.0, abs=1e-9)
    # Degrees: the CSV maximum equals the summary's (same 401-point grid), and the cavitator
    # starts at the trim deflection printed in degrees.
    assert np.max(np.abs(col["theta_deg"])) == pytest.approx(record["max_pitch_deg"], rel=1e-12)
    assert col["delta_N_deg"][0] == pytest.approx(record["trim"]["delta_N_deg"], abs=1e-6)
    # Kinematics x' = V cos Theta (eq. 11): the trapezoid rule over the CSV gives the distance.
    dist = np.trapezoid(col["V_mps"] * np.cos(np.radians(col["Theta_deg"])), col["t_s"])
    assert dist == pytest.approx(record["horizontal_distance_m"], rel=1e-3)
    assert np.all(col["h0_m"] >= 0.0)


@pytest.mark.slow
def test_table_output_and_config_precedence(tmp_path):
    # The config file asks for 20 m and 8 samples; the explicit --depth 10 wins, samples stay.
    cfg = tmp_path / "dive.toml"
    cfg.write_text("depth = 20.0\nsamples = 8\n[bounds]\ndelta_N_max_deg = 1.5\n")
    out = tmp_path / "o"
    code, stdout, stderr = _run(["dive", *REDUCED, "--config", str(cfg), "--out", str(out),
                                 "--no-verify"])
    # without the replay the status is not earned: "unverified", exit 1, one line saying why
    assert code == 1, stderr
    _one_error_line(stderr.replace("supercav: unverified:", "supercav: error:"), "--no-verify")
    saved = json.loads((out / "result.json").read_text())
    assert saved["status"] == "unverified" and saved["solver_status"] == "converged"
    assert saved["config"]["depth_m"] == 10.0
    assert saved["config"]["samples"] == 8
    assert saved["config"]["bounds"]["delta_N_max_deg"] == pytest.approx(1.5, rel=1e-12)
    assert saved["verification"] is None
    for words in ("final time", "horizontal distance", "maximum pitch", "stage N = 4",
                  "stage 8 x N = 5", "unverified", "verification"):
        assert words in stdout
    assert f"{saved['final_time_s']:.4f} s" in stdout


@pytest.mark.parametrize("argv, words", [
    (["--depth", "0"], ["--depth", "[1, 100] m"]),
    (["--depth", "-5"], ["--depth", "[1, 100] m"]),
    (["--depth", "1000"], ["--depth", "[1, 100] m"]),
    (["--nodes", "5,200"], ["--nodes", "[2, 120]", "GB"]),
    (["--nodes", "5,x"], ["--nodes", "[2, 120]"]),
    (["--samples", "100"], ["--samples", "[3, 24]"]),
    (["--nodes", "1"], ["--nodes", ">= 2"]),
    (["--nodes", "5,1"], ["--nodes", ">= 2"]),
    (["--samples", "2"], ["--samples", ">= 3"]),
    (["--formulation", "spline"], ["--formulation"]),
])
def test_bad_options_exit_2_and_write_nothing(tmp_path, argv, words):
    out = tmp_path / "never"
    code, stdout, stderr = _run(["dive", *argv, "--out", str(out)])
    assert code == 2
    _one_error_line(stderr, *words)
    assert not out.exists()


@pytest.mark.parametrize("content, words", [
    (None, ["--config", "cannot read"]),  # missing file
    ("depth = \n", ["--config", "not valid TOML"]),
    ("dpeth = 12.0\n", ["--config", "dpeth: unknown key"]),
    ("[bounds]\nfoo_deg = 1.0\n", ["--config", "bounds.foo_deg"]),
    ("depth = -3.0\n", ["--config", "depth"]),
    # units are unmistakable: the bare radian name is refused with the suggested key
    ("[bounds]\ndelta_N_max = 1.34\n", ["--config", "bounds.delta_N_max_deg"]),
    ("[bounds]\nomega_max = 0.3\n", ["--config", "bounds.omega_max_degps"]),
    ("[bounds]\nrate_N_max_deg = 10\n", ["--config", "bounds.rate_N_max_degps"]),
    # a bad degree value is reported in degrees, with its range in degrees
    ("[bounds]\ndelta_N_max_deg = 45.0\n", ["--config", "bounds.delta_N_max_deg", "(0, 10] deg",
                                            "45"]),
    ("[bounds]\ndelta_N_max_deg = true\n", ["--config", "bounds.delta_N_max_deg", "bool"]),
    ("depth = true\n", ["--config", "depth", "bool"]),
    ("nodes = 5\n", ["--config", "nodes", "list"]),
    ("nodes = [5, true]\n", ["--config", "nodes", "bool"]),
    ("nodes = [5, 2.5]\n", ["--config", "nodes", "integer"]),
    ("[bounds]\ntf_max = 1e308\n", ["--config", "bounds.tf_max", "(0, 100] s"]),
    ("speed = 65.0\n", ["trim delta_N", "65 m/s", "bounds.delta_N_max_deg"]),
    ("speed = 300.0\n", ["--config", "speed", "[60, 110] m/s"]),
    ("[acceptance]\ndepth_m = -1\n", ["--config", "acceptance.depth_m"]),
    ("[acceptance]\npitch = 0.2\n", ["--config", "acceptance.pitch"]),
    ("[ipopt]\nmax_iterr = 5\n", ["--config", "ipopt.max_iterr", "not an accepted IPOPT option"]),
    ("[ipopt]\nmax_iter = \"five\"\n", ["--config [ipopt]", "ipopt.max_iter", "wrong type"]),
    ("[ipopt]\nmu_strategy = \"bogus\"\n", ["--config [ipopt]", "mu_strategy", "not a valid"]),
    ("[ipopt]\nlinear_solver = \"ma97\"\n", ["--config [ipopt]", "linear_solver", "mumps"]),
    ("[ipopt]\nmax_iter = true\n", ["--config", "ipopt.max_iter", "string or a number"]),
])
def test_bad_config_exit_2_and_write_nothing(tmp_path, content, words):
    path = tmp_path / "c.toml"
    if content is not None:
        path.write_text(content)
    out = tmp_path / "never"
    code, _, stderr = _run(["dive", "--config", str(path), "--out", str(out)])
    assert code == 2
    _one_error_line(stderr, *words)
    assert not out.exists()


def test_unreadable_vehicle_exit_2(tmp_path):
    out = tmp_path / "never"
    code, _, stderr = _run(["dive", "--vehicle", str(tmp_path / "none.toml"), "--out", str(out)])
    assert code == 2
    _one_error_line(stderr, "--vehicle")
    assert not out.exists()


@pytest.mark.parametrize("content, words", [
    (b"m = true\n", ["--vehicle", "m: must be a number", "bool"]),
    (b'm = "heavy"\n', ["--vehicle", "m: must be a number"]),
    (b"planing = 1\n", ["--vehicle", "planing: must be one of"]),
    (b"\x89PNG\r\n\x1a\n\x00\xff\xfe", ["--vehicle", "bin.toml", "not UTF-8"]),
])
def test_bad_vehicle_file_exit_2(tmp_path, content, words):
    path = tmp_path / "bin.toml"
    path.write_bytes(content)
    out = tmp_path / "never"
    code, _, stderr = _run(["dive", "--vehicle", str(path), "--out", str(out)])
    assert code == 2
    _one_error_line(stderr, *words)
    assert not out.exists()


def test_binary_config_names_the_file(tmp_path):
    path = tmp_path / "c.toml"
    path.write_bytes(b"\x00\xff\xfe\x89binary")
    code, _, stderr = _run(["dive", "--config", str(path), "--out", str(tmp_path / "never")])
    assert code == 2
    _one_error_line(stderr, "--config", "c.toml", "not UTF-8")


def test_unwritable_out_is_refused_before_solving(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):
            pytest.skip("running with privileges that ignore directory permissions")
        t0 = time.perf_counter()
        code, _, stderr = _run(["dive", *REDUCED, "--out", str(locked / "o")])
        assert code == 2
        _one_error_line(stderr, "--out", "not writable")
        assert time.perf_counter() - t0 < 5.0  # refused before the solve (~4 s here)
    finally:
        locked.chmod(0o700)


def test_out_under_a_file_is_refused_before_solving(tmp_path):
    # the parent cannot be created (a file is in the way): refused before any solve, as root too
    (tmp_path / "plain").write_text("x")
    t0 = time.perf_counter()
    code, _, stderr = _run(["dive", *REDUCED, "--out", str(tmp_path / "plain" / "sub" / "o")])
    assert code == 2
    _one_error_line(stderr, "--out", "not writable")
    assert time.perf_counter() - t0 < 5.0
    assert (tmp_path / "plain").read_text() == "x"


def test_out_with_foreign_files_is_refused(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    code, _, stderr = _run(["dive", *REDUCED, "--out", str(out)])
    assert code == 2
    _one_error_line(stderr, "--out", "thesis.tex", "not part of the supercav output set")
    assert (out / "thesis.tex").read_text() == "precious"


@pytest.mark.slow
def test_failed_solve_exit_1_with_partial_results(tmp_path):
    # One IPOPT iteration cannot converge; config_from_dict prefixes the key ("ipopt.max_iter").
    cfg = tmp_path / "fail.toml"
    cfg.write_text("[ipopt]\nmax_iter = 1\n")
    out = tmp_path / "o"
    code, stdout, stderr = _run(["dive", *REDUCED, "--config", str(cfg), "--out", str(out),
                                 "--json"])
    assert code == 1
    line = _one_error_line(stderr.replace("supercav: failed:", "supercav: error:"), "IPOPT",
                           "Maximum_Iterations_Exceeded", "stage N = 4")
    assert str(out) in line
    record = json.loads(stdout)
    assert record["failed"] is True and record["status"] == "failed"
    assert record["return_status"] == "Maximum_Iterations_Exceeded"
    saved = json.loads((out / "result.json").read_text())
    assert saved["failed"] is True and saved["status"] == "failed"
    assert saved["stages"][0]["iterations"] == 1 and len(saved["stages"]) == 1
    assert saved["config"]["ipopt_options"] == {"ipopt.max_iter": 1,
                                                "ipopt.max_wall_time": WALL_TIME_DEFAULT_S}
    assert (out / "trajectory.csv").exists()
    assert verify_set(out)


@pytest.mark.slow
def test_failed_run_goes_beside_a_good_set(success, tmp_path):
    # a copy of the good (optimal) set of the fixture, then a failing run into it
    _, _, _, good = success
    out = tmp_path / "o"
    out.mkdir()
    for p in good.iterdir():
        (out / p.name).write_bytes(p.read_bytes())
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    cfg = tmp_path / "fail.toml"
    cfg.write_text("[ipopt]\nmax_iter = 1\n")
    code, _, stderr = _run(["dive", *REDUCED, "--config", str(cfg), "--out", str(out)])
    assert code == 1
    beside = tmp_path / "o.failed"
    assert str(beside) in stderr and "--overwrite-failed" in stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # untouched
    assert json.loads((beside / "result.json").read_text())["status"] == "failed"
    assert verify_set(beside)
    # with --overwrite-failed the failed set replaces the good one
    code, _, _ = _run(["dive", *REDUCED, "--config", str(cfg), "--out", str(out),
                       "--overwrite-failed"])
    assert code == 1
    assert json.loads((out / "result.json").read_text())["status"] == "failed"


@pytest.mark.slow
def test_wall_time_limit_is_a_clear_status(tmp_path):
    cfg = tmp_path / "wall.toml"
    cfg.write_text("[ipopt]\nmax_wall_time = 0.01\n")
    out = tmp_path / "o"
    code, stdout, stderr = _run(["dive", *REDUCED, "--config", str(cfg), "--out", str(out),
                                 "--json"])
    assert code == 1
    _one_error_line(stderr.replace("supercav: failed:", "supercav: error:"),
                    "wall-clock limit", "ipopt.max_wall_time = 0.01 s", "stage N = 4")
    assert json.loads(stdout)["return_status"] == "Maximum_WallTime_Exceeded"


def test_out_that_is_a_file_is_bad_input(tmp_path):
    target = tmp_path / "file"
    target.write_text("x")
    code, _, stderr = _run(["dive", *REDUCED, "--out", str(target)])
    assert code == 2
    _one_error_line(stderr, "--out")
    assert target.read_text() == "x"


def test_help_documents_every_option_with_default(capsys):
    assert main(["dive", "--help"]) == 0  # main returns the exit status, even for --help
    text = " ".join(capsys.readouterr().out.split())
    for option, default in (("--depth", "default 10"), ("--nodes", "default 5,20"),
                            ("--samples", "default 12"), ("--formulation", "default rate"),
                            ("--cavity", "default delayed"), ("--vehicle", "default"),
                            ("--config", "default"), ("--out", "default out/dive"),
                            ("--json", "default"), ("--no-verify", "default")):
        assert option in text
        assert default in text
    assert text.count("default") >= 10


def test_non_finite_numbers_become_null_in_json():
    # result.json is strict JSON (supercav.io rejects NaN): e.g. an unfitted growth rate is nan.
    from supercav.cli import _json_safe

    safe = _json_safe({"a": [1.5, math.nan], "b": {"c": -math.inf}, "d": "text", "e": True})
    assert json.loads(json.dumps(safe, allow_nan=False)) == {
        "a": [1.5, None], "b": {"c": None}, "d": "text", "e": True}


@pytest.mark.slow
def test_sensitivities_are_the_finite_differences_of_two_dives(tmp_path):
    """`--sensitivities` (the KKT system) against a central difference of two paper-mode dives
    solved by the library (dt_f/d depth), and the deflection bound's per-degree scaling."""
    code, stdout, stderr = _run(["dive", "--mesh", "paper", "--sensitivities", "--json",
                                 "--out", str(tmp_path / "o")])
    sens = json.loads(stdout)["sensitivities"]
    h = 0.01
    tf = [solve_dive(DiveConfig(mesh="paper", depth=10.0 + s)).summary()["final_time_s"]
          for s in (-h, h)]
    assert sens["dtf_ddepth"]["unit"] == "s/m"  # measured 0.1105479 both ways
    assert sens["dtf_ddepth"]["value"] == pytest.approx((tf[1] - tf[0]) / (2 * h), rel=1e-5)
    assert sens["dtf_ddelta_N_max_deg"]["unit"] == "s/deg"
    assert sens["dtf_ddelta_N_max_deg"]["value"] < 0  # more authority, a faster dive


@pytest.mark.slow
def test_quiet_keeps_a_terminal_silent(tmp_path):
    # issue 22 point 4 / issue 19: --quiet keeps the progress line silent on a terminal's
    # stderr (a real pseudo-terminal, tests/test_progress_terminal.py's runner; that file's
    # test_a_dive_on_a_terminal_shows_its_phases checks the same command without --quiet
    # hears each solve stage)
    from test_progress_terminal import _on_a_terminal

    _, err = _on_a_terminal(["dive", "--nodes", "4", "--quiet", "--out", str(tmp_path / "b")])
    assert "stage 1/2" not in err and "solving" not in err
