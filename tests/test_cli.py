"""Tests of the supercav command (supercav.cli.main)."""

import csv
import json
import math

import pytest

from supercav.cli import main


@pytest.fixture(scope="module")
def reference_trim():
    from supercav.vehicle.trim import trim

    return trim()


def _one_error_line(capsys, *fields):
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("supercav: error: ")
    for f in fields:
        assert f in lines[0]
    return lines[0]


def test_no_subcommand_lists_commands(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "trim" in out and "simulate" in out


def test_trim_alone_compares_both_presets_with_their_published_trims(capsys, reference_trim):
    assert main(["trim", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["vehicle"] for r in rows] == ["paper", "dk2003"]
    paper = rows[0]
    assert paper["thrust_N"] == pytest.approx(reference_trim.thrust, rel=1e-12)
    assert paper["published_thrust_N"] == 3890.0  # paper sec. 4
    assert paper["published_delta_N_deg"] == pytest.approx(-0.903)
    assert paper["thrust_gap_rel"] == pytest.approx(reference_trim.thrust / 3890.0 - 1.0)
    assert rows[1]["speed_m_s"] == 75.0 and rows[1]["success"]
    assert main(["trim"]) == 0
    out = capsys.readouterr().out
    assert "paper" in out and "dk2003" in out and "published" in out


def test_trim_json_matches_library(capsys, reference_trim):
    assert main(["trim", "--json", "--vehicle", "paper"]) == 0
    record = json.loads(capsys.readouterr().out)  # exactly one JSON object
    for key in ("thrust_N", "delta_N_deg", "delta_F_deg", "residual_max", "speed_mps"):
        assert key in record
    # Independent path: the library's trim, converted here.
    assert record["thrust_N"] == pytest.approx(reference_trim.thrust, rel=1e-12)
    assert record["delta_N_deg"] == pytest.approx(math.degrees(reference_trim.delta_N), rel=1e-12)
    assert record["delta_F_deg"] == pytest.approx(math.degrees(reference_trim.delta_F), rel=1e-12)
    assert record["speed_mps"] == 85.0
    # Sanity against the paper (sec. 4: 3.89 kN, -0.903 deg, 0.770 deg): signs and magnitudes.
    assert 3000.0 < record["thrust_N"] < 4500.0
    assert -1.2 < record["delta_N_deg"] < -0.6
    assert 0.5 < record["delta_F_deg"] < 1.0


def test_trim_table_is_readable(capsys):
    assert main(["trim", "--speed", "80"]) == 0
    out = capsys.readouterr().out
    assert "thrust_N" in out and "delta_F_deg" in out and "80" in out


def test_trim_with_vehicle_file(tmp_path, capsys, reference_trim):
    path = tmp_path / "heavy.toml"
    path.write_text("m = 30.0\n")
    assert main(["trim", "--json", "--vehicle", str(path)]) == 0
    record = json.loads(capsys.readouterr().out)
    # More weight to carry needs more lift, hence more induced drag and thrust.
    assert record["thrust_N"] > reference_trim.thrust


@pytest.mark.parametrize(
    "argv, field",
    [
        (["trim", "--speed", "-5"], "--speed"),
        (["trim", "--speed", "abc"], "--speed"),
        (["trim", "--pitch", "45"], "--pitch"),
        (["simulate", "--duration", "0"], "--duration"),
        (["simulate", "--fin-step", "20"], "--fin-step"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(argv, field, capsys):
    assert main(argv) == 2
    line = _one_error_line(capsys, field)
    assert "must be" in line or "invalid choice" in line


@pytest.mark.parametrize(
    "content, field",
    [
        ("wingspan = 3.0\n", "wingspan"),  # unknown key
        ("m = [\n", "not valid TOML"),  # not TOML
        ("m = -1.0\n", "m: must be"),  # invalid value
    ],
)
@pytest.mark.parametrize("command", ["trim", "simulate"])
def test_bad_vehicle_file_exit_2_and_no_output(tmp_path, capsys, content, field, command):
    vehicle = tmp_path / "v.toml"
    vehicle.write_text(content)
    out = tmp_path / "traj.csv"
    argv = [command, "--vehicle", str(vehicle)]
    if command == "simulate":
        argv += ["--out", str(out), "--duration", "0.05"]
    assert main(argv) == 2
    _one_error_line(capsys, field)
    assert not out.exists()


def test_unreadable_vehicle_file(tmp_path, capsys):
    out = tmp_path / "traj.csv"
    argv = ["simulate", "--vehicle", str(tmp_path / "missing.toml"), "--out", str(out)]
    assert main(argv) == 2
    _one_error_line(capsys, "missing.toml")
    assert not out.exists()


def test_bad_simulate_input_writes_nothing(tmp_path, capsys):
    out = tmp_path / "traj.csv"
    assert main(["simulate", "--duration", "-1", "--out", str(out)]) == 2
    _one_error_line(capsys, "--duration")
    assert main(["simulate", "--duration", "0.2", "--fin-step", "1", "--step-time", "0.5",
                 "--out", str(out)]) == 2
    _one_error_line(capsys, "--step-time")
    assert list(tmp_path.iterdir()) == []


def test_simulate_trim_json_and_csv(tmp_path, capsys, reference_trim):
    out = tmp_path / "traj.csv"
    assert main(["simulate", "--duration", "0.3", "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["success"] is True
    assert summary["t_final_s"] == pytest.approx(0.3)
    assert summary["max_depth_drift_m"] < 1e-3  # level trim holds (brief: < 1 mm)
    assert summary["x_final_m"] == pytest.approx(85.0 * 0.3, rel=1e-9)  # x = V t
    assert summary["max_h0_m"] == 0.0
    assert summary["trim_thrust_N"] == pytest.approx(reference_trim.thrust, rel=1e-12)
    with open(out, newline="") as handle:
        rows = list(csv.reader(handle))
    header = rows[0]
    assert header[:7] == ["t_s", "x_m", "y_m", "V_mps", "Theta_deg", "theta_deg", "omega_degps"]
    assert "delta_N_deg" in header and "h0_m" in header and "planing_force_N" in header
    last = dict(zip(header, map(float, rows[-1]), strict=True))
    assert last["t_s"] == pytest.approx(0.3)
    # Controls in degrees: the trim angles.
    assert last["delta_F_deg"] == pytest.approx(math.degrees(reference_trim.delta_F), rel=1e-12)


def test_simulate_fin_pulse_reaches_the_wall(capsys):
    # Same pulse as tests/test_simulate.py (-1.5 deg of fin for 0.1 s): the transom planes.
    argv = ["simulate", "--duration", "0.3", "--fin-step", "-1.5", "--step-time", "0.05",
            "--step-duration", "0.1", "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["max_h0_m"] > 0.0
    assert summary["max_planing_force_N"] > 0.0
    assert summary["min_planing_moment_Nm"] < 0.0
    assert summary["max_abs_theta_change_deg"] > 1.0  # measured 1.66 deg, max h0 4.2 mm
