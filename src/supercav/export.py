"""Output sets written atomically as a set (issue 8).

A set (result.json plus its CSV and figures) is rendered completely into a fresh temporary
directory beside the target (``.<name>.tmp-<pid>-<random>`` in the target's parent, so every
rename stays on one file system), every file is fsynced, result.json gets a ``run_id`` and the
SHA-256 of every other file of the set, and then the directory is moved into place:

- no previous set: one ``rename``;
- a previous set: Linux ``renameat2(RENAME_EXCHANGE)`` swaps the two directories in one step, so
  at every moment the target holds the complete old set or the complete new set; the old set,
  now in the temporary name, is removed afterwards. Where the exchange is not available the old
  set is first renamed aside (a window of two renames without a target).

A kill at any moment leaves at worst a stale ``.<name>.tmp-<pid>-*`` directory whose process is
dead; the next write into the same parent removes those. Files get the usual modes (0666 and
directories 0777 masked by the umask).

:func:`check_target` is the writability check that runs before any solve.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import tempfile
import uuid
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .io import pid_alive as _pid_alive
from .io import write_csv_atomic, write_json_atomic, write_text_atomic

__all__ = ["check_target", "write_set", "read_set", "verify_set", "clean_stale", "sha256_file",
           "is_good_set", "write_text_atomic", "write_json_atomic", "write_csv_atomic"]

RESULT = "result.json"
_TMP_TAG = ".tmp-"


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def sha256_file(path: str | os.PathLike[str]) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()


def _tmp_prefix(target: Path) -> str:
    return f".{target.name}{_TMP_TAG}"


def clean_stale(target: str | os.PathLike[str]) -> list[Path]:
    """Remove leftover temporary set directories of ``target`` whose writer process is dead."""
    target = Path(target)
    parent = target.parent
    removed = []
    if not parent.is_dir():
        return removed
    prefix = _tmp_prefix(target)
    for entry in parent.iterdir():
        if not entry.name.startswith(prefix):
            continue
        pid_text = entry.name[len(prefix):].split("-", 1)[0]
        if pid_text.isdigit() and int(pid_text) != os.getpid() and _pid_alive(int(pid_text)):
            continue  # another run is writing right now
        shutil.rmtree(entry, ignore_errors=True)
        removed.append(entry)
    return removed


def check_target(target: str | os.PathLike[str]) -> Path:
    """Before any work: ``target`` can receive a set. Raises ValueError naming ``--out`` when it
    is a file, a non-empty directory without a result.json (not a supercav set: its files would
    be replaced), or its parent cannot be created or written. Creates the parent directories,
    never ``target`` itself."""
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise ValueError(f"--out must be a directory, {str(target)!r} is a file")
    if target.is_dir():
        names = sorted(p.name for p in target.iterdir())
        if names and RESULT not in names:
            raise ValueError(f"--out {str(target)!r} holds files that are not a supercav output "
                             f"set (no {RESULT}; e.g. {names[0]!r}); the set replaces the whole "
                             "directory: choose a new or empty one")
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        probe = tempfile.mkdtemp(prefix=f"{_tmp_prefix(target)}{os.getpid()}-probe-",
                                 dir=parent)
        os.rmdir(probe)
    except OSError as exc:
        raise ValueError(f"--out {str(target)!r} is not writable: cannot create files in "
                         f"{str(parent)!r} ({exc.strerror or exc})") from None
    if target.is_dir() and not os.access(target, os.W_OK | os.X_OK):
        raise ValueError(f"--out {str(target)!r} is not writable")
    return target


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two paths (Linux renameat2 RENAME_EXCHANGE); False if unsupported."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    rc = fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: file system without the exchange
        return False
    raise OSError(err, os.strerror(err), str(b))


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_set(target: str | os.PathLike[str], files: Mapping[str, Callable[[Path], Any]],
              record: dict[str, Any], *, critical: Callable[[], Any] | None = None
              ) -> dict[str, Any]:
    """Write ``files`` (name -> writer(path)) and ``record`` as ``result.json`` into ``target``
    as one atomic set. A writer that raises ValueError/FloatingPointError/OverflowError (e.g. a
    NaN iterate that cannot be plotted) leaves its file out, named in ``file_problems``; any
    other exception (an interrupt, a full disk) removes the temporary set and leaves ``target``
    as it was. ``critical`` is an optional context-manager factory held around the final
    rename (the CLI defers SIGINT/SIGTERM there). Returns the record as written."""
    target = Path(target)
    parent = target.parent
    parent.mkdir(parents=True, exist_ok=True)
    clean_stale(target)
    run_id = record.get("run_id") or uuid.uuid4().hex
    tmp = Path(tempfile.mkdtemp(prefix=f"{_tmp_prefix(target)}{os.getpid()}-", dir=parent))
    try:
        hashes: dict[str, str] = {}
        problems: list[str] = []
        for name, write in files.items():
            path = tmp / name
            try:
                write(path)
            except (ValueError, FloatingPointError, OverflowError) as exc:
                path.unlink(missing_ok=True)
                problems.append(f"{name}: {' '.join(str(exc).split())}")
                continue
            with open(path, "rb+") as fh:
                os.fsync(fh.fileno())
            hashes[name] = sha256_file(path)
        record = dict(record)
        record["run_id"] = run_id
        record["files"] = [*hashes, RESULT]
        record["sha256"] = hashes
        record["file_problems"] = problems
        text = json.dumps(record, indent=2, allow_nan=False) + "\n"
        with open(tmp / RESULT, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        mask = _umask()
        os.chmod(tmp, 0o777 & ~mask)
        _fsync_dir(tmp)
        ctx = critical() if critical is not None else _Null()
        with ctx:
            if not target.exists():
                os.rename(tmp, target)
            elif not _exchange(tmp, target):
                aside = Path(tempfile.mkdtemp(prefix=f"{_tmp_prefix(target)}{os.getpid()}-old-",
                                              dir=parent))
                os.rmdir(aside)
                os.rename(target, aside)
                os.rename(tmp, target)
                tmp = aside
            _fsync_dir(parent)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # the new set on failure, the old one on success
    return record


class _Null:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def read_set(target: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The result.json of a set, or None if there is none or it is unreadable."""
    try:
        return json.loads((Path(target) / RESULT).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def is_good_set(target: str | os.PathLike[str]) -> bool:
    """True if ``target`` holds a set whose status is "optimal"."""
    record = read_set(target)
    return bool(record) and record.get("status") == "optimal"


def verify_set(target: str | os.PathLike[str]) -> bool:
    """True if ``target`` holds exactly the files its result.json names, with matching hashes."""
    target = Path(target)
    record = read_set(target)
    if not record or "sha256" not in record:
        return False
    names = {p.name for p in target.iterdir()}
    if names != set(record["sha256"]) | {RESULT}:
        return False
    return all(sha256_file(target / n) == h for n, h in record["sha256"].items())
