"""The one supervisor every command runs under: interrupts, time limits, the last resort.

IPOPT (and any C++ code) holds the interpreter while it works, so a Python signal handler would
only run when it returns. The work of a command therefore runs in a forked child that this
process supervises:

- SIGINT / SIGTERM: forwarded to the child, which stops at once in Python code (a write in
  progress removes its temporary set; the final rename is never cut) and prints one line naming
  the phase it interrupted; a child stuck in C++ is killed after ``GRACE_S`` (it has written
  nothing then) and this process prints the line. Exit 128 + the signal number (130, 143).
- Time limits: a command names a limit for any of its phases (``supervised(work, limits=...)``);
  a phase that outlasts its limit ends the child, one line names the phase, the limit and the
  setting, exit 1, nothing written (the old output set stays).
- The child dies with this process (PR_SET_PDEATHSIG), so a SIGKILL leaves no orphan that
  writes later. Its standard output is held and printed when it ends (never half a summary);
  its standard error is live (progress bars), less CasADi's own notes about the interrupt.
- Last resort: an exception that is a bug prints one line with its type, the phase and the
  path of a log file holding the traceback; never a traceback on the terminal.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from typing import Any

from .common import PROG, CliError, one_line

PHASES = ("starting", "solving", "verifying", "recording", "simulating", "flying", "writing",
          "done")
_WHAT = {"solving": "while solving", "verifying": "during the replay check",
         "simulating": "while simulating", "flying": "while flying the closed loop",
         "recording": "while assessing the result", "writing": "while writing the output",
         "starting": "while starting"}
_NOUN = {"solving": "the solve", "verifying": "the replay check", "simulating": "the simulation",
         "flying": "the closed-loop flight", "writing": "the write", "starting": "the start"}
GRACE_S = 1.0  # s a child has to stop by itself after a signal before it is killed

RUN: dict[str, Any] = {"phase": "starting", "signal": None, "critical": False,
                       "deferred": None, "shared": None}


class Interrupted(BaseException):
    """Raised by the signal handler (a BaseException so no `except Exception` swallows it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def set_phase(phase: str) -> None:
    """Name what the command is doing now (the interrupt line and the time limits use it)."""
    check_signal()
    set_phase_quiet(phase)


def _on_signal(signum: int, frame: Any) -> None:
    if RUN["signal"] is None and RUN.get("err_fd") is not None:
        _silence_fd2()  # a child: what C++ code prints about the interrupt goes nowhere
    RUN["signal"] = signum
    if RUN["critical"]:
        RUN["deferred"] = signum  # inside the final rename: act right after it
        return
    raise Interrupted(signum)


def check_signal() -> None:
    """A signal that arrived while C++ code ran and was absorbed there ends the run."""
    if RUN["signal"] is not None and not RUN["critical"]:
        raise Interrupted(RUN["signal"])


class Deferred:
    """Context manager: signals during the rename of the output set act after it."""

    def __enter__(self):
        RUN["critical"] = True
        return self

    def __exit__(self, exc_type, exc, tb):
        RUN["critical"] = False
        if exc_type is None and RUN["deferred"] is not None:
            set_phase_quiet("done")
            raise Interrupted(RUN["deferred"])
        return False


def set_phase_quiet(phase: str) -> None:
    """The phase, without first acting on a pending signal (inside the final rename)."""
    RUN["phase"] = phase
    if RUN["shared"] is not None:
        RUN["shared"].value = PHASES.index(phase)


def interrupted_line(signum: int, phase: str | None = None) -> str:
    name = signal.Signals(signum).name
    phase = RUN["phase"] if phase is None else phase
    if phase == "done":
        return f"interrupted ({name}) after the output set was written"
    tail = ("--out keeps its previous content" if phase == "writing"
            else "nothing written (--out keeps its previous content)")
    return f"interrupted ({name}) {_WHAT.get(phase, phase)}; {tail}"


def log_path() -> str:
    """A fresh file for a traceback: $XDG_CACHE_HOME/supercav/logs (or the temp folder)."""
    import tempfile

    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for folder in (os.path.join(base, "supercav", "logs"), tempfile.gettempdir()):
        try:
            os.makedirs(folder, exist_ok=True)
            fd, path = tempfile.mkstemp(prefix=f"supercav-error-{stamp}-{os.getpid()}-",
                                        suffix=".log", dir=folder)
            os.close(fd)
            return path
        except OSError:
            continue
    return ""


def _last_resort(exc: BaseException) -> None:
    import traceback

    path = log_path()
    where = ""
    if path:
        try:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(f"{PROG} {' '.join(sys.argv[1:])}\n")
                traceback.print_exception(exc, file=fh)
            where = f" (traceback in {path})"
        except OSError:
            pass
    print(f"{PROG}: error: internal error {type(exc).__name__}: {one_line(exc)[:300]} "
          f"{_WHAT.get(RUN['phase'], 'while ' + RUN['phase'])}{where}", file=sys.stderr)


def guarded(work) -> int:
    """``work()`` with the CLI's error policy: one line, exit 2 for bad input, 1 for a failure
    (a full disk, a solver that stopped), 128 + n for signal n; never a traceback."""
    try:
        try:
            return int(work())
        except (CliError, ValueError) as exc:
            check_signal()
            print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr)
            return 2
        except (RuntimeError, OSError, MemoryError) as exc:
            check_signal()
            if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in str(exc):
                text = f"{exc.strerror or one_line(exc)}: {exc.filename!r}"
            else:
                text = one_line(exc) or type(exc).__name__
            print(f"{PROG}: error: {text} {_WHAT.get(RUN['phase'], '')}".rstrip(),
                  file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            raise Interrupted(signal.SIGINT) from None
        except Exception as exc:  # a bug: still one line, the traceback in a log file
            check_signal()
            _last_resort(exc)
            return 1
    except Interrupted as exc:
        print(f"{PROG}: {interrupted_line(exc.signum)}", file=sys.stderr)
        return 128 + int(exc.signum)


def _silence_fd2() -> None:
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.close(devnull)
    except OSError:
        pass


class _Stderr:
    """The child's standard error: written through at once (progress bars), less the lines
    CasADi prints when an interrupt lands inside it."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        if RUN["signal"] is not None:  # after an interrupt: our own line only
            if not (text.startswith(f"{PROG}: ") or text == "\n"):
                return len(text)
            if RUN.get("err_fd") is not None and self._stream is sys.__stderr__:
                os.write(RUN["err_fd"], text.encode())  # fd 2 itself is silenced
                return len(text)
        if "KeyboardInterrupt" in text or ("Interrupt" in text and "WARNING" in text):
            return len(text)  # CasADi's note of the exception the interrupt raised inside it
        return self._stream.write(text)

    def flush(self) -> None:
        self._stream.flush()

    def isatty(self) -> bool:
        return self._stream.isatty()

    def fileno(self) -> int:
        return self._stream.fileno()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _child(work, conn, shared) -> None:
    import contextlib
    import ctypes
    import io

    try:  # die with the parent (Linux): no orphan that writes a set after a SIGKILL
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass
    RUN.update(phase="starting", signal=None, critical=False, deferred=None, shared=shared)
    out, err = io.StringIO(), io.StringIO()
    try:
        sys.stderr.fileno()
        RUN["err_fd"] = os.dup(2)  # where our own interrupt line goes once fd 2 is silenced
    except (AttributeError, OSError, ValueError):
        RUN["err_fd"] = None
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_signal)
    try:  # a real stream (a terminal, a file, a pipe) is written at once; an in-memory one
        sys.stderr.fileno()  # (a caller's redirect) only exists in this process: sent back
        live = sys.stderr
    except (AttributeError, OSError, ValueError):
        live = err
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(_Stderr(live)):
        try:
            code = guarded(work)
        except BaseException as exc:  # noqa: BLE001 - nothing may escape the child
            _last_resort(exc)
            code = 1
        sys.stderr.flush()
    try:
        conn.send((code, out.getvalue(), err.getvalue()))
        conn.close()
    except (OSError, ValueError):
        pass


def supervised(work, limits: dict[str, tuple[float, str]] | None = None,
               grace: float = GRACE_S) -> int:
    """Run ``work`` in a forked child (see the module docstring); in-process where fork is not
    available. ``limits``: phase -> (seconds, the setting's name) of the phases it bounds;
    ``grace``: seconds the child has after a signal to stop by itself (a sweep closes its
    cluster)."""
    import multiprocessing

    try:
        ctx = multiprocessing.get_context("fork")
    except ValueError:
        return guarded(work)
    shared = ctx.Value("i", 0, lock=False)
    receiver, sender = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(work, sender, shared), daemon=False)
    old = {sig: signal.signal(sig, _note_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    received, killed_at, over = None, None, None
    phase_seen, phase_since = 0, time.monotonic()
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        proc.start()
        sender.close()
        while received is None:
            if receiver.poll(0.05):
                try:
                    received = receiver.recv()
                except EOFError:
                    pass
                break
            if not proc.is_alive() and not receiver.poll(0):
                break
            if shared.value != phase_seen:
                phase_seen, phase_since = shared.value, time.monotonic()
            if RUN["signal"] is not None:
                if killed_at is None:
                    killed_at = time.monotonic()
                    os.kill(proc.pid, RUN["signal"])  # the same signal: stops in Python code
                elif (PHASES[shared.value] != "writing"
                      and time.monotonic() - killed_at > grace):
                    proc.kill()  # stuck in C++: nothing written yet
                    break
                continue
            limit = (limits or {}).get(PHASES[shared.value])
            if limit is not None and time.monotonic() - phase_since > limit[0]:
                over = (PHASES[shared.value], limit)
                proc.kill()
                break
        proc.join()
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    phase = PHASES[shared.value]
    if RUN["signal"] is not None:
        if received is None:  # killed, or it died before it could say so
            print(f"{PROG}: {interrupted_line(RUN['signal'], phase)}", file=sys.stderr)
            return 128 + int(RUN["signal"])
        code, out, err = received
        sys.stdout.write(out)
        sys.stderr.write(err)
        if code != 128 + int(RUN["signal"]):  # it finished before the signal reached it
            print(f"{PROG}: {interrupted_line(RUN['signal'], 'done')}", file=sys.stderr)
        return 128 + int(RUN["signal"])
    if over is not None:
        name, (seconds, setting) = over
        print(f"{PROG}: error: {_NOUN.get(name, name)} exceeded its "
              f"time limit of {seconds:g} s ({setting}); stopped, nothing written "
              "(--out keeps its previous content)", file=sys.stderr)
        return 1
    if received is None:
        print(f"{PROG}: error: the worker process ended unexpectedly (exit status "
              f"{proc.exitcode}) {_WHAT.get(phase, phase)}; nothing written", file=sys.stderr)
        return 1
    code, out, err = received
    sys.stdout.write(out)
    sys.stderr.write(err)
    return code


def _note_signal(signum: int, frame: Any) -> None:
    RUN["signal"] = signum


def install_handlers():
    """Handlers for the parent (argument checks before the child starts); returns the old."""
    import threading

    RUN.update(phase="starting", signal=None, critical=False, deferred=None, shared=None)
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            handlers[sig] = signal.signal(sig, _on_signal)
    return handlers


def restore_handlers(handlers) -> None:
    for sig, old in handlers.items():
        signal.signal(sig, old)
