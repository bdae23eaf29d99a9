"""The plant: force pulses, the command the loop sends and what the fins fly."""

from __future__ import annotations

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

