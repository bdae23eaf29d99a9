"""Interrupts and kills of ``supercav dive`` as real subprocesses (issue 8).

SIGINT / SIGTERM: one line, exit 130 / 143, the previous set in --out untouched. SIGKILL during
the write phase: --out holds the complete old or the complete new set (the SHA-256 in result.json
match the files) and the next run leaves no temporary directory behind.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import supercav
from supercav.export import read_set, verify_set

pytestmark = pytest.mark.slow

SRC = str(Path(supercav.__file__).resolve().parents[1])
FAST = ["--nodes", "4,6"]


def _start(out: Path, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": SRC}
    return subprocess.Popen([sys.executable, "-m", "supercav.cli", "dive", *FAST, "--out",
                             str(out), *extra], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _temps(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def _writing(out: Path) -> bool:
    """The set's temporary directory exists (not the writability probe made before solving)."""
    return any("probe" not in name for name in _temps(out))


@pytest.fixture(scope="module")
def old_set(tmp_path_factory):
    """A complete optimal set of a 10 m dive: the 'previous result' every test starts from."""
    out = tmp_path_factory.mktemp("kill") / "dive"
    proc = _start(out, "--depth", "10")
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert verify_set(out)
    return out


def _copy_set(src: Path, dst: Path) -> Path:
    dst.mkdir(parents=True)
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    return dst


def _wait_for(predicate, proc, timeout=300.0, step=0.002) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(step)
    return False


@pytest.mark.parametrize("sig, code, delay", [
    (signal.SIGINT, 130, 2.0),   # while building / solving the first stage
    (signal.SIGINT, 130, 6.0),   # later in the solve
    (signal.SIGTERM, 143, 4.0),
])
def test_interrupt_during_solve_leaves_old_set(tmp_path, old_set, sig, code, delay):
    out = _copy_set(old_set, tmp_path / "dive")
    before = read_set(out)["run_id"]
    # a long solve (paper mode, N = 100: ~25 s on the quiet machine; the default mesh's 5,100
    # ended in under 6 s, so the 6 s case skipped) so that the signal arrives during the solve
    proc = _start(out, "--depth", "12", "--nodes", "5,100", "--mesh", "paper")
    time.sleep(delay)
    proc.send_signal(sig)
    t0 = time.monotonic()
    _, err = proc.communicate(timeout=120)
    latency = time.monotonic() - t0
    lines = err.strip().splitlines()
    if proc.returncode == 0:  # finished before the signal on a fast machine: nothing to test
        pytest.skip("the run ended before the signal")
    assert proc.returncode == code, err
    assert len(lines) == 1 and "interrupted" in lines[0], err
    assert signal.Signals(sig).name in lines[0]
    assert latency < 10.0  # IPOPT does not hold the signal until its stage ends
    assert verify_set(out) and read_set(out)["run_id"] == before
    assert _temps(out) == []


def test_sigint_during_write_phase(tmp_path, old_set):
    out = _copy_set(old_set, tmp_path / "dive")
    before = read_set(out)["run_id"]
    proc = _start(out, "--depth", "12")
    assert _wait_for(lambda: _writing(out), proc), "the write phase was never seen"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    lines = err.strip().splitlines()
    assert proc.returncode in (130, 0), err
    assert verify_set(out)  # a complete set either way
    if proc.returncode == 130:
        assert len(lines) == 1 and "interrupted" in lines[0], err
        if "after the output set was written" not in lines[0]:
            assert read_set(out)["run_id"] == before
    assert _temps(out) == []


@pytest.mark.parametrize("wait_s", [0.0, 0.1])
def test_sigkill_during_write_phase_leaves_a_complete_set(tmp_path, old_set, wait_s):
    out = _copy_set(old_set, tmp_path / "dive")
    before = read_set(out)
    proc = _start(out, "--depth", "12")
    assert _wait_for(lambda: _writing(out), proc), "the write phase was never seen"
    time.sleep(wait_s)
    proc.kill()
    proc.communicate(timeout=60)
    time.sleep(0.5)  # the child dies with the parent (PR_SET_PDEATHSIG)
    assert verify_set(out), sorted(p.name for p in out.iterdir())
    after = read_set(out)
    assert after["run_id"] == before["run_id"] or after["config"]["depth_m"] == 12.0
    # the next run cleans the stale temporary directory of the killed one
    proc = _start(out, "--depth", "10", "--mesh", "paper", "--overwrite-failed", "--no-verify")
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 1, err  # --no-verify: "unverified"
    assert _temps(out) == []
    assert verify_set(out)
    assert json.loads((out / "result.json").read_text())["status"] == "unverified"


def test_sigint_during_simulate_is_one_line_and_writes_nothing(tmp_path):
    env = {**os.environ, "PYTHONPATH": SRC}
    target = tmp_path / "traj.csv"
    proc = subprocess.Popen([sys.executable, "-m", "supercav.cli", "simulate", "--duration", "30",
                             "--out", str(target)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    time.sleep(4.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the simulation ended before the signal")
    assert proc.returncode == 130
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "interrupted (SIGINT)" in lines[0], err
    assert not target.exists() and list(tmp_path.iterdir()) == []
