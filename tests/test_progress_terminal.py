"""Progress on a terminal (issue 22): `supercav dive` run with its standard error on a real
pseudo-terminal (80 columns) says something at once and then shows its phase and elapsed time;
with --json nothing but the record."""

from __future__ import annotations

import fcntl
import os
import pty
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


def test_json_keeps_the_terminal_quiet(tmp_path):
    first, err = _on_a_terminal(["dive", "--nodes", "4", "--json", "--out", str(tmp_path / "o")])
    assert err == "", err
