"""Trust II (issue 18): never touch what is not ours, every accepted input physical or refused,
every command interruptible and bounded in time. One test (or one parametrized row) per numbered
finding of the audit (shared/audits/reliability-2026-12-20.md); inputs are checked with
``--check`` where the point is the refusal, so that no solve runs."""

from __future__ import annotations

import contextlib
import io
import json
import os
import stat
from pathlib import Path

import pytest

from supercav.cli import main
from supercav.export import OutputLock, read_set, verify_set, write_set

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CLIMB = (EXAMPLES / "manoeuvres" / "climb.toml").read_text()


def _run(argv, cwd=None):
    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    finally:
        os.chdir(old)
    return code, out.getvalue(), err.getvalue()


def _one_line(err: str, *words: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("supercav: "), lines[0]
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def _a_set(target: Path) -> dict:
    """A real supercav set written by the set writer (what a dive leaves)."""
    return write_set(target, {"trajectory.csv": lambda p: p.write_text("t\n0.0\n")},
                     {"status": "optimal"})


# ------------------------------------------------------------------ 1. user files in --out
@pytest.mark.parametrize("extra", ["notes.md", "mine/x.csv", "sub/data.bin"])
def test_a_users_file_beside_a_set_survives(tmp_path, extra):
    out = tmp_path / "o"
    _a_set(out)
    user = out / extra
    user.parent.mkdir(parents=True, exist_ok=True)
    user.write_text("precious")
    code, _, err = _run(["dive", "--nodes", "4,6", "--out", str(out)])
    assert code == 2
    _one_line(err, "--out", extra.split("/")[0], "--force")
    assert user.read_text() == "precious" and (out / "result.json").exists()


def test_a_set_of_ours_alone_may_be_replaced_and_force_replaces_any(tmp_path):
    out = tmp_path / "o"
    _a_set(out)
    assert _run(["dive", "--out", str(out), "--check"])[0] == 0  # ours alone: accepted
    (out / "trajectory.csv").write_text("edited by hand\n")  # a listed file, changed
    code, _, err = _run(["dive", "--out", str(out), "--check"])
    assert code == 2 and "changed since it was written" in err
    (out / "notes.md").write_text("x")
    assert _run(["dive", "--out", str(out), "--check", "--force"])[0] == 0


def test_a_result_json_alone_does_not_make_a_folder_ours(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "result.json").write_text("{}")
    (out / "thesis.tex").write_text("precious")
    code, _, err = _run(["plan", str(EXAMPLES / "manoeuvres" / "climb.toml"), "--out",
                         str(out), "--check"])
    assert code == 2
    _one_line(err, "thesis.tex")


def test_the_set_writer_itself_never_replaces_a_foreign_folder(tmp_path):
    out = tmp_path / "o"
    _a_set(out)
    (out / "notes.md").write_text("precious")
    with pytest.raises(ValueError, match="notes.md"):
        _a_set(out)
    assert (out / "notes.md").read_text() == "precious"


# ------------------------------------------------------------------ 2. outside --out
def test_a_spec_name_cannot_leave_the_output_folder(tmp_path):
    work = tmp_path / "w" / "x"
    work.mkdir(parents=True)
    spec = work / "evil.toml"
    spec.write_text('name = "../../../../victim"\n' + CLIMB.split("\n", 2)[2])
    code, out, err = _run(["plan", str(spec), "--check"], cwd=work)
    assert code == 0, err
    assert out.strip().endswith("--out out/plan/victim)"), out
    assert not (tmp_path / "victim").exists()


@pytest.mark.parametrize("option", ['output_file = "LOG"', 'option_file_name = "LOG"',
                                    "print_level = 12", 'file_print_level = 5'])
def test_ipopt_file_and_print_options_are_refused(tmp_path, option):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[ipopt]\n" + option.replace("LOG", str(tmp_path / "ipopt.log")) + "\n")
    code, _, err = _run(["dive", "--config", str(cfg), "--out", str(tmp_path / "o")])
    assert code == 2
    _one_line(err, "--config", option.split(" ")[0])
    assert not (tmp_path / "ipopt.log").exists() and not (tmp_path / "o").exists()


def test_sweep_ipopt_options_are_checked_up_front(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[base]\nnodes = [4, 6]\n[base.ipopt]\noutput_file = "x.log"\n'
                 "[axes]\ndepth = [5.0, 10.0]\n")
    code, _, err = _run(["sweep", str(f), "--out", str(tmp_path / "s")])
    assert code == 2
    _one_line(err, "output_file")
    f.write_text("[base]\nnodes = [4, 6]\n[base.ipopt]\nbogus_option = 1\n"
                 "[axes]\ndepth = [5.0, 10.0]\n")
    code, _, err = _run(["sweep", str(f), "--out", str(tmp_path / "s")])
    assert code == 2
    _one_line(err, "bogus_option")


# ------------------------------------------------------------------ 4. hangs: time limits
@pytest.mark.slow
def test_the_replay_time_limit_fires_and_is_named(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[acceptance]\nmax_wall_s = 0.001\n")
    out = tmp_path / "o"
    code, stdout, err = _run(["dive", "--nodes", "4,6", "--config", str(cfg), "--out",
                              str(out), "--json"])
    assert code == 1
    record = json.loads(stdout)
    assert record["status"] == "unverified"
    assert "the replay check exceeded its time limit of 0.001 s (acceptance.max_wall_s)" in (
        record["reason"])
    assert verify_set(out)


def test_a_phase_past_its_limit_ends_the_run_with_the_limit_named(tmp_path, monkeypatch):
    from supercav.cli import simulate

    monkeypatch.setattr(simulate, "SIMULATE_MAX_WALL_S", 0.5)
    code, _, err = _run(["simulate", "--duration", "30", "--out", str(tmp_path / "t.csv")])
    assert code == 1
    _one_line(err, "the simulation exceeded its time limit of 0.5 s", "SIMULATE_MAX_WALL_S")
    assert not (tmp_path / "t.csv").exists()


def test_ten_thousand_pulses_are_refused(tmp_path):
    cfg = tmp_path / "g.toml"
    cfg.write_text("".join("[[disturbance]]\nstart_s = 0.1\nduration_s = 0.01\n"
                           "force_y_N = 1.0\n" for _ in range(10_000)))
    code, _, err = _run(["guide", "--config", str(cfg), "--out", str(tmp_path / "g")])
    assert code == 2
    _one_line(err, "10000", "at most 100")


# ------------------------------------------------------------------ 5. tracebacks
LONG = "y" * 256


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--duration", "0.5", "--out", ""], ["--out", "empty"]),
    (["simulate", "--duration", "0.5", "--out", "."], ["--out", "must name a file"]),
    (["simulate", "--duration", "0.5", "--out", "DIR"], ["--out", "directory"]),
    (["simulate", "--duration", "0.5", "--out", LONG + ".csv"], ["--out", "255"]),
    (["dive", "--nodes", "4,6", "--out", LONG], ["--out", "255"]),
    (["dive", "--nodes", "4,6", "--config", "/dev/zero"], ["--config", "not a regular file"]),
    (["dive", "--nodes", "4,6", "--out", "/sys/supercav-test"], ["--out", "not writable"]),
    (["guide", "--out", "/sys/supercav-test"], ["--out", "not writable"]),
    (["sweep", "SWEEP", "--out", "/sys/supercav-test"], ["--out", "not writable"]),
    (["sweep", "--plot", "/sys"], ["--plot", "no results"]),
    (["sweep", "--plot", "DIR", "--resume"], ["--plot"]),
    (["dive", "--nodes=-5,20"], ["--nodes", ">= 2"]),
    (["dive", "--nodes", "-5,20"], ["--nodes", "--nodes=-5,20"]),
])
def test_no_traceback_one_line(tmp_path, argv, words):
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text("[base]\nnodes = [4, 6]\n[axes]\ndepth = [5.0]\n")
    argv = [str(tmp_path) if a == "DIR" else str(sweep_file) if a == "SWEEP" else a
            for a in argv]
    code, _, err = _run(argv, cwd=tmp_path)
    assert code in (1, 2)
    _one_line(err, *words)


def test_simulate_on_an_unwritable_folder_is_one_line(tmp_path):
    code, _, err = _run(["simulate", "--duration", "0.2", "--out", "/sys/t.csv"])
    assert code in (1, 2)
    _one_line(err, "--out")


def test_a_bug_is_one_line_with_a_log_of_the_traceback(tmp_path, monkeypatch):
    from supercav.cli import trim as trim_cmd

    def broken(args, params, speed):
        raise KeyError("a bug")

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(trim_cmd, "_one", broken)
    code, _, err = _run(["trim", "--speed", "85"])
    assert code == 1
    line = _one_line(err, "internal error KeyError", "traceback in")
    log = Path(line.split("traceback in ")[1].rstrip(")"))
    assert log.is_file() and "KeyError" in log.read_text() and log.is_relative_to(tmp_path)


# ------------------------------------------------------------------ 6./7. nonsense inputs
def _plan_file(tmp_path, start="depth = 10.0\nspeed = 85.0\n", phase="", solver="", top=""):
    f = tmp_path / "p.toml"
    f.write_text(f'{top}name = "p"\n[start]\n{start}[[phase]]\n{phase}{solver}')
    return str(f)


NONSENSE_PLANS = [
    # (start, phase tables, words of the refusal)
    ("depth = 5.0\nspeed = 85.0\n", "[phase.end]\ndepth = -15.0\n", "above the water surface"),
    ("depth = 0.5\nspeed = 85.0\n", "[phase.end]\ndepth = 5.0\n", "below the water surface"),
    ("depth = 10.0\nspeed = 110.0\n", "[phase.end]\ndepth = 5.0\n", "room to manoeuvre"),
    ("depth = 10.0\nspeed = 85.0\n", "duration_min_s = 50.0\n[phase.end]\ndepth = 5.0\n",
     "exceeds"),
    ("depth = 10.0\nspeed = 85.0\n", "[phase.end]\ndepth = 100.0\n[phase.bounds]\ntf_max = 0.3\n",
     "cannot be made"),
    ("depth = 10.0\nspeed = 85.0\n", "[phase.end]\ndepth = 0.0\nx = 9000.0\n", "cannot be reached"),
    ("depth = 10.0\nspeed = 85.0\n", "[phase.end]\ndepth = 0.0\nx = 0.0\n", "too short"),
    ("depth = 10.0\nspeed = 85.0\n",
     "[phase.end]\ndepth = 0.0\n[phase.path]\nfloor = [[0.0, 2.0], [400.0, 2.0]]\n"
     "ceiling = [[0.0, 3.0], [400.0, 3.0]]\n", "not below the ceiling"),
    ("depth = 10.0\nspeed = 85.0\n",
     "[phase.end]\ndepth = 0.0\n[phase.path]\nfloor = [[0.0, -1.0], [400.0, -1.0]]\n",
     "below the floor"),
    ("depth = 10.0\nspeed = 85.0\n",
     "[phase.end]\ndepth = 8.0\n[phase.path]\nfloor = [[0.0, 5.0], [400.0, 5.0]]\n",
     "every point of the floor"),
    ("depth = 10.0\nspeed = 85.0\npast = { t_s = [-0.1, 0.0], x_m = [-100.0, 0.0], "
     "depth_m = [0.0, 0.0], speed_mps = [85.0, 85.0], path_angle_deg = [0.0, 0.0], "
     "pitch_deg = [0.0, 0.0], omega_degps = [0.0, 0.0] }\n",
     "[phase.end]\ndepth = 5.0\n", "contradicts"),
]


@pytest.mark.parametrize("start, phase, words", NONSENSE_PLANS)
def test_nonsense_plans_are_refused_before_solving(tmp_path, start, phase, words):
    code, _, err = _run(["plan", _plan_file(tmp_path, start, phase), "--out",
                         str(tmp_path / "o")])
    assert code == 2
    _one_line(err, words)
    assert not (tmp_path / "o").exists()


NONSENSE_ARGV = [
    (["dive", "--config", "CFG:y0 = 500.0"], "above the water surface"),
    (["dive", "--config", "CFG:y0 = 0.0"], "below it"),
    (["dive", "--tolerance", "0.001"], "--mesh auto"),
    (["dive", "--depth", "1_0"], "--depth"),
    (["dive", "--depth", "\u0665"], "--depth"),
    (["dive", "--nodes", "\u0665,\u0662\u0660"], "--nodes"),
    (["dive", "--vehicle", "CFG:g = 0.0"], "g: must be in"),
    (["dive", "--vehicle", "CFG:I_z = 1e-12"], "I_z: must be in"),
    (["dive", "--vehicle", "CFG:L = 1e6"], "L: must be in"),
    (["dive", "--vehicle", "CFG:m = 1e-300"], "m: must be in"),
    (["dive", "--vehicle", "CFG:kappa = 1e6"], "kappa: must be in"),
    (["dive", "--config", "CFG:speed = 110.0"], "room to manoeuvre"),
    (["dive", "--depth", "100", "--config", "CFG:[bounds]\ntf_max = 0.3"], "cannot be reached"),
    (["dive", "--depth", "20", "--speed", "70"], "to manoeuvre with"),  # 20 m / 70 m/s
    (["trim", "--speed", "1000"], "--speed"),
    (["simulate", "--speed", "1000", "--duration", "1"], "--speed"),
    (["simulate", "--vehicle", "CFG:I_z = 1e-12", "--duration", "0.5"], "I_z: must be in"),
    (["guide", "--mismatch", "mass=5%,mass=-5%"], "given twice"),
    (["guide", "--offset", "depth=0.3,depth=-0.3"], "given twice"),
    (["guide", "--mismatch", ",,,"], "--mismatch"),
    (["guide", "--mismatch", "mass"], "no '='"),
    (["guide", "--config", "CFG:[[disturbance]]\nstart_s = 1e6\nduration_s = 0.1\n"
      "force_y_N = 10.0"], "never act"),
    (["guide", "--config", "CFG:[[disturbance]]\nstart_s = 0.1\nduration_s = 1e308\n"
      "force_y_N = 1e308"], "disturbance[0]"),
    (["guide", "--config", "CFG:noise_depth_m = 1e6"], "noise_depth_m"),
    (["sweep", "CFG:[base]\nnodes = [4, 6]\n[axes]\ndepth = [" + ", ".join(
        str(1.0 + 0.01 * i) for i in range(100)) + "]\nspeed = [" + ", ".join(
        str(80.0 + 0.1 * i) for i in range(100)) + "]"], "--max-cases"),
    (["sweep", "--workers", "512", "CFG:[axes]\ndepth = [5.0]"], "--workers"),
]


@pytest.mark.parametrize("argv, words", NONSENSE_ARGV)
def test_nonsense_command_lines_are_refused(tmp_path, argv, words):
    args = []
    for a in argv:
        if a.startswith("CFG:"):
            f = tmp_path / f"f{len(args)}.toml"
            f.write_text(a[4:] + "\n")
            a = str(f)
        args.append(a)
    if args[0] in ("dive", "guide", "plan"):
        args += ["--out", str(tmp_path / "o")]
    code, _, err = _run(args, cwd=tmp_path)
    assert code == 2, err
    _one_line(err, words)
    assert not (tmp_path / "o").exists()


def test_a_late_pulse_inside_the_window_is_warned(tmp_path):
    cfg = tmp_path / "g.toml"
    cfg.write_text("[[disturbance]]\nstart_s = 50.0\nduration_s = 0.1\nforce_y_N = 10.0\n")
    code, _, err = _run(["guide", "--config", str(cfg), "--out", str(tmp_path / "g"),
                         "--check"])
    assert code == 0 and "warning" in err and "never act" in err


@pytest.mark.slow
def test_a_sweep_case_the_dive_would_refuse_is_a_row_that_says_why():
    from supercav import sweep

    rows = sweep.run(sweep.spec_from_dict({"base": {"nodes": [4, 6]}, "cases": [
        {"speed": 65.0}]})).to_pylist()
    assert rows[0]["status"] == "failed"
    assert rows[0]["message"].startswith("refused before solving: speed: the trim delta_N")


# ------------------------------------------------------------------ 8. concurrent writers
@pytest.mark.slow
def test_a_second_writer_to_one_out_is_refused_naming_the_first(tmp_path):
    out = tmp_path / "o"
    with OutputLock(out):
        for argv in (["dive", "--out", str(out), "--check"],
                     ["sweep", "SWEEP", "--out", str(out), "--check"]):
            f = tmp_path / "s.toml"
            f.write_text("[base]\nnodes = [4, 6]\n[axes]\ndepth = [5.0]\n")
            argv = [str(f) if a == "SWEEP" else a for a in argv]
            code, _, err = _run(argv)
            assert code == 2
            _one_line(err, "in use by another supercav run", f"pid {os.getpid()}")
    assert _run(["dive", "--out", str(out), "--check"])[0] == 0  # released with the run


# ------------------------------------------------------------------ 9. reproducible records
@pytest.mark.slow
def test_a_record_names_versions_argv_and_its_inputs_as_read(tmp_path):
    import hashlib

    cfg = tmp_path / "c.toml"
    cfg.write_text("samples = 10\n")
    out = tmp_path / "o"
    argv = ["dive", "--nodes", "4,6", "--config", str(cfg), "--out", str(out), "--json"]
    code, stdout, err = _run(argv)
    assert code in (0, 1), err
    rec = read_set(out)
    prov = rec["provenance"]
    assert prov["argv"] == ["supercav", *argv]
    import casadi
    import numpy

    assert prov["versions"]["casadi"] == casadi.__version__
    assert prov["versions"]["numpy"] == numpy.__version__
    assert "supercav" in prov["versions"] and "python" in prov["versions"]
    assert prov["inputs"]["config"]["sha256"] == hashlib.sha256(cfg.read_bytes()).hexdigest()
    mask = os.umask(0o022)
    os.umask(mask)
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask for p in out.iterdir())
