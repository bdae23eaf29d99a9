"""The output folder of a command that writes a set: claimed before any work (ownership check
and lock), written once as an atomic set (supercav.export.write_set) under the supervisor."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from .common import CliError, out_path, provenance
from .supervisor import Deferred, set_phase

STATUS_SUFFIXES = ("acceptable", "unverified", "failed", "missed")


def add_options(p: argparse.ArgumentParser, default: str | None, what: str) -> None:
    p.add_argument("--out", metavar="DIR", default=default,
                   help=f"directory for {what} (default {default or 'see above'}); an existing "
                        "folder is replaced only when it holds a supercav set and nothing else")
    p.add_argument("--force", action="store_true",
                   help="replace --out even if it holds files that are not part of its "
                        "supercav set (they are lost)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress line on stderr (also with --json; progress is shown on a "
                        "terminal only)")
    p.add_argument("--check", action="store_true",
                   help="check every input and --out, print 'inputs OK', exit 0 without "
                        "solving or writing")


def claim(text: str, force: bool, siblings: Iterable[str] = STATUS_SUFFIXES):
    """Before any work: --out (and its DIR.<status> siblings that exist) may receive a set, and
    no other supercav run writes there now. Returns (path, lock); the lock is held until the
    command ends."""
    from supercav.export import OutputLock, check_target

    try:
        out = out_path(text)
        check_target(out, force=force)
        for suffix in siblings:
            sib = out.with_name(f"{out.name}.{suffix}")
            if sib.exists():
                check_target(sib, force=force, option=f"--out's sibling {sib.name}")
        lock = OutputLock(out)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return out, lock


def claim_folder(text: str, force: bool, foreign: Callable[[Path], list[str]], what: str):
    """Before any work, for a folder a command fills piece by piece (a sweep's or a campaign's
    Parquet parts, not one set): it names a directory that is writable, holds nothing that
    ``foreign(folder)`` names as not written by ``what`` (exit 2 unless ``force``), and no other
    run writes there now. Returns (path, lock)."""
    import os

    from supercav.export import OutputLock

    try:
        out = out_path(text)
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out must be a directory, {text!r} is a file")
        if out.is_dir() and not force:
            found = foreign(out)
            if found:
                raise ValueError(f"--out {text!r} holds {found[0]!r}, which is not part of "
                                 f"{what}: choose another --out, or pass --force")
        out.parent.mkdir(parents=True, exist_ok=True)
        if not os.access(out.parent, os.W_OK | os.X_OK) or (
                out.is_dir() and not os.access(out, os.W_OK | os.X_OK)):
            raise ValueError(f"--out {text!r} is not writable")
        return out, OutputLock(out)
    except OSError as exc:
        raise CliError(f"--out {text!r}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise CliError(str(exc)) from None


def write(dest: Path, files: Mapping[str, Callable[[Path], Any]], record: dict[str, Any],
          force: bool) -> dict[str, Any]:
    """Write the set (phase 'writing'); a full or read-only disk is one line, exit 1."""
    from supercav.export import write_set

    set_phase("writing")
    try:
        record = write_set(dest, files, record, critical=Deferred, force=force)
    except OSError as exc:
        raise RuntimeError(f"cannot write to --out {str(dest)!r}: "
                           f"{exc.strerror or exc}; --out keeps its previous content") from None
    set_phase("done")
    return record


def progress_quiet(args: argparse.Namespace) -> bool:
    """No progress line: --json, --quiet, or standard error is not a terminal (a log file or a
    pipe gets the summary only)."""
    import sys

    if getattr(args, "json", False) or getattr(args, "quiet", False):
        return True
    try:
        return not sys.stderr.isatty()
    except (AttributeError, ValueError):
        return True


def with_provenance(record: dict[str, Any], argv: list[str], inputs: dict[str, bytes],
                    extra: dict[str, Any] | None = None) -> dict[str, Any]:
    record = dict(record)
    record["provenance"] = provenance(argv, inputs)
    if extra:
        record["provenance"].update(extra)
    return record
