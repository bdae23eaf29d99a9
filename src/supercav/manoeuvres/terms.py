"""Small pieces shared by the manoeuvre problem (``library``) and its result (``result``): the
piecewise-linear floor / ceiling, the value of a 'trim' end condition, the past of a given
start, and the no-contact integral's scale."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..vehicle.states import State
from .spec import THRUST, ManoeuvreSpec

__all__ = ["CONTACT_SCALE", "CONTACT_BUDGET", "start_past"]

# no-contact limit h0 <= h0_max: a 9th state z' = (max(0, h0_raw - h0_max) / CONTACT_SCALE)^2,
# z(0) = 0, z <= CONTACT_BUDGET at every phase end (the delayed cavity is seen only inside the
# dynamics, the core's path constraints get no past): an RMS excess of at most
# CONTACT_SCALE sqrt(CONTACT_BUDGET / t_f) ~ 1 um over a 1.5 s dive
CONTACT_SCALE = 1.0e-3
CONTACT_BUDGET = 1.0e-6


def _pwl(points, smooth: float):
    """f(x) through ``points`` (constant beyond them) as a CasADi-friendly function: a sum of
    hinges, each max(0, .) smoothed over ``smooth`` metres (0: exact, for numbers)."""
    xs = [p[0] for p in points]
    ys = [p[1] for p in points]
    slopes = [(ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j]) for j in range(len(xs) - 1)]
    jumps = [slopes[0]] + [slopes[j] - slopes[j - 1] for j in range(1, len(slopes))] + \
        [-slopes[-1]]

    def f(x):
        out = ys[0]
        for xj, s in zip(xs, jumps, strict=True):
            z = x - xj
            hinge = 0.5 * (z + ca.sqrt(z * z + smooth * smooth)) if smooth else np.maximum(z, 0.0)
            out = out + s * hinge
        return out

    return f


def _trim_value(c, idx: int, tr, tr_end) -> float:
    """The value of a 'trim' / 'end_trim' end condition of state idx (deflection or thrust)."""
    t = tr if c.trim else tr_end
    return float({State.DELTA_N: t.delta_N, State.DELTA_F: t.delta_F, THRUST: t.thrust}[idx])


_PAST_SMOOTH = 1.0e-6  # s, smoothing of the kinks of a sampled past inside the NLP


def start_past(spec: ManoeuvreSpec):
    """s -> the vehicle state [x, y, V, Theta, theta, omega] at s <= 0 of a given start's past
    (float, numpy array or CasADi s; an array gives a (6, len) array), or None for the level
    trim start (the dive's trim flight). A steady past is the straight track through the start
    point at the start speed, path angle and pitch; sampled values are linear between the
    samples (exact for numbers, each kink smoothed over _PAST_SMOOTH s for CasADi)."""
    st = spec.start
    if st is None:
        return None
    y0, v0 = spec.base.y0, spec.base.speed
    if st.past is None:
        c, sn = math.cos(st.path_angle), math.sin(st.path_angle)

        def steady(s):
            return [v0 * c * s, y0 + v0 * sn * s, v0 + 0.0 * s, st.path_angle + 0.0 * s,
                    st.pitch + 0.0 * s, 0.0 * s]

        def steady_any(s):
            out = steady(s)
            return np.array(out) if isinstance(s, np.ndarray) else out

        return steady_any
    t = np.asarray(st.past[0])
    cols = [np.asarray(st.past[1]), y0 - np.asarray(st.past[2])] + \
        [np.asarray(c) for c in st.past[3:]]
    sym = [_pwl(list(zip(t, c, strict=True)), _PAST_SMOOTH) for c in cols]

    def sampled(s):
        if isinstance(s, (ca.SX, ca.MX)):
            return [f(s) for f in sym]
        out = [np.interp(s, t, c) for c in cols]
        return np.array(out) if isinstance(s, np.ndarray) else [float(v) for v in out]

    return sampled
