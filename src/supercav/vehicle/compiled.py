"""The vehicle's compiled CasADi functions, built once per (params, samples, contact) and cached.

The model is written once, symbolically (``dynamics.state_derivative``, ``forces.loads``); here it
becomes CasADi Functions with the *sampled* past as an input, for numeric use by the simulator,
the verification and anything else:

- ``rhs``:   (state[6], control[2], past[6m], ages[m], thrust) -> xdot[6]
- ``loads``: the same inputs -> the scalar fields of ``Loads`` (``load_names``), e.g. h0, w_F

``past`` holds the m past states row after row (past[6 j + i] = state i at age a_j), at the ages
a_j = (2L/V) j/(m-1) of ``dynamics.sample_ages`` (:meth:`CompiledVehicle.ages`). ``rhs_map(k)``
and ``loads_map(k)`` evaluate k cases in one call (inputs stacked as columns).
:class:`NumericFunction` evaluates a Function with little overhead (bound NumPy buffers).
No solver is imported here.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

import casadi as ca
import numpy as np

from .forces import EXACT, ContactModel, loads
from .params import DEFAULT, VehicleParams

__all__ = ["CompiledVehicle", "compiled_vehicle", "NumericFunction", "INPUT_NAMES"]

INPUT_NAMES = ("state", "control", "past", "ages", "thrust")


def _is_scalar_expr(value: Any) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, int | float):
        return True
    if isinstance(value, ca.SX | ca.MX | ca.DM):
        return value.shape == (1, 1)
    return False


class NumericFunction:
    """Low-overhead numeric evaluation of a CasADi Function with dense inputs and outputs.

    Binds persistent NumPy arrays to the Function's evaluation buffer once (``Function.buffer``);
    a call copies the inputs (each flattened in CasADi's column-major order: for a mapped
    Function with inputs of shape (r, k), pass an array of shape (k, r)) and runs the virtual
    machine: a few microseconds for the vehicle rhs, against ~100 us through
    ``Function.__call__``. One instance per user (the buffers are shared state).
    """

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self._args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i in range(fn.n_in()):
            if fn.nnz_in(i) != fn.numel_in(i):
                raise ValueError(f"fn: input {i} is sparse; NumericFunction needs dense inputs")
        self._buf, self._trigger = fn.buffer()
        for i, arr in enumerate(self._args):
            self._buf.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self._outs):
            self._buf.set_res(i, memoryview(arr))

    @property
    def args(self) -> list[np.ndarray]:
        """The bound input arrays (flat): write into them, then call :meth:`run`."""
        return self._args

    def run(self) -> np.ndarray:
        """Evaluate on the bound inputs; the first output, flat (a copy)."""
        self._trigger()
        return self._outs[0].copy()

    def __call__(self, *args: Any) -> np.ndarray:
        """The first output, flat (a copy), for the inputs ``args``."""
        for dest, value in zip(self._args, args, strict=True):
            dest[...] = np.reshape(value, -1)
        self._trigger()
        return self._outs[0].copy()


@dataclass(frozen=True, eq=False)
class CompiledVehicle:
    """The compiled functions of one (params, samples, contact); see the module docstring."""

    params: VehicleParams
    samples: int
    contact: ContactModel
    rhs: ca.Function
    loads: ca.Function | None
    load_names: tuple[str, ...]
    _maps: dict = field(default_factory=dict, repr=False)

    def ages(self, V: Any) -> np.ndarray:
        """Sampled ages [s] at speed V [m/s] (same arithmetic as ``dynamics.sample_ages``):
        (m,) for a float V, (k, m) for an array of k speeds."""
        V = np.asarray(V, dtype=float)
        j = np.arange(self.samples)
        return (2.0 * self.params.L / V[..., None]) * j / (self.samples - 1)

    def _mapped(self, which: str, k: int) -> ca.Function:
        key = (which, int(k))
        fn = self._maps.get(key)
        if fn is None:
            base = self.rhs if which == "rhs" else self.loads
            fn = base.map(int(k), "serial")
            if len(self._maps) > 64:
                self._maps.clear()
            self._maps[key] = fn
        return fn

    def rhs_map(self, k: int) -> ca.Function:
        """``rhs`` over k cases: inputs (6, k), (2, k), (6m, k), (m, k), (1, k) -> (6, k)."""
        return self._mapped("rhs", k)

    def loads_map(self, k: int) -> ca.Function:
        """``loads`` over k cases (inputs as :meth:`rhs_map`) -> (len(load_names), k)."""
        if self.loads is None:
            raise ValueError("the vehicle's Loads has no scalar fields")
        return self._mapped("loads", k)

    def evaluate_loads(self, state, control, past, ages, thrust) -> dict[str, np.ndarray]:
        """Loads of k cases in one mapped call: state (k, 6), control (k, 2), past (k, m, 6),
        ages (k, m), thrust float or (k,) -> {name: (k,)}."""
        state = np.asarray(state, dtype=float).reshape(-1, 6)
        k = state.shape[0]
        if self.loads is None or k == 0:
            return {name: np.empty(0) for name in self.load_names}
        fn = self.loads_map(k)
        thrust = np.broadcast_to(np.asarray(thrust, dtype=float).reshape(1, -1), (1, k))
        out = fn(state.T, np.asarray(control, dtype=float).reshape(k, 2).T,
                 np.asarray(past, dtype=float).reshape(k, -1).T,
                 np.asarray(ages, dtype=float).reshape(k, -1).T, thrust)
        values = np.asarray(out, dtype=float).reshape(len(self.load_names), k)
        return {name: values[i].copy() for i, name in enumerate(self.load_names)}


@functools.lru_cache(maxsize=32)
def compiled_vehicle(params: VehicleParams = DEFAULT, samples: int = 16,
                     contact: ContactModel = EXACT) -> CompiledVehicle:
    """The vehicle's CasADi Functions for (params, samples, contact), built once and cached."""
    from .dynamics import state_derivative

    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 2:
        raise ValueError(f"samples: must be an integer >= 2, got {samples!r}")
    last_error: Exception | None = None
    for sym in (ca.SX, ca.MX):
        try:
            X = sym.sym("state", 6)
            U = sym.sym("control", 2)
            P = sym.sym("past", 6 * samples)
            A = sym.sym("ages", samples)
            T = sym.sym("thrust")
            state = [X[i] for i in range(6)]
            control = [U[0], U[1]]
            past = [[P[6 * j + i] for i in range(6)] for j in range(samples)]
            ages = [A[j] for j in range(samples)]
            inputs = [X, U, P, A, T]
            f = state_derivative(state, control, past, ages, params, T, contact=contact)
            rhs = ca.Function("supercav_rhs", inputs, [ca.vertcat(*f)], list(INPUT_NAMES),
                              ["xdot"])
            loads_fn, load_names = None, ()
            ld = loads(state, control, past, ages, params, T, contact=contact)
            if is_dataclass(ld):
                items = [(fl.name, getattr(ld, fl.name)) for fl in fields(ld)]
            else:  # a NamedTuple or similar
                items = list(getattr(ld, "_asdict", lambda: {})().items())
            items = [(n, v) for n, v in items if _is_scalar_expr(v)]
            if items:
                load_names = tuple(n for n, _ in items)
                loads_fn = ca.Function("supercav_loads", inputs,
                                       [ca.vertcat(*[v for _, v in items])], list(INPUT_NAMES),
                                       ["loads"])
            return CompiledVehicle(params, samples, contact, rhs, loads_fn, load_names)
        except (RuntimeError, NotImplementedError, TypeError) as exc:  # SX not enough: use MX
            last_error = exc
    raise RuntimeError(f"could not build the vehicle CasADi functions: {last_error}")
