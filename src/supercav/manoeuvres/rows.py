"""The rows every manoeuvre problem shares, written once: the vehicle's state bounds, the NLP
state scale, the angle-of-attack path row, and the between-node check of the same bounds.

Used by the one problem builder (``builder.build_problem``: the dive preset and every spec)
and the check of a result (``result.ManoeuvreResult.constraint_violations``); the guidance
horizon should use them too (its ``RecedingHorizon.__init__`` still spells them out: its scale
row is ``state_scale(speed, depth, bounds)``). States by name (``vehicle.states``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..vehicle.states import BoxControl, Control, State

__all__ = ["vehicle_bounds", "state_scale", "alpha_row", "box_violations",
           "POSITION_SCALE_FACTOR", "ANGLE_SCALE_RAD", "OMEGA_SCALE_RADPS"]

# NLP scale of the rigid-body states (our choice, issue 7): x ~ 3 s of flight, y ~ the depth
# change, V ~ the start speed, the angles ~ 0.05 rad (3 deg), omega ~ 0.5 rad/s
POSITION_SCALE_FACTOR = 3.0
ANGLE_SCALE_RAD = 0.05
OMEGA_SCALE_RADPS = 0.5


def vehicle_bounds(b, y_lo, y_hi, deflections: tuple[Any, Any] | None = None):
    """(lo, hi) of the state bounds [x, y, V, Theta, theta, omega] (+ [delta_N, delta_F] when
    ``deflections = (delta_N_max, delta_F_max)`` is given: the rate formulation): x free, y in
    [y_lo, y_hi], the speed, pitch / path-angle and pitch-rate bounds of ``b`` (DiveBounds)."""
    lo = [None, y_lo, b.speed_min, -b.pitch_max, -b.pitch_max, -b.omega_max]
    hi = [None, y_hi, b.speed_max, b.pitch_max, b.pitch_max, b.omega_max]
    if deflections is not None:
        lo += [-deflections[0], -deflections[1]]
        hi += [deflections[0], deflections[1]]
    return lo, hi


def state_scale(speed: float, depth_scale: float, b=None) -> list[float]:
    """The NLP's state scale [x, y, V, Theta, theta, omega] (+ the deflection bounds of ``b``
    for the rate formulation); ``depth_scale`` the depth change (at least 1 m)."""
    out = [max(speed * POSITION_SCALE_FACTOR, 1.0), max(depth_scale, 1.0), speed,
           ANGLE_SCALE_RAD, ANGLE_SCALE_RAD, OMEGA_SCALE_RADPS]
    if b is not None:
        out += [b.delta_N_max, b.delta_F_max]
    return out


def alpha_row(x):
    """The angle-of-attack path row theta - Theta (bounded by +-alpha_max)."""
    return x[State.PITCH] - x[State.GAMMA]


def box_violations(x, u, b, rate: bool, rates: tuple[Any, ...] | None = None
                   ) -> dict[str, float]:
    """Largest violation of each bound on a grid, relative to the bound (0: none): the speed
    (min / max), path angle, pitch, pitch rate, angle of attack, the deflections (states in the
    rate formulation, controls ``u`` in the box formulation) and the controls' rates (rate
    formulation: the RATE_N / RATE_F controls against ``b.rate_*_max``, plus ``rates`` = extra
    (name, values, limit) triples). ``x`` states (k, n) on the grid, ``u`` controls on the
    one-sided grid."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    out: dict[str, float] = {}

    def put(name, excess, lim):
        out[name] = max(out.get(name, 0.0), max(float(np.max(excess)), 0.0) / abs(lim))

    put("speed_min", b.speed_min - x[:, State.V], b.speed_min)
    put("speed_max", x[:, State.V] - b.speed_max, b.speed_max)
    put("path_angle", np.abs(x[:, State.GAMMA]) - b.pitch_max, b.pitch_max)
    put("pitch", np.abs(x[:, State.PITCH]) - b.pitch_max, b.pitch_max)
    put("omega", np.abs(x[:, State.OMEGA]) - b.omega_max, b.omega_max)
    put("alpha", np.abs(x[:, State.PITCH] - x[:, State.GAMMA]) - b.alpha_max, b.alpha_max)
    dn, df = ((x[:, State.DELTA_N], x[:, State.DELTA_F]) if rate
              else (u[:, BoxControl.DELTA_N], u[:, BoxControl.DELTA_F]))
    put("delta_N", np.abs(dn) - b.delta_N_max, b.delta_N_max)
    put("delta_F", np.abs(df) - b.delta_F_max, b.delta_F_max)
    if rate:
        put("rate_N", np.abs(u[:, Control.RATE_N]) - b.rate_N_max, b.rate_N_max)
        put("rate_F", np.abs(u[:, Control.RATE_F]) - b.rate_F_max, b.rate_F_max)
    for name, v, lim in rates or ():
        put(name, np.abs(np.asarray(v)) - lim, lim)
    return out
