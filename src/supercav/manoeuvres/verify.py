"""Independent check of a dive: replay the optimal controls in the forward simulator.

The simulator (``supercav.manoeuvres.flight`` on ``supercav.dde``) integrates the delay system with
SciPy and the exact (non-smoothed) contact model; it shares only the vehicle equations with the
transcription. Three checks (issue "Minimum-time diving manoeuvre", Independent check):

- replay: the controls interpolated in time, from the initial state with the trim flight as the
  past; the simulated end state against the collocated one;
- local: from each collocation point's state (with the collocated trajectory as the past) to the
  next point; the largest defect shows the discretisation error without open-loop growth. The
  legs are integrated together as one stacked system (``flight.simulate_legs``);
- between the nodes: the transom immersion along the collocated trajectory on a fine grid, exact
  contact, against the simulated one (contact can happen between the nodes); one mapped call of
  the vehicle's compiled loads.

The solution's control polynomials are re-expressed as Chebyshev series per segment
(``flight.PolynomialControls``, checked against ``DiveResult.controls`` to round-off) so that they
are compiled into the simulator's right-hand side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..dde import History, InitialHistory
from ..vehicle import EXACT, level_flight_history
from ..vehicle.compiled import compiled_vehicle
from ..vehicle.states import VEHICLE_STATES as NV
from ..vehicle.states import State
from .flight import PolynomialControls, simulate, simulate_legs

__all__ = ["Verification", "verify_dive"]


@dataclass(frozen=True)
class Verification:
    """Mismatch between the collocated dive and its forward simulation (SI units, radians,
    except the ``*_deg`` fields)."""

    depth_error_m: float
    pitch_error_deg: float
    speed_error_rel: float
    final_state_collocated: tuple[float, ...]
    final_state_simulated: tuple[float, ...]
    local_defect_max: tuple[float, ...]  # per state, largest node-to-node re-simulation defect
    max_h0_simulated_m: float
    max_h0_collocated_fine_m: float
    growth_rate_per_s: float  # fitted exponential growth of the replay's pitch error
    success: bool
    message: str
    replay_t: tuple[float, ...] = ()  # s, the replay's output grid
    replay_error: tuple[tuple[float, ...], ...] = ()  # simulated minus collocated state there

    def as_dict(self) -> dict:
        return {
            "depth_error_m": self.depth_error_m,
            "pitch_error_deg": self.pitch_error_deg,
            "speed_error_rel": self.speed_error_rel,
            "final_state_collocated": list(self.final_state_collocated),
            "final_state_simulated": list(self.final_state_simulated),
            "local_defect_max": list(self.local_defect_max),
            "replay_error_max": [float(max(abs(r[k]) for r in self.replay_error))
                                 if self.replay_error else float("nan") for k in range(NV)],
            "max_h0_simulated_m": self.max_h0_simulated_m,
            "max_h0_collocated_fine_m": self.max_h0_collocated_fine_m,
            "growth_rate_per_s": self.growth_rate_per_s,
            "success": self.success,
            "message": self.message,
        }


def _growth_rate(t, err):
    """Slope of log(err) over the second half of the replay (1/s); nan if too small to fit."""
    t, err = np.asarray(t), np.asarray(err)
    keep = (t >= t[-1] / 2) & (err > 1e-9)
    if keep.sum() < 5:
        return float("nan")
    return float(np.polyfit(t[keep], np.log(err[keep]), 1)[0])


def _controls_of(result, t0: float, tf: float):
    """The dive's controls as a PolynomialControls (exact to round-off), or, if the Chebyshev
    re-expression does not reproduce them, the plain callable (slower, same values)."""
    sol = result.solution

    def plain(t):
        return tuple(result.controls(min(max(t, t0), tf))[0])

    breaks = np.asarray(sol.breaks, dtype=float)
    t_lg = np.asarray(sol.t_lg, dtype=float)
    if breaks.size < 2 or breaks[0] != t0 or breaks[-1] != tf:
        return plain
    degrees = [max(int(np.count_nonzero((t_lg > a) & (t_lg < b))), 1)
               for a, b in zip(breaks[:-1], breaks[1:], strict=True)]
    poly = PolynomialControls.from_function(lambda t: result.controls(t), breaks, degrees)
    probe = np.linspace(t0, tf, 97)
    ref = np.asarray(result.controls(probe), dtype=float)
    if np.max(np.abs(poly.values(probe) - ref)) > 1e-12 * (1.0 + np.max(np.abs(ref))):
        return plain
    return poly


def _reference_history(sol, level, t0: float, tf: float, piece: float):
    """The collocated trajectory as a ``dde.History`` (trim flight before t0, then pieces of at
    most ``piece`` seconds inside each segment, each the degree-7 interpolant of the state
    polynomial at 8 Chebyshev points), for fast vectorised reads; checked against
    ``sol.state`` on a probe grid (within 1e-12 of the state scale), else None."""
    breaks = np.asarray(sol.breaks, dtype=float)
    x_scale = 1.0 + np.max(np.abs(np.asarray(sol.x, dtype=float)[:, :NV]), axis=0)

    def dense(tt):
        return np.asarray(sol.state(tt), dtype=float)[:, :NV].T

    for _ in range(3):
        hist = History(InitialHistory(level, vectorized=True), t0, np.asarray(
            sol.initial_state, dtype=float)[:NV])
        for a, b in zip(breaks[:-1], breaks[1:], strict=True):
            hist.append_pieces(np.linspace(a, b, max(1, math.ceil((b - a) / piece)) + 1), dense)
        probe = np.linspace(t0, tf, 1009)
        if np.max(np.abs(hist(probe) - dense(probe).T) / x_scale) <= 1e-12:
            return hist
        piece /= 2.0
    return None


def verify_dive(result, samples: int | None = None, local: bool = True,
                fine_points: int = 201) -> Verification:
    """Replay ``result`` (a DiveResult) in the forward simulator; see the module docstring."""
    cfg = result.config
    sol = result.solution
    p, thrust = cfg.params, result.trim.thrust
    # a planned thrust history (manoeuvre library, [controls] thrust) replaces the trim thrust
    schedule = getattr(result, "thrust_schedule", None)
    schedule = schedule() if callable(schedule) else None
    if schedule is not None:
        thrust = schedule
    m = cfg.samples if samples is None else samples
    t0, tf = float(sol.t0), float(sol.tf)
    level = level_flight_history(cfg.speed, cfg.y0)
    given = getattr(result, "past_history", None)  # a manoeuvre's given start and its past
    if callable(given) and given() is not None:
        level = given()
    controls = _controls_of(result, t0, tf)

    x_col = np.asarray(sol.final_state, dtype=float)[:NV]
    x0 = np.asarray(sol.initial_state, dtype=float)[:NV]
    t_eval = np.linspace(t0, tf, fine_points)
    rep = simulate(controls, x0, (t0, tf), params=p, thrust=thrust,
                   history=InitialHistory(level, vectorized=True), samples=m, t_eval=t_eval)
    x_sim = rep.x[-1]
    col_fine = np.asarray(sol.state(t_eval))[:, :NV]
    growth = _growth_rate(t_eval, np.abs(rep.x[:, State.PITCH] - col_fine[:, State.PITCH]))

    def past_exact(s):
        """The collocated trajectory (the trim flight before t0) at an array of times, (k, 6)."""
        s = np.asarray(s, dtype=float).reshape(-1)
        out = np.asarray(sol.state(s), dtype=float).reshape(s.size, -1)[:, :NV].copy()
        before = s < t0
        if before.any():
            out[before] = np.asarray(level(s[before]), dtype=float).T
        return out

    local_max = np.zeros(6)
    if local:
        tn = np.asarray(sol.t, dtype=float)
        xn = np.asarray(sol.x, dtype=float)[:, :NV]
        keep = np.flatnonzero(np.diff(tn) > 1e-9)
        if keep.size:
            ref = _reference_history(sol, level, t0, tf, piece=0.9 * float(
                compiled_vehicle(p, m, EXACT).ages(float(np.max(xn[:, State.V])))[1]))
            legs = simulate_legs(controls, xn[keep], np.column_stack([tn[keep], tn[keep + 1]]),
                                 past_exact if ref is None else ref, params=p, thrust=thrust,
                                 samples=m)
            local_max = np.max(np.abs(legs.x - xn[keep + 1]), axis=0)

    cv = compiled_vehicle(p, m, EXACT)
    ages = cv.ages(col_fine[:, State.V])  # (k, m)
    past = past_exact((t_eval[:, None] - ages).ravel()).reshape(t_eval.size, m, NV)
    past[:, 0] = col_fine  # age 0: the state itself
    u_fine = (controls.values(t_eval) if isinstance(controls, PolynomialControls)
              else np.array([controls(t) for t in t_eval]))
    thrust_fine = (np.array([schedule(float(tk)) for tk in t_eval]) if schedule is not None
                   else thrust)
    h0_fine = cv.evaluate_loads(col_fine, u_fine, past, ages, thrust_fine)["h0"]

    ok = bool(rep.success)
    return Verification(
        depth_error_m=float(abs(x_sim[State.Y] - x_col[State.Y])),
        pitch_error_deg=float(abs(x_sim[State.PITCH] - x_col[State.PITCH]) * 180.0 / math.pi),
        speed_error_rel=float(abs(x_sim[State.V] - x_col[State.V]) / abs(x_col[State.V])),
        final_state_collocated=tuple(float(v) for v in x_col),
        final_state_simulated=tuple(float(v) for v in x_sim),
        local_defect_max=tuple(float(v) for v in local_max),
        max_h0_simulated_m=float(np.max(rep.h0)),
        max_h0_collocated_fine_m=float(np.max(h0_fine)),
        growth_rate_per_s=growth,
        success=ok,
        message=rep.message,
        replay_t=tuple(float(v) for v in t_eval),
        replay_error=tuple(tuple(float(v) for v in row) for row in rep.x - col_fine),
    )
