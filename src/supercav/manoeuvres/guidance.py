"""Closed-loop receding-horizon guidance of the dive (delay-aware, docs/guidance.md).

At every control period the loop measures the plant's state (with seeded noise if configured),
takes the plant's actual past from the simulator's history buffer, re-solves the REMAINING
manoeuvre from there and applies the new plan's deflections until the next period:

- **Choice: shrinking-horizon minimum time** to the same end conditions as the nominal dive
  (depth y0 - depth, level: Theta = theta = omega = 0, deflections back at the planner's trim),
  J = t_f of the remaining horizon. It needs no reference trajectory (a tracking formulation
  would have to decide what to track once the plant is off the plan) and it is the nominal
  problem itself, restarted from now.
- **Built once.** :class:`RecedingHorizon` is one :class:`~supercav.tdgpm.Solver` on one
  parametric problem: local time t = 0 is "now"; the initial state (8 values: the 6 vehicle
  states and the 2 commanded deflections) and the past over the cavity window [-H, 0],
  H = 2L/V_min, are runtime parameters. The past is a Chebyshev series of degree
  ``history_degree`` per state in tau = 2 s / H + 1 (s clamped to [-H, 0]) whose coefficients
  are parameters, fitted to the plant's history buffer at Chebyshev points. x is taken relative to
  the current x (the dynamics are invariant to it). The dynamics are the dive's
  (``dive._dive_functions``, smoothed contact of the last stage's width).
- **Warm start: shift.** Each re-solve starts from the previous step's primal-dual point with
  the primal replaced by the previous plan shifted by one period (its trajectory from "now" to its
  end, re-sampled on the new horizon's nodes).
- **Applied controls.** The commanded deflections follow the new plan's deflection polynomials
  (states of the rate formulation, so the command is continuous) until the next period. When the
  plan's remaining time is at most ``final_hold`` x period, the loop applies it to its end and
  stops: the end of that plan is the end of the manoeuvre.
- **Model correction.** The planner's dynamics carry z' += b_z + a_z (alpha + delta_F) for
  z = V, Theta, omega (the fins' incidence: the measured plant-model difference of a cavitation
  number or fin error is affine in it), with b, a estimated every period by recursive least
  squares from the applied plan's prediction error (:class:`_ModelCorrection`); with
  measurement noise the planner gets each coefficient shrunk by its confidence
  (``correction_shrink``: a minimum-time planner exploits a noisy point estimate).
- **A failed solve** (IPOPT not converged, or an exception) does not stop the loop: it is
  retried as a continuation in the parameters from the previous plan's prediction of now to
  the measured state (``retry = "continuation"``; a failed pre-launch plan likewise from the
  nominal start); if that fails too the step is counted as failed, the previous plan keeps
  being applied (shifted; after its end, the trim deflections are held) and the next step
  re-solves from the last converged solution (a staged retry with a lagged correction, a retry
  with the model correction off, from a cold start, or none are options: ``retry``).

The plant is ``flight.simulate`` with the EXACT contact model and a vehicle whose parameters
differ from the planner's (:class:`GuidanceConfig`: mass, inertia, cavitation number, cavitator
drag coefficient, fin lift (fin chord) as relative errors), initial offsets, vertical force
pulses through the mass centre (``simulate(..., external_force=...)``), seeded measurement noise
and an actuator delay. The nominal plan replayed open loop in the same plant is the comparison.
"""

from __future__ import annotations

import dataclasses
import math
import time
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.polynomial import chebyshev as _cheb

from ..dde import InitialHistory
from ..tdgpm import Mesh, OptimalControlProblem, Solver
from ..vehicle import level_flight_history
from .dive import DiveConfig, DivePlanner, DiveResult, _dive_functions
from .flight import PolynomialControls, simulate

__all__ = [
    "ForcePulse",
    "GuidanceConfig",
    "guidance_config_from_dict",
    "load_guidance_config",
    "parse_assignments",
    "RecedingHorizon",
    "StepRecord",
    "GuidanceResult",
    "plant_params",
    "run_guidance",
    "MISMATCH_KEYS",
    "OFFSET_KEYS",
]

_DEG = math.pi / 180.0
#: relative vehicle parameter errors of the plant: key -> VehicleParams field
MISMATCH_KEYS = {"mass": "m", "inertia": "I_z", "sigma": "sigma", "cavitator_drag": "C_x0",
                 "fin_lift": "fin_chord"}
#: s, decay time of the relaxation of the angle-of-attack bound near "now" (our choice: two
#: control periods)
ALPHA_RELAX_S = 0.1
#: initial state offsets: key -> (GuidanceConfig field, unit)
OFFSET_KEYS = {"depth": ("offset_depth_m", "m"), "pitch": ("offset_pitch_deg", "deg"),
               "speed": ("offset_speed_mps", "m/s")}


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------
def _finite(v: Any, name: str, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{name}: must be a finite number, got {v!r}")
    v = float(v)
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ValueError(f"{name}: must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and v > hi:
        raise ValueError(f"{name}: must be <= {hi}, got {v}")
    return v


@dataclass(frozen=True)
class ForcePulse:
    """A force (F_x, F_y) [N] in the earth frame (x forward, y up) through the mass centre on
    start_s <= t < start_s + duration_s [s]."""

    start_s: float
    duration_s: float
    force_y_N: float = 0.0
    force_x_N: float = 0.0

    def __post_init__(self):
        _finite(self.start_s, "disturbance.start_s", 0.0)
        _finite(self.duration_s, "disturbance.duration_s", 0.0, lo_open=True)
        _finite(self.force_y_N, "disturbance.force_y_N")
        _finite(self.force_x_N, "disturbance.force_x_N")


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


@dataclass(frozen=True)
class GuidanceConfig:
    """The loop, the plant's mismatch and disturbances, and the tolerances of "reached".

    Mismatch values are relative errors of the plant against the planner (0.05 = +5 %): ``mass``
    (m), ``inertia`` (I_z), ``sigma`` (cavitation number), ``cavitator_drag`` (C_x0) and
    ``fin_lift`` (applied to the fin chord, which scales the fin's wetted area, hence its lift
    and its friction drag, by the same factor: the model has no separate lift slope).
    """

    period: float = 0.05  # s, control period
    # the horizon mesh: segment edges as fractions of the remaining horizon (graded: short
    # segments near "now", where the applied period lies) and LG nodes per segment
    nodes: int | tuple[int, ...] = (4, 4, 5, 6)
    breaks: tuple[float, ...] = (0.0, 0.05, 0.15, 0.4, 1.0)
    bound_points: int = 0  # state bounds also imposed at this many points inside each segment
    history_degree: int = 6  # Chebyshev degree of the parametric past over [-2L/V_min, 0]
    final_hold: float = 1.5  # the last plan is applied to its end when <= this x period remains
    mass: float = 0.0
    inertia: float = 0.0
    sigma: float = 0.0
    cavitator_drag: float = 0.0
    fin_lift: float = 0.0
    offset_depth_m: float = 0.0  # m, plant starts this much deeper
    offset_pitch_deg: float = 0.0  # deg, plant starts pitched up by this
    offset_speed_mps: float = 0.0  # m/s, plant starts this much faster
    disturbances: tuple[ForcePulse, ...] = ()
    noise_depth_m: float = 0.0  # std of the measured depth (y) [m]
    noise_speed_mps: float = 0.0  # std of the measured speed [m/s]
    noise_angle_deg: float = 0.0  # std of the measured path angle and pitch [deg]
    noise_rate_degps: float = 0.0  # std of the measured pitch rate [deg/s]
    seed: int = 1
    actuator_delay_s: float = 0.0  # s, the fins follow the command this much later
    cavity: str = "delayed"  # the planner in the loop: "delayed" or "quasi-steady"
    plant_samples: int = 16  # cavity samples of the plant simulator
    depth_tol_m: float = 0.1
    pitch_tol_deg: float = 0.2
    deflection_tol_deg: float = 0.05
    time_tol: float = 0.03  # relative to the nominal optimum
    max_time_factor: float = 1.5  # the loop gives up after this x the nominal time
    ipopt_tol: float = 1e-4  # measured: median 5 IPOPT iterations per step against 8 at 1e-6
    # model correction estimated from the loop's own prediction errors (docs/guidance.md):
    # "affine" (V', Theta', omega' += b + a alpha), "bias" (+= b) or "none"
    correction: str = "affine"
    correction_forgetting: float = 0.9  # per control period, of the recursive least squares
    # s, the correction acts on the horizon with weight exp(-t / this) (None: constant)
    bias_time_s: float | None = None
    # state estimate in front of the planner (docs/guidance.md "State filter"): "kalman" (one
    # scalar Kalman filter per measured state on the applied plan's prediction; with no
    # measurement noise configured its gain is 1, i.e. the measurement itself) or "none"
    estimator: str = "none"
    # std of the applied plan's one-period prediction error of the plant (the filter's process
    # noise): depth [m], speed [m/s], path angle and pitch [deg], pitch rate [deg/s]
    process_depth_m: float = 3e-4
    process_speed_mps: float = 1e-3
    process_path_angle_deg: float = 5e-3
    process_pitch_deg: float = 0.05
    process_rate_degps: float = 1.0
    # the model correction's samples whose residual exceeds this many running standard
    # deviations are taken as a transient disturbance, not model error, and skipped -- unless
    # ``outlier_run`` of them come in a row (then the change persists: it is learned) (None: off)
    outlier_sigma: float | None = 4.0
    outlier_run: int = 6
    # compiled kernels of the horizon's NLP (C, cached on disk, docs/tdgpm.md; the first run on
    # a machine compiles them, ~8 s; without a C compiler the SX Functions stay). None: the
    # environment variable SUPERCAV_JIT decides
    jit: bool | None = True
    # s, IPOPT CPU cap of one in-flight solve attempt (None: none; a cap of 0.25 s made the
    # acceptance case fail 44 of 65 steps on the shared machine: failures cascade)
    max_solve_cpu_s: float | None = None
    # s, CPU budget of a whole in-flight step, attempt and retry together (None: none): the first
    # attempt gets min(this, max_solve_cpu_s), the retry what is left (in whole 10 ms, so that a
    # bounded number of IPOPT instances is made) and none when under 20 ms is left
    max_step_cpu_s: float | None = None
    # IPOPT iteration cap of an in-flight attempt (unbounded cold retries ran up to 40 s)
    max_iter: int = 60
    # an in-flight attempt also stops at IPOPT's "acceptable" level: acceptable_tol on the
    # scaled optimality error, reached acceptable_iter times in a row, with the constraint
    # violation at most ipopt_tol (None: off)
    acceptable_tol: float | None = None
    acceptable_iter: int = 1
    # a failed in-flight attempt: "continuation" (default) re-solves as a continuation in all
    # the parameters from the previous plan's own prediction of now (where the shifted plan is
    # nearly optimal) to the measured state, in retry_continuation steps; "staged" re-solves
    # from that prediction with the correction that plan was made with, then at the measured
    # state with that lagged correction, with half and with all of the new correction, and
    # flies the last of the measured-state stages that converged (measured, not the default:
    # docs/guidance.md "When a solve fails"); "none" holds the previous
    # plan; "uncorrected" retries once warm from the shift with the model correction off, "cold"
    # from a cold start (measured, docs/guidance.md: flying an uncorrected plan in the
    # mismatched plant spoils the state). When the retry fails too, the previous plan is held
    retry: str = "continuation"
    # J = t_f + rate_weight x integral of the squared normalised deflection rates (0: none)
    rate_weight: float = 0.0
    # the planner uses the model correction shrunk by its confidence (b * s^2 / (s^2 + var),
    # s the prior scale, var the estimate's variance from the measurement noise; a no-op
    # without measurement noise; docs/guidance.md "Planning on a confident correction")
    correction_shrink: bool = True
    # steps of the in-flight continuation retry (retry = "continuation")
    retry_continuation: int = 2
    # the shrink's variance divided by the effective number of samples, min(samples,
    # 1 / (1 - correction_forgetting)): the measurement noise of consecutive one-period
    # prediction errors telescopes (measured, not the default: docs/guidance.md "Planning on a
    # confident correction")
    shrink_telescoped: bool = False

    def __post_init__(self):
        _finite(self.period, "period", 0.005, 1.0)
        br = tuple(self.breaks)
        if len(br) < 2 or any(isinstance(v, bool) or not isinstance(v, (int, float))
                              for v in br) or br[0] != 0.0 or br[-1] != 1.0 or \
                any(b <= a for a, b in zip(br[:-1], br[1:], strict=False)):
            raise ValueError(f"breaks: must increase strictly from 0 to 1, got {list(br)}")
        object.__setattr__(self, "breaks", tuple(float(v) for v in br))
        nd = (self.nodes,) * (len(br) - 1) if isinstance(self.nodes, int) else tuple(self.nodes)
        if len(nd) != len(br) - 1 or any(isinstance(n, bool) or not isinstance(n, int)
                                         or not 2 <= n <= 40 for n in nd):
            raise ValueError(f"nodes: must be an integer in [2, 40] or one per segment "
                             f"({len(br) - 1}), got {self.nodes!r}")
        if not isinstance(self.nodes, int):
            object.__setattr__(self, "nodes", nd)
        if isinstance(self.bound_points, bool) or not isinstance(self.bound_points, int) or \
                not 0 <= self.bound_points <= 10:
            raise ValueError(f"bound_points: must be an integer in [0, 10], "
                             f"got {self.bound_points!r}")
        if isinstance(self.history_degree, bool) or not isinstance(self.history_degree, int) \
                or not 1 <= self.history_degree <= 12:
            raise ValueError(f"history_degree: must be an integer in [1, 12], "
                             f"got {self.history_degree!r}")
        _finite(self.final_hold, "final_hold", 1.0, 10.0)
        for k in MISMATCH_KEYS:
            _finite(getattr(self, k), k, -0.5, 0.5)
        _finite(self.offset_depth_m, "offset_depth_m", -5.0, 5.0)
        _finite(self.offset_pitch_deg, "offset_pitch_deg", -5.0, 5.0)
        _finite(self.offset_speed_mps, "offset_speed_mps", -10.0, 10.0)
        pulses = tuple(self.disturbances)
        if any(not isinstance(p, ForcePulse) for p in pulses):
            raise ValueError("disturbances: must be ForcePulse entries")
        object.__setattr__(self, "disturbances", pulses)
        for k in ("noise_depth_m", "noise_speed_mps", "noise_angle_deg", "noise_rate_degps"):
            _finite(getattr(self, k), k, 0.0)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")
        _finite(self.actuator_delay_s, "actuator_delay_s", 0.0, 0.5)
        if self.cavity not in ("delayed", "quasi-steady"):
            raise ValueError(f"cavity: must be 'delayed' or 'quasi-steady', got {self.cavity!r}")
        if isinstance(self.plant_samples, bool) or not isinstance(self.plant_samples, int) \
                or not 3 <= self.plant_samples <= 200:
            raise ValueError(f"plant_samples: must be an integer in [3, 200], "
                             f"got {self.plant_samples!r}")
        for k in ("depth_tol_m", "pitch_tol_deg", "deflection_tol_deg", "time_tol"):
            _finite(getattr(self, k), k, 0.0, lo_open=True)
        _finite(self.max_time_factor, "max_time_factor", 1.0, 10.0, lo_open=True)
        _finite(self.ipopt_tol, "ipopt_tol", 0.0, 1e-2, lo_open=True)
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or \
                not 1 <= self.max_iter <= 10000:
            raise ValueError(f"max_iter: must be an integer in [1, 10000], got {self.max_iter!r}")
        if self.correction not in ("affine", "bias", "none"):
            raise ValueError(f"correction: must be 'affine', 'bias' or 'none', "
                             f"got {self.correction!r}")
        _finite(self.correction_forgetting, "correction_forgetting", 0.5, 1.0)
        if self.bias_time_s is not None:
            _finite(self.bias_time_s, "bias_time_s", 0.0, 100.0, lo_open=True)
        if self.jit is not None and not isinstance(self.jit, bool):
            raise ValueError(f"jit: must be true, false or None, got {self.jit!r}")
        if self.estimator not in ("kalman", "none"):
            raise ValueError(f"estimator: must be 'kalman' or 'none', got {self.estimator!r}")
        for k in ("process_depth_m", "process_speed_mps", "process_path_angle_deg",
                  "process_pitch_deg", "process_rate_degps"):
            _finite(getattr(self, k), k, 0.0, lo_open=True)
        if self.outlier_sigma is not None:
            _finite(self.outlier_sigma, "outlier_sigma", 1.0, 100.0)
        if isinstance(self.outlier_run, bool) or not isinstance(self.outlier_run, int) or \
                not 1 <= self.outlier_run <= 100:
            raise ValueError(f"outlier_run: must be an integer in [1, 100], "
                             f"got {self.outlier_run!r}")
        if self.max_solve_cpu_s is not None:
            _finite(self.max_solve_cpu_s, "max_solve_cpu_s", 0.0, 60.0, lo_open=True)
        if self.max_step_cpu_s is not None:
            _finite(self.max_step_cpu_s, "max_step_cpu_s", 0.0, 60.0, lo_open=True)
        if self.acceptable_tol is not None:
            _finite(self.acceptable_tol, "acceptable_tol", 0.0, 1.0, lo_open=True)
        if isinstance(self.acceptable_iter, bool) or not isinstance(self.acceptable_iter, int) \
                or not 1 <= self.acceptable_iter <= 100:
            raise ValueError(f"acceptable_iter: must be an integer in [1, 100], "
                             f"got {self.acceptable_iter!r}")
        _finite(self.rate_weight, "rate_weight", 0.0, 1.0)
        if not isinstance(self.shrink_telescoped, bool):
            raise ValueError(f"shrink_telescoped: must be true or false, "
                             f"got {self.shrink_telescoped!r}")
        if not isinstance(self.correction_shrink, bool):
            raise ValueError(f"correction_shrink: must be true or false, "
                             f"got {self.correction_shrink!r}")
        if self.retry not in ("uncorrected", "cold", "none", "continuation", "staged"):
            raise ValueError(f"retry: must be 'uncorrected', 'cold', 'continuation', 'staged' "
                             f"or 'none', got {self.retry!r}")
        if isinstance(self.retry_continuation, bool) or \
                not isinstance(self.retry_continuation, int) or \
                not 1 <= self.retry_continuation <= 20:
            raise ValueError(f"retry_continuation: must be an integer in [1, 20], "
                             f"got {self.retry_continuation!r}")


def parse_assignments(text: str, keys, name: str, relative: bool) -> dict:
    """``"mass=+5%,sigma=0.1"`` -> {"mass": 0.05, "sigma": 0.1}; ValueError naming the key.
    ``relative``: a trailing ``%`` divides by 100 (only then allowed)."""
    out: dict[str, float] = {}
    for item in filter(None, (s.strip() for s in str(text).split(","))):
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or key not in keys:
            raise ValueError(f"{name}: unknown key {key!r} (allowed: {', '.join(keys)})")
        pct = relative and value.endswith("%")
        try:
            v = float(value[:-1] if pct else value)
        except ValueError:
            raise ValueError(f"{name}.{key}: not a number: {value!r}") from None
        if not math.isfinite(v):
            raise ValueError(f"{name}.{key}: must be finite, got {value!r}")
        out[key] = v / 100.0 if pct else v
    return out


def guidance_config_from_dict(data: dict, base: GuidanceConfig | None = None) -> GuidanceConfig:
    """A GuidanceConfig from a plain dict (e.g. parsed TOML): field names as keys, plus tables
    ``[mismatch]`` (mass, inertia, sigma, cavitator_drag, fin_lift: relative, "+5%" or 0.05),
    ``[offset]`` (depth m, pitch deg, speed m/s) and ``[[disturbance]]`` (start_s, duration_s,
    force_y_N, force_x_N). Unknown keys raise ValueError naming them."""
    base = GuidanceConfig() if base is None else base
    data = dict(data)
    kw: dict[str, Any] = {}
    names = {f.name for f in fields(GuidanceConfig)} - {"disturbances"}
    mism = data.pop("mismatch", {})
    if not isinstance(mism, dict):
        raise ValueError("mismatch: must be a table")
    for k, v in mism.items():
        if k not in MISMATCH_KEYS:
            raise ValueError(f"mismatch: unknown key {k!r} (allowed: {', '.join(MISMATCH_KEYS)})")
        if isinstance(v, str):
            v = parse_assignments(f"{k}={v}", MISMATCH_KEYS, "mismatch", True)[k]
        kw[k] = v
    off = data.pop("offset", {})
    if not isinstance(off, dict):
        raise ValueError("offset: must be a table")
    for k, v in off.items():
        if k not in OFFSET_KEYS:
            raise ValueError(f"offset: unknown key {k!r} (allowed: {', '.join(OFFSET_KEYS)})")
        kw[OFFSET_KEYS[k][0]] = v
    dist = data.pop("disturbance", None)
    if dist is not None:
        if isinstance(dist, dict):
            dist = [dist]
        pulses = []
        allowed = {f.name for f in fields(ForcePulse)}
        for d in dist:
            if not isinstance(d, dict):
                raise ValueError("disturbance: must be a table or an array of tables")
            bad = set(d) - allowed
            if bad:
                raise ValueError(f"disturbance: unknown key {sorted(bad)[0]!r} "
                                 f"(allowed: {', '.join(sorted(allowed))})")
            missing = {"start_s", "duration_s"} - set(d)
            if missing:
                raise ValueError(f"disturbance.{sorted(missing)[0]}: required")
            pulses.append(ForcePulse(**d))
        kw["disturbances"] = tuple(pulses)
    for k, v in data.items():
        if k not in names:
            raise ValueError(f"{k}: unknown guidance setting (allowed: {', '.join(sorted(names))}"
                             ", mismatch, offset, disturbance)")
        kw[k] = v
    return replace(base, **kw)


def load_guidance_config(path, base: GuidanceConfig | None = None) -> GuidanceConfig:
    """Read a TOML guidance configuration (see :func:`guidance_config_from_dict`)."""
    try:
        with open(Path(path), "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ValueError(f"config: cannot read {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config: {path} is not valid TOML: {exc}") from None
    return guidance_config_from_dict(data, base)


def plant_params(dive: DiveConfig, gcfg: GuidanceConfig):
    """The plant's VehicleParams: the planner's with the relative errors of ``gcfg``."""
    p = dive.params
    kw = {fname: getattr(p, fname) * (1.0 + getattr(gcfg, key))
          for key, fname in MISMATCH_KEYS.items() if getattr(gcfg, key) != 0.0}
    return replace(p, **kw) if kw else p


# --------------------------------------------------------------------------------------------
# The receding-horizon problem (built once)
# --------------------------------------------------------------------------------------------
def _clenshaw(tau, coefs):
    b1 = b2 = 0.0 * tau
    for c in coefs[:0:-1]:
        b1, b2 = 2.0 * tau * b1 - b2 + c, b1
    return tau * b1 - b2 + coefs[0]


# the plan before launch, when it fails, is solved again with these IPOPT options, in turn
# (after the continuation of _prelaunch_retry)
PRELAUNCH_RETRIES = ({"ipopt.mumps_pivot_order": 0}, {"ipopt.mu_strategy": "adaptive"})


def _prelaunch_retry(horizon, p: dict, guess, sol, st: str, its: int):
    """The plan before launch when its solve failed (it has no time limit; without it no
    in-flight step has a warm start and the loop flies trim to the end): a continuation from
    the horizon's nominal start (the planner's own state and level past, ``horizon.defaults``,
    with this step's model correction): solved there, then warm at 1/2 and all of the way to the
    measured state and past; then ``PRELAUNCH_RETRIES`` from ``guess``. Returns (sol, ok,
    status, iterations)."""
    horizon.set_limits(None, 1000)
    base = {**horizon.defaults, **{k: v for k, v in p.items() if _correction_key(k)}}
    cur, notes, its_c = horizon.continuation(base, p, guess, 2)
    its += its_c
    st = f"{st}; continuation from the nominal start: {notes}"
    if cur.success:
        return cur, True, st, its
    for extra in PRELAUNCH_RETRIES:
        horizon.set_limits(None, 1000, extra)
        sol = horizon.solve(p, guess)
        st = f"{st}; retry {extra}: {sol.status}"
        its += int(sol.iterations)
        if sol.success:
            return sol, True, st, its
    return sol, False, st, its


class RecedingHorizon:
    """The remaining dive from "now" (local t = 0) as one Solver, re-solved every period.

    Parameters: ``x0_0..x0_7`` (the state now, x relative: x0_0 = 0), ``c{i}_{j}`` (Chebyshev
    coefficient j of state i of the past over [-H, 0]), and the dive's ``thrust``,
    ``delta_N_trim``, ``delta_F_trim``, ``contact_width``, deflection and rate bounds and
    ``y_target``. ``solve(state, past, guess)`` re-solves with no symbolic work.
    """

    def __init__(self, config: DiveConfig, trim_result, nominal: DiveResult, nodes=12,
                 history_degree: int = 6, cavity: str | None = None, tol: float = 1e-6,
                 breaks=(0.0, 1.0), bound_points: int = 0, max_cpu_s: float | None = None,
                 bias_time: float | None = None, max_iter: int = 60,
                 rate_weight: float = 0.0, jit: bool | None = None):
        if config.formulation != "rate":
            raise ValueError("formulation: guidance needs the rate formulation (continuous "
                             "deflections)")
        cfg = replace(config, cavity=cavity) if cavity else config
        self.config = cfg
        self.trim = trim_result
        b = cfg.bounds
        self.H = 2.0 * cfg.params.L / b.speed_min
        self.degree = int(history_degree)
        deg = self.degree
        dive_dynamics, _ = _dive_functions(cfg)

        def dynamics(t, x, u, past, p):
            # the dive's dynamics plus the estimated model correction (offset-free receding
            # horizon, docs/guidance.md): z' += b_z + a_z alpha for z = V, Theta, omega,
            # alpha = theta - Theta; the coefficients are estimated by the loop from its own
            # prediction errors (_ModelCorrection)
            f = list(dive_dynamics(t, x, u, past, p))
            w = 1.0 if bias_time is None else ca.exp(-t / bias_time)
            alpha = x[4] - x[3] + x[7]  # the fins' geometric incidence alpha + delta_F
            f[2] = f[2] + w * (p["bias_V"] + p["slope_V"] * alpha)
            f[3] = f[3] + w * (p["bias_Theta"] + p["slope_Theta"] * alpha)
            f[5] = f[5] + w * (p["bias_omega"] + p["slope_omega"] * alpha)
            return f
        H = self.H
        y0, depth = cfg.y0, cfg.depth
        n = 8
        sol = nominal.solution
        x_start = np.asarray(sol.state(0.0), dtype=float).reshape(-1)
        x_start[0] = 0.0
        coefs = self._level_past(x_start)
        defaults: dict[str, float] = {f"x0_{i}": float(x_start[i]) for i in range(n)}
        defaults.update({f"c{i}_{j}": float(coefs[i, j]) for i in range(6)
                         for j in range(deg + 1)})
        defaults.update({"y_target": y0 - depth, "thrust": float(trim_result.thrust),
                         "delta_N_trim": float(trim_result.delta_N),
                         "delta_F_trim": float(trim_result.delta_F),
                         "contact_width": float(cfg.stage_width(len(cfg.nodes) - 1)),
                         "delta_N_max": b.delta_N_max, "delta_F_max": b.delta_F_max,
                         "rate_N_max": b.rate_N_max, "rate_F_max": b.rate_F_max,
                         "speed": cfg.speed, "alpha_excess": 0.0,
                         "bias_V": 0.0, "bias_Theta": 0.0, "bias_omega": 0.0,
                         "slope_V": 0.0, "slope_Theta": 0.0, "slope_omega": 0.0})

        def history(s, p):
            tau = ca.fmax(ca.fmin(2.0 * s / H + 1.0, 1.0), -1.0)
            out = [_clenshaw(tau, [p[f"c{i}_{j}"] for j in range(deg + 1)]) for i in range(6)]
            return out + [p["x0_6"] + 0.0 * s, p["x0_7"] + 0.0 * s]

        def state_bounds(p):
            lo = [None, y0 - 1.5 * depth, b.speed_min, -b.pitch_max, -b.pitch_max, -b.omega_max,
                  -p["delta_N_max"], -p["delta_F_max"]]
            hi = [None, y0 + 0.5 * depth, b.speed_max, b.pitch_max, b.pitch_max, b.omega_max,
                  p["delta_N_max"], p["delta_F_max"]]
            return lo, hi

        scale = [max(cfg.speed * 3.0, 1.0), max(depth, 1.0), cfg.speed, 0.05, 0.05, 0.5,
                 b.delta_N_max, b.delta_F_max]
        self.problem = OptimalControlProblem(
            n_states=n, n_controls=2, dynamics=dynamics, history=history,
            terminal_cost=lambda t0, xa, tf, xb, p: tf,
            # optional regularisation: rate_weight x the integral of the squared normalised
            # deflection rates (0: pure minimum time)
            running_cost=(lambda t, x, u, p: rate_weight * ((u[0] / b.rate_N_max) ** 2
                                                            + (u[1] / b.rate_F_max) ** 2))
            if rate_weight else None,
            t0=0.0, tf=(1e-3, b.tf_max),
            initial_state=lambda p: [p[f"x0_{i}"] for i in range(n)],
            final_state=lambda p: [None, p["y_target"], cfg.final_speed, 0.0, 0.0, 0.0,
                                   p["delta_N_trim"], p["delta_F_trim"]],
            state_bounds=state_bounds,
            control_bounds=lambda p: ([-p["rate_N_max"], -p["rate_F_max"]],
                                      [p["rate_N_max"], p["rate_F_max"]]),
            # |alpha| <= alpha_max, relaxed near "now" by the measured excess (decaying with
            # ALPHA_RELAX_S): a plant flying just outside the bound must not make the problem
            # infeasible at its first node
            path_constraints=lambda t, x, u, p: [
                (x[4] - x[3]) * b.alpha_max
                / (b.alpha_max + p["alpha_excess"] * ca.exp(-t / ALPHA_RELAX_S))],
            path_bounds=([-b.alpha_max], [b.alpha_max]),
            state_scale=scale, control_scale=[b.rate_N_max, b.rate_F_max],
            parameters=defaults)
        self.defaults = defaults
        options = dict(cfg.ipopt_options)
        options.setdefault("ipopt.tol", float(tol))
        options.setdefault("ipopt.max_iter", int(max_iter))
        # MUMPS with the METIS ordering: the horizon's delay windows couple every node to the
        # segments its past reads, and METIS orders that KKT system better than the AMD the
        # engine picks for an NLP this small (acceptance case, one core, CPU per step, two runs
        # each: median 51 / 49 ms against 59 / 54 ms, p95 130 / 125 against 167 / 149 ms, the
        # same end state to 1e-8; benchmarks/README.md)
        options.setdefault("ipopt.mumps_pivot_order", 5)
        self.max_cpu_s = max_cpu_s
        tic = time.perf_counter()
        self.mesh = Mesh(breaks=tuple(breaks), nodes=nodes)
        self.solver = Solver(self.problem, self.mesh, guess=sol, options=options,
                             parameters=self.defaults, bound_points=int(bound_points),
                             jit=jit)
        self.build_time = time.perf_counter() - tic
        self.nodes = int(sum(self.mesh.nodes))
        self.max_degree = int(max(np.atleast_1d(self.mesh.nodes)))

    def _solve_until(self, pk: dict, guess, cpu_end: float | None):
        """One solve at ``pk`` from ``guess``; with ``cpu_end`` (the process time by which it
        must end) capped at what is left, in whole 10 ms, and not started (None) with under
        20 ms left."""
        limits = dict(getattr(self, "_limits", None) or {})
        if cpu_end is not None:
            left = math.floor((cpu_end - time.process_time()) * 100) / 100
            if left < 0.02:
                return None
            cap = limits.get("ipopt.max_cpu_time")
            self._limits = {**limits, "ipopt.max_cpu_time":
                            left if cap is None else min(left, cap)}
        try:
            return self.solve(pk, guess)
        finally:
            self._limits = limits

    def continuation(self, p_from: dict, p_to: dict, guess, steps: int,
                     cpu_end: float | None = None):
        """Solve at p_from from ``guess``, then at p_from + k/steps (p_to - p_from) for
        k = 1..steps, each from the last solution. Returns (the last solution, a status
        summary, the total IPOPT iterations); stops at the first failure. ``cpu_end``: the
        process time by which the whole continuation must end (each solve is capped at what
        is left, in whole 10 ms; none is started with under 20 ms left)."""
        its, out = 0, []
        sol = self._solve_until(dict(p_from), guess, cpu_end)
        if sol is None:
            return None, "step CPU budget spent", 0
        its += int(sol.iterations)
        out.append(f"0/{steps} {sol.status}")
        for k in range(1, steps + 1):
            if not sol.success:
                break
            lam = k / steps
            pk = {key: float(p_from[key]) + lam * (float(p_to[key]) - float(p_from[key]))
                  for key in p_to}
            nxt = self._solve_until(pk, sol, cpu_end)
            if nxt is None:
                out.append("step CPU budget spent")
                sol = dataclasses.replace(sol, success=False)
                break
            sol = nxt
            its += int(sol.iterations)
            out.append(f"{k}/{steps} {sol.status}")
        return sol, ", ".join(out), its

    def staged(self, plist, guess, cpu_end: float | None = None):
        """Solve at each parameter mapping of ``plist`` in turn, each from the last solution
        (the first from ``guess``); stops at the first failure. Returns (the solutions, a note
        when the CPU budget ended it, the total IPOPT iterations). ``cpu_end`` as in
        :meth:`continuation`."""
        sols, its, note, g = [], 0, "", guess
        for pk in plist:
            sol = self._solve_until(dict(pk), g, cpu_end)
            if sol is None:
                note = "; step CPU budget spent"
                break
            sols.append(sol)
            its += int(sol.iterations)
            if not sol.success:
                break
            g = sol
        return sols, note, its

    # the past as Chebyshev coefficients -------------------------------------------------
    def fit_points(self) -> np.ndarray:
        """Local times s in [-H, 0] at which the past is sampled for the fit."""
        k = 2 * (self.degree + 1)
        tau = np.cos(np.pi * (2 * np.arange(k) + 1) / (2 * k))
        return 0.5 * self.H * (tau - 1.0)

    def fit_past(self, values: np.ndarray) -> np.ndarray:
        """Coefficients (6, degree + 1) of the states ``values`` (k, 6) at :meth:`fit_points`."""
        s = self.fit_points()
        tau = 2.0 * s / self.H + 1.0
        return _cheb.chebfit(tau, np.asarray(values, dtype=float), self.degree).T

    def _level_past(self, x0) -> np.ndarray:
        h = level_flight_history(float(x0[2]), float(x0[1]), float(x0[4]), 0.0, 0.0)
        s = self.fit_points()
        vals = np.array([[float(v) for v in np.broadcast_to(h(si), (6,))] for si in s])
        return self.fit_past(vals)

    def parameters(self, state8, coefs, bias=(0.0, 0.0, 0.0), slope=(0.0, 0.0, 0.0)) -> dict:
        """The parameter mapping for the state now (8 values, x relative), the past and the
        model correction: biases (V' [m/s^2], Theta' [rad/s], omega' [rad/s^2]) and slopes in
        the angle of attack (Theta' [1/s], omega' [1/s^2] per rad)."""
        p = dict(getattr(self, "defaults", {}))
        p["bias_V"], p["bias_Theta"], p["bias_omega"] = (float(v) for v in bias)
        p["slope_V"], p["slope_Theta"], p["slope_omega"] = (float(v) for v in slope)
        for i in range(8):
            p[f"x0_{i}"] = float(state8[i])
        for i in range(6):
            for j in range(self.degree + 1):
                p[f"c{i}_{j}"] = float(coefs[i, j])
        alpha = abs(float(state8[4]) - float(state8[3]))
        amax = self.config.bounds.alpha_max
        p["alpha_excess"] = max(0.0, alpha - amax) * 1.2 + (0.02 * amax if alpha > amax else 0)
        return p

    def shifted(self, prev, dt: float, params: dict, as_dict: bool = False):
        """``prev`` (a solution of this solver) with its primal point replaced by its own
        trajectory from dt to its end, re-sampled on this horizon's nodes; its duals are kept.
        None when that cannot be formed (the caller then warm-starts from ``prev`` itself)."""
        from ..tdgpm.solve import initial_guess as _packed_guess

        extra = getattr(prev, "_extra", None)
        if not isinstance(extra, dict) or extra.get("solver") is not self.solver:
            return None
        tf_new = float(prev.tf) - dt
        if tf_new <= 2e-3:
            return None
        try:
            tr = self.solver.transcription
            pvec = self.problem.parameter_values(params)
            _l, _u, _lg, _ug, bds = tr.bounds(pvec)
            tt = np.linspace(0.0, tf_new, 8 * self.nodes + 1)
            xs = np.asarray(prev.state(tt + dt), dtype=float)
            xs[:, 0] -= xs[0, 0]
            guess = {"t": tt, "x": xs, "u": np.asarray(prev.control(tt + dt), dtype=float),
                     "tf": tf_new}
            T, X, U = _packed_guess(tr, guess, bds)
            w0 = tr.pack(T, X, U, pvec, check=False)
        except Exception:  # noqa: BLE001 - a guess that cannot be formed is not fatal
            return None
        if as_dict:
            return guess
        return dataclasses.replace(prev, _extra={**extra, "w": np.asarray(w0, dtype=float)})

    def clip_state(self, state8) -> np.ndarray:
        """The measured state moved inside the planner's state bounds (a measured pitch rate or
        a commanded deflection just outside them would make the problem ill-posed); x = 0."""
        b = self.config.bounds
        x = np.array(state8, dtype=float)
        x[0] = 0.0
        lim = [(2, b.speed_min, b.speed_max), (3, -b.pitch_max, b.pitch_max),
               (4, -b.pitch_max, b.pitch_max), (5, -b.omega_max, b.omega_max),
               (6, -b.delta_N_max, b.delta_N_max), (7, -b.delta_F_max, b.delta_F_max)]
        for i, lo, hi in lim:
            x[i] = min(max(x[i], lo * (1 - 1e-6) if lo < 0 else lo * (1 + 1e-6)),
                       hi * (1 - 1e-6))
        return x

    def solve(self, params: dict, guess=None, warm: bool = True):
        """Re-solve with the limits of :meth:`set_limits` (IPOPT stops at its iteration or CPU
        cap: a status, not an error)."""
        return self.solver.solve(parameters=params, guess=guess, warm=warm,
                                 options=getattr(self, "_limits", None))

    def set_limits(self, cpu_s: float | None, max_iter: int, acceptable: dict | None = None
                   ) -> None:
        """IPOPT's CPU-time cap (None: none) and iteration cap of the following solves, passed
        per call (``Solver.solve(options=...)``: one IPOPT instance per distinct set, made once
        from the same NLP Functions, no symbolic work)."""
        lim = {"ipopt.max_iter": int(max_iter)}
        if cpu_s is not None:
            lim["ipopt.max_cpu_time"] = float(cpu_s)
        lim.update(acceptable or {})
        self._limits = lim


# --------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------
class _ModelCorrection:
    """Recursive least squares (forgetting factor ``lam`` per sample) of the model correction
    z' += b_z + a_z alpha, z = (V, Theta, omega), from one sample per converged period:
    regressor (1, alpha / alpha_max) at the plan's mean angle of attack over the period, target
    the correction the plan used plus its prediction error / period. ``mode`` "bias" fits b
    only, "none" nothing. The covariance is capped (no wind-up while alpha sits still)."""

    P0 = 10.0  # initial covariance (normalised regressor): the first samples dominate the prior

    #: floors of the residuals' running standard deviation (V' [m/s^2], Theta' [rad/s],
    #: omega' [rad/s^2]) for the outlier test (ours: 1.2-2x the median one-period prediction
    #: error rates of the noise-free acceptance case, 0.01, 0.07 deg/s, 12 deg/s^2;
    #: docs/guidance.md)
    SCALE_FLOOR = np.array([0.02, 0.1 * _DEG, 15.0 * _DEG])
    WARMUP = 3  # samples always taken before the outlier test starts

    #: prior scale of the correction per output (V' [m/s^2], Theta' [rad/s], omega' [rad/s^2];
    #: ours, the size of the acceptance case's errors, docs/guidance.md): with measurement noise
    #: of per-sample standard deviation s_z, output z starts from the covariance
    #: min(P0, (PRIOR_z / s_z)^2) and is capped there (a Bayesian weighting of the noisy samples
    #: against the prior 0); without noise every output has P0 (unweighted least squares)
    PRIOR = np.array([1.0, 0.3 * _DEG, 500.0 * _DEG])

    def __init__(self, mode: str, lam: float, alpha_scale: float,
                 outlier_sigma: float | None = None, outlier_run: int = 6, noise_rate=None):
        self.mode, self.lam, self.scale = mode, float(lam), float(alpha_scale)
        k = 2 if mode == "affine" else 1
        self.theta = np.zeros((k, 3))
        nr = np.zeros(3) if noise_rate is None else np.asarray(noise_rate, dtype=float)
        self.noise_rate = nr
        self.p0 = np.array([self.P0 if v <= 0 else min(self.P0, (self.PRIOR[z] / v) ** 2)
                            for z, v in enumerate(nr)])
        self.P = np.stack([np.eye(k) * v for v in self.p0])
        self.samples = 0
        self.gate, self.run_max = outlier_sigma, int(outlier_run)
        self.var = np.zeros(3)  # running mean square of the residuals of the taken samples
        self.run = 0  # skipped samples in a row
        self.skipped = 0

    def _phi(self, alpha: float) -> np.ndarray:
        return np.array([1.0, alpha / self.scale]) if self.mode == "affine" else np.ones(1)

    def value(self, alpha: float) -> np.ndarray:
        """The correction (V' [m/s^2], Theta' [rad/s], omega' [rad/s^2]) at ``alpha``."""
        return self._phi(alpha) @ self.theta

    def update(self, alpha: float, error_rate, used) -> bool:
        """One sample at mean incidence ``alpha``: the plan's prediction error / period (3
        values) on top of the correction ``used`` by that plan (3 values). With an outlier
        threshold, a sample whose residual exceeds it (in running standard deviations, floored
        by SCALE_FLOOR) is skipped as a transient disturbance unless it is the ``outlier_run``-th
        in a row. Returns whether the sample was taken."""
        if self.mode == "none":
            return True
        phi = self._phi(alpha)
        innovation = np.asarray(used, dtype=float) + np.asarray(error_rate, dtype=float) \
            - phi @ self.theta
        if self.gate is not None and self.samples >= self.WARMUP:
            sd = np.sqrt(np.maximum(self.var, self.SCALE_FLOOR ** 2))
            if np.max(np.abs(innovation) / sd) > self.gate:
                self.run += 1
                if self.run < self.run_max:  # a transient: not learned
                    self.skipped += 1
                    return False
                self.var = innovation ** 2  # it persists: a new level, learned from now on
        self.run = 0
        self.var = innovation ** 2 if self.samples == 0 else \
            self.lam * self.var + (1.0 - self.lam) * innovation ** 2
        n = phi.size
        for z in range(3):  # one recursive least squares per output (own prior and cap)
            P = self.P[z]
            Pphi = P @ phi
            k = Pphi / (self.lam + phi @ Pphi)
            self.theta[:, z] += k * innovation[z]
            P = (P - np.outer(k, Pphi)) / self.lam
            tr = np.trace(P)
            if tr > self.p0[z] * n:
                P *= self.p0[z] * n / tr
            self.P[z] = P
        self.samples += 1
        return True

    def coefficients(self, shrink: bool | str = False) -> tuple[np.ndarray, np.ndarray]:
        """(biases b (3), slopes a per rad of alpha (3)) for :meth:`RecedingHorizon.parameters`.
        ``shrink``: each coefficient times s^2 / (s^2 + var), s = PRIOR of its output, var its
        estimate's variance (one sample's noise variance from the configured measurement noise
        times its covariance entry); no shrinking without measurement noise."""
        th = self.theta
        if shrink and np.any(self.noise_rate > 0) and self.samples:
            s2 = self.noise_rate ** 2  # per output: one sample's noise variance
            var = np.stack([np.diag(self.P[z]) for z in range(3)], axis=1) * s2[None, :]
            if shrink == "telescoped":
                # the samples' noise telescopes (the error of one period's measurement enters
                # that sample +, the next one -): over n_eff samples the estimate's variance
                # is the independent-noise one / n_eff (docs/guidance.md)
                var = var / max(1.0, min(float(self.samples), 1.0 / (1.0 - self.lam)))
            th = th * (self.PRIOR ** 2)[None, :] / ((self.PRIOR ** 2)[None, :] + var)
        b = th[0]
        a = th[1] / self.scale if self.mode == "affine" else np.zeros(3)
        return b, a


class _StateFilter:
    """One scalar Kalman filter per measured state (depth, speed, path angle, pitch, pitch
    rate; ours, a diagonal simplification): the prediction is the applied plan's state at the
    measurement time (the planner's corrected model from the previous estimate under the
    applied deflections), its variance grows by ``q**2`` per control period, the measurement's
    variance is ``r**2`` (the configured noise). With r = 0 the gain is 1: the estimate is the
    measurement. x (index 0) is not measured and not filtered."""

    def __init__(self, r, q):
        self.r2 = np.asarray(r, dtype=float) ** 2
        self.q2 = np.asarray(q, dtype=float) ** 2
        self.P = None
        self.x = None

    def update(self, y, prediction=None, periods: float = 1.0) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        if self.P is None or prediction is None:  # no prediction: the measurement
            self.P, self.x = self.r2.copy(), y.copy()
            return self.x.copy()
        pred = np.asarray(prediction, dtype=float)
        Pm = self.P + self.q2 * max(periods, 1e-6)
        gain = np.where(self.r2 > 0.0, Pm / np.where(self.r2 > 0, Pm + self.r2, 1.0), 1.0)
        self.x = pred + gain * (y - pred)
        self.x[0] = y[0]
        self.P = (1.0 - gain) * Pm
        self.gain = gain
        return self.x.copy()


@dataclass(frozen=True)
class StepRecord:
    """One control period: start time [s], solve time [s], IPOPT iterations and status, whether
    the plan was replaced (``action`` "new plan") or the previous one held, the plan's remaining
    time [s]."""

    t: float
    solve_s: float
    iterations: int
    status: str
    success: bool
    action: str
    remaining_s: float
    # the model correction this step's plan used: biases (V', Theta', omega') and slopes per rad
    # of the fins' incidence
    correction: tuple = ()
    solve_cpu_s: float = float("nan")  # CPU time of the step's solve(s) [s] (process time)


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


@dataclass(frozen=True, eq=False)
class GuidanceResult:
    """One closed-loop run (see :func:`run_guidance`); ``summary()`` is the report."""

    dive: DiveConfig
    config: GuidanceConfig
    nominal: DiveResult
    t: np.ndarray  # closed loop output times [s]
    x: np.ndarray  # plant states (k, 6)
    u: np.ndarray  # fin deflections (k, 2) [rad]
    h0: np.ndarray  # transom immersion [m]
    open_loop: Any  # SimulationResult of the nominal plan in the same plant
    steps: tuple[StepRecord, ...]
    final_time: float
    errors: dict
    open_loop_errors: dict
    status: str
    message: str
    build_time: float
    target: dict = field(default_factory=dict)

    @property
    def solve_times(self) -> np.ndarray:
        return np.array([s.solve_s for s in self.steps], dtype=float)

    @property
    def solve_cpu_times(self) -> np.ndarray:
        return np.array([s.solve_cpu_s for s in self.steps], dtype=float)

    def summary(self) -> dict:
        st = self.solve_times
        b = self.dive.bounds
        tf_nom = float(self.nominal.solution.tf)
        failed = [s for s in self.steps if not s.success]
        q = (lambda f: float(f(st))) if st.size else (lambda f: float("nan"))
        return {
            "status": self.status,
            "message": self.message,
            "depth_m": float(self.dive.depth),
            "final_time_s": float(self.final_time),
            "nominal_time_s": tf_nom,
            "time_ratio": float(self.final_time / tf_nom),
            "depth_error_m": self.errors["depth_m"],
            "pitch_error_deg": self.errors["pitch_deg"],
            "path_angle_error_deg": self.errors["path_angle_deg"],
            "pitch_rate_error_degps": self.errors["pitch_rate_degps"],
            "deflection_error_deg": self.errors["deflection_deg"],
            "max_immersion_m": float(np.max(self.h0)) if self.h0.size else 0.0,
            "max_deflection_deg": [float(np.max(np.abs(self.u[:, k]))) / _DEG for k in (0, 1)],
            "deflection_bound_deg": [b.delta_N_max / _DEG, b.delta_F_max / _DEG],
            "max_rate_degps": self.errors["max_rate_degps"],
            "rate_bound_degps": [b.rate_N_max / _DEG, b.rate_F_max / _DEG],
            "open_loop": {"depth_error_m": self.open_loop_errors["depth_m"],
                          "pitch_error_deg": self.open_loop_errors["pitch_deg"],
                          "max_immersion_m": self.open_loop_errors["max_immersion_m"],
                          "success": self.open_loop_errors["success"]},
            "steps": len(self.steps),
            "failed_steps": len(failed),
            "failures": [{"t_s": s.t, "status": s.status, "action": s.action} for s in failed],
            "step_solve_s": {"median": q(np.median), "p95": q(lambda a: np.percentile(a, 95)),
                             "max": q(np.max)},
            "step_solve_cpu_s": _quantiles(self.solve_cpu_times),
            "step_iterations_median": float(np.median([s.iterations for s in self.steps]))
            if self.steps else float("nan"),
            "horizon": {"nodes": self.config.nodes, "breaks": list(self.config.breaks),
                        "bound_points": self.config.bound_points,
                        "history_degree": self.config.history_degree,
                        "ipopt_tol": self.config.ipopt_tol, "period_s": self.config.period},
            "planner_cavity": self.config.cavity,
            "build_time_s": float(self.build_time),
        }

    def trajectory_table(self) -> tuple[list[str], list[list[float]]]:
        header = ["t_s", "x_m", "y_m", "V_mps", "Theta_rad", "theta_rad", "omega_radps",
                  "delta_N_rad", "delta_F_rad", "h0_m"]
        rows = np.column_stack([self.t, self.x, self.u, self.h0]).tolist()
        return header, rows


def _quantiles(a) -> dict:
    a = np.asarray(a, dtype=float)
    if not a.size:
        return {"median": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "max": float(np.max(a))}


def _end_errors(x_end, u_end, target, rate_max: float = float("nan")) -> dict:
    return {"depth_m": float(x_end[1] - target["y"]),
            "path_angle_deg": float(x_end[3]) / _DEG,
            "pitch_deg": float(x_end[4]) / _DEG,
            "pitch_rate_degps": float(x_end[5]) / _DEG,
            "deflection_deg": float(np.max(np.abs(np.asarray(u_end) - target["u"]))) / _DEG,
            "max_rate_degps": rate_max}


def _state_key(k: str) -> bool:
    """A horizon parameter of the state now or of the past (``x0_*``, ``c*_*``)."""
    return k.startswith("x0_") or (k[0] == "c" and k[1].isdigit())


def _predicted_parameters(horizon, pred_state8, state8, past) -> dict:
    """The horizon's parameters at the applied plan's own prediction of now (``pred_state8``):
    the measured past shifted by the same amount to end there, no model correction (the
    retries take theirs from the step's parameters)."""
    return horizon.parameters(pred_state8, horizon.fit_past(
        past + (pred_state8[:6] - state8[:6])[None, :]))


def _correction_key(k: str) -> bool:
    """A horizon parameter of the model correction (``bias_*``, ``slope_*``)."""
    return k.startswith(("bias_", "slope_"))


def _initial_state(dive: DiveConfig, trim_result, g: GuidanceConfig) -> np.ndarray:
    return np.array([0.0, dive.y0 - g.offset_depth_m, dive.speed + g.offset_speed_mps, 0.0,
                     float(getattr(trim_result, "pitch", 0.0)) + g.offset_pitch_deg * _DEG, 0.0])


def run_guidance(dive: DiveConfig | None = None, config: GuidanceConfig | None = None, *,
                 planner: DivePlanner | None = None, nominal: DiveResult | None = None,
                 horizon: RecedingHorizon | None = None, record: list | None = None
                 ) -> GuidanceResult:
    """Fly the dive closed loop in the perturbed plant (module docstring) and replay the nominal
    plan open loop in the same plant. ``planner``, ``nominal`` and ``horizon`` may be passed to
    reuse them between runs (their dive config must be ``dive``). Never raises for a failed solve
    or simulation: the status says so."""
    dive = DiveConfig(depth=20.0) if dive is None else dive
    g = GuidanceConfig() if config is None else config
    tic = time.perf_counter()
    if nominal is None:
        planner = DivePlanner(dive) if planner is None else planner
        nominal = planner.solve()
    tr = nominal.trim
    if horizon is None:
        horizon = RecedingHorizon(dive, tr, nominal, g.nodes, g.history_degree, g.cavity,
                                  g.ipopt_tol, g.breaks, g.bound_points, g.max_solve_cpu_s,
                                  g.bias_time_s, g.max_iter, g.rate_weight, jit=g.jit)
    build_time = time.perf_counter() - tic
    u_trim = np.array([tr.delta_N, tr.delta_F], dtype=float)
    target = {"y": dive.y0 - dive.depth, "u": u_trim}
    params = plant_params(dive, g)
    force = _ForceProfile(g.disturbances) if g.disturbances else None
    thrust = float(tr.thrust)
    x0 = _initial_state(dive, tr, g)
    history0 = InitialHistory(level_flight_history(float(x0[2]), float(x0[1]), float(x0[4]),
                                                   0.0, 0.0), vectorized=True)
    sim_kw = {"params": params, "thrust": thrust, "samples": g.plant_samples,
              "external_force": force}
    tf_nom = float(nominal.solution.tf)
    degree = horizon.max_degree + 1

    # ---- open loop: the nominal plan's deflections in the same plant
    ol_cmd = _Command(u_trim)
    ol_cmd.add(0.0, tf_nom, nominal.solution)
    try:
        ol = simulate(_plant_controls(ol_cmd, 0.0, tf_nom, g.actuator_delay_s,
                                      max(dive.nodes[-1], 2) + 1),
                      x0, (0.0, tf_nom), history=history0, **sim_kw)
        ol_err = _end_errors(ol.x[-1], ol.u[-1], target)
        ol_err.update(max_immersion_m=float(np.max(ol.h0)), success=bool(ol.success))
    except Exception as exc:  # noqa: BLE001 - the comparison must not stop the run
        ol = None
        ol_err = {"depth_m": float("nan"), "pitch_deg": float("nan"),
                  "max_immersion_m": float("nan"), "success": False, "error": str(exc)}

    # ---- closed loop
    rng = np.random.default_rng(g.seed)
    noise = np.array([0.0, g.noise_depth_m, g.noise_speed_mps, g.noise_angle_deg * _DEG,
                      g.noise_angle_deg * _DEG, g.noise_rate_degps * _DEG])
    cmd = _Command(u_trim)
    plan = None  # the plan being applied (a Solution in local time) and its start time
    plan_t0 = 0.0
    plan_params: dict = {}
    last_ok = None  # the last converged solution (warm start)
    last_ok_t0 = 0.0
    acceptable = None if g.acceptable_tol is None else {
        "ipopt.acceptable_tol": g.acceptable_tol, "ipopt.acceptable_iter": g.acceptable_iter,
        "ipopt.acceptable_constr_viol_tol": g.ipopt_tol, "ipopt.acceptable_dual_inf_tol": 1e10,
        "ipopt.acceptable_compl_inf_tol": g.ipopt_tol, "ipopt.acceptable_obj_change_tol": 1e20}
    # per-sample standard deviation of the measured prediction-error rates of V, Theta, omega
    # from the measurement noise (a difference of two measurements over one period)
    noise_rate = math.sqrt(2.0) * noise[[2, 3, 5]] / g.period
    corr = _ModelCorrection(g.correction, g.correction_forgetting, dive.bounds.alpha_max,
                            g.outlier_sigma, g.outlier_run, noise_rate)
    filt = _StateFilter(noise, [0.0, g.process_depth_m, g.process_speed_mps,
                                g.process_path_angle_deg * _DEG, g.process_pitch_deg * _DEG,
                                g.process_rate_degps * _DEG]) if g.estimator == "kalman" else None
    t, hist, x_now = 0.0, history0, x0.copy()
    ts, xs, us, hs = [], [], [], []
    steps: list[StepRecord] = []
    status, message = "reached", ""
    t_max = g.max_time_factor * tf_nom
    done = False
    while not done:
        # measure
        x_meas = x_now + noise * rng.standard_normal(6)
        x_meas[0] = x_now[0]
        u_cmd = cmd.values(t)[0]
        # the applied plan's prediction of now (from the previous estimate)
        pred_now = None
        if plan is not None and t > plan_t0 and t - plan_t0 <= float(plan.tf) + 1e-9:
            pred_now = np.asarray(plan.state(t - plan_t0), dtype=float).reshape(-1)[:6]
        x_est = x_meas if filt is None else \
            filt.update(x_meas, pred_now, (t - plan_t0) / g.period if plan else 1.0)
        s_fit = t + horizon.fit_points()
        if t > 0:
            past = np.asarray(hist(s_fit), dtype=float).reshape(-1, 6)
        else:  # before the first period the past is the initial function (level flight)
            past = np.column_stack([np.broadcast_to(np.asarray(v, dtype=float), s_fit.shape)
                                    for v in history0.fn(s_fit)])
        past[:, 0] -= x_now[0]
        # the measured past is consistent with the measured now: the window carries this
        # period's measurement error (an error constant over the 60 ms window). Without it a
        # 1 mm depth error is a fake 1 mm offset between the hull and its own cavity, as large
        # as the tail's clearance (docs/guidance.md)
        past += (x_est - x_now)[None, :]
        state8 = horizon.clip_state(np.concatenate([x_est, u_cmd]))
        # model correction: the last plan's prediction error over the last period
        if plan is not None and steps and steps[-1].success and t > plan_t0:
            dt = t - plan_t0
            pred = np.asarray(plan.state(np.array([0.25, 0.5, 0.75, 1.0]) * dt),
                              dtype=float).reshape(-1, 8)
            alpha_mean = float(np.mean(pred[:3, 4] - pred[:3, 3] + pred[:3, 7]))
            err = (x_meas[[2, 3, 5]] - pred[-1, [2, 3, 5]]) / dt
            used = np.array([plan_params[k] + plan_params[k.replace("bias", "slope")]
                             * alpha_mean for k in ("bias_V", "bias_Theta", "bias_omega")])
            corr.update(alpha_mean, err, used)
        p = horizon.parameters(state8, horizon.fit_past(past),
                               *corr.coefficients("telescoped" if g.correction_shrink and
                                                  g.shrink_telescoped else g.correction_shrink))
        pred_state8 = None
        if pred_now is not None:
            pred_state8 = horizon.clip_state(np.concatenate([pred_now[:6], u_cmd]))
        p_used = p
        guess = None
        if last_ok is not None:
            guess = horizon.shifted(last_ok, t - last_ok_t0, p) or last_ok
        elif plan is None:
            guess = nominal.solution
        tic, cpu0 = time.perf_counter(), time.process_time()
        try:
            # the first plan is made before the manoeuvre starts (the vehicle is still in its
            # level flight): no CPU cap; in flight every attempt is capped
            caps = [c for c in (g.max_solve_cpu_s, g.max_step_cpu_s) if c is not None]
            if steps:
                horizon.set_limits(min(caps) if caps else None, g.max_iter, acceptable)
            else:
                horizon.set_limits(None, 1000)
            sol = horizon.solve(p, guess)
            ok, st, its = bool(sol.success), str(sol.status), int(sol.iterations)
            if not ok and not steps:
                sol, ok, st, its = _prelaunch_retry(horizon, p, guess, sol, st, its)
            retry = g.retry
            if not ok and steps and g.max_step_cpu_s is not None:
                left = math.floor((g.max_step_cpu_s - (time.process_time() - cpu0)) * 100) / 100
                if left >= 0.02:
                    horizon.set_limits(min([left, *caps]), g.max_iter, acceptable)
                else:  # the step fails: the previous plan is held below
                    retry = "none"
                    st = f"{st}; no retry (step CPU budget {g.max_step_cpu_s:g} s spent)"
            if not ok and last_ok is not None and retry == "cold":
                cold = horizon.shifted(last_ok, t - last_ok_t0, p, as_dict=True)
                if cold is not None:
                    sol = horizon.solve(p, cold, warm=False)
                    ok = bool(sol.success)
                    st = f"{st}; cold retry: {sol.status}"
                    its += int(sol.iterations)
            elif not ok and retry == "staged" and pred_state8 is not None and plan_params:
                # the staged retry (docs/guidance.md "When a solve fails"): from the applied
                # plan's own prediction of now and the correction that plan was made with (where
                # the shifted plan is nearly optimal), to the measured state with that
                # correction, then to half and all of the new correction; the last converged
                # stage from the MEASURED state is flown (a plan on a lagging correction)
                p_pred = _predicted_parameters(horizon, pred_state8, state8, past)
                is_corr = _correction_key
                p_old = {k: plan_params[k] if is_corr(k) else p[k] for k in p}
                p_half = {k: 0.5 * (plan_params[k] + p[k]) if is_corr(k) else p[k] for k in p}
                stages = [({k: p_pred[k] if _state_key(k) or k == "alpha_excess" else p_old[k]
                            for k in p}, "predicted"),
                          (p_old, "measured, lagged correction"),
                          (p_half, "measured, half the new correction"), (p, "measured")]
                sols, st_c, its_c = horizon.staged([q for q, _ in stages], guess,
                                                   None if g.max_step_cpu_s is None
                                                   else cpu0 + g.max_step_cpu_s)
                its += its_c
                st = f"{st}; staged retry: " + ", ".join(
                    f"{stages[i][1]} {s_.status}" for i, s_ in enumerate(sols)) + st_c
                good = [i for i, s_ in enumerate(sols) if s_.success and i >= 1]
                if good:  # the last stage from the measured state that converged
                    i = good[-1]
                    sol, ok, p_used = sols[i], True, stages[i][0]
                    if i < len(stages) - 1:
                        st = f"{st}; flown: {stages[i][1]}"
                elif sols:
                    sol = sols[-1]
            elif not ok and retry == "continuation" and pred_state8 is not None:
                # a state jump: from the previous plan's own prediction of now (the measured
                # past shifted to end there), where the shifted plan is nearly optimal, to the
                # measured state in continuation steps
                # (only its state and past: everything else, the correction included, is p's)
                p_pred = _predicted_parameters(horizon, pred_state8, state8, past)
                p_pred = {k: p_pred[k] if _state_key(k) else p[k] for k in p}
                sol_c, st_c, its_c = horizon.continuation(
                    p_pred, p, guess, g.retry_continuation,
                    None if g.max_step_cpu_s is None else cpu0 + g.max_step_cpu_s)
                sol = sol if sol_c is None else sol_c
                ok = sol_c is not None and bool(sol_c.success)
                st = f"{st}; continuation from the predicted state: {st_c}"
                its += its_c
            elif not ok and retry == "uncorrected" and g.correction != "none":
                p_used = horizon.parameters(state8, horizon.fit_past(past))
                sol = horizon.solve(p_used, guess)
                ok = bool(sol.success)
                st = f"{st}; uncorrected retry: {sol.status}"
                its += int(sol.iterations)
        except Exception as exc:  # noqa: BLE001 - a failed step must not stop the loop
            sol, ok, st, its = None, False, f"exception: {exc}", -1
        solve_s = time.perf_counter() - tic
        solve_cpu_s = time.process_time() - cpu0
        if record is not None:  # for diagnosis: what each step solved
            record.append({"t": t, "parameters": p, "guess": guess, "solution": sol,
                           "x_true": x_now.copy(), "x_meas": x_meas.copy(),
                           "x_est": np.asarray(x_est, dtype=float).copy()})
        if ok:
            plan, plan_t0, plan_params = sol, t, p_used
            last_ok, last_ok_t0 = sol, t
            action = "new plan"
            cmd.add(t, t + float(sol.tf), sol)
        else:
            action = "held previous plan" if plan is not None else "held trim"
        remaining = (plan_t0 + float(plan.tf) - t) if plan is not None else float("nan")
        steps.append(StepRecord(t=float(t), solve_s=solve_s, iterations=its, status=st,
                                success=ok, action=action, remaining_s=float(remaining),
                                correction=tuple(float(v) for v in
                                                 np.concatenate(corr.coefficients())),
                                solve_cpu_s=solve_cpu_s))
        if plan is not None and remaining <= g.final_hold * g.period:
            t_next, done = plan_t0 + float(plan.tf), True
        else:
            t_next = t + g.period
        if t_next >= t_max:
            t_next, done = t_max, True
            status, message = "missed", f"the loop reached {t_max:.3f} s without ending"
        if t_next <= t + 1e-9:
            t_next = t + 1e-6
        try:
            res = simulate(_plant_controls(cmd, t, t_next, g.actuator_delay_s, degree),
                           None if t > 0 else x0, (t, t_next),
                           history=hist if t > 0 else history0, **sim_kw)
        except Exception as exc:  # noqa: BLE001
            status, message = "failed", f"plant simulation raised at t = {t:.3f} s: {exc}"
            break
        if not res.success:
            status, message = "failed", f"plant simulation failed at t = {t:.3f} s: " \
                                        f"{res.message}"
            break
        sl = slice(1, None) if ts else slice(None)
        ts.append(res.t[sl])
        xs.append(res.x[sl])
        us.append(res.u[sl])
        hs.append(res.h0[sl])
        hist, t, x_now = res.history, float(res.t[-1]), res.x[-1].copy()

    T = np.concatenate(ts) if ts else np.zeros(0)
    X = np.concatenate(xs) if xs else np.zeros((0, 6))
    U = np.concatenate(us) if us else np.zeros((0, 2))
    H0 = np.concatenate(hs) if hs else np.zeros(0)
    rates = np.abs(np.diff(U, axis=0)) / np.maximum(np.diff(T), 1e-12)[:, None] \
        if T.size > 1 else np.zeros((0, 2))
    rmax = [float(np.max(rates[:, k])) / _DEG if rates.size else 0.0 for k in (0, 1)]
    if X.shape[0]:
        err = _end_errors(X[-1], U[-1], target, rmax)
    else:
        err = _end_errors(np.full(6, np.nan), np.full(2, np.nan), target, rmax)
    if not any(s.success for s in steps):
        status, message = "failed", "no re-solve converged: " + (message or "no plan")
    elif status == "reached":
        checks = [("depth", abs(err["depth_m"]), g.depth_tol_m, "m"),
                  ("pitch", abs(err["pitch_deg"]), g.pitch_tol_deg, "deg"),
                  ("deflection", err["deflection_deg"], g.deflection_tol_deg, "deg"),
                  ("time", abs(t / tf_nom - 1.0), g.time_tol, "(relative)")]
        bad = [c for c in checks if not c[1] <= c[2]]
        if bad:
            status = "missed"
            message = "; ".join(f"{n} error {v:.4g} {u} > {tol:.4g}" for n, v, tol, u in bad)
        else:
            message = "end conditions reached within tolerance"
    return GuidanceResult(dive=dive, config=g, nominal=nominal, t=T, x=X, u=U, h0=H0,
                          open_loop=ol, steps=tuple(steps), final_time=float(t), errors=err,
                          open_loop_errors=ol_err, status=status, message=message,
                          build_time=build_time, target=target)
