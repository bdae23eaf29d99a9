"""Atomic file output: a file is either written completely or not at all.

Each writer renders the whole content into a temporary file in the destination's directory (so the
final rename never crosses a file system), flushes and fsyncs it, then moves it over the destination
with :func:`os.replace`, which is atomic on POSIX and Windows. If anything fails (rendering, I/O, a
value that cannot be serialised) the temporary file is removed and the destination is untouched: a
pre-existing file keeps its old content and a new one is not created. New files get the usual
mode (0666 masked by the umask); a temporary file left by a killed writer (``.<name>.<pid>.*.tmp``
of a dead process) is removed by the next write to the same name. Sets of files that must change
together are written by :mod:`supercav.export`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import numbers
import os
import tempfile
from collections.abc import Iterable, Sequence
from glob import escape as glob_escape
from pathlib import Path
from typing import Any

__all__ = ["write_bytes_atomic", "write_text_atomic", "write_json_atomic", "write_csv_atomic"]


def pid_alive(pid: int) -> bool:
    """The process exists and is not a zombie (a killed writer whose parent died too stays a
    zombie until its new parent reaps it, and kill(pid, 0) still succeeds on it)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    if not Path("/proc/self/stat").exists():
        return True  # no /proc (not Linux): trust kill(pid, 0)
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False  # gone in between
    except OSError:
        return True
    return stat.rsplit(")", 1)[-1].split()[:1] != ["Z"]


def _clean_stale(directory: Path, name: str) -> None:
    """Remove ``.<name>.<pid>.*.tmp`` files left by a killed writer (its process is dead)."""
    prefix = f".{name}."
    for entry in directory.glob(f".{glob_escape(name)}.*.tmp"):
        pid = entry.name[len(prefix):].split(".", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        if pid_alive(int(pid)):
            continue  # alive: another writer
        try:
            entry.unlink()
        except OSError:
            pass


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically with the usual mode (0666 less the umask); return
    the destination as a Path. Raises ValueError if the destination's directory does not
    exist."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ValueError(f"data must be bytes, got {type(data).__name__}")
    dest = Path(path)
    directory = dest.parent if str(dest.parent) else Path(".")
    if not directory.is_dir():
        raise ValueError(f"path: directory {str(directory)!r} does not exist")
    _clean_stale(directory, dest.name)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{dest.name}.{os.getpid()}.", suffix=".tmp",
                                    dir=directory)
    try:
        mask = os.umask(0o022)
        os.umask(mask)
        os.fchmod(fd, 0o666 & ~mask)  # the usual mode of a new file (mkstemp gives 0600)
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, dest)
    except BaseException:
        # Leave nothing behind: the temporary file goes, the destination was never touched.
        try:
            os.unlink(tmp_name)
        except FileNotFoundError:
            pass
        raise
    return dest


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; return the destination as a Path.

    Raises ValueError if ``text`` is not a str or the destination's directory does not exist.
    """
    if not isinstance(text, str):
        raise ValueError(f"text must be a str, got {type(text).__name__}")
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | os.PathLike[str], obj: Any, *, indent: int | None = 2) -> Path:
    """Serialise ``obj`` as strict JSON (NaN/inf rejected) and write it atomically.

    The object is fully serialised before any file is created, so a value that cannot be encoded
    raises ValueError/TypeError and leaves no file.
    """
    try:
        text = json.dumps(obj, indent=indent, allow_nan=False, sort_keys=False)
    except ValueError as exc:
        raise ValueError(f"obj: not representable as strict JSON ({exc})") from exc
    return write_text_atomic(path, text + "\n")


def write_csv_atomic(
    path: str | os.PathLike[str],
    header: Sequence[str],
    rows: Iterable[Sequence[Any]],
) -> Path:
    """Write a CSV file (one header line, then ``rows``) atomically.

    Floats are written with ``repr`` precision (round-trip exact). Every row must have as many
    fields as the header, and no float may be NaN or infinite; otherwise ValueError and no file.
    """
    header = [str(h) for h in header]
    if not header:
        raise ValueError("header: must name at least one column")
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    for i, row in enumerate(rows):
        row = list(row)
        if len(row) != len(header):
            raise ValueError(
                f"rows[{i}]: has {len(row)} fields, header has {len(header)} (must be equal)"
            )
        out = []
        for value in row:
            if isinstance(value, numbers.Real) and not isinstance(value, numbers.Integral):
                value = float(value)
                if not math.isfinite(value):
                    raise ValueError(f"rows[{i}]: value {value} is not finite (must be finite)")
                out.append(repr(value))
            else:
                out.append(value)
        writer.writerow(out)
    return write_text_atomic(path, buffer.getvalue())
