"""Manoeuvre specs: the start, one or more phases with end conditions, bounds and path
constraints, and one objective over the whole manoeuvre (issue 11). Read from TOML by
:func:`load_spec` / :func:`spec_from_dict`; solved by ``supercav.manoeuvres.library``.

Conventions (docs/manoeuvres.md): ``depth`` is metres *below the start point* (positive down,
``depth = -10`` is a 10 m climb), ``x`` metres ahead of the start. An end condition is a number
(fixed), a ``[lo, hi]`` pair (range) or absent (free); the deflections may also be ``"trim"``
(the start's trim value) or ``"end_trim"`` (the trim at the phase's fixed end speed). The
start is level trim flight, or a given state with its past (:class:`StartState`); thrust is the
constant trim thrust or a bounded control with a rate limit (:class:`ThrustControl`). Angles
are given in degrees (``_deg`` keys), rates in deg/s (``_degps``), radians inside.

Every table of the file is a settings class of the one mechanism (:mod:`supercav.fields`: unit,
range or choices and doc per key, one reader, docs/config.md generated from them): the top
level :class:`SpecFile` (its scalars are the :class:`ManoeuvreSpec` fields' own settings),
``[start]`` :class:`StartTable`, ``[start.state]`` :class:`StartState`, ``[start.past]``
:class:`PastSamples`, ``[[phase]]`` :class:`PhaseSpec`, ``[phase.end]`` :class:`EndTable`,
``[phase.bounds]`` DiveBounds, ``[phase.path]`` :class:`PathLimits`, ``[controls]``
:class:`Controls`, ``[controls.thrust]`` :class:`ThrustControl`, ``[solver]`` DiveConfig.
Every bad value raises one ValueError ``key: ...`` naming the key as the file spells it
(``FILE: key: ...`` from :func:`load_spec`; exit 2 at the CLI).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from .. import _validate as V
from .. import fields as F
from ..vehicle.states import State
from .config import DiveBounds, DiveConfig

__all__ = ["EndCondition", "PathLimits", "PhaseSpec", "ManoeuvreSpec", "ThrustControl",
           "StartState", "SpecFile", "StartTable", "PastSamples", "EndTable", "Controls",
           "NOT_SOLVER_KEYS",
           "spec_from_dict", "load_spec", "END_KEYS", "OBJECTIVES", "dive_spec", "THRUST"]

_DEG = math.pi / 180.0
_s = F.setting  # the settings metadata helper (supercav.fields)
OBJECTIVES = ("min_time", "min_effort", "mix", "max_final_speed")
#: state index of the thrust when it is a control ([controls] thrust): after the deflections
THRUST = State.THRUST


@dataclass(frozen=True)
class EndCondition:
    """One end condition in SI: ``lo == hi`` fixed, ``lo < hi`` a range, ``trim`` = the start's
    trim value, ``end_trim`` = the level trim at the phase's fixed end speed (deflections and
    thrust only)."""

    lo: float
    hi: float
    trim: bool = False
    end_trim: bool = False


_TRIM = ("trim", "end_trim")
_ANGLE, _RATE = 45 * _DEG, 180 * _DEG
_DEFL = 10 * _DEG


def _end(default_doc: str, unit: str, lo: float, hi: float, trims: bool = False, **kw):
    return _s(None, unit, lo, hi, kind="condition", optional=True,
              choices=_TRIM if trims else (), doc=default_doc, **kw)


@dataclass(frozen=True)
class EndTable:
    """``[phase.end]``: the end conditions of a phase, each a number (fixed), a ``[lo, hi]``
    pair (a range) or absent (free); the deflections and the thrust may also be ``"trim"`` /
    ``"end_trim"`` (read as ``(lo, hi)`` in SI or the name)."""

    x: Any = _end("x at the phase's end, metres ahead of the start", "m", 0.0, 1.0e4)
    depth: Any = _end("depth below the START point (positive down: -10 is 10 m up); the last "
                      "phase must give it", "m", -1.0e3, 1.0e3)
    speed: Any = _end("speed V", "m/s", 1.0, 300.0)
    path_angle: Any = _end("path angle Theta", "rad", -_ANGLE, _ANGLE)
    pitch: Any = _end("pitch theta", "rad", -_ANGLE, _ANGLE)
    omega: Any = _end("pitch rate", "rad/s", -_RATE, _RATE)
    delta_N: Any = _end("cavitator deflection; 'trim': the start's trim value, 'end_trim': the "
                        "level trim at this phase's fixed end speed", "rad", -_DEFL, _DEFL, True)
    delta_F: Any = _end("fin deflection ('trim' / 'end_trim' as delta_N_deg)", "rad", -_DEFL,
                        _DEFL, True)
    thrust: Any = _end("thrust, only with [controls] thrust ('trim' / 'end_trim' as "
                       "delta_N_deg)", "N", 0.0, 1.0e6, True, key="thrust_N")

    #: the state index each end condition holds
    STATE = {"x": State.X, "depth": State.Y, "speed": State.V, "path_angle": State.GAMMA,
             "pitch": State.PITCH, "omega": State.OMEGA, "delta_N": State.DELTA_N,
             "delta_F": State.DELTA_F, "thrust": THRUST}

    def conditions(self) -> tuple[tuple[int, EndCondition], ...]:
        """(state index, EndCondition) of every condition given, by state index."""
        out = []
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            c = EndCondition(0.0, 0.0, trim=v == "trim", end_trim=v == "end_trim") \
                if isinstance(v, str) else EndCondition(*v)
            out.append((EndTable.STATE[f.name], c))
        return tuple(sorted(out))


# end-condition key in a file -> (state index, factor to SI, unit shown, range allowed in SI)
END_KEYS = {key: (EndTable.STATE[f.name], F.edge_key(f)[2], F.edge_key(f)[1],
                  (f.metadata["lo"], f.metadata["hi"]))
            for key, f in F.file_keys(EndTable).items()}


def _end_conditions(value: Any, name: str, current: Any) -> tuple[tuple[int, EndCondition], ...]:
    return F.read(EndTable, value, name + ".").conditions()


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


@dataclass(frozen=True)
class StartState:
    """A given start state (``[start] state``, SI / rad; None = the level trim value; without
    thrust control a given ``thrust`` is the constant thrust of the whole manoeuvre) and its
    past (``[start] past``): ``past`` None is the steady straight track through the start point
    at the start speed, path angle and pitch (omega 0: for a level trim start the trim flight,
    the default); else samples (t_s, x, depth, V, Theta, theta, omega) with t_s increasing to 0,
    x / depth relative to the start point (the last sample is the start point), linear between
    the samples and constant before the first."""

    path_angle: float = _s(0.0, "rad", -_ANGLE, _ANGLE, doc="path angle Theta at the start")
    pitch: float = _s(0.0, "rad", -_ANGLE, _ANGLE, doc="pitch theta at the start")
    omega: float = _s(0.0, "rad/s", -_RATE, _RATE, doc="pitch rate at the start")
    delta_N: float | None = _s(None, "rad", -_DEFL, _DEFL, optional=True, kind="real",
                               doc="cavitator deflection at the start (unset: the trim)")
    delta_F: float | None = _s(None, "rad", -_DEFL, _DEFL, optional=True, kind="real",
                               doc="fin deflection at the start (unset: the trim)")
    thrust: float | None = _s(None, "N", 0.0, 1.0e6, optional=True, kind="real", key="thrust_N",
                              doc="thrust at the start (unset: the trim); without thrust "
                                  "control the constant thrust of the whole manoeuvre")
    # 7 columns, each a tuple over the samples ([start] past, PastSamples)
    past: tuple[tuple[float, ...], ...] | None = _s(None, kind="raw", in_file=False)

    __file_hints__ = {k: "the start speed is start.speed, the depth start.depth"
                      for k in ("speed", "depth", "x")}


def _column(doc: str, unit: str, lo: float, hi: float):
    return _s((), unit, lo, hi, kind="reals", required=True, doc=doc + ", one per sample")


@dataclass(frozen=True)
class PastSamples:
    """``[start] past`` as samples: one list per column, the times strictly increasing to 0,
    x and depth shifted so that the last sample is the start point."""

    t_s: tuple[float, ...] = _column("time, strictly increasing to exactly 0 (the start)", "s",
                                     -10.0, 0.0)
    x_m: tuple[float, ...] = _column("x (shifted: the last sample is the start point)", "m",
                                     -1.0e4, 1.0e4)
    depth_m: tuple[float, ...] = _column("depth, positive down (shifted as x_m)", "m", -1.0e3,
                                         1.0e3)
    speed_mps: tuple[float, ...] = _column("speed V", "m/s", 1.0, 300.0)
    path_angle: tuple[float, ...] = _column("path angle Theta", "rad", -_ANGLE, _ANGLE)
    pitch: tuple[float, ...] = _column("pitch theta", "rad", -_ANGLE, _ANGLE)
    omega: tuple[float, ...] = _column("pitch rate", "rad/s", -_RATE, _RATE)

    def __post_init__(self):
        cols = [(F.edge_key(f)[0], getattr(self, f.name)) for f in fields(self)]
        for key, col in cols:
            if len(col) < 2:
                raise ValueError(f"start.past.{key}: must be a list of at least two numbers")
            if len(col) != len(self.t_s):
                raise ValueError(f"start.past.{key}: must have {len(self.t_s)} values (as "
                                 f"start.past.t_s), got {len(col)}")
        t = self.t_s
        for j in range(1, len(t)):
            if t[j] <= t[j - 1]:
                raise ValueError(f"start.past.t_s[{j}]: must be > start.past.t_s[{j - 1}] "
                                 f"(times strictly increasing), got {t[j]:g} after {t[j - 1]:g}")
        if t[-1] != 0.0:
            raise ValueError(f"start.past.t_s[{len(t) - 1}]: the last sample must be 0 (the "
                             f"start) (got {t[-1]:g})")

    def columns(self) -> tuple[tuple[float, ...], ...]:
        """(t, x, depth, V, Theta, theta, omega) with x and depth relative to the last
        sample (StartState.past)."""
        cols = [getattr(self, f.name) for f in fields(self)]
        cols[1] = tuple(x - cols[1][-1] for x in cols[1])
        cols[2] = tuple(d - cols[2][-1] for d in cols[2])
        return tuple(cols)


def _past(value: Any, name: str, current: Any) -> Any:
    if value == "steady":
        return value
    if not isinstance(value, dict):
        keys = ", ".join(F.file_keys(PastSamples))
        raise ValueError(f'{name}: must be "steady" or a table of samples ({keys}) (got '
                         f'{V.show(value)})')
    return F.read(PastSamples, value, name + ".")


_DIVE = DiveConfig()


@dataclass(frozen=True)
class StartTable:
    """``[start]``: level trim flight at ``depth`` / ``speed`` (also the past before t = 0),
    or a given ``state`` and its ``past``."""

    depth: float = _s(-_DIVE.y0, "m", 0.0, 1.0e4, lo_open=True, doc="m below the surface")
    speed: float = _s(_DIVE.speed, "m/s", 0.0, 300.0, lo_open=True,
                      doc="start speed (with samples in past: their last speed)")
    state: StartState | None = _s(None, kind="table", cls=StartState, optional=True,
                                  doc="a given start state ([start.state])")
    past: Any = _s("steady", kind="raw", parse=_past, allowed="'steady' or a table of samples",
                   doc="'steady': the straight track through the start point at its speed, "
                       "path angle and pitch; or samples ([start.past])")


def _start(table: StartTable, given: dict) -> tuple[dict, StartState | None]:
    """(DiveConfig keywords, StartState or None) of the [start] table (``given``: its keys as
    the file gave them)."""
    kw: dict[str, Any] = {"y0": -table.depth, "speed": table.speed}
    if "state" not in given and "past" not in given:
        return kw, None
    state = table.state or StartState()
    if table.past == "steady":
        return kw, state
    cols = table.past.columns()
    for key in ("path_angle_deg", "pitch_deg", "omega_degps"):
        if key in given.get("state", {}):
            raise ValueError(f"start.state.{key}: given by the last sample of start.past "
                             f"(remove one of them)")
    v_end = cols[3][-1]
    if "speed" in given and abs(kw["speed"] - v_end) > 1e-9 * v_end:
        raise ValueError(f"start.speed: must equal the last sample of start.past.speed_mps "
                         f"({v_end:g} m/s) (got {kw['speed']:g})")
    kw["speed"] = v_end
    return kw, replace(state, past=cols, path_angle=cols[4][-1], pitch=cols[5][-1],
                       omega=cols[6][-1])


def _path(value: Any, name: str, current: Any) -> PathLimits:
    kw = F.read_kw(PathLimits, value, name + ".")
    if "h0_min" in kw and kw.get("h0_max") is not None and kw["h0_max"] < kw["h0_min"]:
        raise ValueError(f"{name}.h0_max: must be >= h0_min = {kw['h0_min']:g} m (got "
                         f"{kw['h0_max']:g})")
    return PathLimits(**kw)


@dataclass(frozen=True)
class PhaseSpec:
    """One phase: end conditions (state index -> EndCondition), bounds, path constraints."""

    end: tuple[tuple[int, EndCondition], ...] = _s(
        (), kind="table", cls=EndTable, parse=_end_conditions,
        doc="end conditions ([phase.end]); none: every end state free")
    bounds: DiveBounds = _s(default_factory=DiveBounds, kind="table", cls=DiveBounds,
                            doc="the box bounds ([phase.bounds]; default: the solver's)")
    path: PathLimits = _s(default_factory=PathLimits, kind="table", cls=PathLimits,
                          parse=_path, doc="path constraints ([phase.path])")
    duration_min: float = _s(0.0, "s", 0.0, 100.0, key="duration_min_s",
                             doc="the phase lasts at least this long (0: any length > 0)")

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

    name: str = _s(kind="str", doc="the manoeuvre's name (default: the file's name)")
    phases: tuple[PhaseSpec, ...] = _s(kind="raw", in_file=False)
    base: DiveConfig = _s(default_factory=DiveConfig, kind="raw", in_file=False)
    objective: str = _s("min_time", choices=OBJECTIVES,
                        doc="min_time: J = t_f; min_effort: the normalised rate effort; mix: "
                            "time_weight t_f + effort_weight x effort; max_final_speed: "
                            "J = -V(t_f) / V0")
    time_weight: float = _s(1.0, "", 0.0, 1.0e6, doc="objective = 'mix': the weight of t_f")
    effort_weight: float = _s(0.0, "", 0.0, 1.0e6,
                              doc="objective = 'mix': the weight of the effort integral")
    regularization: float = _s(0.0, "", 0.0, 1.0,
                               doc="J += this x the normalised rate effort, whatever the "
                                   "objective (0: none; makes singular / bang-bang arcs "
                                   "regular, docs/manoeuvres.md 'Objective')")
    mesh: str = _s("segments", choices=("paper", "segments", "auto"),
                   doc="'paper': one global segment of nodes[k] per phase and stage; "
                       "'segments': nodes[0], then fine_segments x 5 nodes per phase with the "
                       "bounds held between the nodes; 'auto' (one phase): then the "
                       "hp-adaptive mesh to tolerance")
    fine_segments: int = _s(8, "", 1, 24, doc="segments of the fine stage (mesh 'segments' "
                                              "or 'auto')")
    tolerance: float = _s(5e-3, "", 1e-6, 0.1,
                          doc="mesh = 'auto': the adaptive mesh's relative error per segment")
    mesh_iterations: int = _s(15, "", 1, 40, doc="mesh = 'auto': at most this many adaptive "
                                                 "solves")
    # None: the paper's constant trim thrust
    thrust: ThrustControl | None = _s(None, kind="raw", in_file=False)
    # None: level trim flight at base.y0, base.speed
    start: StartState | None = _s(None, kind="raw", in_file=False)
    # "dive": the paper's dive (dive_spec; not a TOML key): one phase whose end depth, deflection
    # and rate bounds are runtime parameters (DivePlanner.solve), the dive's y bounds and guess
    # rule, the box formulation allowed (manoeuvres/builder.py)
    preset: str = _s("", choices=("", "dive"), in_file=False)

    def __post_init__(self):
        F.check(self)  # the scalars' ranges and choices (supercav.fields)
        if not self.phases:
            raise ValueError("phase: at least one [[phase]] is needed")
        if self.mesh == "auto" and len(self.phases) > 1:
            raise ValueError(f"mesh: 'auto' needs one phase (the adaptive mesh is single-phase), "
                             f"got {len(self.phases)}; use mesh = 'segments'")
        tw, ew = self.time_weight, self.effort_weight
        if self.objective == "min_time":
            tw, ew = 1.0, 0.0
        elif self.objective == "min_effort":
            tw, ew = 0.0, 1.0
        elif self.objective == "max_final_speed":
            tw, ew = 0.0, 0.0
            c = self.phases[-1].end_of(State.V)
            if c is not None and c.lo == c.hi:
                raise ValueError(f"objective: 'max_final_speed' needs a free or bounded final "
                                 f"speed, but phase[{len(self.phases) - 1}].end.speed is fixed")
        elif tw + ew <= 0.0:
            raise ValueError("time_weight: time_weight + effort_weight must be > 0 for "
                             "objective = 'mix'")
        object.__setattr__(self, "time_weight", tw)
        object.__setattr__(self, "effort_weight", ew)
        if tw > 0.0 and ew == 0.0 and \
                all(q.bounds.tf_min == q.bounds.tf_max for q in self.phases):
            raise ValueError(f"objective: '{self.objective}' minimises the final time, but "
                             f"every phase's bounds.tf_min = tf_max fixes it (use min_effort, "
                             f"mix or max_final_speed with a fixed final time)")
        if self.preset == "dive" and (len(self.phases) > 1 or self.thrust is not None
                                      or self.start is not None
                                      or any(ph.contact for ph in self.phases)):
            raise ValueError("preset: 'dive' is one phase from level trim without thrust "
                             "control or contact limits (dive_spec)")
        if self.base.formulation != "rate" and self.preset != "dive":
            raise ValueError("solver.formulation: must be 'rate' in a manoeuvre spec")
        for k, ph in enumerate(self.phases):
            if self.thrust is None and ph.end_of(THRUST) is not None:
                raise ValueError(f"phase[{k}].end.thrust_N: needs thrust as a control "
                                 f"([controls] thrust = {{min_N, max_N, rate_max_N_s}})")
            if self.thrust is not None:
                c = ph.end_of(THRUST)
                if c is not None and not (c.trim or c.end_trim) and not (
                        self.thrust.min_N <= c.lo and c.hi <= self.thrust.max_N):
                    raise ValueError(f"phase[{k}].end.thrust_N: must lie in [controls.thrust."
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
                raise ValueError(f"start.state.thrust_N: must lie in [controls.thrust.min_N, "
                                 f"max_N] = [{self.thrust.min_N:g}, {self.thrust.max_N:g}] N")
        if st is not None:
            b = self.phases[0].bounds
            for name, v, lim in (("path_angle_deg", st.path_angle, b.pitch_max),
                                 ("pitch_deg", st.pitch, b.pitch_max),
                                 ("omega_degps", st.omega, b.omega_max),
                                 ("delta_N_deg", st.delta_N, b.delta_N_max),
                                 ("delta_F_deg", st.delta_F, b.delta_F_max)):
                if v is not None and abs(v) > lim * (1 + 1e-12):
                    raise ValueError(f"start.state.{name}: must lie within phase[0].bounds "
                                     f"(|value| <= {lim / _DEG:g}), got {v / _DEG:g}")
            if not b.speed_min <= self.base.speed <= b.speed_max:
                raise ValueError(f"start.speed: must lie in phase[0].bounds [speed_min, "
                                 f"speed_max] = [{b.speed_min:g}, {b.speed_max:g}] m/s")
            if st.past is not None:
                need = 2.0 * self.base.params.L / b.speed_min
                if st.past[0][0] > -need:
                    raise ValueError(f"start.past.t_s[0]: must be <= {-need:.4g} s (the cavity "
                                     f"memory 2 L / speed_min), got {st.past[0][0]:g}")
        if self.phases[-1].end_of(State.Y) is None:
            raise ValueError(f"phase[{len(self.phases) - 1}].end.depth: must be given in the "
                             f"last phase")


@dataclass(frozen=True)
class Controls:
    """``[controls]``: the controls beyond the deflection rates."""

    thrust: ThrustControl | None = _s(None, kind="table", cls=ThrustControl, optional=True,
                                      doc="thrust as a bounded control with a rate limit "
                                          "([controls.thrust]); absent: the constant trim "
                                          "thrust")


#: dive-configuration keys that a spec's [solver] table refuses: the start, the phases and the
#: top-level mesh define them
NOT_SOLVER_KEYS = ("depth", "y0", "speed", "formulation", "final_speed", "mesh", "guess")


def _solver(value: Any, name: str, current: Any) -> DiveConfig:
    if isinstance(value, dict):
        for key in NOT_SOLVER_KEYS:
            if key in value:
                raise ValueError(f"{name}.{key}: not a solver setting here (start.depth, "
                                 f"start.speed and the [[phase]] tables define the manoeuvre)")
    return F.read(DiveConfig, value, name + ".", base=DiveConfig(formulation="rate"))


def _phase_tables(value: Any, name: str, current: Any) -> tuple[dict, ...]:
    if not isinstance(value, list) or not value:
        raise ValueError(f"{name}: at least one [[phase]] table is needed")
    return tuple(value)  # each read by spec_from_dict, over the solver's bounds


def _like(name: str, **override):
    return F.like(ManoeuvreSpec, name, **override)


@dataclass(frozen=True)
class SpecFile:
    """The top level of a manoeuvre spec file (docs/manoeuvres.md): the ManoeuvreSpec's own
    settings as they are, and the tables that make its start, solver settings and phases."""

    name: str | None = _like("name", default=None, optional=True)
    objective: str = _like("objective")
    time_weight: float = _like("time_weight")
    effort_weight: float = _like("effort_weight")
    regularization: float = _like("regularization")
    mesh: str = _like("mesh")
    fine_segments: int = _like("fine_segments")
    tolerance: float = _like("tolerance")
    mesh_iterations: int = _like("mesh_iterations")
    vehicle: str | None = _s(None, optional=True, kind="str",
                             doc="a vehicle preset name or a vehicle TOML file (default: the "
                                 "paper's vehicle)")
    start: StartTable = _s(default_factory=StartTable, kind="table", cls=StartTable,
                           doc="the start ([start])")
    solver: DiveConfig = _s(default_factory=lambda: DiveConfig(formulation="rate"),
                            kind="table", cls=DiveConfig, parse=_solver,
                            doc="the dive configuration's solver keys ([solver])")
    phase: tuple[dict, ...] = _s((), kind="raw", parse=_phase_tables, required=True,
                                 allowed="[[phase]] tables",
                                 doc="the phases in order ([[phase]])")
    controls: Controls = _s(default_factory=Controls, kind="table", cls=Controls,
                            doc="[controls]")


def spec_from_dict(data: Any, name: str = "manoeuvre") -> ManoeuvreSpec:
    """A ManoeuvreSpec from a parsed TOML table (format: docs/manoeuvres.md), every table read
    by the one settings reader (supercav.fields.read) against the metadata of SpecFile,
    StartTable, StartState, PastSamples, PhaseSpec, EndTable, PathLimits, Controls and
    ThrustControl."""
    if not isinstance(data, dict):
        raise ValueError("the manoeuvre spec must be a table of keys")
    file = F.read(SpecFile, data)
    base = file.solver
    if file.vehicle is not None:
        from ..vehicle.presets import resolve_vehicle

        try:
            params = resolve_vehicle(file.vehicle)
        except ValueError as exc:
            raise ValueError(f"vehicle: {exc}") from None
        base = replace(base, params=params)
    start_kw, start_state = _start(file.start, data.get("start", {}))
    base = replace(base, **start_kw, mesh=file.mesh)  # the record names the spec's mesh
    ph = tuple(F.read(PhaseSpec, p, f"phase[{k}].", base=PhaseSpec(bounds=base.bounds))
               for k, p in enumerate(file.phase))
    for k, p in enumerate(ph):
        c = p.end_of(State.V)
        if c is not None and not (p.bounds.speed_min <= c.lo and c.hi <= p.bounds.speed_max):
            raise ValueError(f"phase[{k}].end.speed: must lie in [bounds.speed_min, "
                             f"bounds.speed_max] = [{p.bounds.speed_min:g}, "
                             f"{p.bounds.speed_max:g}] m/s")
    spec = ManoeuvreSpec(name=file.name if file.name is not None else name, phases=ph,
                         base=base, objective=file.objective, time_weight=file.time_weight,
                         effort_weight=file.effort_weight, regularization=file.regularization,
                         mesh=file.mesh, fine_segments=file.fine_segments,
                         tolerance=file.tolerance, mesh_iterations=file.mesh_iterations,
                         thrust=file.controls.thrust, start=start_state)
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
