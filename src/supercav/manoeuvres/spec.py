"""Manoeuvre specs: the start, one or more phases with end conditions, bounds and path
constraints, and one objective over the whole manoeuvre (issue 11). Read from TOML by
:func:`load_spec` / :func:`spec_from_dict`; solved by ``supercav.manoeuvres.library``.

Conventions (docs/manoeuvres.md): ``depth`` is metres *below the start point* (positive down,
``depth = -10`` is a 10 m climb), ``x`` metres ahead of the start. An end condition is a number
(fixed), a ``[lo, hi]`` pair (range) or absent (free); the deflections may also be ``"trim"``
(the start's trim value) or ``"end_trim"`` (the trim at the phase's fixed end speed). The
start is level trim flight, or a given state with its past (:class:`StartState`); thrust is the
constant trim thrust or a bounded control with a rate limit (:class:`ThrustControl`). Angles
are given in degrees (``_deg`` keys), rates in deg/s
(``_degps``), radians inside. Every bad value raises one ValueError naming its field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .. import _validate as V
from .. import fields as F
from ..vehicle.states import State
from .config import DiveBounds, DiveConfig, config_from_dict

__all__ = ["EndCondition", "PathLimits", "PhaseSpec", "ManoeuvreSpec", "ThrustControl",
           "StartState",
           "spec_from_dict", "load_spec", "END_KEYS", "OBJECTIVES", "dive_spec", "THRUST"]

_DEG = math.pi / 180.0
_s = F.setting  # the settings metadata helper (supercav.fields)
OBJECTIVES = ("min_time", "min_effort", "mix", "max_final_speed")
#: state index of the thrust when it is a control ([controls] thrust): after the deflections
THRUST = State.THRUST
# end-condition key in a file -> (state index, factor to SI, unit shown, range allowed in SI)
END_KEYS = {
    "x": (State.X, 1.0, "m", (0.0, 1.0e4)),
    "depth": (State.Y, 1.0, "m", (-1.0e3, 1.0e3)),
    "speed": (State.V, 1.0, "m/s", (1.0, 300.0)),
    "path_angle_deg": (State.GAMMA, _DEG, "deg", (-45 * _DEG, 45 * _DEG)),
    "pitch_deg": (State.PITCH, _DEG, "deg", (-45 * _DEG, 45 * _DEG)),
    "omega_degps": (State.OMEGA, _DEG, "deg/s", (-180 * _DEG, 180 * _DEG)),
    "delta_N_deg": (State.DELTA_N, _DEG, "deg", (-10 * _DEG, 10 * _DEG)),
    "delta_F_deg": (State.DELTA_F, _DEG, "deg", (-10 * _DEG, 10 * _DEG)),
    "thrust_N": (THRUST, 1.0, "N", (0.0, 1.0e6)),  # only with [controls] thrust
}
_TRIMMABLE = (State.DELTA_N, State.DELTA_F, THRUST)


@dataclass(frozen=True)
class EndCondition:
    """One end condition in SI: ``lo == hi`` fixed, ``lo < hi`` a range, ``trim`` = the start's
    trim value, ``end_trim`` = the level trim at the phase's fixed end speed (deflections and
    thrust only)."""

    lo: float
    hi: float
    trim: bool = False
    end_trim: bool = False


def _end_condition(key: str, value: Any, prefix: str) -> EndCondition:
    idx, factor, unit, (lo, hi) = END_KEYS[key]
    name = prefix + key
    if value in ("trim", "end_trim"):
        if idx not in _TRIMMABLE:
            raise ValueError(f"{name}: {value!r} is allowed for delta_N_deg / delta_F_deg / "
                             f"thrust_N only")
        return EndCondition(0.0, 0.0, trim=value == "trim", end_trim=value == "end_trim")
    if isinstance(value, list):
        if len(value) != 2:
            raise ValueError(f"{name}: must be a number or a [lo, hi] pair (got {value!r})")
        a = V.real(value[0], name + "[0]", lo / factor, hi / factor, unit) * factor
        b = V.real(value[1], name + "[1]", lo / factor, hi / factor, unit) * factor
        if a > b:
            raise ValueError(f"{name}: must be [lo, hi] with lo <= hi (got {value!r})")
        return EndCondition(a, b)
    v = V.real(value, name, lo / factor, hi / factor, unit) * factor
    return EndCondition(v, v)


def _points(value: Any, name: str) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list) or len(value) < 2:
        raise ValueError(f"{name}: must be a list of at least two [x_m, depth_m] points")
    pts = []
    for j, pt in enumerate(value):
        if not isinstance(pt, list) or len(pt) != 2:
            raise ValueError(f"{name}[{j}]: must be an [x_m, depth_m] pair (got {pt!r})")
        pts.append((V.real(pt[0], f"{name}[{j}][0]", -1.0e4, 1.0e4, "m"),
                    V.real(pt[1], f"{name}[{j}][1]", -1.0e3, 1.0e3, "m")))
    for j in range(1, len(pts)):
        if pts[j][0] <= pts[j - 1][0]:
            raise ValueError(f"{name}[{j}][0]: must be > {name}[{j - 1}][0] (x strictly "
                             f"increasing), got {pts[j][0]:g} after {pts[j - 1][0]:g}")
    return tuple(pts)


@dataclass(frozen=True)
class PathLimits:
    """Path constraints of one phase: ``floor`` depth(x) <= f(x) (terrain / an obstacle below),
    ``ceiling`` depth(x) >= g(x) (above), both piecewise linear through (x_m, depth_m) points
    and constant beyond the end points; ``h0_max`` the no-contact limit on the transom
    immersion h0 (``supercav.vehicle.loads(...).h0``, with the delayed cavity), held through
    the contact integral state (``contact_limit = "integral"``) or pointwise at the nodes and
    the bound points (``"pointwise"``: both wall sides, h_b = +-e_T + R - R_cT <= h0_max);
    ``h0_min`` a pointwise planing limit, the immersion into ``planing_wall`` ("lower": the hull
    bottom on the lower wall, h_+ = e_T + R - R_cT; "upper": h_-) at least h0_min; pitch and
    angle-of-attack limits are the phase's ``bounds`` (pitch_max, alpha_max)."""

    floor: tuple[tuple[float, float], ...] = _s(
        (), "m", kind="raw", parse=lambda v, name, cur: _points(v, name),
        allowed="[[x_m, depth_m], ...], x increasing", doc="depth(x) <= this piecewise linear "
        "floor (terrain, an obstacle below), constant beyond the end points")
    ceiling: tuple[tuple[float, float], ...] = _s(
        (), "m", kind="raw", parse=lambda v, name, cur: _points(v, name),
        allowed="[[x_m, depth_m], ...], x increasing", doc="depth(x) >= this piecewise linear "
        "ceiling (above)")
    h0_max: float | None = _s(None, "m", 0.0, 0.1, optional=True, kind="real",
                              doc="transom immersion limit (0: never touch the cavity wall)")
    h0_min: float | None = _s(None, "m", 0.0, 0.1, lo_open=True, optional=True, kind="real",
                              allowed="<= h0_max", doc="planing: the tail at least this deep "
                                                       "in planing_wall")
    contact_limit: str = _s("integral", choices=("integral", "pointwise"),
                            doc="how h0_max is held: through the contact integral state or "
                                "pointwise at the nodes and bound points")
    planing_wall: str = _s("lower", choices=("lower", "upper"),
                           doc="the wall h0_min refers to")

    def __post_init__(self):
        F.check(self, "path.")

    @property
    def pointwise(self) -> bool:
        """Immersion limits as (past-reading) path constraints."""
        return self.h0_min is not None or (self.h0_max is not None
                                           and self.contact_limit == "pointwise")


@dataclass(frozen=True)
class ThrustControl:
    """Thrust as a bounded control with a rate limit (``[controls] thrust``): the thrust T [N]
    becomes a state between ``min_N`` and ``max_N`` driven by its rate dT/dt [N/s], a control
    bounded by +-``rate_max_N_s``; it starts at the start's trim thrust. Absent: the paper's
    constant trim thrust."""

    min_N: float = _s(0.0, "N", 0.0, 1.0e6, allowed="< max_N", doc="least thrust")
    max_N: float = _s(0.0, "N", 0.0, 1.0e6, lo_open=True, required=True, doc="largest thrust")
    rate_max_N_s: float = _s(0.0, "N/s", 0.0, 1.0e8, lo_open=True, required=True,
                             doc="|dT/dt|, the thrust rate bound")

    def __post_init__(self):
        F.check(self, "controls.thrust.")
        if self.min_N >= self.max_N:
            raise ValueError(f"controls.thrust.min_N: must be < max_N = {self.max_N:g} N "
                             f"(got {self.min_N:g})")


def _thrust_from_dict(data: Any) -> ThrustControl:
    return F.read(ThrustControl, data, "controls.thrust.")


@dataclass(frozen=True)
class StartState:
    """A given start state (``[start] state``, SI / rad; None = the level trim value; without
    thrust control a given ``thrust`` is the constant thrust of the whole manoeuvre) and its
    past (``[start] past``): ``past`` None is the steady straight track through the start point
    at the start speed, path angle and pitch (omega 0: for a level trim start the trim flight,
    the default); else samples (t_s, x, depth, V, Theta, theta, omega) with t_s increasing to 0,
    x / depth relative to the start point (the last sample is the start point), linear between
    the samples and constant before the first."""

    path_angle: float = 0.0
    pitch: float = 0.0
    omega: float = 0.0
    delta_N: float | None = None
    delta_F: float | None = None
    thrust: float | None = None
    past: tuple[tuple[float, ...], ...] | None = None  # 7 columns, each a tuple over the samples


_STATE_KEYS = {"path_angle_deg": ("path_angle", _DEG, "deg", 45.0),
               "pitch_deg": ("pitch", _DEG, "deg", 45.0),
               "omega_degps": ("omega", _DEG, "deg/s", 180.0),
               "delta_N_deg": ("delta_N", _DEG, "deg", 10.0),
               "delta_F_deg": ("delta_F", _DEG, "deg", 10.0),
               "thrust_N": ("thrust", 1.0, "N", 1.0e6)}
_PAST_COLUMNS = ("t_s", "x_m", "depth_m", "speed_mps", "path_angle_deg", "pitch_deg",
                 "omega_degps")


def _past_from_dict(data: Any) -> tuple[tuple[float, ...], ...]:
    if not isinstance(data, dict):
        raise ValueError('start.past must be "steady" or a table of samples '
                         f'({", ".join(_PAST_COLUMNS)})')
    for key in data:
        if key not in _PAST_COLUMNS:
            raise ValueError(f"start.past.{key}: unknown key (allowed: "
                             f"{', '.join(_PAST_COLUMNS)})")
    for key in _PAST_COLUMNS:
        if key not in data:
            raise ValueError(f"start.past.{key}: must be given (a list, one value per sample)")
    n = None
    cols = []
    limits = {"t_s": (-10.0, 0.0), "x_m": (-1.0e4, 1.0e4), "depth_m": (-1.0e3, 1.0e3),
              "speed_mps": (1.0, 300.0), "path_angle_deg": (-45.0, 45.0),
              "pitch_deg": (-45.0, 45.0), "omega_degps": (-180.0, 180.0)}
    for key in _PAST_COLUMNS:
        v = data[key]
        if not isinstance(v, list) or len(v) < 2:
            raise ValueError(f"start.past.{key}: must be a list of at least two numbers")
        if n is None:
            n = len(v)
        elif len(v) != n:
            raise ValueError(f"start.past.{key}: must have {n} values (as start.past.t_s), got "
                             f"{len(v)}")
        lo, hi = limits[key]
        unit = {"t_s": "s", "x_m": "m", "depth_m": "m", "speed_mps": "m/s",
                "omega_degps": "deg/s"}.get(key, "deg")
        col = [V.real(x, f"start.past.{key}[{j}]", lo, hi, unit) for j, x in enumerate(v)]
        factor = _DEG if key.endswith(("_deg", "_degps")) else 1.0
        cols.append(tuple(c * factor for c in col))
    t = cols[0]
    for j in range(1, len(t)):
        if t[j] <= t[j - 1]:
            raise ValueError(f"start.past.t_s[{j}]: must be > start.past.t_s[{j - 1}] (times "
                             f"strictly increasing), got {t[j]:g} after {t[j - 1]:g}")
    if t[-1] != 0.0:
        raise ValueError(f"start.past.t_s[{len(t) - 1}] (the last sample) must be 0 (the start), "
                         f"got {t[-1]:g}")
    # the start point is the last sample: x and depth relative to it
    cols[1] = tuple(x - cols[1][-1] for x in cols[1])
    cols[2] = tuple(d - cols[2][-1] for d in cols[2])
    return tuple(cols)


def _start_from_dict(start: dict) -> tuple[dict, StartState | None]:
    """(DiveConfig keywords, StartState or None) of the [start] table."""
    for key in start:
        if key not in ("depth", "speed", "state", "past"):
            raise ValueError(f"start.{key}: unknown key (allowed: depth, speed, state, past)")
    kw: dict[str, Any] = {}
    if "depth" in start:
        kw["y0"] = -V.real(start["depth"], "start.depth", 0.0, 1.0e4, "m", lo_open=True)
    if "speed" in start:
        kw["speed"] = V.real(start["speed"], "start.speed", 0.0, 300.0, "m/s", lo_open=True)
    if "state" not in start and "past" not in start:
        return kw, None
    state = start.get("state", {})
    if not isinstance(state, dict):
        raise ValueError("start.state: must be a table (path_angle_deg, pitch_deg, omega_degps, "
                         "delta_N_deg, delta_F_deg, thrust_N)")
    st: dict[str, Any] = {}
    for key, value in state.items():
        if key not in _STATE_KEYS:
            bare = {"path_angle": "path_angle_deg", "pitch": "pitch_deg", "omega": "omega_degps",
                    "delta_N": "delta_N_deg", "delta_F": "delta_F_deg"}.get(key)
            hint = f" (angles in degrees: use start.state.{bare})" if bare else ""
            extra = (" (the start speed is start.speed, the depth start.depth)"
                     if key in ("speed", "depth", "x") else "")
            raise ValueError(f"start.state.{key}: unknown key (allowed: "
                             f"{', '.join(_STATE_KEYS)}){hint}{extra}")
        name, factor, unit, lim = _STATE_KEYS[key]
        lo = 0.0 if key == "thrust_N" else -lim
        st[name] = V.real(value, f"start.state.{key}", lo, lim, unit) * factor
    past = start.get("past", "steady")
    if past == "steady":
        return kw, StartState(**st)
    cols = _past_from_dict(past)
    for key in ("path_angle_deg", "pitch_deg", "omega_degps"):
        if key in state:
            raise ValueError(f"start.state.{key} is given by the last sample of start.past "
                             f"(remove one of them)")
    v_end = cols[3][-1]
    if "speed" in kw and abs(kw["speed"] - v_end) > 1e-9 * v_end:
        raise ValueError(f"start.speed must equal the last sample of start.past.speed_mps "
                         f"({v_end:g} m/s), got {kw['speed']:g}")
    kw["speed"] = v_end
    st.update(path_angle=cols[4][-1], pitch=cols[5][-1], omega=cols[6][-1])
    return kw, StartState(past=cols, **st)


@dataclass(frozen=True)
class PhaseSpec:
    """One phase: end conditions (state index -> EndCondition), bounds, path constraints."""

    end: tuple[tuple[int, EndCondition], ...]
    bounds: DiveBounds = field(default_factory=DiveBounds)
    path: PathLimits = field(default_factory=PathLimits)
    duration_min: float = 0.0  # s, the phase lasts at least this long (0: any length > 0)

    @property
    def contact(self) -> bool:
        """The no-contact limit through the contact integral state."""
        return self.path.h0_max is not None and self.path.contact_limit == "integral"

    def end_of(self, idx: int) -> EndCondition | None:
        return dict(self.end).get(idx)


@dataclass(frozen=True)
class ManoeuvreSpec:
    """A whole manoeuvre. ``base`` carries the start (``y0``, ``speed``), the vehicle and the
    solver settings (``nodes``, ``samples``, ``contact_width``, ``cavity``, ``ipopt``,
    ``acceptance``) as a DiveConfig in the rate formulation; ``mesh`` is "paper" (one global
    segment of ``nodes[k]`` per phase and stage), "segments" (``nodes[0]`` global, then
    ``fine_segments`` x 5 nodes per phase with the bounds also at points inside every
    segment, library.BOUND_POINTS) or "auto" (one phase only: the "segments" stages, then the
    hp-adaptive mesh of supercav.tdgpm.adaptive from the fine stage, to ``tolerance`` in at
    most ``mesh_iterations`` solves)."""

    name: str
    phases: tuple[PhaseSpec, ...]
    base: DiveConfig = field(default_factory=DiveConfig)
    objective: str = "min_time"
    time_weight: float = 1.0
    effort_weight: float = 0.0
    # J += regularization x the normalised rate effort, whatever the objective (0: none; see
    # docs/manoeuvres.md "Objective": makes singular / bang-bang arcs regular)
    regularization: float = 0.0
    mesh: str = "segments"
    fine_segments: int = 8
    tolerance: float = 5e-3  # mesh = "auto": the adaptive mesh's relative error per segment
    mesh_iterations: int = 15  # mesh = "auto": at most this many adaptive solves
    thrust: ThrustControl | None = None  # None: the paper's constant trim thrust
    start: StartState | None = None  # None: level trim flight at base.y0, base.speed
    # "dive": the paper's dive (dive_spec; not a TOML key): one phase whose end depth, deflection
    # and rate bounds are runtime parameters (DivePlanner.solve), the dive's y bounds and guess
    # rule, the box formulation allowed (manoeuvres/builder.py)
    preset: str = ""

    def __post_init__(self):
        V.integer(self.fine_segments, "fine_segments", 1, 24)
        if not self.phases:
            raise ValueError("phase: at least one [[phase]] is needed")
        V.choice(self.objective, "objective", OBJECTIVES)
        V.choice(self.mesh, "mesh", ("paper", "segments", "auto"))
        object.__setattr__(self, "tolerance",
                           V.real(self.tolerance, "tolerance", 1e-6, 0.1, ""))
        V.integer(self.mesh_iterations, "mesh_iterations", 1, 40)
        if self.mesh == "auto" and len(self.phases) > 1:
            raise ValueError(f"mesh = 'auto' needs one phase (the adaptive mesh is single-phase), "
                             f"got {len(self.phases)}; use mesh = 'segments'")
        tw = V.real(self.time_weight, "time_weight", 0.0, 1.0e6, "")
        ew = V.real(self.effort_weight, "effort_weight", 0.0, 1.0e6, "")
        if self.objective == "min_time":
            tw, ew = 1.0, 0.0
        elif self.objective == "min_effort":
            tw, ew = 0.0, 1.0
        elif self.objective == "max_final_speed":
            tw, ew = 0.0, 0.0
            c = self.phases[-1].end_of(State.V)
            if c is not None and c.lo == c.hi:
                raise ValueError(f"objective = 'max_final_speed' needs a free or bounded final "
                                 f"speed, but phase[{len(self.phases) - 1}].end.speed is fixed")
        elif tw + ew <= 0.0:
            raise ValueError("time_weight + effort_weight must be > 0 for objective = 'mix'")
        object.__setattr__(self, "time_weight", tw)
        object.__setattr__(self, "effort_weight", ew)
        if tw > 0.0 and ew == 0.0 and \
                all(q.bounds.tf_min == q.bounds.tf_max for q in self.phases):
            raise ValueError(f"objective = '{self.objective}' minimises the final time, but "
                             f"every phase's bounds.tf_min = tf_max fixes it (use min_effort, "
                             f"mix or max_final_speed with a fixed final time)")
        object.__setattr__(self, "regularization",
                           V.real(self.regularization, "regularization", 0.0, 1.0, ""))
        V.choice(self.preset, "preset", ("", "dive"))
        if self.preset == "dive" and (len(self.phases) > 1 or self.thrust is not None
                                      or self.start is not None
                                      or any(ph.contact for ph in self.phases)):
            raise ValueError("preset = 'dive' is one phase from level trim without thrust "
                             "control or contact limits (dive_spec)")
        if self.base.formulation != "rate" and self.preset != "dive":
            raise ValueError("formulation must be 'rate' in a manoeuvre spec")
        for k, ph in enumerate(self.phases):
            if self.thrust is None and ph.end_of(THRUST) is not None:
                raise ValueError(f"phase[{k}].end.thrust_N needs thrust as a control "
                                 f"([controls] thrust = {{min_N, max_N, rate_max_N_s}})")
            if self.thrust is not None:
                c = ph.end_of(THRUST)
                if c is not None and not (c.trim or c.end_trim) and not (
                        self.thrust.min_N <= c.lo and c.hi <= self.thrust.max_N):
                    raise ValueError(f"phase[{k}].end.thrust_N must lie in [controls.thrust."
                                     f"min_N, max_N] = [{self.thrust.min_N:g}, "
                                     f"{self.thrust.max_N:g}] N")
            if any(c.end_trim for _, c in ph.end):
                c = ph.end_of(State.V)
                if c is None or c.lo != c.hi:
                    raise ValueError(f"phase[{k}].end: 'end_trim' needs a fixed end speed "
                                     f"(phase[{k}].end.speed = a number)")
        st = self.start
        if st is not None and st.thrust is not None and self.thrust is not None:
            if not self.thrust.min_N <= st.thrust <= self.thrust.max_N:
                raise ValueError(f"start.state.thrust_N must lie in [controls.thrust.min_N, "
                                 f"max_N] = [{self.thrust.min_N:g}, {self.thrust.max_N:g}] N")
        if st is not None:
            b = self.phases[0].bounds
            for name, v, lim in (("path_angle_deg", st.path_angle, b.pitch_max),
                                 ("pitch_deg", st.pitch, b.pitch_max),
                                 ("omega_degps", st.omega, b.omega_max),
                                 ("delta_N_deg", st.delta_N, b.delta_N_max),
                                 ("delta_F_deg", st.delta_F, b.delta_F_max)):
                if v is not None and abs(v) > lim * (1 + 1e-12):
                    raise ValueError(f"start.state.{name} must lie within phase[0].bounds "
                                     f"(|value| <= {lim / _DEG:g}), got {v / _DEG:g}")
            if not b.speed_min <= self.base.speed <= b.speed_max:
                raise ValueError(f"start.speed must lie in phase[0].bounds [speed_min, "
                                 f"speed_max] = [{b.speed_min:g}, {b.speed_max:g}] m/s")
            if st.past is not None:
                need = 2.0 * self.base.params.L / b.speed_min
                if st.past[0][0] > -need:
                    raise ValueError(f"start.past.t_s[0] must be <= {-need:.4g} s (the cavity "
                                     f"memory 2 L / speed_min), got {st.past[0][0]:g}")
        if self.phases[-1].end_of(State.Y) is None:
            raise ValueError(f"phase[{len(self.phases) - 1}].end.depth must be given in the "
                             f"last phase")


_PHASE_KEYS = ("end", "bounds", "path", "duration_min_s")
_TOP_KEYS = ("name", "objective", "time_weight", "effort_weight", "regularization", "mesh",
             "fine_segments", "tolerance", "mesh_iterations", "vehicle", "start", "solver",
             "phase", "controls")


def _phase_from_dict(data: Any, k: int, base_bounds: DiveBounds) -> PhaseSpec:
    prefix = f"phase[{k}]."
    if not isinstance(data, dict):
        raise ValueError(f"phase[{k}]: must be a table")
    for key in data:
        if key not in _PHASE_KEYS:
            raise ValueError(f"{prefix}{key}: unknown key (allowed: {', '.join(_PHASE_KEYS)})")
    end = data.get("end", {})
    if not isinstance(end, dict):
        raise ValueError(f"{prefix}end: must be a table")
    conds = []
    for key, value in end.items():
        if key not in END_KEYS:
            bare = {"path_angle": "path_angle_deg", "pitch": "pitch_deg", "omega": "omega_degps",
                    "delta_N": "delta_N_deg", "delta_F": "delta_F_deg"}.get(key)
            hint = f" (angles in degrees: use {prefix}end.{bare})" if bare else ""
            raise ValueError(f"{prefix}end.{key}: unknown key (allowed: "
                             f"{', '.join(END_KEYS)}){hint}")
        conds.append((END_KEYS[key][0], _end_condition(key, value, prefix + "end.")))
    bounds = base_bounds
    if "bounds" in data:
        bounds = F.read(DiveBounds, data["bounds"], prefix + "bounds.", base=base_bounds)
    kw = F.read_kw(PathLimits, data.get("path", {}), prefix + "path.")
    if "h0_min" in kw and kw.get("h0_max") is not None and kw["h0_max"] < kw["h0_min"]:
        raise ValueError(f"{prefix}path.h0_max: must be >= h0_min = {kw['h0_min']:g} m (got "
                         f"{kw['h0_max']:g})")
    limits = PathLimits(**kw)
    dmin = 0.0
    if "duration_min_s" in data:
        dmin = V.real(data["duration_min_s"], prefix + "duration_min_s", 0.0, 100.0, "s")
    return PhaseSpec(end=tuple(sorted(conds)), bounds=bounds, path=limits, duration_min=dmin)


def spec_from_dict(data: Any, name: str = "manoeuvre") -> ManoeuvreSpec:
    """A ManoeuvreSpec from a parsed TOML table (format: docs/manoeuvres.md)."""
    if not isinstance(data, dict):
        raise ValueError("the manoeuvre spec must be a table of keys")
    for key in data:
        if key not in _TOP_KEYS:
            raise ValueError(f"{key}: unknown key (allowed: {', '.join(_TOP_KEYS)})")
    start = data.get("start", {})
    if not isinstance(start, dict):
        raise ValueError("start: must be a table")
    start_kw, start_state = _start_from_dict(start)
    solver = data.get("solver", {})
    if not isinstance(solver, dict):
        raise ValueError("solver: must be a table")
    for key in ("depth", "y0", "speed", "formulation", "final_speed", "mesh", "guess"):
        if key in solver:
            raise ValueError(f"solver.{key} is not a solver setting here (start.depth, "
                             f"start.speed and the [[phase]] tables define the manoeuvre)")
    base = config_from_dict(dict(solver), DiveConfig(formulation="rate"))
    if "vehicle" in data:
        from ..vehicle.presets import resolve_vehicle

        if not isinstance(data["vehicle"], str):
            raise ValueError("vehicle must be a preset name or a TOML file path")
        try:
            params = resolve_vehicle(data["vehicle"])
        except ValueError as exc:
            raise ValueError(f"vehicle: {exc}") from None
        base = replace(base, params=params)
    base = replace(base, **start_kw)
    if isinstance(data.get("mesh", "segments"), str) and \
            data.get("mesh", "segments") in ("paper", "segments", "auto"):
        base = replace(base, mesh=data.get("mesh", "segments"))  # the record names the spec's
    phases = data.get("phase")
    if not isinstance(phases, list) or not phases:
        raise ValueError("phase: at least one [[phase]] table is needed")
    ph = tuple(_phase_from_dict(p, k, base.bounds) for k, p in enumerate(phases))
    for k, p in enumerate(ph):
        c = p.end_of(State.V)
        if c is not None and not (p.bounds.speed_min <= c.lo and c.hi <= p.bounds.speed_max):
            raise ValueError(f"phase[{k}].end.speed must lie in [bounds.speed_min, "
                             f"bounds.speed_max] = [{p.bounds.speed_min:g}, "
                             f"{p.bounds.speed_max:g}] m/s")
    nm = data.get("name", name)
    if not isinstance(nm, str):
        raise ValueError("name must be a string")
    controls = data.get("controls", {})
    if not isinstance(controls, dict):
        raise ValueError("controls: must be a table")
    for key in controls:
        if key != "thrust":
            raise ValueError(f"controls.{key}: unknown key (allowed: thrust)")
    thrust = _thrust_from_dict(controls["thrust"]) if "thrust" in controls else None
    spec = ManoeuvreSpec(name=nm, phases=ph, base=base,
                         objective=data.get("objective", "min_time"),
                         time_weight=data.get("time_weight", 1.0),
                         effort_weight=data.get("effort_weight", 0.0),
                         regularization=data.get("regularization", 0.0),
                         mesh=data.get("mesh", "segments"),
                         fine_segments=data.get("fine_segments", 8),
                         tolerance=data.get("tolerance", 5e-3),
                         mesh_iterations=data.get("mesh_iterations", 15), thrust=thrust,
                         start=start_state)
    from .checks import check_spec_physics

    check_spec_physics(spec)  # what cannot be flown is refused before any solve
    return spec


def load_spec(path: str | Path, data: bytes | None = None) -> ManoeuvreSpec:
    """Read a manoeuvre spec TOML file (see :func:`spec_from_dict`); ``data``: its bytes as
    already read (the CLI reads a file once, records that text and plans what it read)."""
    return F.load(path, lambda t: spec_from_dict(t, name=Path(path).stem), "spec file", data)


def dive_spec(config: DiveConfig | None = None) -> ManoeuvreSpec:
    """The paper's dive as a spec (``preset = "dive"``): one phase ending level ``depth`` deeper
    with trim deflections (rate formulation; the box formulation has no deflection states),
    speed free unless ``final_speed``; the stages of ``config.mesh`` ("paper": the paper's
    N = 5 then N = 20; "segments": N = 5 then 8 x 5 with the bounds held between the nodes, the
    default). Its NLP is the one ``dive.dive_problem`` built before issue 19."""
    cfg = DiveConfig() if config is None else config
    end = [(State.Y, EndCondition(cfg.depth, cfg.depth)), (State.GAMMA, EndCondition(0.0, 0.0)),
           (State.PITCH, EndCondition(0.0, 0.0)), (State.OMEGA, EndCondition(0.0, 0.0)),
           (State.DELTA_N, EndCondition(0.0, 0.0, True)),
           (State.DELTA_F, EndCondition(0.0, 0.0, True))]
    if cfg.formulation != "rate":
        end = end[:-2]
    if cfg.final_speed is not None:
        end.append((State.V, EndCondition(cfg.final_speed, cfg.final_speed)))
    return ManoeuvreSpec(name="dive", phases=(PhaseSpec(end=tuple(sorted(end)),
                                                        bounds=cfg.bounds),),
                         base=cfg, mesh=cfg.mesh, preset="dive")
