"""supercav.progress: the first line on stderr within 2 s, nothing with quiet=True, nothing on
stdout. Measured on real child processes that work (sleep) for 3 s inside the progress."""

import os
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

# slow: the quick loop (-m 'not slow') stays near a minute; CI runs every test
pytestmark = pytest.mark.slow

SRC = str(Path(__file__).resolve().parents[1] / "src")

CODE = {
    "bar": ("from supercav import progress\nimport time\n"
            "with progress.bar(total=3, desc='mesh', quiet={quiet}) as b:\n"
            "    for _ in range(3):\n        time.sleep(1.0)\n        b.update(1)\n"),
    "activity": ("from supercav import progress\nimport time\n"
                 "with progress.activity('compiling kernels', quiet={quiet}, interval=0.2):\n"
                 "    time.sleep(3.0)\n"),
}


def _run(kind: str, quiet: bool):
    """(seconds from start to the first stderr byte or None, stderr text, stdout text)."""
    env = dict(os.environ, PYTHONPATH=SRC)
    start = time.monotonic()
    p = subprocess.Popen([sys.executable, "-c", CODE[kind].format(quiet=quiet)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = None
    err = b""
    while True:
        ready, _, _ = select.select([p.stderr], [], [], 0.05)
        if ready:
            chunk = os.read(p.stderr.fileno(), 65536)
            if not chunk:
                break
            if first is None:
                first = time.monotonic() - start
            err += chunk
        elif p.poll() is not None:
            err += p.stderr.read()
            break
    out = p.stdout.read()
    assert p.wait(timeout=30) == 0, err.decode()
    return first, err.decode(), out.decode()


@pytest.mark.parametrize("kind", ["bar", "activity"])
def test_progress_starts_within_two_seconds_on_stderr(kind):
    from supercav.progress import FIRST_OUTPUT_S

    first, err, out = _run(kind, quiet=False)
    assert out == ""
    assert first is not None and first < FIRST_OUTPUT_S, (first, err)
    if kind == "bar":
        assert "mesh" in err and "3/3" in err
    else:
        # redrawn while the work runs: several distinct elapsed readings, then "done in"
        assert err.count("compiling kernels") >= 3 and "done in 3." in err


@pytest.mark.parametrize("kind", ["bar", "activity"])
def test_quiet_progress_writes_nothing(kind):
    first, err, out = _run(kind, quiet=True)
    assert first is None and err == "" and out == ""
