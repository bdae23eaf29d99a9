"""The plant: force pulses, the command the loop sends and what the fins fly."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..manoeuvres.dive import DiveConfig
from ..manoeuvres.flight import PolynomialControls
from .config import _DEG, ForcePulse, GuidanceConfig


class _ForceProfile:
    """Sum of force pulses as the simulator's ``external_force`` (with breakpoints)."""

    def __init__(self, pulses: tuple[ForcePulse, ...]):
        self.pulses = pulses
        self.breakpoints = tuple(sorted({b for p in pulses
                                         for b in (p.start_s, p.start_s + p.duration_s)}))

    def __call__(self, t: float) -> tuple[float, float]:
        fx = fy = 0.0
        for p in self.pulses:
            if p.start_s <= t < p.start_s + p.duration_s:
                fx += p.force_x_N
                fy += p.force_y_N
        return fx, fy



class _Command:
    """The commanded deflections: plan pieces (t_start, t_end, plan), each in its own local
    time; before the first piece and after the last, the edge values."""

    def __init__(self, trim_values):
        self.pieces: list[tuple[float, float, Any]] = []
        self.trim = np.asarray(trim_values, dtype=float)

    def add(self, t0: float, t1: float, plan) -> None:
        self.pieces.append((t0, t1, plan))

    def values(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.tile(self.trim, (t.size, 1))
        for a, b, plan in self.pieces:
            sel = t >= a
            if sel.any():
                tl = np.clip(t[sel] - a, 0.0, float(plan.tf))
                out[sel] = np.asarray(plan.state(tl), dtype=float).reshape(-1, 8)[:, 6:8]
            del b
        return out

    def breaks(self) -> list[float]:
        """Times where the command may lose smoothness: piece starts and plan segment edges."""
        out = []
        for a, _b, plan in self.pieces:
            out.append(a)
            out.extend(a + float(e) for e in np.asarray(plan.breaks, dtype=float)[1:-1])
            out.append(a + float(plan.tf))
        return out


def _plant_controls(cmd: _Command, t0: float, t1: float, delay: float, degree: int):
    """The fins' deflections over [t0, t1]: the command delayed by ``delay``, as an exact
    PolynomialControls (each plan's deflections are polynomials of degree ``degree``)."""
    cuts = sorted({t0, t1} | {b + delay for b in cmd.breaks() if t0 < b + delay < t1})
    cuts = [c for i, c in enumerate(cuts) if i == 0 or c - cuts[i - 1] > 1e-9]
    return PolynomialControls.from_function(lambda t: cmd.values(t - delay), cuts,
                                            [degree] * (len(cuts) - 1))



def _initial_state(dive: DiveConfig, trim_result, g: GuidanceConfig) -> np.ndarray:
    return np.array([0.0, dive.y0 - g.offset_depth_m, dive.speed + g.offset_speed_mps, 0.0,
                     float(getattr(trim_result, "pitch", 0.0)) + g.offset_pitch_deg * _DEG, 0.0])



class SampledControls:
    """Fin deflections known at the times ``t`` (k,) as ``values`` (k, 2), linear in between
    (clamped outside); for the simulator (``controls(t)`` -> 2 values). ``breakpoints``: the
    times where the actuator switched between following the command and its rate limit (the
    signal's kinks), so the integrator restarts there."""

    def __init__(self, t, values, breakpoints=()):
        self.t = np.asarray(t, dtype=float)
        self.v = np.asarray(values, dtype=float).reshape(-1, 2)
        self.breakpoints = tuple(float(b) for b in breakpoints)

    def values(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.column_stack([np.interp(t, self.t, self.v[:, k]) for k in (0, 1)])

    def __call__(self, t: float) -> tuple[float, float]:
        return (float(np.interp(t, self.t, self.v[:, 0])),
                float(np.interp(t, self.t, self.v[:, 1])))


@dataclass(frozen=True)
class ActuatorModel:
    """The fin and cavitator actuators (index 0: cavitator delta_N, 1: fins delta_F): the
    deflection each flies, from its command, with (in this order) a transport delay
    ``delay_s``, quantisation of the command to ``quantum`` [rad] (0: none), saturation at
    +-``delta_max`` [rad], a first-order lag of time constant ``lag_s`` (0: none) and a rate
    limit +-``rate_max`` [rad/s]. Integrated on a grid of ``dt`` [s] (exact for the rate limiter
    without lag: per step the deflection moves towards the target by at most rate_max x dt)."""

    delta_max: tuple[float, float]
    rate_max: tuple[float, float]
    delay_s: float = 0.0
    lag_s: float = 0.0
    quantum: float = 0.0
    dt: float = 1e-3
    saturate: bool = True

    @classmethod
    def for_dive(cls, dive: DiveConfig, g: GuidanceConfig) -> ActuatorModel:
        b = dive.bounds
        return cls(delta_max=(b.delta_N_max, b.delta_F_max), rate_max=(b.rate_N_max, b.rate_F_max),
                   delay_s=g.actuator_delay_s, lag_s=g.actuator_lag_s,
                   quantum=g.actuator_quantum_deg * _DEG, saturate=g.actuator_saturate)


class Actuators:
    """The actuators' state (the deflections they fly) carried from one control period to the
    next; :meth:`fly` turns the command over [t0, t1] into the deflections flown, and keeps the
    largest command and flown value against each bound (:meth:`extremes`)."""

    def __init__(self, model: ActuatorModel, initial):
        self.model = model
        self.delta = np.asarray(initial, dtype=float).copy()
        self.max_cmd = np.zeros(2)
        self.max_cmd_rate = np.zeros(2)
        self.max_flown = np.zeros(2)
        self.max_flown_rate = np.zeros(2)
        self.limited_s = 0.0  # s of flight during which a limit was active (either actuator)

    def fly(self, cmd: _Command, t0: float, t1: float, degree: int):
        """The deflections flown over [t0, t1] for the command ``cmd``: the exact command
        polynomials (``_plant_controls``) when no limit, lag or quantisation changed them (to
        1e-12 rad on the grid), otherwise :class:`SampledControls` on the grid."""
        m = self.model
        n = max(1, int(math.ceil((t1 - t0) / m.dt - 1e-9)))
        tg = np.linspace(t0, t1, n + 1)
        raw = cmd.values(tg - m.delay_s)
        # the command's extremes: deflection, and its rate inside each plan piece (a re-plan
        # starts from the flown deflection: a step there is not a rate)
        starts = np.array([a + m.delay_s for a, _b, _p in cmd.pieces])
        self.max_cmd = np.maximum(self.max_cmd, np.max(np.abs(raw), axis=0))
        if n >= 1:
            dr = np.abs(np.diff(raw, axis=0)) / np.diff(tg)[:, None]
            cross = np.zeros(n, dtype=bool)
            for s in starts:
                cross |= (tg[:-1] < s) & (s <= tg[1:])
            if (~cross).any():
                self.max_cmd_rate = np.maximum(self.max_cmd_rate, np.max(dr[~cross], axis=0))
        target = raw.copy()
        if m.quantum > 0:
            target = np.round(target / m.quantum) * m.quantum
        dmax = np.asarray(m.delta_max, dtype=float)
        rmax = np.asarray(m.rate_max, dtype=float)
        if m.saturate:
            target = np.clip(target, -dmax, dmax)
        out = np.empty_like(target)
        out[0] = self.delta
        active = np.zeros(n + 1, dtype=bool)
        decay = 0.0 if m.lag_s <= 0 else math.exp(-m.dt / m.lag_s)
        for k in range(n):
            h = tg[k + 1] - tg[k]
            step = target[k + 1] - out[k] if m.lag_s <= 0 else \
                (target[k] - out[k]) * (1.0 - (decay if h == m.dt else math.exp(-h / m.lag_s)))
            if m.saturate:
                lim = rmax * h
                clipped = np.clip(step, -lim, lim)
                active[k + 1] = bool(np.any(np.abs(clipped - step) > 1e-15))
                step = clipped
            out[k + 1] = out[k] + step
        self.delta = out[-1].copy()
        self.max_flown = np.maximum(self.max_flown, np.max(np.abs(out), axis=0))
        self.max_flown_rate = np.maximum(self.max_flown_rate, np.max(
            np.abs(np.diff(out, axis=0)) / np.diff(tg)[:, None], axis=0))
        if np.max(np.abs(out - raw)) <= 1e-12:
            return _plant_controls(cmd, t0, t1, m.delay_s, degree)
        self.limited_s += float(np.sum(np.diff(tg)[active[1:]]))
        sw = tg[1:-1][np.diff(active[1:].astype(int)) != 0] if n > 1 else []
        return SampledControls(tg, out, sw)

    def extremes(self) -> dict:
        """The largest command and flown value against each bound (degrees, deg/s)."""
        m = self.model
        return {"max_command_deg": (self.max_cmd / _DEG).tolist(),
                "max_command_rate_degps": (self.max_cmd_rate / _DEG).tolist(),
                "max_flown_deg": (self.max_flown / _DEG).tolist(),
                "max_flown_rate_degps": (self.max_flown_rate / _DEG).tolist(),
                "deflection_bound_deg": (np.asarray(m.delta_max) / _DEG).tolist(),
                "rate_bound_degps": (np.asarray(m.rate_max) / _DEG).tolist(),
                "limited_s": float(self.limited_s)}
