"""Output sets written atomically as a set (supercav.export), with real files and processes."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys

import pytest

from supercav.export import (
    check_target,
    clean_stale,
    read_set,
    sha256_file,
    verify_set,
    write_set,
)


def _writer(text):
    def write(path):
        path.write_text(text)
    return write


def _names(d):
    return sorted(p.name for p in d.iterdir())


def test_new_set_has_run_id_hashes_and_umask_modes(tmp_path):
    out = tmp_path / "set"
    rec = write_set(out, {"a.csv": _writer("1,2\n"), "b.txt": _writer("b")}, {"status": "x"})
    assert _names(out) == ["a.csv", "b.txt", "result.json"]
    saved = json.loads((out / "result.json").read_text())
    assert saved == rec and len(saved["run_id"]) == 32
    # independent hash of the bytes on disk
    import hashlib
    assert saved["sha256"]["a.csv"] == hashlib.sha256(b"1,2\n").hexdigest()
    assert verify_set(out)
    mask = os.umask(0o022)
    os.umask(mask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~mask
    assert stat.S_IMODE((out / "a.csv").stat().st_mode) == 0o666 & ~mask
    assert _names(tmp_path) == ["set"]  # no temporary directory left


def test_replacing_a_set_swaps_it_whole(tmp_path):
    out = tmp_path / "set"
    write_set(out, {"old.csv": _writer("old")}, {"v": 1})
    inode_parent = tmp_path.stat().st_ino
    write_set(out, {"new.csv": _writer("new")}, {"v": 2})
    assert _names(out) == ["new.csv", "result.json"]  # nothing of the old set survives
    assert read_set(out)["v"] == 2 and verify_set(out)
    assert _names(tmp_path) == ["set"] and tmp_path.stat().st_ino == inode_parent


def test_a_failing_writer_leaves_the_old_set(tmp_path):
    out = tmp_path / "set"
    write_set(out, {"a.csv": _writer("old")}, {"v": 1})
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(path):
        path.write_text("half")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError):
        write_set(out, {"a.csv": _writer("new"), "b.png": boom}, {"v": 2})
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert _names(tmp_path) == ["set"]


def test_a_value_problem_leaves_that_file_out_and_names_it(tmp_path):
    def nan(path):
        raise ValueError("rows[3]: value nan is not finite")

    rec = write_set(tmp_path / "s", {"a.csv": _writer("1"), "fig.png": nan}, {})
    assert rec["files"] == ["a.csv", "result.json"]
    assert rec["file_problems"] == ["fig.png: rows[3]: value nan is not finite"]
    assert verify_set(tmp_path / "s")


def test_stale_temporaries_of_dead_writers_are_cleaned(tmp_path):
    out = tmp_path / "set"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    pid = int(dead.stdout)  # a process that has exited
    stale = tmp_path / f".set.tmp-{pid}-abc"
    stale.mkdir()
    (stale / "result.json").write_text("{}")
    live = tmp_path / f".set.tmp-{os.getppid()}-xyz"  # a live process (our parent): kept
    live.mkdir()
    assert clean_stale(out) == [stale]
    assert not stale.exists() and live.exists()
    live.rmdir()
    write_set(out, {}, {})
    assert _names(tmp_path) == ["set"]


def test_verify_set_detects_a_changed_or_extra_file(tmp_path):
    out = tmp_path / "s"
    write_set(out, {"a.csv": _writer("1")}, {})
    assert verify_set(out)
    (out / "a.csv").write_text("2")
    assert not verify_set(out)
    (out / "a.csv").write_text("1")
    (out / "extra").write_text("")
    assert not verify_set(out)
    assert sha256_file(out / "a.csv") == read_set(out)["sha256"]["a.csv"]


def test_check_target(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(ValueError, match="--out must be a directory"):
        check_target(tmp_path / "f")
    with pytest.raises(ValueError, match="not writable"):
        check_target(tmp_path / "f" / "sub")
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not part of the supercav output set"):
        check_target(foreign)
    assert check_target(tmp_path / "a" / "b" / "new") == tmp_path / "a" / "b" / "new"
    assert (tmp_path / "a" / "b").is_dir() and not (tmp_path / "a" / "b" / "new").exists()
    assert _names(tmp_path / "a" / "b") == []  # the probe is gone
