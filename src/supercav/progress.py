"""Progress on stderr for every long run (plan stages, adaptive mesh iterations, guidance steps,
campaign runs, kernel compiles): a thin wrapper over tqdm.

- :func:`bar` — a counted bar (``total`` steps, or None when the count is unknown); shown at once
  (tqdm draws its first line when it is made), refreshed at most every ``mininterval`` s;
- :func:`activity` — a context for work without steps (a compile, one long IPOPT solve): a
  line with the elapsed time, drawn at once and redrawn every ``interval`` s by a daemon
  thread (the thread needs the GIL: a C call that holds it delays the redraw until it returns;
  the first line is out before the work starts either way);
- ``quiet=True`` (``--json``, ``--quiet``) makes both silent: nothing is written, nothing
  started.

Everything goes to ``sys.stderr`` (stdout carries the summary or the JSON record).
"""

from __future__ import annotations

import sys
import threading
import time
from contextlib import contextmanager
from typing import Any

from tqdm import tqdm

__all__ = ["bar", "activity", "Silent"]

FIRST_OUTPUT_S = 2.0  # s, the longest a long run may stay silent before its first line (issue 22)


class Silent:
    """What :func:`bar` returns with ``quiet=True``: the same methods, no output."""

    n = 0
    total = None

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_description(self, desc: str | None = None, refresh: bool = True) -> None:
        pass

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def refresh(self) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> bool:
        return False

    def __iter__(self):
        return iter(())


def bar(total: int | None = None, desc: str = "", *, unit: str = "step", quiet: bool = False,
        iterable: Any = None, file: Any = None, mininterval: float = 0.5, leave: bool = True):
    """A progress bar on stderr (tqdm), or :class:`Silent` when ``quiet``. Use as a context
    manager or close it; ``update(n)`` advances it, ``set_postfix_str`` adds a note (e.g. the
    IPOPT status of the last stage)."""
    if quiet:
        return Silent() if iterable is None else iter(iterable)
    return tqdm(iterable=iterable, total=total, desc=desc, unit=unit,
                file=sys.stderr if file is None else file, mininterval=mininterval,
                leave=leave, dynamic_ncols=True, delay=0)


@contextmanager
def activity(desc: str, *, quiet: bool = False, interval: float = 0.5, file: Any = None):
    """A line ``desc: <elapsed>`` on stderr for the duration of the block, redrawn every
    ``interval`` s (silent with ``quiet``). Yields the tqdm object (or :class:`Silent`)."""
    if quiet:
        yield Silent()
        return
    t = tqdm(total=None, desc=desc, file=sys.stderr if file is None else file,
             bar_format="{desc}: {elapsed}{postfix}", mininterval=0.0, leave=True, delay=0)
    t.refresh()
    stop = threading.Event()

    def tick() -> None:
        while not stop.wait(interval):
            t.refresh()

    th = threading.Thread(target=tick, name="supercav-progress", daemon=True)
    th.start()
    start = time.monotonic()
    try:
        yield t
    finally:
        stop.set()
        th.join(timeout=2 * interval + 1.0)
        t.set_postfix_str(f"done in {time.monotonic() - start:.1f} s", refresh=False)
        t.close()
