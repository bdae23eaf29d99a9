"""Every ```python block of the README runs alone (a fresh interpreter, nothing from the other
blocks) and prints what the README says: each ``print(...)`` line whose comment states its
output is checked against the line it printed.

A comment states the output as tokens: a number matches to the digits it is written with
(``4.7967986877`` is the printed value rounded to 10 decimals), a word matches exactly, text in
parentheses is commentary (``3.229 (paper: 3.27)``), and a comment that starts with ``<`` or
``>`` is a comparison (``< 1e-9``).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
FENCE = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def python_blocks(text: str) -> list[str]:
    return FENCE.findall(text)


def _expectations(block: str) -> list[str | None]:
    """Per top-level print(...) line of the block, in order: its comment, or None."""
    out = []
    for line in block.splitlines():
        if line.startswith("print("):
            code, sep, comment = line.partition("#")
            out.append(comment.strip() if sep else None)
        elif re.match(r"\s+print\(", line):
            raise AssertionError(f"a print inside a block cannot be matched to its line: {line}")
    return out


def _decimals(token: str) -> int | None:
    m = re.fullmatch(r"[-+]?\d+(?:\.(\d+))?", token)
    return None if m is None else len(m.group(1) or "")


def matches(expected: str, printed: str) -> bool:
    """Does the printed line say what the comment says?"""
    expected = re.sub(r"\([^)]*\)", "", expected).strip()
    if expected[:1] in "<>":
        op, value = expected[0], float(expected[1:])
        got = float(printed.strip())
        return got < value if op == "<" else got > value
    want, got = expected.split(), printed.split()
    if len(want) != len(got):
        return False
    for w, g in zip(want, got, strict=True):
        d = _decimals(w)
        if d is None:
            if w != g:
                return False
        elif _decimals(g) is None or round(float(g), d) != float(w):
            return False
    return True


def test_the_matcher_can_fail():
    assert matches("True Solve_Succeeded 4.7967986877", "True Solve_Succeeded 4.79679868766")
    assert not matches("True Solve_Succeeded 4.7967986877", "True Solve_Succeeded 4.79679869")
    assert matches("3.229 (paper: 3.27)", "3.2294426")
    assert not matches("3.229 (paper: 3.27)", "3.2304")
    assert matches("< 1e-9", "3.2e-10") and not matches("< 1e-9", "2e-9")
    assert not matches("optimal", "unverified")


BLOCKS = python_blocks(README.read_text(encoding="utf-8"))


def test_the_readme_has_python_blocks_that_say_what_they_print():
    assert len(BLOCKS) >= 3
    assert all(any(e is not None for e in _expectations(b)) for b in BLOCKS)


@pytest.mark.parametrize("k", range(len(BLOCKS)))
def test_readme_block_runs_alone_and_prints_what_the_readme_says(k, tmp_path):
    block = BLOCKS[k]
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", block], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"README python block {k + 1} fails alone:\n{done.stderr[-3000:]}"
    lines = done.stdout.splitlines()
    wants = _expectations(block)
    assert len(lines) == len(wants), (lines, wants)
    for want, got in zip(wants, lines, strict=True):
        if want is not None:
            assert matches(want, got), f"block {k + 1}: README says {want!r}, printed {got!r}"
