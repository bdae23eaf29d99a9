"""Progress on a terminal (issue 22): `supercav dive` run with its standard error on a real
pseudo-terminal (80 columns) says something at once and then shows its phase and elapsed time;
with --json nothing but the record."""

from __future__ import annotations

import fcntl
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest

import supercav

SRC = str(Path(supercav.__file__).resolve().parents[1])
pytestmark = pytest.mark.slow


def _on_a_terminal(argv):
    """(seconds to the first byte on stderr, all of stderr) of the command on a pty."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    start = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "supercav.cli", *argv], stderr=slave,
                            stdout=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
                            env={**os.environ, "PYTHONPATH": SRC})
    os.close(slave)
    data, first = b"", None
    while True:
        ready, _, _ = select.select([master], [], [], 0.1)
        if ready:
            try:
                chunk = os.read(master, 4096)
            except OSError:
                break
            if not chunk:
                break
            first = time.monotonic() - start if first is None else first
            data += chunk
        elif proc.poll() is not None:
            break
    proc.wait(timeout=60)
    os.close(master)
    return first, data.decode(errors="replace")


def test_a_dive_on_a_terminal_shows_its_phases(tmp_path):
    first, err = _on_a_terminal(["dive", "--nodes", "4", "--out", str(tmp_path / "o")])
    assert first is not None and first < 2.0  # the first line comes before any import work
    assert "dive: checking the inputs" in err.splitlines()[0]
    for phase in ("solving: ", "verifying: ", "done in"):
        assert phase in err, err[-500:]
    # issue 22 point 4 / issue 19: the planner's progress(text) reaches the progress line
    # (tests/test_cli_dive.py ran the same command a second time for these notes)
    for note in ("stage 1/2: 4 nodes", "stage 2/2: 40 nodes", "Solve_Succeeded in"):
        assert note in err, err[-800:]


def test_json_keeps_the_terminal_quiet(tmp_path):
    first, err = _on_a_terminal(["dive", "--nodes", "4", "--json", "--out", str(tmp_path / "o")])
    assert err == "", err


def test_a_guide_flight_on_a_terminal_counts_its_steps(tmp_path):
    """`supercav guide` (the first 0.15 s: 3 control periods) on a terminal: the flying line
    names the flight time, the step count and the failed steps as the loop goes (issue 22
    point 4: guidance steps)."""
    cfg = tmp_path / "short.toml"
    cfg.write_text("stop_at_s = 0.15\n")
    first, err = _on_a_terminal(["guide", "--config", str(cfg), "--out", str(tmp_path / "g")])
    assert first is not None and first < 2.0, err
    assert "flying the closed loop" in err
    steps = [int(s) for s in re.findall(r"step (\d+), \d+ failed", err)]
    assert steps and steps == sorted(steps) and steps[-1] >= 2, err
