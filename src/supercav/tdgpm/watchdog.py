"""A wall-clock limit for a solver call that cannot stop itself: the call runs in a forked child
process, which is killed when the limit passes.

Why: FATROP 1.1.8 (the CasADi 3.8 wheels' ``fatrop`` nlpsol plugin) has neither a time limit
nor a limit on its restoration phase, and on some NLPs it never returns from that phase
(measured on the ``no_contact`` spec's coarse stage: iteration 15 enters restoration, then no
output for more than 220 s at 100 % CPU). A thread cannot be stopped; a forked child can. The
child inherits the built solver (copy-on-write), runs the one call and sends its numeric
outputs and statistics back through a pipe; the parent waits at most ``wall_s`` seconds. The
child's CPU time is the parent's ``RUSAGE_CHILDREN``, returned as ``cpu_s``.

POSIX only (``os.fork``); elsewhere the call runs in the process, without a limit.
"""

from __future__ import annotations

import os
import pickle
import resource
import select
import signal
import time

import numpy as np

__all__ = ["run_limited", "TimeLimit"]


class TimeLimit(RuntimeError):
    """The call did not return within its wall-clock limit (its child was killed)."""


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _plain(stats):
    """``stats`` with only picklable plain values (CasADi's stats are dicts of numbers,
    strings, lists and dicts)."""
    if isinstance(stats, dict):
        return {str(k): _plain(v) for k, v in stats.items()}
    if isinstance(stats, (list, tuple)):
        return [_plain(v) for v in stats]
    if isinstance(stats, (bool, int, float, str)) or stats is None:
        return stats
    return str(stats)


def run_limited(fn, kwargs: dict, wall_s: float):
    """``fn(**kwargs)`` (a CasADi Function with DM outputs, e.g. an nlpsol) with at most
    ``wall_s`` seconds of wall clock: (outputs as flat float arrays, ``fn.stats()``, CPU
    seconds of the call). :class:`TimeLimit` when the limit passed; RuntimeError with the
    call's own message when it raised."""
    if not hasattr(os, "fork"):  # pragma: no cover - not POSIX
        c0 = time.process_time()
        out = fn(**kwargs)
        return ({k: np.array(v, dtype=float).ravel() for k, v in out.items()}, fn.stats(),
                time.process_time() - c0)
    rfd, wfd = os.pipe()
    cpu0 = _children_cpu()
    pid = os.fork()
    if pid == 0:  # the child: one call, its result down the pipe, and out without cleanup
        code = 0
        try:
            os.close(rfd)
            try:
                out = fn(**kwargs)
                payload = ("ok", {k: np.array(v, dtype=float).ravel() for k, v in out.items()},
                           _plain(fn.stats()))
            except Exception as err:  # noqa: BLE001 - any failure goes back as a message
                payload = ("error", str(err), None)
            data = pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
            view = memoryview(data)
            while view:
                n = os.write(wfd, view)
                view = view[n:]
        except BaseException:  # noqa: BLE001
            code = 1
        finally:
            os._exit(code)
    os.close(wfd)
    chunks, deadline, done = [], time.monotonic() + wall_s, False
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            ready, _, _ = select.select([rfd], [], [], left)
            if not ready:
                break
            chunk = os.read(rfd, 1 << 20)
            if not chunk:
                done = True
                break
            chunks.append(chunk)
    finally:
        os.close(rfd)
        if not done:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        os.waitpid(pid, 0)
    cpu = _children_cpu() - cpu0
    if not done:
        raise TimeLimit(f"did not return within {wall_s:g} s (wall clock)")
    try:
        kind, out, stats = pickle.loads(b"".join(chunks))
    except Exception as err:  # noqa: BLE001 - a child that died before writing
        raise RuntimeError(f"the solver process ended without a result ({err})") from None
    if kind != "ok":
        raise RuntimeError(out)
    return out, stats, cpu
