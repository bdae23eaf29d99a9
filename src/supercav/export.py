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

__all__ = ["check_target", "foreign_entries", "OutputLock", "write_set", "read_set",
           "verify_set", "clean_stale", "sha256_file",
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


def foreign_entries(target: str | os.PathLike[str]) -> list[str]:
    """The entries of an existing ``target`` folder that are not provably part of the supercav
    set there: everything, if it has no result.json naming a ``run_id`` and the SHA-256 of its
    files; else every name the record does not list, and every listed file whose content no
    longer has the recorded hash (a user edited it). Sorted; [] for a set that is ours alone."""
    target = Path(target)
    names = sorted(p.name for p in target.iterdir())
    record = read_set(target)
    if (not isinstance(record, dict) or not record.get("run_id")
            or not isinstance(record.get("sha256"), dict)):
        return sorted(names, key=lambda n: (n == RESULT, n))  # a user's file named first
    listed = {str(k) for k in record["sha256"]} | {RESULT}
    foreign = [n for n in names if n not in listed]
    for name, digest in record["sha256"].items():
        path = target / str(name)
        if path.is_file() and not path.is_symlink():
            if sha256_file(path) != digest:
                foreign.append(f"{name} (changed since it was written)")
        elif path.exists() or path.is_symlink():
            foreign.append(str(name))
    return sorted(foreign)


def check_target(target: str | os.PathLike[str], *, force: bool = False,
                 option: str = "--out") -> Path:
    """Before any work: ``target`` can receive a set. Raises ValueError naming ``option`` when it
    is a file, an existing folder holding anything that is not provably part of the supercav
    set there (:func:`foreign_entries`; the set replaces the whole folder, so a user's file would
    be lost) unless ``force``, or its parent cannot be created or written. Creates the parent
    directories, never ``target`` itself."""
    target = Path(target)
    try:
        exists = target.exists() or target.is_symlink()
        if exists and (target.is_symlink() or not target.is_dir()):
            raise ValueError(f"{option} must be a directory, {str(target)!r} is a "
                             f"{'link' if target.is_symlink() else 'file'}")
        if exists and not force:
            foreign = foreign_entries(target)
            if foreign:
                more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
                raise ValueError(
                    f"{option} {str(target)!r} holds {foreign[0]!r}{more}, which is not part of "
                    f"the supercav output set there (its {RESULT} lists every file of the set); "
                    "the new set would replace the whole folder: move it away, choose another "
                    f"{option}, or pass --force to replace the folder anyway")
    except OSError as exc:
        raise ValueError(f"{option} {str(target)!r} cannot be read: "
                         f"{exc.strerror or exc}") from None
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        probe = tempfile.mkdtemp(prefix=f"{_tmp_prefix(target)}{os.getpid()}-probe-",
                                 dir=parent)
        os.rmdir(probe)
    except OSError as exc:
        raise ValueError(f"{option} {str(target)!r} is not writable: cannot create files in "
                         f"{str(parent)!r} ({exc.strerror or exc})") from None
    if target.is_dir() and not os.access(target, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {str(target)!r} is not writable")
    return target


class OutputLock:
    """An exclusive lock on an output folder for the life of one run: a second run that asks for
    the same folder gets ValueError naming the first one's pid. The lock is ``flock`` on
    ``.<name>-supercav.lock`` beside the folder, so it ends with the process however it ends;
    the small lock file stays. A lock still held is waited for ``WAIT_S`` (the supervised child
    of a run killed a moment ago dies with it, PR_SET_PDEATHSIG, but not in the same instant)."""

    WAIT_S = 2.0

    def __init__(self, target: str | os.PathLike[str], option: str = "--out") -> None:
        import fcntl
        import time

        target = Path(target)
        self.path = target.parent / f".{target.name}-supercav.lock"
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ValueError(f"{option} {str(target)!r} is not writable: cannot create "
                             f"{str(self.path)!r} ({exc.strerror or exc})") from None

        deadline = time.monotonic() + self.WAIT_S
        while True:  # a run that was just killed releases the lock when its child is gone
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError:
                if time.monotonic() < deadline:
                    time.sleep(0.05)
                    continue
            try:
                other = os.read(fd, 32).decode("ascii", "replace").strip() or "unknown"
            finally:
                os.close(fd)
            raise ValueError(f"{option} {str(target)!r} is in use by another supercav run "
                             f"(pid {other}); wait for it to end or choose another "
                             f"{option}")
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the last descriptor releases the flock
            self._fd = None

    def __enter__(self) -> OutputLock:
        return self

    def __exit__(self, *exc) -> bool:
        self.release()
        return False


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
              record: dict[str, Any], *, critical: Callable[[], Any] | None = None,
              force: bool = False) -> dict[str, Any]:
    """Write ``files`` (name -> writer(path)) and ``record`` as ``result.json`` into ``target``
    as one atomic set. A writer that raises ValueError/FloatingPointError/OverflowError (e.g. a
    NaN iterate that cannot be plotted) leaves its file out, named in ``file_problems``; any
    other exception (an interrupt, a full disk) removes the temporary set and leaves ``target``
    as it was. ``critical`` is an optional context-manager factory held around the final
    rename (the CLI defers SIGINT/SIGTERM there). An existing ``target`` holding anything that
    is not part of its supercav set is never replaced (ValueError, :func:`check_target`) unless
    ``force``. Returns the record as written."""
    target = Path(target)
    if target.exists() or target.is_symlink():
        check_target(target, force=force)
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
