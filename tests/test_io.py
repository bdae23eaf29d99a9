"""Tests of the atomic writers in supercav.io."""

import csv
import json
import os

import pytest

from supercav.io import write_csv_atomic, write_json_atomic, write_text_atomic


def _listing(directory):
    return sorted(os.listdir(directory))


def test_text_roundtrip_and_overwrite(tmp_path):
    target = tmp_path / "a.txt"
    write_text_atomic(target, "first\n")
    write_text_atomic(target, "sécond\n")
    assert target.read_text(encoding="utf-8") == "sécond\n"
    assert _listing(tmp_path) == ["a.txt"]  # no temporary file left over


def test_json_roundtrip(tmp_path):
    obj = {"thrust_N": 3890.0, "ok": True, "list": [1, 2.5, None]}
    target = write_json_atomic(tmp_path / "o.json", obj)
    assert json.loads(target.read_text()) == obj


def test_csv_roundtrip_exact_floats(tmp_path):
    rows = [[0.1, 1, "a"], [1.0 / 3.0, -2, "b"]]
    target = write_csv_atomic(tmp_path / "t.csv", ["x_m", "n", "tag"], rows)
    with open(target, newline="") as handle:
        read = list(csv.reader(handle))
    assert read[0] == ["x_m", "n", "tag"]
    assert float(read[2][0]) == 1.0 / 3.0  # repr round-trips exactly
    assert read[2][1] == "-2"


@pytest.mark.parametrize(
    "write",
    [
        lambda p: write_json_atomic(p, {"bad": float("nan")}),
        lambda p: write_json_atomic(p, {"bad": object()}),
        lambda p: write_csv_atomic(p, ["a", "b"], [[1.0, 2.0], [1.0]]),
        lambda p: write_csv_atomic(p, ["a"], [[float("inf")]]),
    ],
)
def test_failure_leaves_nothing_and_keeps_old_content(tmp_path, write):
    fresh = tmp_path / "fresh.out"
    with pytest.raises((ValueError, TypeError)):
        write(fresh)
    assert _listing(tmp_path) == []
    old = tmp_path / "old.out"
    old.write_text("old")
    with pytest.raises((ValueError, TypeError)):
        write(old)
    assert old.read_text() == "old"
    assert _listing(tmp_path) == ["old.out"]


def test_exception_while_writing_removes_temp(tmp_path, monkeypatch):
    target = tmp_path / "x.txt"
    target.write_text("old")

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        write_text_atomic(target, "new")
    assert target.read_text() == "old"
    assert _listing(tmp_path) == ["x.txt"]


def test_rows_generator_failing_midway_leaves_nothing(tmp_path):
    def rows():
        yield [1.0]
        raise RuntimeError("producer failed")

    with pytest.raises(RuntimeError):
        write_csv_atomic(tmp_path / "g.csv", ["a"], rows())
    assert _listing(tmp_path) == []


def test_missing_directory_is_value_error(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        write_text_atomic(tmp_path / "nope" / "f.txt", "x")


def test_a_zombie_writer_counts_as_dead():
    """A killed writer whose parent died too is a zombie until reaped: kill(pid, 0) succeeds on
    it, but its temporary files are stale (tests/test_kill.py saw one left behind)."""
    import os
    import subprocess
    import time
    from pathlib import Path

    from supercav.io import pid_alive

    assert pid_alive(os.getpid())
    child = subprocess.Popen(["true"])
    stat = Path(f"/proc/{child.pid}/stat")
    for _ in range(200):  # until it has exited (not reaped: a zombie)
        if stat.read_text().rsplit(")", 1)[-1].split()[0] == "Z":
            break
        time.sleep(0.01)
    os.kill(child.pid, 0)  # still "exists" for kill
    assert not pid_alive(child.pid)
    child.wait()
    assert not pid_alive(child.pid)
