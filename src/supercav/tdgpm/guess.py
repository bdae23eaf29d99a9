"""The initial guess of a transcription's NLP: the default rule (straight lines between the given
boundary values, mid-bounds), a previous Solution or a dict of arrays / callables, as the
physical (T, X, U) on the transcription's points (see :func:`supercav.tdgpm.solve`)."""

from __future__ import annotations

import math

import numpy as np

from .grid import TIME_GAP
from .solution import PhasedSolution, Solution

__all__ = ["initial_guess"]


def _mid(lo: float, hi: float, fallback: float = 0.0) -> float:
    if math.isfinite(lo) and math.isfinite(hi):
        return 0.5 * (lo + hi)
    if math.isfinite(lo):
        return lo
    if math.isfinite(hi):
        return hi
    return fallback


def _default_guess(tr, bds):
    """Boundary times mid-bounds (increasing), states on straight lines between the boundary
    values given by the phases' initial/final states (interpolated in time where a boundary has
    none, else mid-bounds or 0), controls mid-bounds or 0."""
    n, m, P = tr.n, tr.m, tr.n_phases
    tb = tr.time_bounds(bds)
    T = np.array([_mid(lo, hi, math.nan) for lo, hi in tb])
    if math.isnan(T[0]):
        T[0] = 0.0
    for k in range(1, P + 1):
        if math.isnan(T[k]) or T[k] <= T[k - 1]:
            T[k] = T[k - 1] + 1.0
    V = np.full((n, P + 1), math.nan)  # state values at the boundaries
    for k in range(P + 1):
        for i in range(n):
            given = []
            if k < P:
                a = bds[k].x0[i]
                if math.isfinite(a[0]) or math.isfinite(a[1]):
                    given.append(_mid(*a))
            if k > 0:
                b = bds[k - 1].xf[i]
                if math.isfinite(b[0]) or math.isfinite(b[1]):
                    given.append(_mid(*b))
            if given:
                V[i, k] = float(np.mean(given))
    for i in range(n):
        ok = ~np.isnan(V[i])
        if ok.any():
            V[i] = np.interp(T, T[ok], V[i, ok])
        else:
            V[i] = _mid(*bds[0].x[i])
    t_all, _ = tr.point_times(T)
    X = np.column_stack([V[:, 0]] * t_all.size)
    for k in range(P):
        first, last, _lg = tr.phase_points(k)
        tt = t_all[first:last + 1]
        frac = (tt - T[k]) / (T[k + 1] - T[k])
        X[:, first:last + 1] = V[:, k:k + 1] + (V[:, k + 1] - V[:, k])[:, None] * frac[None, :]
    U = np.zeros((m, tr.n_lg))
    for i in range(tr.n_lg):
        ub = bds[tr.node_phase[i]].u
        U[:, i] = [_mid(*ub[j]) for j in range(m)]
    return T, X, U


def _eval_guess_fn(f, t, k, name):
    vals = np.array([np.asarray(f(ti), dtype=float).ravel() for ti in t])
    if vals.ndim != 2 or vals.shape[1] != k:
        raise ValueError(f"guess['{name}'](t) must return {k} values, got shape {vals.shape[1:]}")
    return vals


def _clip_times(T, tb, gap: float = 0.0):
    """The guess's phase boundary times clipped into their bounds. A phase of zero length (or
    one that ends up to 1e-6 (relative) before it starts: a converged solution may honour the
    duration row only to IPOPT's constraint tolerance, and a phase the optimiser shrank to its
    minimum lands there) is widened to ``gap`` if the bounds allow; anything else that does not
    increase is a ValueError."""
    T = np.array([float(np.clip(v, lo, hi)) for v, (lo, hi) in zip(T, tb, strict=True)])
    for k in range(1, T.size):
        if T[k] <= T[k - 1]:
            if T[k - 1] - T[k] <= 1e-6 * max(1.0, abs(T[k - 1])) and \
                    T[k - 1] + gap <= tb[k][1] and gap > 0.0:
                T[k] = T[k - 1] + gap
                continue
            raise ValueError(f"guess: boundary times must increase, got {T.tolist()}")
    return T


def initial_guess(tr, guess, bds=None):
    """(T, X n x points, U m x M) in physical units from ``guess`` (see :func:`solve`) with the
    phases' bounds ``bds`` (default: at the problem's default parameters). T are the phase
    boundary times ([t0, tf] for one phase)."""
    n, m = tr.n, tr.m
    if bds is None:
        bds = [q.bounds_at() for q in tr.phases]
    elif not isinstance(bds, (list, tuple)):
        bds = [bds]
    tb = tr.time_bounds(bds)
    gap = 2 * TIME_GAP * tr.st  # twice the duration row's minimum (transcription.TIME_GAP)
    T, X, U = _default_guess(tr, bds)
    if guess is None:
        return T, X, U
    if isinstance(guess, (Solution, PhasedSolution)):
        if guess.n_states != n or guess.n_controls != m:
            raise ValueError(f"guess: Solution has {guess.n_states} states / {guess.n_controls} "
                             f"controls, problem has {n} / {m}")
        gT = guess.boundary_times
        if gT.size == T.size:
            T = _clip_times(gT, tb, gap)
        else:  # another number of phases: stretch the guess over [t0, tf]
            T = _clip_times(np.linspace(gT[0], gT[-1], T.size), tb, gap)
        t_all, t_lg = tr.point_times(T)
        X = guess.state(np.clip(t_all, gT[0], gT[-1])).T
        X[:, 0] = guess.initial_state
        if math.isclose(T[-1], gT[-1]):
            X[:, -1] = guess.final_state
        if m:
            U = guess.control(np.clip(t_lg, gT[0], gT[-1])).T
    elif isinstance(guess, dict):
        unknown = set(guess) - {"t", "x", "u", "t0", "tf", "T"}
        if unknown:
            raise ValueError(f"guess: unknown keys {sorted(unknown)}; allowed t, x, u, t0, tf, T")
        if "T" in guess:
            gT = np.asarray(guess["T"], dtype=float).ravel()
            if gT.size != T.size:
                raise ValueError(f"guess['T'] must have {T.size} boundary times, got {gT.size}")
            T = _clip_times(gT, tb, gap)
        if "t0" in guess:
            T[0] = float(np.clip(float(guess["t0"]), *tb[0]))
        if "tf" in guess:
            T[-1] = float(np.clip(float(guess["tf"]), *tb[-1]))
        t_all, t_lg = tr.point_times(T)
        tg = None
        if "t" in guess:
            tg = np.asarray(guess["t"], dtype=float).ravel()
            if tg.size < 1 or np.any(np.diff(tg) < 0):
                raise ValueError("guess['t'] must be a non-empty non-decreasing array")
        for key, k, tq in (("x", n, t_all), ("u", m, t_lg)):
            if key not in guess or (key == "u" and m == 0):
                continue
            v = guess[key]
            if callable(v):
                vals = _eval_guess_fn(v, tq, k, key)
            else:
                if tg is None:
                    raise ValueError(f"guess['{key}'] given as an array needs guess['t']")
                arr = np.asarray(v, dtype=float)
                if arr.ndim == 1 and k == 1:
                    arr = arr[:, None]
                if arr.shape != (tg.size, k):
                    raise ValueError(f"guess['{key}'] must have shape ({tg.size}, {k}), "
                                     f"got {arr.shape}")
                vals = np.column_stack([np.interp(tq, tg, arr[:, j]) for j in range(k)])
            if key == "x":
                X = vals.T
            else:
                U = vals.T
    else:
        raise ValueError("guess must be None, a Solution or a dict {'t', 'x', 'u'} "
                         "(arrays or callables of t)")
    return T, X, U
