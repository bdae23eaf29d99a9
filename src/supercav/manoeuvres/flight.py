"""Flight of the vehicle: control schedules, the forward simulation, its summaries and tables.

Joins the generic delay integrator (``supercav.dde``) and the vehicle's compiled functions
(``supercav.vehicle.compiled``). The vehicle's right-hand side depends on the state now and on m
past states at the ages ``sample_ages(V, p, m)`` spanning [0, 2L/V] (the cavity memory, paper
sec. 2.2 and 3.2); ``dde.Delays`` gets those ages, so every step is capped at 0.9 x the smallest
positive one (method of steps). All m past samples are read from the dense history in one
vectorised call and the right-hand side is one call of a compiled CasADi Function; a control
schedule that can write itself symbolically (``casadi(t)``) is compiled into that Function.

Controls are a callable t -> (delta_N, delta_F) [rad] or one of the schedules below
(:class:`StepControls`, :class:`PiecewiseConstantControls` per period, :class:`PolynomialControls`);
a schedule's ``breakpoints`` make the stepper restart exactly at its discontinuities. A run can
start from the actual past of another: pass its ``history`` (a ``dde.History``, e.g.
``SimulationResult.history``) and it continues from the end of that buffer.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.polynomial import chebyshev as _cheb

from ..dde import DDEResult, Delays, History, InitialHistory, row_value, row_width, solve_dde
from ..vehicle.compiled import NumericFunction, compiled_vehicle
from ..vehicle.states import VEHICLE_STATES, State

__all__ = [
    "CONTROL_NAMES",
    "STATE_NAMES",
    "PAPER_INITIAL_DEPTH_Y",
    "StepControls",
    "PiecewiseConstantControls",
    "PolynomialControls",
    "step_controls",
    "constant_controls",
    "SimulationResult",
    "LegsResult",
    "simulate",
    "simulate_legs",
    "simulate_from_trim",
    "summarize",
    "trajectory_table",
]

STATE_NAMES = ("x", "y", "V", "Theta", "theta", "omega")  # m, m, m/s, rad, rad, rad/s
CONTROL_NAMES = ("delta_N", "delta_F")  # rad
# Key contact quantities reported at the output times: our name -> field of the vehicle's Loads.
# "planing_force" is derived: the planing force resolved on the body normal (see SimulationResult).
_KEY_LOADS = {"h0": "h0", "w_F": "w_F", "planing_moment": "M_P"}
# The sampled ages scale with 1/V and V changes slowly (0.04 % over the paper's dives): the
# integrator's solver is built with 0.999 x the step cap and rebuilt when the speed has grown by
# 0.1 % (dde.Delays.margin; our choice, 1 extra evaluation per rebuild).
_MARGIN = 0.999
# m; initial y of the dives, paper sec. 4: [x0, y0, V0, ...] = [0, -10, 85, ...]
PAPER_INITIAL_DEPTH_Y = -10.0


# --------------------------------------------------------------------------------------------
# Control schedules
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StepControls:
    """Controls u(t) = base + increment on step_time <= t < step_time + duration, else base [rad].

    ``breakpoints`` lists the discontinuity times, at which :func:`simulate` restarts the stepper.
    """

    delta_N: float
    delta_F: float
    step_time: float = 0.0
    d_delta_N: float = 0.0
    d_delta_F: float = 0.0
    duration: float = math.inf

    def __post_init__(self) -> None:
        for name in ("delta_N", "delta_F", "d_delta_N", "d_delta_F", "step_time"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: must be finite, got {getattr(self, name)}")
        if not self.duration > 0:
            raise ValueError(f"duration: must be > 0 s, got {self.duration}")

    def __call__(self, t: float) -> tuple[float, float]:
        if self.step_time <= t < self.step_time + self.duration:
            return (self.delta_N + self.d_delta_N, self.delta_F + self.d_delta_F)
        return (self.delta_N, self.delta_F)

    def casadi(self, t: Any) -> Any:
        """The same schedule as a CasADi expression of t (2-vector)."""
        base = ca.vertcat(self.delta_N, self.delta_F)
        if not self.breakpoints:
            return base + 0.0 * t
        on = ca.logic_and(t >= self.step_time, t < self.step_time + self.duration)
        return ca.if_else(on, base + ca.vertcat(self.d_delta_N, self.d_delta_F), base)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        if self.d_delta_N == 0.0 and self.d_delta_F == 0.0:
            return ()
        end = self.step_time + self.duration
        return (self.step_time,) if math.isinf(end) else (self.step_time, end)


def constant_controls(delta_N: float, delta_F: float) -> StepControls:
    """Controls held at (delta_N, delta_F) [rad]."""
    return StepControls(float(delta_N), float(delta_F))


def step_controls(
    delta_N: float,
    delta_F: float,
    *,
    step_time: float = 0.0,
    d_delta_N: float = 0.0,
    d_delta_F: float = 0.0,
    duration: float = math.inf,
) -> StepControls:
    """Base controls (delta_N, delta_F) [rad] plus increments (d_delta_N, d_delta_F) [rad] on
    step_time <= t < step_time + duration [s]: a step (infinite duration) or a pulse."""
    return StepControls(
        float(delta_N), float(delta_F), float(step_time), float(d_delta_N), float(d_delta_F),
        float(duration),
    )


class PiecewiseConstantControls:
    """u(t) = values[i] [rad] on times[i] <= t < times[i + 1] (values[0] before times[0], the
    last value after the last time): a control held per period, e.g. a guidance loop's."""

    def __init__(self, times: Sequence[float], values: Sequence[Sequence[float]]):
        times = np.asarray(times, dtype=float).reshape(-1)
        values = np.asarray(values, dtype=float)
        if times.size == 0 or not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
            raise ValueError("times: must be one or more finite, strictly increasing times [s]")
        if values.shape != (times.size, 2) or not np.all(np.isfinite(values)):
            raise ValueError(f"values: must be finite, shape ({times.size}, 2) (delta_N, "
                             f"delta_F per time) [rad], got shape {values.shape}")
        self.times, self.values = times, values
        self.times.setflags(write=False)
        self.values.setflags(write=False)

    def __call__(self, t: float) -> tuple[float, float]:
        i = max(int(np.searchsorted(self.times, t, side="right")) - 1, 0)
        return (float(self.values[i, 0]), float(self.values[i, 1]))

    def casadi(self, t: Any) -> Any:
        out = ca.DM(self.values[0])
        for tk, vk in zip(self.times[1:], self.values[1:], strict=True):
            out = ca.if_else(t >= tk, ca.DM(vk), out)
        return out + 0.0 * t

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return tuple(float(v) for v in self.times[1:])


class PolynomialControls:
    """Piecewise polynomial controls: on each segment [breaks[k], breaks[k+1]] a Chebyshev series
    in tau = (2t - a - b)/(b - a); t is clamped to [breaks[0], breaks[-1]]. The segment of t is
    the one whose left break is the last <= t (the last segment includes its right end).

    ``from_function(fn, breaks, degrees)`` interpolates fn (t -> 2 values) at degree + 1
    Chebyshev points per segment, which reproduces a polynomial of that degree to round-off.
    Smooth inside each segment, so no breakpoints are declared.
    """

    breakpoints: tuple[float, ...] = ()

    def __init__(self, breaks: Sequence[float], coefficients: Sequence[np.ndarray]):
        breaks = np.asarray(breaks, dtype=float).reshape(-1)
        if breaks.size < 2 or np.any(np.diff(breaks) <= 0) or not np.all(np.isfinite(breaks)):
            raise ValueError("breaks: must be two or more finite, strictly increasing times [s]")
        coefs = [np.asarray(c, dtype=float) for c in coefficients]
        if len(coefs) != breaks.size - 1 or any(c.ndim != 2 or c.shape[1] != 2 for c in coefs):
            raise ValueError("coefficients: one (degree + 1, 2) array per segment")
        self.breaks, self.coefficients = breaks, tuple(coefs)

    @classmethod
    def from_function(cls, fn: Callable[[np.ndarray], np.ndarray], breaks: Sequence[float],
                      degrees: Sequence[int]) -> PolynomialControls:
        """fn: array of times (k,) -> (k, 2); degrees: one per segment."""
        breaks = np.asarray(breaks, dtype=float).reshape(-1)
        coefs = []
        for a, b, d in zip(breaks[:-1], breaks[1:], degrees, strict=True):
            tau = np.cos(np.pi * (2 * np.arange(d + 1) + 1) / (2 * (d + 1)))
            values = np.asarray(fn(0.5 * (a + b) + 0.5 * (b - a) * tau), dtype=float)
            coefs.append(_cheb.chebfit(tau, values.reshape(d + 1, 2), int(d)))
        return cls(breaks, coefs)

    def _segment(self, t: np.ndarray) -> np.ndarray:
        k = np.searchsorted(self.breaks[1:-1], t, side="right")
        return np.clip(k, 0, len(self.coefficients) - 1)

    def values(self, t: Sequence[float]) -> np.ndarray:
        """Controls at an array of times, shape (k, 2)."""
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), self.breaks[0], self.breaks[-1])
        seg = self._segment(t)
        out = np.empty((t.size, 2))
        for k, c in enumerate(self.coefficients):
            sel = seg == k
            if sel.any():
                a, b = self.breaks[k], self.breaks[k + 1]
                out[sel] = _cheb.chebval((2 * t[sel] - a - b) / (b - a), c).T
        return out

    def __call__(self, t: float) -> tuple[float, float]:
        u = self.values([t])[0]
        return (float(u[0]), float(u[1]))

    def casadi(self, t: Any) -> Any:
        tc = ca.fmin(ca.fmax(t, self.breaks[0]), self.breaks[-1])
        out = None
        for k in range(len(self.coefficients)):  # the last segment whose left break <= t
            a, b = self.breaks[k], self.breaks[k + 1]
            tau = (2 * tc - a - b) / (b - a)
            c = self.coefficients[k]
            # Clenshaw recurrence for sum c_j T_j(tau), both controls at once
            b1, b2 = ca.DM.zeros(2), ca.DM.zeros(2)
            for j in range(c.shape[0] - 1, 0, -1):
                b1, b2 = 2 * tau * b1 - b2 + ca.DM(c[j]), b1
            val = tau * b1 - b2 + ca.DM(c[0])
            out = val if out is None else ca.if_else(tc >= a, val, out)
        return out


# --------------------------------------------------------------------------------------------
# Simulation
# --------------------------------------------------------------------------------------------
def _default_params() -> Any:
    from ..vehicle.params import DEFAULT

    return DEFAULT


def _default_contact() -> Any:
    from ..vehicle.forces import EXACT

    return EXACT


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Forward simulation of the vehicle.

    t (k,) [s]; x (k, 6) states (x, y [m], V [m/s], Theta, theta [rad], omega [rad/s]);
    u (k, 2) controls (delta_N, delta_F) [rad]; ``loads`` maps each scalar field of the vehicle's
    Loads to its values at t; h0 [m] (transom immersion), planing_force [N], planing_moment [N m]
    and w_F [m] (fin wetted span) are the key contact quantities. ``state(t)`` is the dense
    solution (``history`` before t0); ``history`` is the dense buffer, to continue from.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    success: bool
    message: str
    thrust: float | np.ndarray  # N; an array (at t) when simulated with a thrust history
    loads: dict[str, np.ndarray]
    nfev: int
    n_steps: int
    n_unresolved: int
    integration: DDEResult = field(repr=False)

    @property
    def status(self) -> int:
        """0 reached the end, 1 a terminal event, -1 failed (see ``message``)."""
        return self.integration.status

    @property
    def history(self) -> History:
        return self.integration.history

    def state(self, t: float | np.ndarray) -> np.ndarray:
        """State at t [s]: shape (6,) for scalar t, (k, 6) for an array."""
        return self.integration.sol(t)

    def _key(self, name: str) -> np.ndarray:
        if name not in self.loads:
            raise KeyError(f"the vehicle's Loads has no field {name!r}")
        return self.loads[name]

    @property
    def h0(self) -> np.ndarray:
        """Transom immersion depth h0 [m] at t (eq. 9; 0 when the tail is inside the cavity)."""
        return self._key(_KEY_LOADS["h0"])

    @property
    def planing_force(self) -> np.ndarray:
        """Planing force (eq. 9) on the body normal [N] at t, positive pushing the tail up.

        The vehicle reports it in the velocity frame (F_P_x, F_P_y); the body axis is at the angle
        of attack alpha = theta - Theta from the velocity, so the body-normal component is
        -F_P_x sin(alpha) + F_P_y cos(alpha).
        """
        alpha = self.x[:, State.PITCH] - self.x[:, State.GAMMA]
        return -self._key("F_P_x") * np.sin(alpha) + self._key("F_P_y") * np.cos(alpha)

    @property
    def planing_moment(self) -> np.ndarray:
        """Pitching moment of the planing force about the mass centre M_P [N m] at t."""
        return self._key(_KEY_LOADS["planing_moment"])

    @property
    def w_F(self) -> np.ndarray:
        """Fin wetted span w_F [m] at t (eq. 7)."""
        return self._key(_KEY_LOADS["w_F"])


def _check_common(controls: Any, samples: Any, thrust: Any) -> float:
    if isinstance(controls, str):
        raise ValueError(
            f"controls: {controls!r} must be a callable t -> (delta_N, delta_F); "
            "'trim' is resolved by simulate_from_trim or the CLI"
        )
    if not callable(controls):
        raise ValueError("controls: must be a callable t -> (delta_N, delta_F) [rad]")
    if isinstance(samples, bool) or not isinstance(samples, int) or not 2 <= samples <= 200:
        raise ValueError(f"samples: must be an integer in [2, 200], got {samples!r}")
    if callable(thrust):
        return thrust  # a thrust history t -> N (the manoeuvre library's thrust control)
    thrust = float(thrust)
    if not (math.isfinite(thrust) and thrust >= 0):
        raise ValueError(f"thrust: must be finite and >= 0 N, got {thrust}")
    return thrust


def _control_function(controls: Any) -> Callable[[float], np.ndarray]:
    def control_at(t: float) -> np.ndarray:
        u = np.asarray(controls(t), dtype=float).reshape(-1)
        if u.size != 2:
            raise ValueError(f"controls: must return 2 values (delta_N, delta_F), got {u.size}")
        return u

    return control_at


def _sampled_rhs(cv: Any, controls: Any, k: int = 1) -> tuple[ca.Function, bool]:
    """(t, state, control, past_rest, thrust) -> xdot: the vehicle rhs with the ages computed
    from the speed (as ``dynamics.sample_ages``) and the age-0 sample taken from the state, so
    past_rest holds the m - 1 older samples only. A schedule with a CasADi form (``casadi(t)``)
    is compiled in (the control input is then unused; the flag says so). Mapped over k cases
    if k > 1."""
    m = cv.samples
    t = ca.SX.sym("t")
    X = ca.SX.sym("state", VEHICLE_STATES)
    U = ca.SX.sym("control", 2)
    R = ca.SX.sym("past", VEHICLE_STATES * (m - 1))
    T = ca.SX.sym("thrust")
    compiled = hasattr(controls, "casadi")
    u = controls.casadi(t) if compiled else U
    A = ca.vertcat(*[2.0 * cv.params.L / X[State.V] * j / (m - 1) for j in range(m)])
    fn = ca.Function("supercav_rhs_sampled", [t, X, U, R, T],
                     [cv.rhs(X, u, ca.vertcat(X, R), A, T)],
                     ["t", "state", "control", "past", "thrust"], ["xdot"])
    return (fn if k == 1 else fn.map(k, "serial")), compiled


def _single_rhs(cv: Any, controls: Any, thrust: float, external_force: Any = None) -> Callable:
    """fun(t, y, past) of the vehicle for ``dde.solve_dde``: one compiled call that also
    evaluates the m - 1 older past samples from the history's stored rows (``past.rows``), so
    the Python side only locates the rows and copies them into the bound inputs."""
    m = cv.samples
    width = row_width(6)
    t_s = ca.SX.sym("t")
    X = ca.SX.sym("state", 6)
    U = ca.SX.sym("control", 2)
    xs = ca.SX.sym("x", m - 1)
    rows = ca.SX.sym("rows", width * (m - 1))
    T = ca.SX.sym("thrust")
    fn, compiled = _sampled_rhs(cv, controls)
    past_rest = ca.vertcat(*[ca.vertcat(*row_value(xs[j], rows[width * j:width * (j + 1)], 6))
                             for j in range(m - 1)])
    full = ca.Function("supercav_rhs_rows", [t_s, X, U, xs, rows, T],
                       [fn(t_s, X, U, past_rest, T)])
    call = NumericFunction(full)  # one evaluation buffer per simulation (not shared)
    a_t, a_x, a_u, a_xs, a_rows, a_thrust = call.args
    thrust_at = thrust if callable(thrust) else None
    if thrust_at is None:
        a_thrust[0] = thrust
    control_at = _control_function(controls)
    jn = np.arange(1, m) / (m - 1)
    two_L = 2.0 * cv.params.L
    run = call.run
    mass = float(cv.params.m)

    def fun(t: float, y: np.ndarray, past: Any) -> np.ndarray:
        a_x[:] = y
        a_t[0] = t
        x, r = past.rows(t - (two_L / y[State.V]) * jn)  # the sampled times (age 0 excluded)
        a_xs[:] = x
        a_rows[:] = r.reshape(-1)
        if not compiled:
            a_u[:] = control_at(t)
        if thrust_at is not None:
            a_thrust[0] = thrust_at(t)
        if external_force is None:
            return run()
        out = run()
        # an external force (F_x, F_y) [N] in the earth frame at the mass centre, resolved in
        # the velocity frame: m V' = F . t, m V Theta' = F . n (t, n the path tangent, normal)
        fx, fy = external_force(t)
        c, s = math.cos(y[State.GAMMA]), math.sin(y[State.GAMMA])
        out[State.V] += (fx * c + fy * s) / mass
        out[State.GAMMA] += (-fx * s + fy * c) / (mass * y[State.V])
        return out

    return fun


def _loads_at(cv: Any, integ: DDEResult, u: np.ndarray, thrust: float) -> dict[str, np.ndarray]:
    """The vehicle's loads at the output times, all in one mapped call."""
    if cv.loads is None or integ.t.size == 0:
        return {}
    t, x = integ.t, integ.y
    ages = cv.ages(x[:, State.V])  # (k, m)
    s = np.minimum(t[:, None] - ages, integ.history.t_end)
    past = integ.sol(s)  # (k, m, 6)
    zero = ages == 0.0
    past[zero] = np.broadcast_to(x[:, None, :], past.shape)[zero]  # age 0: the state itself
    return cv.evaluate_loads(x, u, past, ages, thrust)


def simulate(
    controls: Callable[[float], Sequence[float]],
    x0: Sequence[float] | None,
    t_span: tuple[float, float],
    *,
    params: Any = None,
    thrust: float,
    history: Callable | InitialHistory | History | None = None,
    samples: int = 16,
    contact: Any = None,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    max_step: float | None = None,
    t_eval: Sequence[float] | None = None,
    method: str = "DOP853",
    events: Sequence[Callable] = (),
    external_force: Callable[[float], Sequence[float]] | None = None,
) -> SimulationResult:
    """Integrate the vehicle's delay system (eq. 1 with the delayed cavity of eq. 2-4, 14).

    controls: callable t -> (delta_N, delta_F) [rad] or a schedule (its ``breakpoints`` make the
    stepper restart at its discontinuities). x0: the state at t_span[0]. params: VehicleParams
    (default ``supercav.vehicle.params.DEFAULT``). thrust [N], or a callable t -> N (a thrust
    history, e.g. a planned thrust control; ``SimulationResult.thrust`` is then its values at
    the output times). history: callable s -> state for
    s < t0 (or a ``dde.InitialHistory``, possibly vectorised); default: the straight level flight
    through x0 at speed x0[2] and pitch x0[4] (``level_flight_history``), i.e. the trim flight
    when x0 is level. history may also be a ``dde.History`` (e.g. a previous result's
    ``history``): the run continues from its end (t_span[0] = its end time; x0 None = its end
    state). samples: m, the number of cavity sections sampled over [0, 2L/V]. contact:
    ContactModel (default EXACT, the non-smoothed max(0, .)). Output at every accepted step, or
    at t_eval. events: ``dde.solve_dde`` events g(t, state). external_force: optional callable
    t -> (F_x, F_y) [N], a force in the earth frame (x forward, y up) through the mass centre
    (e.g. a disturbance); its ``breakpoints`` (if any) restart the stepper like a schedule's.
    Default None: the vehicle's own loads only (bit-identical to the run without the argument).
    """
    thrust = _check_common(controls, samples, thrust)
    t0 = float(t_span[0])
    if isinstance(history, History):
        if x0 is None:
            x0 = history.y_end
    if x0 is None:
        raise ValueError("x0: must be 6 finite values (x, y, V, Theta, theta, omega)")
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    if x0.size != 6 or not np.all(np.isfinite(x0)):
        raise ValueError("x0: must be 6 finite values (x, y, V, Theta, theta, omega)")
    if not x0[State.V] > 0:
        raise ValueError(f"x0: speed V must be > 0 m/s, got {x0[State.V]}")
    params = _default_params() if params is None else params
    contact = _default_contact() if contact is None else contact
    if history is None:
        from ..vehicle.dynamics import level_flight_history

        history = InitialHistory(level_flight_history(
            speed=float(x0[2]), depth_y=float(x0[1]), pitch=float(x0[4]), x0=float(x0[0]), t0=t0
        ), vectorized=True)
    cv = compiled_vehicle(params, samples, contact)
    fun = _single_rhs(cv, controls, thrust, external_force)
    control_at = _control_function(controls)

    def check(t: float, y: np.ndarray) -> str | None:
        return None if y[State.V] > 0 else f"speed V = {y[State.V]:.6g} m/s is not > 0"

    delays = Delays(lambda t, y: cv.ages(y[State.V]), margin=_MARGIN)
    integ = solve_dde(
        fun, (t0, float(t_span[1])), history, delays=delays, y0=x0, method=method, rtol=rtol,
        atol=atol, max_step=max_step, t_eval=t_eval, check=check,
        breakpoints=tuple(getattr(controls, "breakpoints", ()))
        + tuple(getattr(external_force, "breakpoints", ())), events=events,
    )
    u = np.array([control_at(float(tk)) for tk in integ.t]).reshape(-1, 2)
    if callable(thrust):  # the thrust history at the output times
        thrust = np.array([float(thrust(float(tk))) for tk in integ.t])
    loads = _loads_at(cv, integ, u, thrust)
    return SimulationResult(
        t=integ.t, x=integ.y, u=u, success=integ.success, message=integ.message, thrust=thrust,
        loads=loads, nfev=integ.nfev, n_steps=integ.n_steps, n_unresolved=integ.n_unresolved,
        integration=integ,
    )


@dataclass(frozen=True, eq=False)
class LegsResult:
    """:func:`simulate_legs`: x (K, 6) the state at the end of each leg; success, message."""

    x: np.ndarray
    success: bool
    message: str
    n_steps: int
    nfev: int
    n_unresolved: int


def simulate_legs(
    controls: Callable[[float], Sequence[float]],
    starts: Sequence[Sequence[float]],
    legs: Sequence[tuple[float, float]],
    past: Callable[[np.ndarray], np.ndarray],
    *,
    params: Any = None,
    thrust: float,
    samples: int = 16,
    contact: Any = None,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    method: str = "DOP853",
) -> LegsResult:
    """K independent flights at once: leg k from state starts[k] at a_k to b_k, its past before a_k
    given by ``past`` (a vectorised reference trajectory: array of times (P,) -> (P, 6)).

    The legs are integrated together in the normalised time tau in [0, 1] (t = a_k + tau (b_k -
    a_k)) as one stacked system of 6K states: one compiled call evaluates the K right-hand sides.
    A leg's own past after a_k is read from the stacked dense history, its component block
    only. Tolerances are divided by sqrt(K) so that the RMS error norm of the stacked system
    bounds each leg's error as a single run would.
    """
    thrust = _check_common(controls, samples, thrust)
    starts = np.asarray(starts, dtype=float).reshape(-1, 6)
    legs = np.asarray(legs, dtype=float).reshape(-1, 2)
    K = starts.shape[0]
    if legs.shape[0] != K or K == 0:
        raise ValueError(f"legs: must be one (a, b) per start ({K}), got {legs.shape[0]}")
    if not (np.all(np.isfinite(starts)) and np.all(starts[:, State.V] > 0)):
        raise ValueError("starts: must be finite states with speed V > 0")
    if not (np.all(np.isfinite(legs)) and np.all(legs[:, 1] > legs[:, 0])):
        raise ValueError("legs: each (a, b) must be finite with b > a")
    params = _default_params() if params is None else params
    contact = _default_contact() if contact is None else contact
    cv = compiled_vehicle(params, samples, contact)
    m = samples
    a, h = legs[:, 0], legs[:, 1] - legs[:, 0]
    fn, compiled = _sampled_rhs(cv, controls, K)
    call = NumericFunction(fn)
    a_t, a_x, a_u, a_p, a_thrust = call.args
    thrust_at = thrust if callable(thrust) else None
    if thrust_at is None:
        a_thrust[:] = thrust
    control_at = _control_function(controls)
    rest = a_p.reshape(K, m - 1, 6)
    jn = np.arange(1, m) / (m - 1)
    two_L = 2.0 * params.L
    legs_of = np.repeat(np.arange(K), m - 1)  # the leg of each sampled past value
    h_rep = np.repeat(h, 6)
    run = call.run

    def fun(tau: float, z: np.ndarray, past_z: Any) -> np.ndarray:
        t = a + tau * h
        ages = (two_L / z[2::6])[:, None] * jn  # (K, m - 1), age 0 excluded
        tau_past = tau - ages / h[:, None]  # the sampled times in each leg's own clock
        own = tau_past >= 0.0
        if own.all():
            rest[...] = past_z.block(tau_past.ravel(), legs_of, 6).reshape(rest.shape)
        else:
            rest[~own] = past((t[:, None] - ages)[~own])
            if own.any():
                rest[own] = past_z.block(tau_past[own], legs_of.reshape(K, m - 1)[own], 6)
        a_t[:] = t
        a_x[:] = z
        if not compiled:
            a_u[:] = np.array([control_at(float(tk)) for tk in t]).reshape(-1)
        if thrust_at is not None:
            a_thrust[:] = [thrust_at(float(tk)) for tk in t]
        return run() * h_rep

    def lags(tau: float, z: np.ndarray) -> np.ndarray:
        return (cv.ages(z.reshape(K, VEHICLE_STATES)[:, State.V]) / h[:, None]).reshape(-1)

    scale = math.sqrt(K)
    integ = solve_dde(fun, (0.0, 1.0), lambda s: starts.reshape(-1),
                      delays=Delays(lags, margin=_MARGIN), y0=starts.reshape(-1), method=method,
                      rtol=rtol / scale, atol=atol / scale)
    return LegsResult(x=integ.y[-1].reshape(K, 6).copy(), success=integ.success,
                      message=integ.message, n_steps=integ.n_steps, nfev=integ.nfev,
                      n_unresolved=integ.n_unresolved)


def simulate_from_trim(
    params: Any = None,
    *,
    speed: float = 85.0,
    pitch: float = 0.0,
    y0: float = PAPER_INITIAL_DEPTH_Y,
    duration: float = 3.0,
    d_delta_N: float = 0.0,
    d_delta_F: float = 0.0,
    step_time: float = 0.0,
    step_duration: float = math.inf,
    samples: int = 16,
    contact: Any = None,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    t_eval: Sequence[float] | None = None,
) -> tuple[Any, SimulationResult]:
    """Trim at (speed [m/s], pitch [rad]), then fly ``duration`` [s] from level trim flight at depth
    y0 [m] with the trim thrust and trim controls plus an optional control step/pulse (increments
    d_delta_N, d_delta_F [rad] on step_time <= t < step_time + step_duration [s]).

    Returns (Trim, SimulationResult); the history before t=0 is the trim flight.
    """
    from ..vehicle.trim import trim as solve_trim

    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration: must be finite and > 0 s, got {duration}")
    if not math.isfinite(y0):
        raise ValueError(f"y0: must be finite, got {y0}")
    params = _default_params() if params is None else params
    tr = solve_trim(params, speed=speed, pitch=pitch)
    controls = step_controls(
        tr.delta_N, tr.delta_F, step_time=step_time, d_delta_N=d_delta_N, d_delta_F=d_delta_F,
        duration=step_duration,
    )
    x0 = (0.0, float(y0), float(tr.speed), 0.0, float(tr.pitch), 0.0)  # level: Theta = omega = 0
    result = simulate(
        controls, x0, (0.0, float(duration)), params=params, thrust=float(tr.thrust),
        samples=samples, contact=contact, rtol=rtol, atol=atol, t_eval=t_eval,
    )
    return tr, result


def summarize(result: SimulationResult) -> dict[str, Any]:
    """Key numbers of a simulation (SI units and radians; units in the key names)."""
    x, t, final = result.x, result.t, result.x[-1]
    out: dict[str, Any] = {
        "success": bool(result.success),
        "message": result.message,
        "t_final_s": float(t[-1]),
        "x_final_m": float(final[0]),
        "y_final_m": float(final[State.Y]),
        "V_final_mps": float(final[State.V]),
        "Theta_final_rad": float(final[State.GAMMA]),
        "theta_final_rad": float(final[State.PITCH]),
        "omega_final_radps": float(final[State.OMEGA]),
        "max_depth_drift_m": float(np.max(np.abs(x[:, State.Y] - x[0, State.Y]))),
        "max_abs_theta_change_rad": float(np.max(np.abs(x[:, State.PITCH] - x[0, State.PITCH]))),
        "thrust_N": float(np.mean(result.thrust)),  # the constant thrust (mean of a history)
        "n_steps": int(result.n_steps),
        "nfev": int(result.nfev),
        "n_unresolved_delays": int(result.n_unresolved),
    }
    for key, unit in (("h0", "m"), ("planing_force", "N"), ("planing_moment", "Nm"), ("w_F", "m")):
        try:
            values = getattr(result, key)
        except KeyError:
            continue
        out[f"max_{key}_{unit}"] = float(np.max(values))
        out[f"min_{key}_{unit}"] = float(np.min(values))
    try:
        out["contact_sample_fraction"] = float(np.mean(result.h0 > 0.0))
    except KeyError:
        pass
    return out


def trajectory_table(result: SimulationResult) -> tuple[list[str], list[list[float]]]:
    """(header, rows) of the trajectory at the output times, SI units and radians, units in names.

    Columns: t_s, the state, the controls, then h0_m, planing_force_N, w_F_m when available.
    """
    header = ["t_s", "x_m", "y_m", "V_mps", "Theta_rad", "theta_rad", "omega_radps",
              "delta_N_rad", "delta_F_rad"]
    columns = [result.t, *result.x.T, *result.u.T]
    for key, unit in (("h0", "m"), ("planing_force", "N"), ("planing_moment", "Nm"), ("w_F", "m")):
        try:
            columns.append(getattr(result, key))
        except KeyError:
            continue
        header.append(f"{key}_{unit}")
    rows = np.column_stack(columns).tolist()
    return header, rows
