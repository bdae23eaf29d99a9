"""Method-of-steps integration of delay-differential equations x'(t) = f(t, x(t), past).

The right-hand side reads the solution's past through ``past(s)`` (any s <= t). The integrator
keeps a dense history buffer (:class:`History`): the prescribed initial function before t0, then
the continuous extension of every accepted step. Stepping uses only SciPy's public ``OdeSolver``
interface (``scipy.integrate.DOP853`` / ``RK45`` / ``RK23``: the constructor with ``max_step`` and
``first_step``, ``step()``, ``dense_output()``, and the ``t``, ``y``, ``status`` and
``nfev`` attributes; nothing is written into a solver):

* method of steps: every step is capped by ``safety`` x the smallest positive delay (a
  :class:`Delays` object handed to the integrator), so the delayed values a step needs, at
  s = t - tau with tau > 0, lie in completed steps or in the initial function. A solver is built
  with that cap as its ``max_step``; it is rebuilt (at the current state, first step = the last
  step size) when the smallest delay shrinks below the built cap, or grows past it by a factor
  1 / margin**2, so the cap always holds;
* dense history: after each accepted step its ``dense_output()`` (degree 7 for DOP853, 4 for
  RK45, 3 for RK23) is sampled at 8 Chebyshev points of the step and stored as the coefficients of
  the same polynomial (exact to round-off for degree <= 7) in a growing array, so ``past`` at many
  times is one vectorised evaluation;
* a delayed time that nevertheless falls inside the running step (possible only when delays
  shrink within one step) is read on the chord from the end of the buffer to the current state
  and counted in ``n_unresolved``; age 0 (s = t) is the current state itself;
* ``breakpoints`` (e.g. control switch times) end one solver and start the next exactly there;
  ``events`` (scipy ``solve_ivp`` style functions g(t, y) with optional ``terminal`` and
  ``direction`` attributes) are located on each step's continuous extension.

It knows nothing of vehicles. A :class:`History` can be handed over to a later integration to
continue from its end (the handed-over buffer is copied, never modified).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import DOP853, RK23, RK45
from scipy.optimize import brentq

__all__ = [
    "TimeLimitExceeded", "time_limit",
    "METHODS",
    "Delays",
    "InitialHistory",
    "History",
    "DDEResult",
    "solve_dde",
    "integrate_delay",
    "DelayIntegration",
    "row_value",
    "row_width",
]

METHODS = {"DOP853": DOP853, "RK45": RK45, "RK23": RK23}

# Continuous extensions are stored as polynomials of degree <= 7 in x in [-1, 1] over each step,
# fitted at 8 Chebyshev points (the Vandermonde matrix there has condition number ~1e2).
_DEGREE = 7
_NODES = np.cos(np.pi * (2 * np.arange(_DEGREE + 1) + 1) / (2 * (_DEGREE + 1)))[::-1]
_FIT = np.linalg.inv(np.vander(_NODES, _DEGREE + 1, increasing=True))  # values -> coefficients
_POWERS = np.arange(_DEGREE + 1)


def row_width(n: int) -> int:
    """Length of one stored step of an n-dimensional history (see ``past.rows``)."""
    return 2 + n * (_DEGREE + 2)


def row_value(x: Any, row: Any, n: int) -> list:
    """The n values of a stored row at position x in [-1, 1] (Horner's rule); x and row may be
    NumPy or CasADi values (row indexable, length ``row_width(n)``)."""
    out = []
    for i in range(n):
        c = 2 + n + (_DEGREE + 1) * i
        acc = row[c + _DEGREE]
        for d in range(_DEGREE - 1, -1, -1):
            acc = acc * x + row[c + d]
        out.append(row[2 + i] + acc)
    return out


def _powers(x: np.ndarray) -> np.ndarray:
    """x**0 .. x**7 per row: elementwise powers for a few points (fewer calls), repeated products
    (``np.vander``) for many (the power function is slow per element)."""
    if x.size <= 32:
        return x[:, None] ** _POWERS
    return np.vander(x, _DEGREE + 1, increasing=True)


# --------------------------------------------------------------------------------------------
# Delays
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Delays:
    """The delays of the system, handed to :func:`solve_dde` (they set the step cap).

    lags: a sequence of constant delays tau_j >= 0 [time], or a callable (t, y) -> array of delays
    (state-dependent). safety: steps are capped at ``safety`` x the smallest positive delay at the
    step's start (0 < safety <= 1). margin: for callable lags, a solver is built with the cap
    ``margin`` x (safety x smallest delay), leaving room for the delay to shrink before the
    solver must be rebuilt (0 < margin <= 1; constant lags use no margin).
    """

    lags: Any
    safety: float = 0.9
    margin: float = 0.98

    def __post_init__(self) -> None:
        if not callable(self.lags):
            try:
                lags = tuple(float(v) for v in np.atleast_1d(np.asarray(self.lags, dtype=float)))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"lags: must be numbers >= 0 or a callable (t, y), got "
                                 f"{self.lags!r}") from exc
            if not lags or not all(math.isfinite(v) and v >= 0.0 for v in lags):
                raise ValueError(f"lags: must be one or more finite numbers >= 0, got {lags}")
            object.__setattr__(self, "lags", lags)
        if not (isinstance(self.safety, int | float) and 0.0 < self.safety <= 1.0):
            raise ValueError(f"safety: must be in (0, 1], got {self.safety!r}")
        if not (isinstance(self.margin, int | float) and 0.0 < self.margin <= 1.0):
            raise ValueError(f"margin: must be in (0, 1], got {self.margin!r}")

    @property
    def constant(self) -> bool:
        return not callable(self.lags)

    def at(self, t: float, y: np.ndarray) -> np.ndarray:
        """The delays at (t, y), a 1-D array."""
        if callable(self.lags):
            return np.asarray(self.lags(t, y), dtype=float).reshape(-1)
        return np.asarray(self.lags)

    def cap(self, t: float, y: np.ndarray) -> float:
        """safety x the smallest positive delay at (t, y): inf without one, nan if not finite."""
        lags = self.at(t, y)
        positive = lags[lags > 0.0]
        if positive.size and not np.all(np.isfinite(positive)):
            return math.nan
        return self.safety * float(positive.min()) if positive.size else math.inf


# --------------------------------------------------------------------------------------------
# History buffer
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class InitialHistory:
    """The prescribed solution before t0: ``fn(s)`` for s < t0.

    vectorized False: fn takes a float and returns n values. vectorized True: fn also takes a
    1-D array of k times and returns an array of shape (n, k) (like ``solve_ivp``'s vectorized
    functions; a result of shape (n,) is taken as constant).
    """

    fn: Callable[[Any], Any]
    vectorized: bool = False

    def __post_init__(self) -> None:
        if not callable(self.fn):
            raise ValueError("history: must be a callable s -> state for s < t0")


class History:
    """Dense solution: an initial function before ``t0``, then the continuous extension of each
    accepted step up to ``t_end`` (state ``y_end``). ``history(s)`` for a float s gives (n,), for
    an array of k times (k, n). ``copy()`` gives an independent buffer (handing a buffer to
    :func:`solve_dde` copies it).

    Storage per step k: its end time, (midpoint, half-length), its start value and the
    coefficients (8, n) of the increment from it, a polynomial in x = (s - mid)/half in [-1, 1],
    in arrays that double their capacity when full.
    """

    def __init__(self, initial: InitialHistory | Callable, t0: float, y0: Sequence[float]):
        if not isinstance(initial, InitialHistory):
            initial = InitialHistory(initial)
        y0 = np.asarray(y0, dtype=float).reshape(-1)
        self.initial = initial
        self.t0 = float(t0)
        self.n = y0.size
        self.y0 = y0.copy()
        self.t_end = self.t0
        self.y_end = y0.copy()
        self.count = 0
        self._cap = 0
        self._ends = np.empty(0)
        # per step, one row: midpoint, half-length, start value (n), coefficients (n x 8)
        self._rec = np.empty((0, 2 + self.n * (_DEGREE + 2)))

    # ---------------------------------------------------------------------------- building
    def copy(self) -> History:
        new = History.__new__(History)
        new.__dict__.update(self.__dict__)
        k = self.count
        new._cap = k
        new._ends, new._rec = self._ends[:k].copy(), self._rec[:k].copy()
        new.y0, new.y_end = self.y0.copy(), self.y_end.copy()
        return new

    def _grow(self) -> None:
        cap = max(256, 2 * self._cap)
        k = self.count
        for name in ("_ends", "_rec"):
            old = getattr(self, name)
            new = np.empty((cap, *old.shape[1:]))
            new[:k] = old[:k]
            setattr(self, name, new)
        self._cap = cap

    def append(self, t_old: float, t_new: float, dense: Callable, y_new: np.ndarray) -> None:
        """Store a step [t_old, t_new] (t_old = t_end) from its continuous extension ``dense``
        (a callable on arrays returning (n, k), e.g. ``OdeSolver.dense_output()``)."""
        if self.count >= self._cap:
            self._grow()
        k = self.count
        mid, half = 0.5 * (t_old + t_new), 0.5 * (t_new - t_old)
        values = np.asarray(dense(mid + half * _NODES), dtype=float).reshape(self.n, -1)
        base = self.y_end
        rec = self._rec[k]
        n = self.n
        rec[0], rec[1], rec[2:2 + n] = mid, half, base
        # fitted on the increments from the start value (small numbers)
        rec[2 + n:] = ((values - base[:, None]) @ _FIT.T).reshape(-1)
        self._ends[k] = t_new
        self.count = k + 1
        self.t_end = float(t_new)
        self.y_end = np.array(y_new, dtype=float)

    def append_pieces(self, edges: Sequence[float], fn: Callable[[np.ndarray], Any]) -> None:
        """Store pieces [edges[i], edges[i+1]] (edges[0] = t_end, increasing) of a smooth function
        given vectorised (``fn``: array of k times -> (n, k)), each as its degree-7 interpolant at
        8 Chebyshev points (exact for polynomials of degree <= 7): one call of fn for all."""
        edges = np.asarray(edges, dtype=float).reshape(-1)
        if edges.size < 2 or np.any(np.diff(edges) <= 0) or abs(edges[0] - self.t_end) > 1e-12 * (
                1.0 + abs(self.t_end)):
            raise ValueError("edges: must be increasing and start at the end of the buffer")
        mid, half = 0.5 * (edges[:-1] + edges[1:]), 0.5 * np.diff(edges)
        nodes = (mid[:, None] + half[:, None] * _NODES).reshape(-1)
        values = np.asarray(fn(np.concatenate([nodes, edges[1:]])), dtype=float)
        values = values.reshape(self.n, -1)
        p = mid.size
        at_nodes = values[:, : nodes.size].T.reshape(p, _DEGREE + 1, self.n)
        ends = values[:, nodes.size:].T  # (p, n), the state at each piece's end
        starts = np.vstack([self.y_end[None, :], ends[:-1]])
        while self.count + p > self._cap:
            self._grow()
        k = self.count
        n = self.n
        rows = self._rec[k:k + p]
        coef = np.einsum("dj,pjn->pnd", _FIT, at_nodes - starts[:, None, :])
        rows[:, 2 + n:] = coef.reshape(p, -1)
        rows[:, 0], rows[:, 1], rows[:, 2:2 + n] = mid, half, starts
        self._ends[k:k + p] = edges[1:]
        self.count = k + p
        self.t_end = float(edges[-1])
        self.y_end = ends[-1].copy()

    def truncate(self, t: float, y: np.ndarray) -> None:
        """End the buffer at t inside its last step (a terminal event), with state y."""
        if self.count:
            self._ends[self.count - 1] = t
        self.t_end, self.y_end = float(t), np.array(y, dtype=float)

    # ---------------------------------------------------------------------------- reading
    def _initial(self, s: np.ndarray) -> np.ndarray:
        n = self.n
        if self.initial.vectorized:
            value = np.asarray(self.initial.fn(s), dtype=float)
            if value.size == n:
                return np.broadcast_to(value.reshape(n), (s.size, n))
            if value.shape != (n, s.size):
                raise ValueError(f"history: vectorized history returned shape {value.shape} "
                                 f"for {s.size} times, must be ({n}, {s.size})")
            return value.T
        out = np.empty((s.size, n))
        for i, si in enumerate(s):
            value = np.asarray(self.initial.fn(float(si)), dtype=float).reshape(-1)
            if value.size != n:
                raise ValueError(f"history: returned {value.size} values at s={si}, must "
                                 f"return {n}")
            out[i] = value
        return out

    def _coef_view(self) -> np.ndarray:
        """The coefficients of every stored row, shape (capacity, n, 8) (a view)."""
        return self._rec[:, 2 + self.n:].reshape(self._rec.shape[0], self.n, _DEGREE + 1)

    def _steps(self, s: np.ndarray, cols: np.ndarray | None = None) -> np.ndarray:
        """Buffer values at times t0 <= s <= t_end (1-D): (k, n), or the columns ``cols``
        (k, c) of each point: (k, c)."""
        k = self.count
        if k == 0:
            return np.broadcast_to(self.y_end if cols is None else self.y_end[cols],
                                   (s.size, self.n) if cols is None else cols.shape).copy()
        idx = self._ends[:k - 1].searchsorted(s)  # in [0, k - 1]
        n = self.n
        if cols is None:
            rec = self._rec[idx]  # one gather of whole rows
            x = (s - rec[:, 0]) / rec[:, 1]
            powers = x[:, None] ** _POWERS if x.size <= 32 else _powers(x)
            coef = rec[:, 2 + n:].reshape(idx.size, n, _DEGREE + 1)
            return rec[:, 2:2 + n] + (coef @ powers[:, :, None])[:, :, 0]
        rec = self._rec[idx, :2]
        powers = _powers((s - rec[:, 0]) / rec[:, 1])
        rows = idx[:, None]
        coef = self._coef_view()[rows, cols]  # (k, c, degree + 1)
        return self._rec[rows, 2 + cols] + np.matmul(coef, powers[:, :, None])[:, :, 0]

    def _steps_block(self, s: np.ndarray, block: np.ndarray, width: int) -> np.ndarray:
        """Buffer values at times t0 <= s <= t_end (1-D) of the components
        [block[i] * width, (block[i] + 1) * width) of each point i, shape (k, width)."""
        k = self.count
        cap = self._rec.shape[0]
        nb = self.n // width
        if k == 0:
            return self.y_end.reshape(nb, width)[block].copy()
        idx = np.searchsorted(self._ends[:k - 1], s)
        rec = self._rec[idx, :2]
        powers = _powers((s - rec[:, 0]) / rec[:, 1])
        base = self._rec[:, 2:2 + self.n].reshape(cap, nb, width)[idx, block]
        coef = self._coef_view().reshape(cap, nb, width, _DEGREE + 1)[idx, block]  # (k, w, 8)
        return base + np.matmul(coef, powers[:, :, None])[:, :, 0]

    def _read(self, s: np.ndarray, cols: np.ndarray | None) -> np.ndarray:
        before = s < self.t0
        if not before.any():
            return self._steps(s, cols)
        out = np.empty((s.size, self.n if cols is None else cols.shape[1]))
        init = self._initial(s[before])
        out[before] = init if cols is None else init[np.arange(init.shape[0])[:, None],
                                                      cols[before]]
        after = ~before
        if after.any():
            out[after] = self._steps(s[after], None if cols is None else cols[after])
        return out

    def __call__(self, s: float | np.ndarray) -> np.ndarray:
        """Values at s <= t_end: (n,) for a float, (k, n) for an array of k times."""
        arr = np.asarray(s, dtype=float)
        flat = arr.reshape(-1)
        slack = 16.0 * np.finfo(float).eps * max(1.0, abs(self.t_end))
        if flat.size and flat.max() > self.t_end + slack:
            raise ValueError(f"s: must be <= {self.t_end} (end of the history buffer)")
        out = self._read(np.minimum(flat, self.t_end), None)
        return out[0].copy() if arr.ndim == 0 else out.reshape(arr.shape + (self.n,))


_EPS16 = 16.0 * np.finfo(float).eps


class _Past:
    """The ``past`` handed to the right-hand side: the buffer, plus the chord to the current
    state for times inside the running step."""

    __slots__ = ("buffer", "t", "y", "unresolved", "t0", "dense")

    def __init__(self, buffer: History):
        self.buffer = buffer
        self.t = buffer.t_end
        self.y = buffer.y_end
        self.unresolved = 0
        self.t0 = buffer.t0
        self.dense = buffer._steps  # fast path, see below

    @property
    def t_end(self) -> float:
        """End of the completed steps: past(s) for t0 <= s <= t_end can use ``dense``."""
        return self.buffer.t_end

    # ``dense(s)``: values at a 1-D array s that the caller knows lies in [t0, t_end], without
    # checks (shape (k, n)); the right-hand sides of the simulator use it on their hot path.

    def rows(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stored representation at a 1-D array of times s <= t, for evaluation elsewhere
        (e.g. inside a compiled right-hand side): (x (k,), rows (k, 2 + n(8 + 1))) such that
        ``row_value(x[i], rows[i], n)`` is the past at s[i]. A row is [midpoint, half-length,
        start value (n), coefficients (n x 8, row-major)] and x the position in [-1, 1]; times
        outside the completed steps (before t0, in the running step) get a constant row."""
        s = np.asarray(s, dtype=float).reshape(-1)
        buf = self.buffer
        k = buf.count
        if k and s.min() >= buf.t0 and s.max() <= buf.t_end:
            rows = buf._rec[buf._ends[:k - 1].searchsorted(s)]
            return (s - rows[:, 0]) / rows[:, 1], rows
        rows = np.zeros((s.size, buf._rec.shape[1] if k else row_width(buf.n)))
        rows[:, 1] = 1.0
        rows[:, 2:2 + buf.n] = self(s)
        return np.zeros(s.size), rows

    def block(self, s: np.ndarray, block: np.ndarray, width: int) -> np.ndarray:
        """For stacked systems (n = B x width): the components [block[i] * width, (block[i] + 1)
        * width) of the past at each time s[i] (1-D, t0 <= s <= t, s[i] <= t_end unless s[i] = t),
        shape (k, width)."""
        s = np.asarray(s, dtype=float).reshape(-1)
        block = np.asarray(block, dtype=np.intp).reshape(-1)
        buf = self.buffer
        other = (s > buf.t_end) | (s < buf.t0)
        if not other.any():
            return buf._steps_block(s, block, width)
        out = np.empty((s.size, width))
        done = ~other
        if done.any():
            out[done] = buf._steps_block(s[done], block[done], width)
        # before t0, the current state (age 0), or inside the running step: the general path
        cols = block[other, None] * width + np.arange(width)
        out[other] = self(s[other], cols)
        return out

    def __call__(self, s: float | np.ndarray, components: Any = None) -> np.ndarray:
        """Past values at s <= t (float -> (n,) or (c,); array of k -> (k, n) or (k, c)).

        components: None (all), an index array (c,) for every time, or (k, c) per time.
        """
        arr = np.asarray(s, dtype=float)
        flat = arr.reshape(-1)
        buf = self.buffer
        cols = None
        if components is not None:
            cols = np.asarray(components, dtype=np.intp)
            cols = np.broadcast_to(cols.reshape(-1, cols.shape[-1]), (flat.size, cols.shape[-1]))
        t_end = buf.t_end
        limit = t_end + _EPS16 * max(1.0, abs(self.t))
        if flat.size and flat.max() <= limit:
            if flat.min() >= buf.t0:
                out = buf._steps(np.minimum(flat, t_end), cols)
            else:
                out = buf._read(np.minimum(flat, t_end), cols)
        else:
            out = self._with_running_step(flat, cols, limit)
        if arr.ndim == 0:
            return out[0]
        return out.reshape(arr.shape + (out.shape[-1],))

    def _with_running_step(self, flat: np.ndarray, cols: np.ndarray | None,
                           limit: float) -> np.ndarray:
        buf = self.buffer
        t_end = buf.t_end
        out = np.empty((flat.size, buf.n if cols is None else cols.shape[1]))
        done = flat <= limit
        if done.any():
            out[done] = buf._read(np.minimum(flat[done], t_end),
                                  None if cols is None else cols[done])
        late = ~done
        sl = flat[late]
        slack = _EPS16 * max(1.0, abs(self.t))
        if sl.max() > self.t + slack:
            raise ValueError(f"past: s = {sl.max()} is after the current time t = {self.t}")
        # age 0 (s = t): the current state; strictly inside the running step: the chord
        span = self.t - t_end
        w = np.where(sl >= self.t - slack, 1.0, (sl - t_end) / span if span > 0 else 1.0)
        self.unresolved += int(np.count_nonzero(w < 1.0))
        rows = np.where((w == 1.0)[:, None], self.y, buf.y_end + w[:, None] * (self.y - buf.y_end))
        out[late] = rows if cols is None else rows[np.arange(rows.shape[0])[:, None], cols[late]]
        return out


# --------------------------------------------------------------------------------------------
# The integrator
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class DDEResult:
    """Result of :func:`solve_dde`.

    t (k,): output times (every accepted step end, or t_eval); y (k, n): states there (rows are
    times). success; status: 0 reached the end of t_span, 1 a terminal event, -1 failed (the
    stepper, a non-finite state, or ``check``); message. t_events / y_events: per event, the times
    (and states) where it occurred. ``history``: the dense buffer (hand it to :func:`solve_dde` to
    continue); ``sol(t)`` evaluates it. n_unresolved counts delayed reads that fell inside a
    running step (0 while the cap holds).
    """

    t: np.ndarray
    y: np.ndarray
    success: bool
    status: int
    message: str
    nfev: int
    n_steps: int
    n_unresolved: int
    t_events: tuple = ()
    y_events: tuple = ()
    history: History = field(default=None, repr=False)

    def sol(self, t: float | np.ndarray) -> np.ndarray:
        """Dense solution at t (float -> (n,), array -> (k, n)); the initial function before t0."""
        return self.history(t)

    @property
    def _buffer(self) -> History:  # name used by earlier callers
        return self.history


def _check_positive(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if not (arr.size and np.all(np.isfinite(arr)) and np.all(arr > 0)):
        raise ValueError(f"{name}: must be > 0, got {value!r}")
    return arr


def _event_meta(ev: Callable) -> tuple[bool, float]:
    return bool(getattr(ev, "terminal", False)), float(getattr(ev, "direction", 0.0))


class TimeLimitExceeded(RuntimeError):
    """A wall-clock limit set by :func:`time_limit` ran out inside :func:`solve_dde`."""


_LIMITS: list[tuple[float, str]] = []  # (monotonic deadline, message), innermost last


@contextlib.contextmanager
def time_limit(seconds: float, what: str = "the integration", name: str = ""):
    """Bound every :func:`solve_dde` call inside the ``with`` block by one wall-clock budget of
    ``seconds``: past it the integrator raises :class:`TimeLimitExceeded` naming ``what`` and
    the setting ``name`` (checked once per step, so a step in progress finishes first)."""
    seconds = float(seconds)
    if not seconds > 0:
        raise ValueError(f"seconds: must be > 0, got {seconds}")
    where = f" ({name})" if name else ""
    _LIMITS.append((time.monotonic() + seconds,
                    f"{what} exceeded its time limit of {seconds:g} s{where}"))
    try:
        yield
    finally:
        _LIMITS.pop()


def _check_deadline() -> None:
    if _LIMITS:
        now = time.monotonic()
        for deadline, message in _LIMITS:
            if now > deadline:
                raise TimeLimitExceeded(message)


def solve_dde(
    fun: Callable[[float, np.ndarray, Callable], Any],
    t_span: tuple[float, float],
    history: Callable | InitialHistory | History,
    *,
    delays: Delays,
    y0: Sequence[float] | None = None,
    method: str = "DOP853",
    rtol: float = 1e-8,
    atol: Any = 1e-10,
    max_step: float | None = None,
    t_eval: Sequence[float] | None = None,
    breakpoints: Sequence[float] = (),
    events: Sequence[Callable] = (),
    check: Callable[[float, np.ndarray], str | None] | None = None,
) -> DDEResult:
    """Integrate x'(t) = fun(t, x, past) over t_span by the method of steps.

    fun(t, y, past) returns n values; past(s) (s <= t, float or array, optional ``components``)
    reads the dense history. history: the initial function (a callable s -> state, or an
    :class:`InitialHistory`), with y0 the state at t0 (default: history(t0)); or a
    :class:`History` buffer to continue from (t_span[0] must be its end; y0 defaults to its end
    state, another y0 makes the state jump at t0). delays: a :class:`Delays`. breakpoints: times
    where fun is discontinuous (the stepper restarts there). events: functions g(t, y), located
    on the steps' continuous extension (``terminal``, ``direction`` attributes as in solve_ivp).
    check(t, y) may return a message that stops the integration as failed.
    """
    if not callable(fun):
        raise ValueError("fun: must be a callable (t, y, past) -> dy/dt")
    if method not in METHODS:
        raise ValueError(f"method: {method!r} not supported (allowed: {', '.join(METHODS)})")
    if not isinstance(delays, Delays):
        raise ValueError(f"delays: must be a supercav.dde.Delays, got {type(delays).__name__}")
    try:
        t0, t1 = (float(v) for v in t_span)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"t_span: must be two numbers (t0, t1), got {t_span!r}") from exc
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise ValueError(f"t_span: must be finite with t_span[1] > t_span[0], got {t_span}")
    rtol_arr, atol_arr = np.asarray(rtol, dtype=float), np.asarray(atol, dtype=float)
    if not (np.all(rtol_arr > 0) and np.all(atol_arr > 0)):
        raise ValueError(f"rtol, atol: must be > 0, got rtol={rtol}, atol={atol}")
    user_max = math.inf if max_step is None else float(_check_positive("max_step", max_step))
    if isinstance(history, History):
        slack = 1e-12 * max(1.0, abs(history.t_end))
        if abs(t0 - history.t_end) > slack:
            raise ValueError(f"t_span: must start at the end of the history buffer "
                             f"({history.t_end}), got {t0}")
        buffer = history.copy()
        if y0 is not None:
            y0 = np.asarray(y0, dtype=float).reshape(-1)
            if y0.size != buffer.n:
                raise ValueError(f"y0: must have {buffer.n} values, got {y0.size}")
            buffer.y_end = y0.copy()
        y0 = buffer.y_end.copy()
    else:
        if not isinstance(history, InitialHistory):
            if not callable(history):
                raise ValueError("history: must be a callable s -> state, an InitialHistory or "
                                 "a History")
            history = InitialHistory(history)
        if y0 is None:
            y0 = np.asarray(history.fn(t0) if not history.vectorized
                            else np.asarray(history.fn(np.array([t0]))).reshape(-1), dtype=float)
        y0 = np.asarray(y0, dtype=float).reshape(-1)
        buffer = History(history, t0, y0)
    if not (y0.size and np.all(np.isfinite(y0))):
        raise ValueError("y0: must be finite")
    if t_eval is not None:
        t_eval = np.asarray(t_eval, dtype=float)
        if t_eval.ndim != 1 or np.any(np.diff(t_eval) < 0):
            raise ValueError("t_eval: must be a 1-D non-decreasing sequence")
        if t_eval.size and (t_eval[0] < t0 or t_eval[-1] > t1):
            raise ValueError(f"t_eval: must lie within t_span [{t0}, {t1}]")
    try:
        bps = sorted({float(b) for b in breakpoints})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"breakpoints: must be numbers, got {breakpoints!r}") from exc
    if any(not math.isfinite(b) for b in bps):
        raise ValueError("breakpoints: must be finite")
    events = tuple(events)
    if any(not callable(ev) for ev in events):
        raise ValueError("events: must be callables g(t, y)")

    past = _Past(buffer)
    n = y0.size

    # A piece that ends at a breakpoint is integrated with fun's left limit there: SciPy
    # evaluates fun at the step end (t_bound) for the dense output and the error estimate, and
    # a schedule switching at t_bound would otherwise hand it the value after the switch.
    left = {"t": math.inf, "t_left": math.inf}

    def f(t: float, y: np.ndarray) -> np.ndarray:
        if t >= left["t"]:
            t = left["t_left"]
        past.t, past.y = t, y
        return fun(t, y, past)

    cap = delays.cap(t0, y0)
    if not cap > 0:
        raise ValueError(f"delays: the smallest positive delay at t0 is not finite (cap {cap})")
    margin = 1.0 if delays.constant else float(delays.margin)
    stops = [b for b in bps if t0 < b < t1] + [t1]
    ts, ys = [t0], [y0.copy()]
    t_events: list[list[float]] = [[] for _ in events]
    y_events: list[list[np.ndarray]] = [[] for _ in events]
    g_old = [float(ev(t0, y0)) for ev in events]
    status, message = 0, "reached the end of t_span"
    nfev = n_steps = 0
    t, y = t0, y0.copy()
    last_step: float | None
    solver_max = math.nan
    for t_stop in stops:
        solver = None
        if t_stop < t1:
            left["t"], left["t_left"] = t_stop, float(np.nextafter(t_stop, -math.inf))
        else:
            left["t"], left["t_left"] = math.inf, math.inf
        last_step = None  # a new piece (after a breakpoint) starts with SciPy's initial step
        while status == 0 and t < t_stop:
            cap = delays.cap(t, y)
            if not cap > 0:
                status, message = -1, f"delays not finite at t={t:.6g}"
                break
            if solver is None or cap < solver_max or (
                    solver_max < user_max and margin * cap > solver_max / margin):
                if solver is not None:
                    nfev += int(solver.nfev)
                solver_max = min(user_max, margin * cap)
                first = None if last_step is None else min(last_step, solver_max, t_stop - t)
                solver = METHODS[method](f, t, y, t_stop, max_step=solver_max, rtol=rtol,
                                         atol=atol, first_step=first)
            _check_deadline()
            msg = solver.step()
            if solver.status == "failed":
                status, message = -1, f"integrator failed at t={solver.t:.6g}: {msg}"
                break
            t_new, y_new = float(solver.t), solver.y.copy()
            buffer.append(t, t_new, solver.dense_output(), y_new)
            n_steps += 1
            last_step = t_new - t
            t, y = t_new, y_new
            ts.append(t)
            ys.append(y)
            if not np.all(np.isfinite(y)):
                status, message = -1, f"state not finite at t={t:.6g}"
                break
            if events:
                hit = _locate_events(events, g_old, buffer, t - last_step, t, t_events, y_events)
                if hit is not None:
                    t, y = hit
                    buffer.truncate(t, y)
                    ts[-1], ys[-1] = t, y
                    status, message = 1, f"a terminal event occurred at t={t:.6g}"
                    break
            if check is not None:
                problem = check(t, y)
                if problem:
                    status, message = -1, f"stopped at t={t:.6g}: {problem}"
                    break
        if solver is not None:
            nfev += int(solver.nfev)
            solver = None
        if status != 0:
            break
    t_out, y_out = np.asarray(ts), np.asarray(ys).reshape(-1, n)
    if t_eval is not None:
        t_out = t_eval[t_eval <= buffer.t_end]
        y_out = buffer(t_out) if t_out.size else np.empty((0, n))
    return DDEResult(
        t=t_out, y=y_out, success=status >= 0, status=status, message=message, nfev=nfev,
        n_steps=n_steps, n_unresolved=past.unresolved,
        t_events=tuple(np.asarray(v) for v in t_events),
        y_events=tuple(np.asarray(v).reshape(-1, n) for v in y_events), history=buffer,
    )


def _locate_events(events, g_old, buffer, ta, tb, t_events, y_events):
    """Record the events whose sign changes over the step [ta, tb]; return (t, y) of the first
    terminal one (or None). Roots by Brent's method on the step's continuous extension."""
    found = []
    for i, ev in enumerate(events):
        terminal, direction = _event_meta(ev)
        gb = float(ev(tb, buffer(tb)))
        ga = g_old[i]
        g_old[i] = gb
        crossed = (ga < 0 <= gb) if direction > 0 else (ga > 0 >= gb) if direction < 0 else (
            (ga < 0 <= gb) or (ga > 0 >= gb))
        if not crossed:
            continue
        if gb == 0.0:
            te = tb
        else:
            te = brentq(lambda s, ev=ev: float(ev(s, buffer(s))), ta, tb, xtol=4 * np.finfo(
                float).eps * max(1.0, abs(tb)), rtol=4 * np.finfo(float).eps)
        found.append((te, i, terminal))
    first_terminal = None
    for te, i, terminal in sorted(found):
        if first_terminal is not None:
            break
        t_events[i].append(te)
        y_events[i].append(buffer(te))
        if terminal:
            first_terminal = (te, buffer(te))
    return first_terminal


# --------------------------------------------------------------------------------------------
# Sampled-delay convenience interface
# --------------------------------------------------------------------------------------------
DelayIntegration = DDEResult


def integrate_delay(
    rhs: Callable[[float, np.ndarray, np.ndarray, np.ndarray], Any],
    ages_of: Callable[[float, np.ndarray], Any],
    y0: Sequence[float],
    t_span: tuple[float, float],
    history: Callable[[float], Sequence[float]] | InitialHistory | History,
    *,
    method: str = "DOP853",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    max_step: float | None = None,
    t_eval: Sequence[float] | None = None,
    check: Callable[[float, np.ndarray], str | None] | None = None,
    breakpoints: Sequence[float] = (),
    events: Sequence[Callable] = (),
) -> DDEResult:
    """Integrate y'(t) = rhs(t, y(t), [y(t - a_j)]_j, a) with ages a = ages_of(t, y(t)).

    rhs receives the past as an (m, n) array at the ages (>= 0; age 0 gives y(t) itself). A thin
    layer over :func:`solve_dde` with ``Delays(ages_of)``; the other arguments are the same.
    """
    if not callable(ages_of):
        raise ValueError("ages_of: must be a callable (t, y) -> ages")

    def fun(t, y, past):
        ages = np.asarray(ages_of(t, y), dtype=float).reshape(-1)
        return rhs(t, y, past(t - ages), ages)

    return solve_dde(fun, t_span, history, delays=Delays(ages_of), y0=y0, method=method,
                     rtol=rtol, atol=atol, max_step=max_step, t_eval=t_eval,
                     breakpoints=breakpoints, events=events, check=check)
