"""Guidance configuration: the loop, the plant's mismatch and disturbances, the tolerances of
"reached" (one frozen dataclass read from TOML or a dict; bad input raises ValueError naming the
field and its range)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from .. import _validate as V
from .. import fields as F
from ..manoeuvres.dive import DiveConfig

#: the settings metadata helper (unit, range, doc: supercav.fields)
_g = F.setting

_DEG = math.pi / 180.0
#: relative vehicle parameter errors of the plant: key -> VehicleParams field
MISMATCH_KEYS = {"mass": "m", "inertia": "I_z", "sigma": "sigma", "cavitator_drag": "C_x0",
                 "fin_lift": "fin_chord"}
#: initial state offsets: key -> (GuidanceConfig field, unit)
OFFSET_KEYS = {"depth": ("offset_depth_m", "m"), "pitch": ("offset_pitch_deg", "deg"),
               "speed": ("offset_speed_mps", "m/s")}



def _finite(v: Any, name: str, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False) -> float:
    """A finite number in [lo, hi] (supercav._validate.real: one error style)."""
    return V.real(v, name, lo, hi, lo_open=lo_open)


@dataclass(frozen=True)
class ForcePulse:
    """A force (F_x, F_y) [N] in the earth frame (x forward, y up) through the mass centre on
    start_s <= t < start_s + duration_s [s]."""

    start_s: float = _g(unit="s", lo=0.0, kind="real", doc="start of the pulse")
    duration_s: float = _g(unit="s", lo=0.0, lo_open=True, kind="real", doc="its length")
    force_y_N: float = _g(0.0, "N", doc="vertical force (up)")
    force_x_N: float = _g(0.0, "N", doc="horizontal force (forward)")

    def __post_init__(self):
        F.check(self, "disturbance.")


def _relative(value: Any, name: str) -> Any:
    """A relative error as a number (0.05) or a percentage string ("+5%")."""
    if isinstance(value, str):
        key = name.rsplit(".", 1)[-1]
        return parse_assignments(f"{key}={value}", [key], name.rsplit(".", 1)[0], True)[key]
    return value


_REL = {"lo": -0.5, "hi": 0.5}


@dataclass(frozen=True)
class GuidanceConfig:
    """The loop, the plant's mismatch and disturbances, and the tolerances of "reached".

    Mismatch values are relative errors of the plant against the planner (0.05 = +5 %): ``mass``
    (m), ``inertia`` (I_z), ``sigma`` (cavitation number), ``cavitator_drag`` (C_x0) and
    ``fin_lift`` (applied to the fin chord, which scales the fin's wetted area, hence its lift
    and its friction drag, by the same factor: the model has no separate lift slope).
    Each field's unit, range and meaning is its metadata (supercav.fields.setting); a file
    sets any field by name, the mismatch also in ``[mismatch]`` (``"+5%"`` allowed), the
    offsets in ``[offset]`` and the force pulses in ``[[disturbance]]``.
    """

    period: float = _g(0.05, "s", 0.005, 1.0, doc="control period")
    # the horizon mesh: segment edges as fractions of the remaining horizon (graded: short
    # segments near "now", where the applied period lies) and LG nodes per segment
    nodes: int | tuple[int, ...] = _g((4, 4, 5, 6), "-", 2, 40, scalar=True,
                                      allowed="one per segment",
                                      doc="LG nodes per segment of the horizon mesh (one "
                                          "integer for all segments, or one per segment)")
    breaks: tuple[float, ...] = _g((0.0, 0.05, 0.15, 0.4, 1.0), "-", 0.0, 1.0,
                                   allowed="increasing strictly from 0 to 1",
                                   doc="segment edges of the horizon mesh as fractions of the "
                                       "remaining horizon (graded: short segments near now)")
    # state bounds (the deflections among them) also imposed at this many points inside each
    # segment (default 0: measured, 3 points made 60 of 73 steps fail on the acceptance case,
    # docs/guidance.md), and the rate bounds on the Bernstein coefficients of each segment's
    # rate interpolant (the engine's bounds between the nodes): the plan's rate commands
    # respect their bounds everywhere, not only at the nodes
    bound_points: int = _g(0, "-", 0, 10, doc="state bounds also imposed at this many points "
                                              "inside each segment")
    bound_controls: bool = _g(True, doc="the horizon's deflection rates held everywhere "
                                        "between the nodes (Bernstein bounds)")
    # the planner's deflection bounds are held this much (relative) inside the vehicle's, where
    # the actuators saturate: the plan's deflections may exceed its bounds between the bound
    # points, and a plan that counts on more deflection than the fins fly teaches the model
    # correction a false model error (docs/guidance.md "Actuators that are real")
    deflection_margin: float = _g(0.025, "-", 0.0, 0.5,
                                  doc="the planner's deflection bounds held this much "
                                      "(relative) inside the actuators' saturation")
    history_degree: int = _g(6, "-", 1, 12, doc="Chebyshev degree of the parametric past over "
                                                "[-2L/V_min, 0]")
    # 4 (0.2 s at the default period): with noise the shrinking-horizon minimum time creeps at
    # its end (run 4 of the campaign re-planned 0.12-0.2 s remaining for 0.5 s; 1.5
    # before: t / plant optimum 1.376 -> 1.252, docs/guidance.md)
    final_hold: float = _g(4.0, "-", 1.0, 10.0, doc="the last plan is applied to its end when "
                                                    "<= this x period remains")
    mass: float = _g(0.0, "-", **_REL, doc="relative error of the plant's mass m (same as "
                                           "`[mismatch] mass`)")
    inertia: float = _g(0.0, "-", **_REL, doc="relative error of the plant's pitch inertia I_z "
                                              "(`[mismatch] inertia`)")
    sigma: float = _g(0.0, "-", **_REL, doc="relative error of the plant's cavitation number "
                                            "σ (`[mismatch] sigma`)")
    cavitator_drag: float = _g(0.0, "-", **_REL,
                               doc="relative error of the plant's cavitator drag C_x0 "
                                   "(`[mismatch] cavitator_drag`)")
    fin_lift: float = _g(0.0, "-", **_REL, doc="relative error of the plant's fin chord, "
                                               "scaling fin lift and friction (`[mismatch] "
                                               "fin_lift`)")
    offset_depth_m: float = _g(0.0, "m", -5.0, 5.0, doc="the plant starts this much deeper "
                                                        "(same as `[offset] depth`)")
    offset_pitch_deg: float = _g(0.0, "deg", -5.0, 5.0,
                                 doc="the plant starts pitched up by this (`[offset] pitch`)")
    offset_speed_mps: float = _g(0.0, "m/s", -10.0, 10.0,
                                 doc="the plant starts this much faster (`[offset] speed`)")
    disturbances: tuple[ForcePulse, ...] = _g((), key="disturbance", cls=ForcePulse,
                                              kind="tables",
                                              doc="force pulses ([[disturbance]] tables)")
    noise_depth_m: float = _g(0.0, "m", 0.0, doc="std of the measured depth (y)")
    noise_speed_mps: float = _g(0.0, "m/s", 0.0, doc="std of the measured speed")
    noise_angle_deg: float = _g(0.0, "deg", 0.0, doc="std of the measured path angle and pitch")
    noise_rate_degps: float = _g(0.0, "deg/s", 0.0, doc="std of the measured pitch rate")
    seed: int = _g(1, "-", 0, doc="seed of the measurement noise")
    actuator_delay_s: float = _g(0.0, "s", 0.0, 0.5,
                                 doc="the fins follow the command this much later")
    # the actuators (guidance.plant.ActuatorModel): saturation at the dive's deflection and rate
    # bounds (on by default), a first-order lag [s] (0: none), command quantisation [deg] (0:
    # none)
    actuator_saturate: bool = _g(True, doc="the plant's fins and cavitator saturate at the "
                                           "deflection and rate bounds")
    # what a step without a new plan flies: "lqr" (the previous plan with the time-varying LQR
    # of its delay-aware linearisation and a Kalman filter of the unmodelled forcing,
    # guidance.policy) or "hold" (the previous plan open loop). "lqr" is the default: on a
    # forced 0.3 s failure (acceptance case) it held the plant within 1.0 mm / 0.090 deg of the
    # plan (held plan 0.80 mm / 0.128 deg), with noise 1.8 mm / 0.066 deg (held 4.0 mm / 0.195
    # deg; docs/guidance.md "3. Never open loop")
    fallback: str = _g("lqr", choices=("lqr", "hold"),
                       doc='a step without a new plan flies "lqr" (the previous plan with a '
                           'time-varying LQR, docs/guidance.md) or "hold" (the previous plan '
                           "open loop)")
    # s, the fallback's feedback period: below the control period an inner loop re-measures
    # and corrects this often (docs/guidance.md: with the delay-aware LQR 10 ms held the plant
    # within 1 cm / 0.1 deg of the plan over a forced 0.3 s failure, 50 ms did not)
    fallback_period: float = _g(0.01, "s", 0.001, 1.0, doc="the fallback's feedback period")
    # fault injection: steps starting in [start, start + duration) [s] get no new plan (tests)
    fail_windows: tuple = _g((), "s", kind="raw", allowed="[start_s, duration_s] pairs",
                             doc="fault injection: [start_s, duration_s] pairs in which steps "
                                 "get no new plan (tests)")
    # s, the loop stops here (status "missed", tests and diagnosis; None: at its end)
    stop_at_s: float | None = _g(None, "s", 0.0, 100.0, lo_open=True, optional=True,
                                 kind="real", doc='the loop stops here (status "missed"; tests '
                                                  "and diagnosis; unset: at its end)")
    actuator_lag_s: float = _g(0.0, "s", 0.0, 0.5,
                               doc="first-order lag of the actuators (0: none)")
    actuator_quantum_deg: float = _g(0.0, "deg", 0.0, 1.0, doc="command quantisation (0: none)")
    cavity: str = _g("delayed", choices=("delayed", "quasi-steady"),
                     doc='the planner in the loop: "delayed" or "quasi-steady"')
    plant_samples: int = _g(16, "-", 3, 200, doc="cavity samples of the plant simulator")
    depth_tol_m: float = _g(0.1, "m", 0.0, lo_open=True,
                            doc='"reached": end depth within this')
    pitch_tol_deg: float = _g(0.2, "deg", 0.0, lo_open=True,
                              doc='"reached": end pitch within this')
    deflection_tol_deg: float = _g(0.05, "deg", 0.0, lo_open=True,
                                   doc='"reached": end deflections within this of trim')
    time_tol: float = _g(0.03, "-", 0.0, lo_open=True,
                         doc='"reached" (time_reference = "nominal"): final time within this '
                             "fraction of the nominal optimum")
    # "reached" judges the time against the plant's own minimum time ("plant": the dive solved
    # with the plant's true parameters and start, an oracle per run; t <= (1 + plant_time_tol)
    # x that) or against the nominal optimum ("nominal": |t / t_nom - 1| <= time_tol, as before)
    time_reference: str = _g("plant", choices=("plant", "nominal"),
                             doc='"reached" judges the time against the plant\'s own minimum '
                                 'time ("plant", an oracle per run) or the nominal optimum '
                                 '("nominal")')
    plant_time_tol: float = _g(0.05, "-", 0.0, lo_open=True,
                               doc='"reached": final time at most (1 + this) x the plant\'s '
                                   "own minimum time")
    # every command (deflection and rate, the largest over the run) within its bound to this
    # (relative)
    command_tol: float = _g(0.01, "-", 0.0, lo_open=True,
                            doc='"reached": every command within its bound to this (relative)')
    max_time_factor: float = _g(1.5, "-", 1.0, 10.0, lo_open=True,
                                doc="the loop gives up after this x the nominal time")
    ipopt_tol: float = _g(1e-4, "-", 0.0, 1e-2, lo_open=True,
                          doc="IPOPT tolerance of the in-flight solves (measured: median 5 "
                              "iterations per step against 8 at 1e-6)")
    # model correction estimated from the loop's own prediction errors (docs/guidance.md):
    # "affine" (V', Theta', omega' += b + a alpha), "bias" (+= b) or "none"
    correction: str = _g("affine", choices=("affine", "bias", "none"),
                         doc="model correction from the loop's own prediction errors: "
                             '"affine" (V\', Θ\', ω\' += b + a α), "bias" (+= b) or "none"')
    correction_forgetting: float = _g(0.9, "-", 0.5, 1.0, doc="per control period, of the "
                                                              "recursive least squares")
    # s, the correction acts on the horizon with weight exp(-t / this) (None: constant)
    bias_time_s: float | None = _g(None, "s", 0.0, 100.0, lo_open=True, optional=True,
                                   kind="real", doc="the correction acts on the horizon with "
                                                    "weight exp(-t / this) (unset: constant)")
    # state estimate in front of the planner (docs/guidance.md "State filter"): "kalman" (one
    # scalar Kalman filter per measured state on the applied plan's prediction; with no
    # measurement noise configured its gain is 1, i.e. the measurement itself) or "none"
    estimator: str = _g("none", choices=("kalman", "none"),
                        doc='state estimate in front of the planner: "kalman" (a scalar '
                            'Kalman filter per measured state) or "none"')
    # std of the applied plan's one-period prediction error of the plant (the filter's process
    # noise): depth [m], speed [m/s], path angle and pitch [deg], pitch rate [deg/s]
    process_depth_m: float = _g(3e-4, "m", 0.0, lo_open=True,
                                doc="std of the applied plan's one-period prediction error of "
                                    "the depth (the filter's process noise)")
    process_speed_mps: float = _g(1e-3, "m/s", 0.0, lo_open=True, doc="the same for the speed")
    process_path_angle_deg: float = _g(5e-3, "deg", 0.0, lo_open=True,
                                       doc="the same for the path angle")
    process_pitch_deg: float = _g(0.05, "deg", 0.0, lo_open=True, doc="the same for the pitch")
    process_rate_degps: float = _g(1.0, "deg/s", 0.0, lo_open=True,
                                   doc="the same for the pitch rate")
    # the model correction's samples whose residual exceeds this many running standard
    # deviations are taken as a transient disturbance, not model error, and skipped -- unless
    # ``outlier_run`` of them come in a row (then the change persists: it is learned) (None: off)
    outlier_sigma: float | None = _g(4.0, "-", 1.0, 100.0, optional=True,
                                     doc="model-correction samples beyond this many running "
                                         "standard deviations are taken as a transient "
                                         "disturbance and skipped (unset: off)")
    outlier_run: int = _g(6, "-", 1, 100, doc="that many outliers in a row are a persistent "
                                              "change: learned")
    # compiled kernels of the horizon's NLP (C, cached on disk, docs/tdgpm.md; the first run on
    # a machine compiles them, ~8 s; without a C compiler the SX Functions stay). None: the
    # environment variable SUPERCAV_JIT decides
    jit: bool | None = _g(True, optional=True,
                          doc="compiled kernels of the horizon's NLP (C, cached; the first run "
                              "compiles them, ~8 s); unset: the environment variable "
                              "SUPERCAV_JIT decides")
    # s, IPOPT CPU cap of one in-flight solve attempt (None: none; a cap of 0.25 s made the
    # acceptance case fail 44 of 65 steps on the shared machine: failures cascade)
    max_solve_cpu_s: float | None = _g(None, "s", 0.0, 60.0, lo_open=True, optional=True,
                                       kind="real", doc="IPOPT CPU cap of one in-flight solve "
                                                        "attempt (unset: none)")
    # s, CPU budget of a whole in-flight step, attempt and retry together (None: none): the first
    # attempt gets min(this, max_solve_cpu_s), the retry what is left (in whole 10 ms, so that a
    # bounded number of IPOPT instances is made) and none when under 20 ms is left
    max_step_cpu_s: float | None = _g(None, "s", 0.0, 60.0, lo_open=True, optional=True,
                                      kind="real", doc="CPU budget of a whole in-flight step, "
                                                       "attempt and retry together (unset: "
                                                       "none)")
    # with max_step_cpu_s: keep one IPOPT iteration's CPU time (a running estimate) back from
    # the step's cap, so that no iteration starts that cannot end before the deadline
    predictive_cap: bool = _g(True, doc="with max_step_cpu_s: never start an IPOPT iteration "
                                        "that cannot finish before the deadline")
    # with max_step_cpu_s: the anytime re-solve. An attempt that runs out of its budget
    # (IPOPT's iteration or CPU cap) passes its last primal-dual iterate on: the next period's
    # attempt starts from it, shifted in time like a converged plan, with the new measured
    # state and past as parameters (no retry in between: the iterate is the continuation); the
    # command meanwhile is the last converged plan under the fallback. At most anytime_max
    # consecutive continuations, then the shifted converged plan again (docs/guidance.md
    # section 4)
    anytime: bool = _g(True, doc="with max_step_cpu_s: an attempt that runs out of its budget "
                                 "passes its last iterate on as the next attempt's warm start")
    # what the continuation re-solves: "shifted" (the iterate's trajectory shifted to now, the
    # new measured state and past as parameters) or "frozen" (the same NLP again, the iterate
    # exactly and the parameters it was made with: IPOPT resumes where it stopped; a plan that
    # converges is adopted with its start at the time its state was measured, the fallback's
    # feedback correcting the difference)
    anytime_resume: str = _g("shifted", choices=("shifted", "frozen"),
                             doc='the anytime continuation: "shifted" (to now, the new '
                                 'measurement) or "frozen" (the same NLP resumed, its plan '
                                 'started when its state was measured)')
    anytime_max: int = _g(10, "-", 1, 1000, doc="consecutive anytime continuations before the "
                                                "shifted converged plan is the warm start "
                                                "again")
    # IPOPT iteration cap of an in-flight attempt (unbounded cold retries ran up to 40 s)
    max_iter: int = _g(60, "-", 1, 10000, doc="IPOPT iteration cap of an in-flight attempt "
                                              "(unbounded cold retries ran up to 40 s)")
    # an in-flight attempt also stops at IPOPT's "acceptable" level: acceptable_tol on the
    # scaled optimality error, reached acceptable_iter times in a row, with the constraint
    # violation at most ipopt_tol (None: off)
    acceptable_tol: float | None = _g(None, "-", 0.0, 1.0, lo_open=True, optional=True,
                                      kind="real", doc="an in-flight attempt also stops at "
                                                       "IPOPT's acceptable level on this scaled "
                                                       "optimality error (unset: off)")
    acceptable_iter: int = _g(1, "-", 1, 100, doc="iterations in a row at acceptable_tol that "
                                                  "stop an in-flight attempt")
    # a failed in-flight attempt: "staged" (default) re-solves from the previous plan's own
    # prediction of now with the correction that plan was made with, then at the measured
    # state with that lagged correction, with half and with all of the new correction, and
    # flies the last of the measured-state stages that converged (campaign runs 0-5 + the
    # acceptance case: 143 of 492 steps failed against 211 of 487 with "continuation"; the
    # failing re-solves under noise are made infeasible by the new correction, the lagged one
    # solves them, docs/guidance.md); "continuation" re-solves as a continuation in the state
    # and past from that prediction to the measured state, in retry_continuation steps (the
    # default before); "none" holds the previous
    # plan; "uncorrected" retries once warm from the shift with the model correction off, "cold"
    # from a cold start (measured, docs/guidance.md: flying an uncorrected plan in the
    # mismatched plant spoils the state). When the retry fails too, the previous plan is held
    retry: str = _g("staged", choices=("uncorrected", "cold", "continuation", "staged",
                                              "none"),
                    doc='a failed in-flight attempt: "staged" (from the previous plan\'s '
                        'prediction and correction to the measured state and the new '
                        'correction), "continuation", "uncorrected", '
                        '"cold" or "none" (hold the previous plan); docs/guidance.md "When a '
                        'solve fails"')
    # J = t_f + rate_weight x integral of the squared normalised deflection rates (0: none)
    rate_weight: float = _g(0.0, "-", 0.0, 1.0, doc="J = t_f + rate_weight x integral of the "
                                                    "squared normalised deflection rates (0: "
                                                    "none)")
    # the planner uses the model correction shrunk by its confidence (b * s^2 / (s^2 + var),
    # s the prior scale, var the estimate's variance from the measurement noise; a no-op
    # without measurement noise; docs/guidance.md "Planning on a confident correction")
    correction_shrink: bool = _g(True, doc="plan on the model correction shrunk by its "
                                           "confidence (docs/guidance.md \"Planning on a "
                                           "confident correction\")")
    # steps of the in-flight continuation retry (retry = "continuation")
    retry_continuation: int = _g(2, "-", 1, 20, doc="steps of the in-flight continuation retry "
                                                    '(retry = "continuation")')
    # the shrink's variance divided by the effective number of samples, min(samples,
    # 1 / (1 - correction_forgetting)): the measurement noise of consecutive one-period
    # prediction errors telescopes (measured, not the default: docs/guidance.md "Planning on a
    # confident correction")
    shrink_telescoped: bool = _g(False, doc="the shrink's variance divided by the effective "
                                            "number of samples (measured, not the default)")
    # the campaign turns it off: its rows hold no open-loop column, and the replay of the whole
    # dive was 80 % of the CPU of a run stopped after one period
    open_loop_replay: bool = _g(True, doc="fly the nominal plan open loop in the same plant for "
                                          "comparison (GuidanceResult.open_loop)")
    # the engine's Bernstein bounds on the deflection states between the nodes (exact: the
    # plan's deflections respect their bounds everywhere, so the margin need not cover the
    # overshoot between the nodes)
    bound_deflections: bool = _g(False, doc="the horizon's deflections held inside their bounds "
                                            "everywhere (Bernstein coefficients, exact)")
    # the in-flight step: "ipopt" (IPOPT to convergence, with the retries) or "rti" (the
    # engine's real-time iteration: ONE exact-Hessian SQP step warm from the shifted plan, no
    # retry; a step whose QP fails flies the fallback; the pre-launch plan is IPOPT's)
    step_method: str = _g("ipopt", choices=("ipopt", "rti"),
                          doc='the in-flight step: "ipopt" (to convergence, with the retries) '
                              'or "rti" (one SQP step, warm from the shifted plan)')

    def __post_init__(self):
        F.check(self)
        br = self.breaks
        if br[0] != 0.0 or br[-1] != 1.0 or len(br) < 2 or \
                any(b <= a for a, b in zip(br[:-1], br[1:], strict=False)):
            raise ValueError(f"breaks: must increase strictly from 0 to 1 (got {list(br)})")
        nd = (self.nodes,) * (len(br) - 1) if isinstance(self.nodes, int) else self.nodes
        if len(nd) != len(br) - 1:
            raise ValueError(f"nodes: must be an integer in [2, 40] or one per segment "
                             f"({len(br) - 1}) (got {self.nodes!r})")
        try:
            fw = tuple((float(a), float(d)) for a, d in self.fail_windows)
        except (TypeError, ValueError):
            raise ValueError("fail_windows: must be [start_s, duration_s] pairs "
                             f"(got {V.show(self.fail_windows)})") from None
        object.__setattr__(self, "fail_windows", fw)


#: the tables of a guidance file that set top-level fields (supercav.fields.read)
GuidanceConfig.__file_aliases__ = {
    "mismatch": ({k: k for k in MISMATCH_KEYS}, _relative),
    "offset": {k: v[0] for k, v in OFFSET_KEYS.items()},
}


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
    """A GuidanceConfig from a plain dict (e.g. parsed TOML) by the one settings reader
    (supercav.fields.read): field names as keys, plus tables ``[mismatch]`` (mass, inertia,
    sigma, cavitator_drag, fin_lift: relative, "+5%" or 0.05), ``[offset]`` (depth m, pitch
    deg, speed m/s) and ``[[disturbance]]`` (start_s, duration_s, force_y_N, force_x_N).
    Unknown keys and bad values raise one ValueError ``key: ...`` naming them."""
    return F.read(GuidanceConfig, data, "", base=GuidanceConfig() if base is None else base)


def load_guidance_config(path, base: GuidanceConfig | None = None) -> GuidanceConfig:
    """Read a TOML guidance configuration (see :func:`guidance_config_from_dict`); errors as
    ``FILE: key: ...``."""
    return F.load(path, lambda t: guidance_config_from_dict(t, base), "guidance config file")


# ------------------------------------------------------------------------------------------
# the campaign file ([dive], [guidance], [monte_carlo]; guidance.campaign)
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CampaignDive:
    """``[dive]`` of a campaign file: the nominal dive every run flies."""

    depth: float = _g(20.0, "m", 0.0, 100.0, lo_open=True, doc="depth change of the dive")
    speed: float | None = _g(None, "m/s", 40.0, 150.0, optional=True, kind="real",
                             doc="start (trim) speed (unset: the dive's default, 85 m/s)")

    def __post_init__(self):
        F.check(self, "dive.")


def _spread(doc: str, unit: str = "-", lo: float | None = None, hi: float | None = None):
    return _g(None, unit, lo, hi, kind="spread", optional=True, doc=doc)


@dataclass(frozen=True)
class MismatchSpread:
    """``[monte_carlo.mismatch]``: relative plant errors drawn uniformly per run."""

    mass: tuple | None = _spread("mass m", "-", -0.5, 0.5)
    inertia: tuple | None = _spread("pitch inertia I_z", "-", -0.5, 0.5)
    sigma: tuple | None = _spread("cavitation number σ", "-", -0.5, 0.5)
    cavitator_drag: tuple | None = _spread("cavitator drag coefficient C_x0", "-", -0.5, 0.5)
    fin_lift: tuple | None = _spread("fin chord (lift and friction drag together)", "-",
                                     -0.5, 0.5)

    def __post_init__(self):
        F.check(self, "monte_carlo.mismatch.")


@dataclass(frozen=True)
class OffsetSpread:
    """``[monte_carlo.offset]``: the plant's start off the plan, drawn uniformly per run."""

    depth: tuple | None = _spread("deeper", "m")
    pitch: tuple | None = _spread("nose up", "deg")
    speed: tuple | None = _spread("faster", "m/s")

    def __post_init__(self):
        F.check(self, "monte_carlo.offset.")


@dataclass(frozen=True)
class NoiseStd:
    """``[monte_carlo.noise]``: the measurement noise of every run (standard deviations)."""

    depth_m: float | None = _g(None, "m", 0.0, optional=True, kind="real",
                               doc="std of the measured depth")
    speed_mps: float | None = _g(None, "m/s", 0.0, optional=True, kind="real",
                                 doc="std of the measured speed")
    angle_deg: float | None = _g(None, "deg", 0.0, optional=True, kind="real",
                                 doc="std of the measured path angle and pitch")
    rate_degps: float | None = _g(None, "deg/s", 0.0, optional=True, kind="real",
                                  doc="std of the measured pitch rate")

    def __post_init__(self):
        F.check(self, "monte_carlo.noise.")


@dataclass(frozen=True)
class PulseDraw:
    """``[monte_carlo.pulse]``: a vertical force pulse in a fraction of the runs."""

    probability: float = _g(0.0, "-", 0.0, 1.0, doc="fraction of the runs with the pulse")
    force_y_N: float = _g(0.0, "N", doc="vertical force (up)")
    duration_s: float = _g(0.2, "s", 0.0, lo_open=True, doc="its length")
    window_s: tuple[float, ...] = _g((0.5, 2.5), "s", 0.0, allowed="[start, end], start <= end",
                                     doc="its start, uniform in this window")

    def __post_init__(self):
        F.check(self, "monte_carlo.pulse.")
        w = self.window_s
        if len(w) != 2 or w[1] < w[0]:
            raise ValueError(f"monte_carlo.pulse.window_s: must be [start, end] with "
                             f"start <= end (got {list(w)})")


@dataclass(frozen=True)
class MonteCarlo:
    """``[monte_carlo]``: how many runs, the seed, the distributions of the draws."""

    runs: int = _g(20, "-", 1, 100000, doc="number of runs")
    seed: int = _g(1, "-", 0, doc="run i draws from numpy.random.default_rng([seed, i])")
    mismatch: MismatchSpread = _g(default_factory=MismatchSpread, cls=MismatchSpread,
                                  doc="the [monte_carlo.mismatch] table")
    offset: OffsetSpread = _g(default_factory=OffsetSpread, cls=OffsetSpread,
                              doc="the [monte_carlo.offset] table")
    noise: NoiseStd = _g(default_factory=NoiseStd, cls=NoiseStd,
                         doc="the [monte_carlo.noise] table")
    pulse: PulseDraw | None = _g(None, cls=PulseDraw, optional=True, kind="table",
                                 doc="the [monte_carlo.pulse] table (unset: no pulse)")

    def __post_init__(self):
        F.check(self, "monte_carlo.")


@dataclass(frozen=True)
class CampaignFile:
    """A campaign file: ``[dive]``, ``[guidance]`` (a guidance configuration) and
    ``[monte_carlo]`` (guidance.campaign.campaign_spec_from_dict makes the CampaignSpec)."""

    dive: CampaignDive = _g(default_factory=CampaignDive, cls=CampaignDive, doc="[dive]")
    guidance: GuidanceConfig = _g(default_factory=GuidanceConfig, cls=GuidanceConfig,
                                  doc="[guidance]")
    monte_carlo: MonteCarlo = _g(default_factory=MonteCarlo, cls=MonteCarlo,
                                 doc="[monte_carlo]")


def read_campaign_file(data: Any) -> CampaignFile:
    """The campaign file's tables, each value checked (the one settings reader)."""
    return F.read(CampaignFile, data, "")


def plant_params(dive: DiveConfig, gcfg: GuidanceConfig):
    """The plant's VehicleParams: the planner's with the relative errors of ``gcfg``."""
    p = dive.params
    kw = {fname: getattr(p, fname) * (1.0 + getattr(gcfg, key))
          for key, fname in MISMATCH_KEYS.items() if getattr(gcfg, key) != 0.0}
    return replace(p, **kw) if kw else p

