"""Guidance configuration: the loop, the plant's mismatch and disturbances, the tolerances of
"reached" (one frozen dataclass read from TOML or a dict; bad input raises ValueError naming the
field and its range)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

from .. import _validate as V
from ..manoeuvres.dive import DiveConfig

_DEG = math.pi / 180.0
#: relative vehicle parameter errors of the plant: key -> VehicleParams field
MISMATCH_KEYS = {"mass": "m", "inertia": "I_z", "sigma": "sigma", "cavitator_drag": "C_x0",
                 "fin_lift": "fin_chord"}
#: initial state offsets: key -> (GuidanceConfig field, unit)
OFFSET_KEYS = {"depth": ("offset_depth_m", "m"), "pitch": ("offset_pitch_deg", "deg"),
               "speed": ("offset_speed_mps", "m/s")}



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
    # state bounds (the deflections among them) also imposed at this many points inside each
    # segment (default 0: measured, 3 points made 60 of 73 steps fail on the acceptance case,
    # docs/guidance.md), and the rate bounds on the Bernstein coefficients of each segment's
    # rate interpolant (the engine's bounds between the nodes): the plan's rate commands
    # respect their bounds everywhere, not only at the nodes
    bound_points: int = 0
    bound_controls: bool = True
    # the planner's deflection bounds are held this much (relative) inside the vehicle's, where
    # the actuators saturate: the plan's deflections may exceed its bounds between the bound
    # points, and a plan that counts on more deflection than the fins fly teaches the model
    # correction a false model error (docs/guidance.md "Actuators that are real")
    deflection_margin: float = 0.025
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
    # the actuators (guidance.plant.ActuatorModel): saturation at the dive's deflection and rate
    # bounds (on by default), a first-order lag [s] (0: none), command quantisation [deg] (0:
    # none)
    actuator_saturate: bool = True
    # what a step without a new plan flies: "lqr" (the previous plan with the time-varying LQR
    # of its linearisation, guidance.policy) or "hold" (the previous plan open loop, as before).
    # "hold" is the default: on a forced 0.3 s failure the LQR held the plant 2.8x farther from
    # the plan than the held plan, and its distance shrank to the held plan's as its gains went
    # to zero (docs/guidance.md "Never open loop": the quasi-steady linearisation is not the
    # delayed plant)
    fallback: str = "hold"
    # s, the fallback's feedback period: below the control period an inner loop re-measures
    # and corrects this often (measured on a forced 0.3 s failure, docs/guidance.md: 10 ms did
    # not hold the plant closer to the plan than 50 ms; the default is the control period)
    fallback_period: float = 0.05
    # fault injection: steps starting in [start, start + duration) [s] get no new plan (tests)
    fail_windows: tuple = ()
    # s, the loop stops here (status "missed", tests and diagnosis; None: at its end)
    stop_at_s: float | None = None
    actuator_lag_s: float = 0.0
    actuator_quantum_deg: float = 0.0
    cavity: str = "delayed"  # the planner in the loop: "delayed" or "quasi-steady"
    plant_samples: int = 16  # cavity samples of the plant simulator
    depth_tol_m: float = 0.1
    pitch_tol_deg: float = 0.2
    deflection_tol_deg: float = 0.05
    time_tol: float = 0.03  # relative to the nominal optimum (time_reference = "nominal")
    # "reached" judges the time against the plant's own minimum time ("plant": the dive solved
    # with the plant's true parameters and start, an oracle per run; t <= (1 + plant_time_tol)
    # x that) or against the nominal optimum ("nominal": |t / t_nom - 1| <= time_tol, as before)
    time_reference: str = "plant"
    plant_time_tol: float = 0.05
    # every command (deflection and rate, the largest over the run) within its bound to this
    # (relative)
    command_tol: float = 0.01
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
    # with max_step_cpu_s: keep one IPOPT iteration's CPU time (a running estimate) back from
    # the step's cap, so that no iteration starts that cannot end before the deadline
    predictive_cap: bool = True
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
    # fly the nominal plan open loop in the same plant for comparison (GuidanceResult.open_loop;
    # the campaign turns it off: its rows hold no open-loop column, and the replay of the whole
    # dive was 80 % of the CPU of a run stopped after one period)
    open_loop_replay: bool = True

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
        _finite(self.actuator_lag_s, "actuator_lag_s", 0.0, 0.5)
        _finite(self.deflection_margin, "deflection_margin", 0.0, 0.5)
        _finite(self.actuator_quantum_deg, "actuator_quantum_deg", 0.0, 1.0)
        if self.stop_at_s is not None:
            _finite(self.stop_at_s, "stop_at_s", 0.0, 100.0, lo_open=True)
        _finite(self.fallback_period, "fallback_period", 0.001, 1.0)
        if self.fallback not in ("lqr", "hold"):
            raise ValueError(f"fallback: must be 'lqr' or 'hold', got {self.fallback!r}")
        try:
            fw = tuple((float(a), float(d)) for a, d in self.fail_windows)
        except (TypeError, ValueError):
            raise ValueError("fail_windows: must be [start_s, duration_s] pairs") from None
        object.__setattr__(self, "fail_windows", fw)
        for k in ("actuator_saturate", "bound_controls", "predictive_cap"):
            if not isinstance(getattr(self, k), bool):
                raise ValueError(f"{k}: must be true or false, got {getattr(self, k)!r}")
        if self.cavity not in ("delayed", "quasi-steady"):
            raise ValueError(f"cavity: must be 'delayed' or 'quasi-steady', got {self.cavity!r}")
        if isinstance(self.plant_samples, bool) or not isinstance(self.plant_samples, int) \
                or not 3 <= self.plant_samples <= 200:
            raise ValueError(f"plant_samples: must be an integer in [3, 200], "
                             f"got {self.plant_samples!r}")
        if self.time_reference not in ("plant", "nominal"):
            raise ValueError(f"time_reference: must be 'plant' or 'nominal', "
                             f"got {self.time_reference!r}")
        for k in ("depth_tol_m", "pitch_tol_deg", "deflection_tol_deg", "time_tol",
                  "plant_time_tol", "command_tol"):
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
        if not isinstance(self.open_loop_replay, bool):
            raise ValueError(f"open_loop_replay: must be true or false, "
                             f"got {self.open_loop_replay!r}")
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
    data = V.toml_file(path, "guidance config file")
    return guidance_config_from_dict(data, base)


def plant_params(dive: DiveConfig, gcfg: GuidanceConfig):
    """The plant's VehicleParams: the planner's with the relative errors of ``gcfg``."""
    p = dive.params
    kw = {fname: getattr(p, fname) * (1.0 + getattr(gcfg, key))
          for key, fname in MISMATCH_KEYS.items() if getattr(gcfg, key) != 0.0}
    return replace(p, **kw) if kw else p

