"""Problem statement (:class:`OptimalControlProblem`) and mesh description (:class:`Mesh`)."""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["OptimalControlProblem", "Mesh", "ParameterValues", "Bounds"]


def _is_pair(v) -> bool:
    return isinstance(v, (tuple, list)) and len(v) == 2


def _as_float(v, name: str) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {v!r}") from None
    if math.isnan(f):
        raise ValueError(f"{name} must not be NaN")
    return f


def _interval(v, name: str, allow_free: bool) -> tuple[float, float]:
    """Normalise a scalar / None / (lo, hi) to a (lo, hi) pair of floats."""
    if v is None:
        if not allow_free:
            raise ValueError(f"{name} must be a number or a (lo, hi) pair, got None")
        return (-math.inf, math.inf)
    if _is_pair(v):
        lo = -math.inf if v[0] is None else _as_float(v[0], f"{name} lower")
        hi = math.inf if v[1] is None else _as_float(v[1], f"{name} upper")
        if lo > hi:
            raise ValueError(f"{name}: lower bound {lo} > upper bound {hi}")
        return (lo, hi)
    f = _as_float(v, name)
    if math.isinf(f):
        raise ValueError(f"{name} must be finite, got {f}")
    return (f, f)


def _boundary(spec, n: int, name: str):
    """initial_state/final_state: None or a list of n entries (number, None or (lo, hi))."""
    if spec is None:
        return tuple((-math.inf, math.inf) for _ in range(n))
    spec = list(np.atleast_1d(np.asarray(spec, dtype=object))) if np.isscalar(spec) else list(spec)
    if len(spec) != n:
        raise ValueError(f"{name} must have n_states={n} entries, got {len(spec)}")
    return tuple(_interval(v, f"{name}[{i}]", True) for i, v in enumerate(spec))


def _bounds(spec, n: int, name: str):
    """(lower list, upper list) -> tuple of n (lo, hi) pairs; None entries mean unbounded."""
    if spec is None:
        return tuple((-math.inf, math.inf) for _ in range(n))
    if not _is_pair(spec):
        raise ValueError(f"{name} must be a (lower list, upper list) pair")
    lo, hi = spec
    lo = [None] * n if lo is None else list(np.atleast_1d(np.asarray(lo, dtype=object)))
    hi = [None] * n if hi is None else list(np.atleast_1d(np.asarray(hi, dtype=object)))
    if len(lo) != n or len(hi) != n:
        raise ValueError(f"{name} lower and upper must each have {n} entries, "
                         f"got {len(lo)} and {len(hi)}")
    pairs = enumerate(zip(lo, hi, strict=True))
    return tuple(_interval((a, b), f"{name}[{i}]", True) for i, (a, b) in pairs)


def _scale(spec, n: int, name: str):
    if spec is None:
        return None
    s = np.atleast_1d(np.asarray(spec, dtype=float)).ravel()
    if s.size != n:
        raise ValueError(f"{name} must have {n} entries, got {s.size}")
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"{name} entries must be finite and > 0, got {s.tolist()}")
    return tuple(float(v) for v in s)


def _show(a: float, b: float) -> str:
    return f"{a:g}" if a == b else f"[{a:g}, {b:g}]"


def _size_of(val) -> int:
    if isinstance(val, (ca.SX, ca.MX, ca.DM)):
        return int(val.numel())
    if isinstance(val, np.ndarray):
        return int(val.size)
    if isinstance(val, (list, tuple)):
        return len(val)
    return 1


class ParameterValues(Mapping):
    """Read-only mapping name -> value (a CasADi symbol inside the NLP, a float outside) handed to
    every problem callable as its last argument ``p``; an undeclared name is a ValueError."""

    def __init__(self, names: Sequence[str], values: Sequence[Any]):
        self._d = dict(zip(names, values, strict=True))

    def __getitem__(self, key):
        try:
            return self._d[key]
        except KeyError:
            raise ValueError(f"unknown parameter {key!r} (declared: "
                             f"{', '.join(self._d) or 'none'})") from None

    def __iter__(self):
        return iter(self._d)

    def __len__(self):
        return len(self._d)

    def __repr__(self):
        return f"ParameterValues({self._d!r})"


@dataclass(frozen=True)
class Bounds:
    """Normalised bounds of a problem at given parameter values (all (lo, hi) float pairs)."""

    t0: tuple[float, float]
    tf: tuple[float, float]
    x0: tuple
    xf: tuple
    x: tuple
    u: tuple
    g: tuple


def same_call(calls, s, control: bool):
    """The symbol of an earlier recorded ``past(s)`` call (s, z, control) with the same s
    expression (structurally, e.g. the dynamics and a path constraint both reading past(t - a)),
    or None: a repeated delayed value is one lifted value."""
    if not isinstance(s, ca.SX):
        try:
            s = ca.SX(s)
        except Exception:
            return None
    for s_, z, c in calls:
        if c == control and isinstance(s_, (ca.SX, float, int)) and \
                ca.is_equal(ca.SX(s_), s, _SAME_DEPTH):
            return z
    return None


_SAME_DEPTH = 64  # expression depth compared by same_call; ours


def _takes(fn, nargs: int) -> bool:
    """True if ``fn`` can be called with ``nargs`` positional arguments."""
    try:
        inspect.signature(fn).bind(*([None] * nargs))
    except TypeError:
        return False
    except ValueError:  # no signature (builtins): assume yes
        return True
    return True


@dataclass(frozen=True)
class OptimalControlProblem:
    """A (possibly time-delayed) optimal control problem, Bolza form (paper eq. 12).

    minimise ``terminal_cost(t0, x0, tf, xf) + integral_{t0}^{tf} running_cost(t, x, u) dt``
    subject to ``x'(t) = dynamics(t, x, u, past)``, where ``past(s)`` is the state at any earlier
    time ``s`` (``past(s)`` for ``s < t0`` returns ``history(s)``), the boundary conditions, the
    bounds and ``path_bounds[0] <= path_constraints(t, x, u) <= path_bounds[1]``.
``path_constraints`` may also read the past: ``path_constraints(t, x, u, past)`` (detected from
its arity, like ``p``) gets the same ``past(s)`` accessor as the dynamics, evaluated at the LG
nodes and, with ``bound_path``, at the bound points between them (``path_reads_past``).

    ``tf`` (and ``t0``) is a number (fixed) or a ``(lo, hi)`` pair (free); ``duration`` an
    optional ``(lo, hi)`` bound on ``tf - t0`` (e.g. a phase's minimum length), one row. Entries of
    ``initial_state`` / ``final_state`` are numbers (fixed), ``None`` (free) or ``(lo, hi)``.
    ``history(s)`` is called with a CasADi symbol ``s`` and must use CasADi-compatible operations
    (a constant list is fine); ``control_history(s)`` likewise for ``past.control(s)``, s < t0.
    All callables must return n-indexable sequences (lists, NumPy arrays or CasADi columns).

    ``parameters`` (``{"name": default, ...}``) declares runtime parameters: when it is non-empty,
    every callable takes one more, last, positional argument ``p`` (a :class:`ParameterValues`
    mapping name -> value; a CasADi symbol inside the NLP), and ``t0``, ``tf``, ``initial_state``,
    ``final_state``, ``state_bounds``, ``control_bounds`` and ``path_bounds`` may each be a callable
    ``p -> value`` of the usual form. A :class:`~supercav.tdgpm.Solver` re-solves for new values
    without rebuilding. The normalised attributes (``tf_bounds``, ``x_bounds``, ...) hold the
    values at the defaults; :meth:`bounds_at` gives them at any values.
    """

    n_states: int
    n_controls: int
    dynamics: Callable[..., Any]
    history: Callable[..., Any] | None = None
    running_cost: Callable[..., Any] | None = None
    terminal_cost: Callable[..., Any] | None = None
    t0: Any = 0.0
    tf: Any = 1.0
    initial_state: Sequence[Any] | None = None
    final_state: Sequence[Any] | None = None
    state_bounds: Any = None
    control_bounds: Any = None
    path_constraints: Callable[..., Any] | None = None
    path_bounds: Any = None
    state_scale: Sequence[float] | None = None
    control_scale: Sequence[float] | None = None
    control_history: Callable[..., Any] | None = None
    parameters: Mapping[str, float] | None = None
    duration: Any = None  # (lo, hi) of tf - t0 (a phase's duration), None: any > 0
    # normalised forms, filled in __post_init__
    t0_bounds: tuple[float, float] = field(init=False, repr=False)
    tf_bounds: tuple[float, float] = field(init=False, repr=False)
    x0_bounds: tuple = field(init=False, repr=False)
    xf_bounds: tuple = field(init=False, repr=False)
    x_bounds: tuple = field(init=False, repr=False)
    u_bounds: tuple = field(init=False, repr=False)
    n_path: int = field(init=False, repr=False)
    g_bounds: tuple = field(init=False, repr=False)
    param_names: tuple[str, ...] = field(init=False, repr=False)
    param_defaults: tuple[float, ...] = field(init=False, repr=False)
    duration_bounds: tuple[float, float] | None = field(init=False, repr=False)
    path_reads_past: bool = field(init=False, repr=False)

    # ------------------------------------------------------------------------------ parameters
    def _setup_parameters(self):
        put = object.__setattr__
        spec = self.parameters
        if spec is None:
            spec = {}
        if not isinstance(spec, Mapping):
            raise ValueError("parameters must be a mapping {name: default value}")
        names, defaults = [], []
        for k, v in spec.items():
            if not isinstance(k, str) or not k.isidentifier():
                raise ValueError(f"parameters: names must be identifiers, got {k!r}")
            if isinstance(v, bool):
                raise ValueError(f"parameters[{k!r}] must be a number, got {v!r}")
            f = _as_float(v, f"parameters[{k!r}]")
            if not math.isfinite(f):
                raise ValueError(f"parameters[{k!r}] must be finite, got {f}")
            names.append(k)
            defaults.append(f)
        put(self, "param_names", tuple(names))
        put(self, "param_defaults", tuple(defaults))
        extra = 1 if names else 0
        arity = {"dynamics": 4, "history": 1, "running_cost": 3, "terminal_cost": 4,
                 "path_constraints": 3, "control_history": 1}
        # path_constraints(t, x, u[, p]) or, reading the past, (t, x, u, past[, p])
        fn = self.path_constraints
        reads = (fn is not None and callable(fn) and not _takes(fn, 3 + extra)
                 and _takes(fn, 4 + extra))
        put(self, "path_reads_past", bool(reads))
        if reads:
            arity["path_constraints"] = 4
        for name, k in arity.items():
            fn = getattr(self, name)
            if fn is not None and callable(fn) and not _takes(fn, k + extra):
                args = {"dynamics": "t, x, u, past", "history": "s", "running_cost": "t, x, u",
                        "terminal_cost": "t0, x0, tf, xf",
                        "path_constraints": "t, x, u[, past]", "control_history": "s"}[name]
                want = f"({args}, p)" if extra else f"({args})"
                raise ValueError(f"{name} must accept {k + extra} positional arguments {want}")

    @property
    def n_parameters(self) -> int:
        return len(self.param_names)

    def parameter_values(self, values=None) -> np.ndarray:
        """Parameter vector (declaration order) from the defaults updated by ``values``."""
        vals = dict(zip(self.param_names, self.param_defaults, strict=True))
        if values:
            if not isinstance(values, Mapping):
                raise ValueError("parameters must be a mapping {name: value}")
            for k, v in values.items():
                if k not in vals:
                    raise ValueError(f"unknown parameter {k!r} (declared: "
                                     f"{', '.join(self.param_names) or 'none'})")
                if isinstance(v, bool):
                    raise ValueError(f"parameters[{k!r}] must be a number, got {v!r}")
                f = _as_float(v, f"parameters[{k!r}]")
                if not math.isfinite(f):
                    raise ValueError(f"parameters[{k!r}] must be finite, got {f}")
                vals[k] = f
        return np.array([vals[k] for k in self.param_names], dtype=float)

    def parameter_map(self, values=None) -> ParameterValues:
        """The mapping handed to the callables, at the defaults updated by ``values``."""
        return ParameterValues(self.param_names, [float(v) for v in
                                                  self.parameter_values(values)])

    def call_path(self, t, x, u, past, p=None):
        """path_constraints(t, x, u[, past][, p]) in whichever form the problem gives."""
        if self.path_reads_past:
            return self.call("path_constraints", t, x, u, past, p=p)
        return self.call("path_constraints", t, x, u, p=p)

    def call(self, name: str, *args, p=None):
        """Call the problem's callable ``name`` with ``p`` appended when parameters exist."""
        fn = getattr(self, name)
        if self.param_names:
            return fn(*args, p)
        return fn(*args)

    def _spec(self, name: str, p):
        v = getattr(self, name)
        if callable(v) and not isinstance(v, (list, tuple)):
            if not self.param_names:
                raise ValueError(f"{name} may be a callable of p only when parameters are given")
            return v(p)
        return v

    def bounds_at(self, values=None) -> Bounds:
        """All bounds normalised at the parameter values (defaults updated by ``values``)."""
        pv = ParameterValues(self.param_names, list(self.parameter_values(values)))
        return self._bounds_for(pv)

    def _bounds_for(self, pv) -> Bounds:
        n, m = int(self.n_states), int(self.n_controls)
        t0b = _interval(self._spec("t0", pv), "t0", False)
        tfb = _interval(self._spec("tf", pv), "tf", False)
        if not all(math.isfinite(v) for v in t0b + tfb):
            raise ValueError("t0 and tf (and their bounds) must be finite")
        if tfb[1] <= t0b[0]:
            raise ValueError(f"tf must exceed t0: tf upper bound {tfb[1]} <= t0 lower {t0b[0]}")
        x0 = _boundary(self._spec("initial_state", pv), n, "initial_state")
        xf = _boundary(self._spec("final_state", pv), n, "final_state")
        xb = _bounds(self._spec("state_bounds", pv), n, "state_bounds")
        ub = _bounds(self._spec("control_bounds", pv), m, "control_bounds")
        for i, ((a, b), (lo, hi)) in enumerate(zip(x0, xb, strict=True)):
            if max(a, lo) > min(b, hi):
                raise ValueError(f"initial_state[{i}] = {_show(a, b)} lies outside "
                                 f"state_bounds[{i}] = [{lo:g}, {hi:g}]")
        for i, ((a, b), (lo, hi)) in enumerate(zip(xf, xb, strict=True)):
            if max(a, lo) > min(b, hi):
                raise ValueError(f"final_state[{i}] = {_show(a, b)} lies outside "
                                 f"state_bounds[{i}] = [{lo:g}, {hi:g}]")
        if self.path_constraints is None:
            gb = ()
        else:
            gb = _bounds(self._spec("path_bounds", pv), self.n_path, "path_bounds")
        return Bounds(t0=t0b, tf=tfb, x0=x0, xf=xf, x=xb, u=ub, g=gb)

    def __post_init__(self):
        put = object.__setattr__
        for name in ("n_states", "n_controls"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ValueError(f"{name} must be an integer, got {v!r}")
        if self.n_states < 1:
            raise ValueError(f"n_states must be >= 1, got {self.n_states}")
        if self.n_controls < 0:
            raise ValueError(f"n_controls must be >= 0, got {self.n_controls}")
        if not callable(self.dynamics):
            raise ValueError("dynamics must be callable (t, x, u, past) -> list of n_states")
        for name in ("history", "running_cost", "terminal_cost", "path_constraints",
                     "control_history"):
            v = getattr(self, name)
            if v is not None and not callable(v):
                raise ValueError(f"{name} must be callable or None")
        n, m = int(self.n_states), int(self.n_controls)
        self._setup_parameters()
        psym = ParameterValues(self.param_names,
                               [ca.SX.sym(k) for k in self.param_names])
        pdef = ParameterValues(self.param_names, list(self.param_defaults))
        put(self, "state_scale", _scale(self.state_scale, n, "state_scale"))
        put(self, "control_scale", _scale(self.control_scale, m, "control_scale"))

        # symbolic size checks of every user function (cheap: SX, before any NLP is built)
        t = ca.SX.sym("t")
        x = ca.SX.sym("x", n)
        u = ca.SX.sym("u", m)
        s = ca.SX.sym("s")
        if self.history is not None:
            k = _size_of(self.call("history", s, p=psym))
            if k != n:
                raise ValueError(f"history(s) must return n_states={n} values, got {k}")
        if self.control_history is not None:
            k = _size_of(self.call("control_history", s, p=psym))
            if k != m:
                raise ValueError(f"control_history(s) must return n_controls={m} values, got {k}")

        # the delayed times asked for are recorded (unchecked here) so that the transcription can
        # reuse this trace instead of calling the user's functions again (supercav.tdgpm
        # .transcription._Trace; the dive's dynamics take ~0.2 s to trace)
        calls: list = []

        def fake_past(s_):
            z = same_call(calls, s_, False)
            if z is None:
                z = ca.SX.sym("xp", n)
                calls.append((s_, z, False))
            return z

        def fake_past_control(s_):
            z = same_call(calls, s_, True)
            if z is None:
                z = ca.SX.sym("up", m)
                calls.append((s_, z, True))
            return z

        fake_past.control = fake_past_control
        f_out = self.call("dynamics", t, x, u, fake_past, p=psym)
        k = _size_of(f_out)
        if k != n:
            raise ValueError(f"dynamics must return n_states={n} derivatives, got {k}")
        L_out = None
        if self.running_cost is not None:
            L_out = self.call("running_cost", t, x, u, p=psym)
            k = _size_of(L_out)
            if k != 1:
                raise ValueError(f"running_cost must return a scalar, got {k} values")
        if self.terminal_cost is not None:
            k = _size_of(self.call("terminal_cost", t, x, t, x, p=psym))
            if k != 1:
                raise ValueError(f"terminal_cost must return a scalar, got {k} values")
        g_out = None
        if self.path_constraints is None:
            if self.path_bounds is not None:
                raise ValueError("path_bounds given without path_constraints")
            put(self, "n_path", 0)
        else:
            g_out = self.call_path(t, x, u, fake_past, p=psym)
            put(self, "n_path", _size_of(g_out))
            if self.path_bounds is None:
                raise ValueError("path_constraints requires path_bounds=(lower list, upper list)")
        put(self, "_pretrace", {"t": t, "x": x, "u": u, "p": [psym[k] for k in self.param_names],
                                "dynamics": f_out, "calls": tuple(calls),
                                "running_cost": L_out, "path_constraints": g_out})
        if self.duration is None:
            put(self, "duration_bounds", None)
        else:
            db = _interval(self.duration, "duration", False)
            if not (db[0] >= 0.0 and db[0] < math.inf and db[0] <= db[1]):
                raise ValueError(f"duration must be a (lo, hi) pair with 0 <= lo <= hi, got "
                                 f"{self.duration!r}")
            put(self, "duration_bounds", db)
        bd = self._bounds_for(pdef)
        put(self, "t0_bounds", bd.t0)
        put(self, "tf_bounds", bd.tf)
        put(self, "x0_bounds", bd.x0)
        put(self, "xf_bounds", bd.xf)
        put(self, "x_bounds", bd.x)
        put(self, "u_bounds", bd.u)
        put(self, "g_bounds", bd.g)

    @property
    def free_tf(self) -> bool:
        return self.tf_bounds[0] < self.tf_bounds[1]

    @property
    def free_t0(self) -> bool:
        return self.t0_bounds[0] < self.t0_bounds[1]


@dataclass(frozen=True)
class Mesh:
    """Segments of the time interval and the number of LG nodes in each.

    ``breaks`` are fractions of [t0, tf], strictly increasing from 0.0 to 1.0 (the default is one
    segment). With ``absolute=True`` they are instead the *interior* break times in seconds (fixed
    in absolute time, e.g. t0 + k*tau for a delay tau), and the segments are
    [t0, b_1], [b_1, b_2], ..., [b_last, tf]; every break must lie strictly inside (t0, tf) for all
    admissible t0, tf. ``nodes`` is an int (every segment) or one int per segment, each >= 1.
    """

    breaks: tuple[float, ...] = (0.0, 1.0)
    nodes: Any = 10
    absolute: bool = False

    def __post_init__(self):
        b = tuple(float(v) for v in np.atleast_1d(np.asarray(self.breaks, dtype=float)))
        if any(not math.isfinite(v) for v in b):
            raise ValueError("Mesh.breaks must be finite")
        if any(b2 <= b1 for b1, b2 in zip(b[:-1], b[1:], strict=True)):
            raise ValueError(f"Mesh.breaks must be strictly increasing, got {list(b)}")
        if not self.absolute:
            if len(b) < 2 or b[0] != 0.0 or b[-1] != 1.0:
                raise ValueError(f"Mesh.breaks must run from 0.0 to 1.0 (fractions of [t0, tf]), "
                                 f"got {list(b)}")
            nseg = len(b) - 1
        else:
            nseg = len(b) + 1
        nodes = self.nodes
        if isinstance(nodes, (int, np.integer)) and not isinstance(nodes, bool):
            nodes = (int(nodes),) * nseg
        else:
            if not isinstance(nodes, (list, tuple, np.ndarray)):
                raise ValueError(f"Mesh.nodes must be integers >= 1 (an int or one per segment), "
                                 f"got {nodes!r}")
            nodes = tuple(nodes)
            if len(nodes) != nseg:
                raise ValueError(f"Mesh.nodes must be an int or {nseg} ints (one per segment), "
                                 f"got {len(nodes)}")
        for k in nodes:
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
                raise ValueError(f"Mesh.nodes entries must be integers >= 1 (N >= 1), got {k!r}")
        object.__setattr__(self, "breaks", b)
        object.__setattr__(self, "nodes", tuple(int(k) for k in nodes))

    @property
    def n_segments(self) -> int:
        return len(self.nodes)

    @classmethod
    def delay_aligned(cls, tau: float, t0: float, t_end: float, nodes=10) -> Mesh:
        """Absolute breaks at t0 + k*tau for every k >= 1 with t0 + k*tau < t_end.

        Use ``t_end`` = the smallest admissible tf, so that the breaks stay inside [t0, tf] while
        tf moves. The solution of a constant-delay problem is only piecewise smooth, with kinks
        propagated from t0 at multiples of tau; putting breaks there restores spectral accuracy.
        """
        tau = _as_float(tau, "tau")
        if tau <= 0:
            raise ValueError(f"tau must be > 0, got {tau}")
        times = []
        k = 1
        while t0 + k * tau < t_end * (1 - 1e-12) - 1e-12:
            times.append(t0 + k * tau)
            k += 1
        if not times:
            return cls(breaks=(0.0, 1.0), nodes=nodes if isinstance(nodes, int) else nodes[0])
        return cls(breaks=tuple(times), nodes=nodes, absolute=True)

    @classmethod
    def coerce(cls, mesh) -> Mesh:
        if isinstance(mesh, Mesh):
            return mesh
        if isinstance(mesh, (int, np.integer)) and not isinstance(mesh, bool):
            if mesh < 1:
                raise ValueError(f"mesh: number of nodes must be an int N >= 1, got {mesh}")
            return cls(breaks=(0.0, 1.0), nodes=int(mesh))
        raise ValueError(f"mesh must be a Mesh or an int N >= 1, got {mesh!r}")


@dataclass(frozen=True)
class MultiPhaseProblem:
    """Phases solved as one problem: phase k runs on [T_k, T_{k+1}], the state is continuous
    across every phase boundary (the boundary point is one NLP variable) and so is time.

    Each phase is an :class:`OptimalControlProblem` with its own dynamics, costs, bounds, path
    constraints, mesh and free duration: its ``t0`` / ``tf`` bound T_k / T_{k+1} (a boundary's
    bounds are the intersection of the two phases' ones, likewise its state conditions:
    ``final_state`` of phase k and ``initial_state`` of phase k + 1 both apply to the boundary
    point, e.g. a waypoint). The objective is the sum of the phases' running and terminal costs.
    A delayed value ``past(s)`` of any phase is read from the polynomial of whichever earlier
    phase's segment contains s, and from the first phase's ``history`` before T_0 (the other
    phases' histories are not used). All phases have the same numbers of states and controls and
    the same runtime parameters (the first phase's defaults apply).
    """

    phases: tuple

    def __post_init__(self):
        ph = tuple(self.phases)
        if len(ph) < 1 or not all(isinstance(q, OptimalControlProblem) for q in ph):
            raise ValueError("phases must be one or more OptimalControlProblem")
        n, m = ph[0].n_states, ph[0].n_controls
        for k, q in enumerate(ph):
            if (q.n_states, q.n_controls) != (n, m):
                raise ValueError(f"phases[{k}] has {q.n_states} states / {q.n_controls} controls;"
                                 f" every phase needs {n} / {m}")
            if q.param_names != ph[0].param_names:
                raise ValueError(f"phases[{k}] declares parameters {list(q.param_names)}; every "
                                 f"phase needs {list(ph[0].param_names)}")
        for k in range(len(ph) - 1):
            lo = max(ph[k].tf_bounds[0], ph[k + 1].t0_bounds[0])
            hi = min(ph[k].tf_bounds[1], ph[k + 1].t0_bounds[1])
            if lo > hi:
                raise ValueError(f"phases[{k}].tf bounds {ph[k].tf_bounds} and phases[{k + 1}].t0 "
                                 f"bounds {ph[k + 1].t0_bounds} do not overlap")
        object.__setattr__(self, "phases", ph)

    @property
    def n_phases(self) -> int:
        return len(self.phases)
