"""`supercav guide` and `supercav sweep` interrupted as real subprocesses (issue 18): one line
naming the phase, exit 130 / 143, the old output set intact, no CasADi or Dask noise."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import supercav
from supercav.export import read_set, verify_set, write_set

pytestmark = pytest.mark.slow
SRC = str(Path(supercav.__file__).resolve().parents[1])


def _old_set(out: Path) -> str:
    rec = write_set(out, {"trajectory.csv": lambda p: p.write_text("t\n0.0\n")},
                    {"status": "reached"})
    return rec["run_id"]


def _start(argv, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": SRC}
    return subprocess.Popen([sys.executable, "-m", "supercav.cli", *argv], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _child_started(pid: int, timeout: float = 60.0) -> bool:
    """The supervised child (the flight) has been forked by ``pid``."""
    path = Path(f"/proc/{pid}/task/{pid}/children")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            own = Path(f"/proc/{pid}/cmdline").read_bytes()
            for child in path.read_text().split():  # a fork has the parent's command line
                try:
                    if Path(f"/proc/{child}/cmdline").read_bytes() == own:
                        return True
                except OSError:
                    continue
        except OSError:
            return False
        time.sleep(0.02)
    return False


# two moments before the flight (the imports and checks inside main(); earlier, in the
# interpreter's own start-up, Python itself reports the signal) and three inside it
@pytest.mark.parametrize("moment, delay, sig", [
    ("start", 1.0, signal.SIGINT), ("start", 2.0, signal.SIGTERM),
    ("flight", 0.5, signal.SIGINT), ("flight", 3.0, signal.SIGTERM),
    ("flight", 6.0, signal.SIGINT)])
def test_guide_interrupted_exits_with_the_signal_and_keeps_the_old_set(tmp_path, moment, delay,
                                                                       sig):
    out = tmp_path / "g"
    run_id = _old_set(out)
    proc = _start(["guide", "--depth", "5", "--out", str(out)])
    if moment == "flight":
        assert _child_started(proc.pid)
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err
    # a first run on a machine compiles the horizon's kernels and says so on its own line
    lines = [ln for ln in err.strip().splitlines()
             if ln and not ln.startswith("supercav: compiling")]
    assert len(lines) == 1 and "interrupted" in lines[0], err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    if moment == "flight":
        assert "while flying the closed loop" in lines[0], lines[0]
    assert verify_set(out) and read_set(out)["run_id"] == run_id
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_sweep_interrupted_by_the_terminal_group_is_one_line(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[base]\nnodes = [4, 6]\n[axes]\ndepth = [3.0, 5.0, 7.0, 9.0, 11.0, 13.0]\n")
    out = tmp_path / "s"
    proc = _start(["sweep", str(f), "--out", str(out), "--json"], start_new_session=True)
    deadline = time.monotonic() + 120
    while not list((out / "results").glob("part-*.parquet")) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    _, err = proc.communicate(timeout=120)
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    assert proc.returncode == 130, err
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert len(lines) == 1 and "interrupted (SIGINT)" in lines[0], err


def _full_disk():
    """In the child: files may grow to 60 kB only (RLIMIT_FSIZE) and a write past it fails with
    EFBIG, as on a full disk (SIGXFSZ ignored)."""
    import resource

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (60_000, 60_000))


@pytest.mark.parametrize("command", [
    ["dive", "--nodes", "4", "--no-verify"],
    ["simulate", "--duration", "2.0"],
])
def test_a_full_disk_is_one_line_and_keeps_the_old_output(tmp_path, command):
    if command[0] == "simulate":
        out = tmp_path / "t.csv"
        out.write_text("old\n")
        argv = [*command, "--out", str(out)]
    else:
        out = tmp_path / "o"
        run_id = _old_set(out)
        argv = [*command, "--out", str(out)]
    proc = _start(argv, preexec_fn=_full_disk)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, err
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("supercav: error")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "File too large" in lines[0] or "cannot write" in lines[0], lines[0]
    if command[0] == "simulate":
        assert out.read_text() == "old\n"
    else:
        assert verify_set(out) and read_set(out)["run_id"] == run_id
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name], list(tmp_path.iterdir())


def test_a_campaign_from_the_command_line_resumes_and_guards_its_folder(tmp_path):
    """`supercav guide SPEC.toml --monte-carlo N` (the smoke spec: 0.15 s flights): rows,
    summary, figures and report.html; a resume flies nothing again; a user's file stops it."""
    import json

    from supercav.guidance.campaign import read_campaign

    spec = Path(__file__).resolve().parents[1] / "examples" / "guidance" / "smoke_campaign.toml"
    out = tmp_path / "c"
    argv = ["guide", str(spec), "--monte-carlo", "2", "--workers", "0", "--out", str(out),
            "--json"]
    proc = _start(argv)
    stdout, err = proc.communicate(timeout=600)
    assert proc.returncode == 1, err  # the smoke flights stop at 0.15 s: "missed" by design
    summary = json.loads(stdout)
    assert summary["runs"] == 2 and summary["counts"]["missed"] == 2
    for name in ("summary.json", "campaign.json", "run.json", "report.html", "end_errors.png"):
        assert (out / name).is_file(), name
    rows = read_campaign(out).to_pylist()
    proc = _start([*argv, "--resume"])
    proc.communicate(timeout=600)
    again = read_campaign(out).to_pylist()

    def key(r):  # repr: a run stopped early has no oracle, and NaN != NaN
        return r["case_id"], r["status"], repr(r["depth_error_m"]), repr(r["plant_time_s"])

    assert sorted(map(key, again)) == sorted(map(key, rows))  # nothing flown twice or lost
    (out / "notes.md").write_text("mine")
    proc = _start(argv)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 2 and "notes.md" in err
