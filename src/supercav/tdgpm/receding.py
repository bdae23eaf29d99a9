"""A vehicle-free receding horizon on the TDGPM core: the measured state and the measured past
as runtime parameters, a shifted warm start, a CPU deadline with a predictive iteration cap, and
a fallback (docs/tdgpm.md, "Receding horizon").

:class:`RecedingHorizon` builds, once, one :class:`~supercav.tdgpm.OptimalControlProblem` on
the horizon [0, H] (time relative to the current instant) whose

* initial state is the parameters ``x0_0 .. x0_{n-1}`` (the measured state), and whose
* past before 0 (``past(s)``, s < 0: what the delayed dynamics read of the time before the
  horizon) is the parameters ``c_i_k``: per state i a Chebyshev series of degree ``past_degree``
  in the age a = -s on [0, memory], xi = 2 a / memory - 1, x_i(s) = sum_k c_i_k T_k(xi)
  (ages beyond ``memory`` read the series at a = memory);

and its :class:`~supercav.tdgpm.Solver`. :meth:`RecedingHorizon.step` (measured state, the
measured past as a callable of s < 0 or as coefficients, the time since the previous step)
re-solves it warm from the previous plan SHIFTED by that time (the plan's state and control
on [dt, H], held at its end value beyond H: on a plan flown without disturbance the shifted
guess is the optimum's own trajectory) with a CPU deadline: IPOPT with an iteration cap
predicted from the CPU per iteration of the previous steps (``method="ipopt"``), or real-time
iterations that never start one that cannot finish (``method="rti"``,
:meth:`RealTimeIteration.iterate`; a QP that does not settle hands the step to IPOPT in what is
left of the deadline). When the solve fails or runs out of time the step returns
the previous plan, shifted (``fallback`` True): the caller flies it and the next step starts
from it. Nothing here knows about vehicles.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.polynomial import chebyshev as npcheb

from .problem import OptimalControlProblem
from .solver import Solver

__all__ = ["RecedingHorizon", "HorizonStep", "chebyshev_past", "shift_plan"]


def chebyshev_past(past: Callable[[np.ndarray], np.ndarray], n_states: int, memory: float,
                   degree: int, samples: int | None = None) -> np.ndarray:
    """The Chebyshev coefficients (n_states x (degree + 1)) of ``past(s)`` (a callable of an
    array of times s < 0 returning (len(s), n_states)) in the age a = -s on [0, memory], fitted
    by least squares on Chebyshev-Lobatto points of the age interval (4 (degree + 1) of them by
    default): x_i(s) = sum_k c_ik T_k(2 a / memory - 1)."""
    K = samples or 4 * (degree + 1)
    xi = np.cos(np.pi * np.arange(K) / (K - 1))
    s = -(xi + 1.0) * memory / 2.0
    vals = np.asarray(past(s), dtype=float).reshape(K, n_states)
    return np.stack([npcheb.chebfit(xi, vals[:, i], degree) for i in range(n_states)])


def shift_plan(solution, dt: float, horizon: float, points: int = 200) -> dict:
    """A guess dict on [0, horizon] from ``solution`` (a plan on [0, horizon]) shifted by ``dt``:
    its state and control at t + dt, held at the plan's end value for t + dt > horizon."""
    t = np.linspace(0.0, horizon, points)
    ts = np.minimum(t + dt, solution.tf)
    return {"t": t, "x": np.asarray(solution.state(ts)), "u": np.asarray(solution.control(ts)),
            "t0": 0.0, "tf": horizon}


def _cheb_symbolic(coefs, xi):
    """sum_k coefs[k] T_k(xi) for a CasADi symbol xi (three-term recurrence)."""
    t_prev, t_cur = 1.0, xi
    out = coefs[0] * t_prev
    if len(coefs) > 1:
        out = out + coefs[1] * t_cur
    for k in range(2, len(coefs)):
        t_prev, t_cur = t_cur, 2.0 * xi * t_cur - t_prev
        out = out + coefs[k] * t_cur
    return out


@dataclass(frozen=True)
class HorizonStep:
    """One receding-horizon step: ``plan`` (a Solution on [0, H], time relative to the step's
    instant: fly ``plan.control(t)``), ``status`` (the solve's, or "fallback: ..."),
    ``fallback`` (True: the plan is the previous one shifted), ``cpu`` CPU seconds of the step,
    ``iterations`` of the solve, ``iteration_cap`` the predicted cap it ran with (None: none)."""

    plan: object
    status: str
    fallback: bool
    cpu: float
    iterations: int
    iteration_cap: int | None


class RecedingHorizon:
    """Receding-horizon optimal control of a delay system (module docstring).

    ``dynamics(t, x, u, past, p)``, ``running_cost(t, x, u, p)``, ``terminal_cost(t0, x0, tf,
    xf, p)`` as for :class:`~supercav.tdgpm.OptimalControlProblem` (always with ``p``: it holds
    the parameters ``x0_i``, ``c_i_k`` and the caller's ``parameters``); ``horizon`` H (s),
    ``memory`` the longest delay (s) of the dynamics (the past the series covers),
    ``past_degree`` its Chebyshev degree; ``mesh`` the horizon's mesh; ``state_bounds``,
    ``control_bounds``, ``final_state`` as for the problem. ``method`` "ipopt" or "rti",
    ``deadline_cpu_s`` the CPU budget of a step (None: none), ``options`` IPOPT options,
    ``rti_steps`` the real-time iterations per step with ``method="rti"`` (default 1: the
    real-time iteration proper; fewer when the KKT residual is already <= 1e-8),
    ``solver_options`` more keywords of :class:`~supercav.tdgpm.Solver` (e.g.
    ``{"bound_controls": True, "bound_states": (0,)}``: the bounds between the nodes).
    """

    def __init__(self, *, n_states: int, n_controls: int, dynamics, horizon: float,
                 memory: float, mesh, running_cost=None, terminal_cost=None,
                 past_degree: int = 8, state_bounds=None, control_bounds=None,
                 final_state=None, parameters: dict | None = None, method: str = "ipopt",
                 deadline_cpu_s: float | None = None, options: dict | None = None,
                 initial_guess: dict | None = None, solver_options: dict | None = None,
                 rti_steps: int = 1):
        if method not in ("ipopt", "rti"):
            raise ValueError(f"method must be 'ipopt' or 'rti', got {method!r}")
        for name, v in (("horizon", horizon), ("memory", memory)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0 (s), got {v!r}")
        if isinstance(past_degree, bool) or not isinstance(past_degree, int) or \
                past_degree < 0:
            raise ValueError(f"past_degree must be an integer >= 0, got {past_degree!r}")
        if deadline_cpu_s is not None and not (deadline_cpu_s > 0):
            raise ValueError(f"deadline_cpu_s must be > 0 (s), got {deadline_cpu_s!r}")
        n, m, K = n_states, n_controls, past_degree + 1
        self.n, self.m, self.horizon, self.memory = n, m, float(horizon), float(memory)
        self.degree = past_degree
        self.method = method
        self.rti_steps = int(rti_steps)
        self.deadline_cpu_s = deadline_cpu_s
        self.x0_names = [f"x0_{i}" for i in range(n)]
        self.c_names = [[f"c_{i}_{k}" for k in range(K)] for i in range(n)]
        user = dict(parameters or {})
        clash = set(user) & (set(self.x0_names) | {c for row in self.c_names for c in row})
        if clash:
            raise ValueError(f"parameters: {sorted(clash)[0]} is reserved for the measured "
                             f"state and past")
        params = {**{nm: 0.0 for nm in self.x0_names},
                  **{c: 0.0 for row in self.c_names for c in row}, **user}
        mem = self.memory

        def history(s, p):
            age = ca.fmin(ca.fmax(-s, 0.0), mem)
            xi = 2.0 * age / mem - 1.0
            return [_cheb_symbolic([p[c] for c in self.c_names[i]], xi) for i in range(n)]

        self.problem = OptimalControlProblem(
            n_states=n, n_controls=m, dynamics=dynamics, history=history,
            running_cost=running_cost, terminal_cost=terminal_cost, t0=0.0, tf=self.horizon,
            initial_state=lambda p: [p[nm] for nm in self.x0_names], final_state=final_state,
            state_bounds=state_bounds, control_bounds=control_bounds, parameters=params)
        self.user_parameters = user
        self.solver = Solver(self.problem, mesh, guess=initial_guess, options=options,
                             parameters=params, **dict(solver_options or {}))
        self.plan = None  # the last plan (a Solution on [0, H])
        self._per_iter: list[float] = []  # CPU s per IPOPT iteration of the last steps
        self._initial_guess = initial_guess

    # --------------------------------------------------------------------------- parameters
    def parameters_for(self, x_now: Sequence[float], past, extra: dict | None = None) -> dict:
        """The runtime parameters of a step: the measured state ``x_now`` (n), the measured
        past (a callable of s < 0 -> (len(s), n), or coefficients n x (degree + 1)), and the
        caller's parameters ``extra``."""
        x_now = np.asarray(x_now, dtype=float).ravel()
        if x_now.size != self.n or not np.all(np.isfinite(x_now)):
            raise ValueError(f"x_now must be {self.n} finite values")
        coef = past if not callable(past) else chebyshev_past(past, self.n, self.memory,
                                                              self.degree)
        coef = np.asarray(coef, dtype=float).reshape(self.n, self.degree + 1)
        out = {nm: float(v) for nm, v in zip(self.x0_names, x_now, strict=True)}
        for i in range(self.n):
            out.update({c: float(v) for c, v in zip(self.c_names[i], coef[i], strict=True)})
        out.update(extra or {})
        return out

    def iteration_cap(self) -> int | None:
        """The predicted IPOPT iteration cap of the next step: what fits the deadline at the
        largest CPU per iteration of the last 5 steps (None: no deadline or no history)."""
        if self.deadline_cpu_s is None or not self._per_iter:
            return None
        per = max(self._per_iter[-5:])
        return max(int(self.deadline_cpu_s / per), 1) if per > 0 else None

    # -------------------------------------------------------------------------------- step
    def step(self, x_now, past, dt: float = 0.0, extra: dict | None = None) -> HorizonStep:
        """Plan from the measured state and past, warm from the previous plan shifted by ``dt``
        (s since the previous step); the fallback when the solve fails or runs out of time."""
        cpu0 = time.process_time()
        S = self.solver
        p = self.parameters_for(x_now, past, extra)
        prev = self.plan
        if prev is None:
            guess = self._initial_guess
        else:
            base = prev._plan if isinstance(prev, _ShiftedPlan) else prev
            guess = S.with_primal(base, shift_plan(prev, dt, self.horizon), p)
        cap = self.iteration_cap()
        if self.method == "rti":
            left = self.deadline_cpu_s
            sol = S.rti_engine.iterate(p, guess=guess if prev is not None else
                                       S.solve(p, guess=guess), tol=1e-8,
                                       max_steps=self.rti_steps, deadline_cpu_s=left)
            ok = sol.success or sol.status == "RTI_Converged"
            iters = len(sol.stats.get("rti_steps", ()))
            if not ok and sol.status != "RTI_Deadline":
                # the QP did not settle: IPOPT from the same shifted plan, in what is left
                left = None if self.deadline_cpu_s is None else \
                    self.deadline_cpu_s - (time.process_time() - cpu0)
                if left is None or left > 0.01:
                    opts = {} if left is None else {"ipopt.max_cpu_time": left}
                    sol = S.solve(p, guess=guess, options=opts or None)
                    ok = bool(sol.success)
                    iters += max(int(sol.iterations), 0)
        else:
            opts = {}
            if cap is not None:
                opts["ipopt.max_iter"] = cap
            if self.deadline_cpu_s is not None:
                opts["ipopt.max_cpu_time"] = float(self.deadline_cpu_s)
            c1 = time.process_time()
            sol = S.solve(p, guess=guess, options=opts or None)
            iters = max(int(sol.iterations), 0)
            if iters:
                self._per_iter.append((time.process_time() - c1) / iters)
            ok = bool(sol.success)
        if ok:
            self.plan = sol
            return HorizonStep(plan=sol, status=sol.status, fallback=False,
                               cpu=time.process_time() - cpu0, iterations=iters,
                               iteration_cap=cap)
        if prev is None:
            raise RuntimeError(f"receding horizon: the first solve failed ({sol.status}); "
                               f"there is no plan to fall back on")
        # the fallback: the previous plan, shifted (re-timed to this instant)
        fb = _shifted_solution(prev, dt)
        self.plan = fb
        return HorizonStep(plan=fb, status=f"fallback: {sol.status}", fallback=True,
                           cpu=time.process_time() - cpu0, iterations=iters, iteration_cap=cap)

    def cpu_median(self, steps: Sequence[HorizonStep]) -> float:
        return statistics.median(s.cpu for s in steps) if steps else math.nan


class _ShiftedPlan:
    """The previous plan re-timed by ``dt`` (state(t) = plan.state(t + dt), held at its end):
    what the fallback flies; it keeps the plan's solver point for the next warm start."""

    def __init__(self, plan, dt):
        self._plan, self._dt = plan, float(dt)
        self.t0, self.tf = plan.t0, plan.tf
        self.status, self.success = "fallback", False
        self._extra = plan._extra
        self.stats = plan.stats

    @property
    def solver(self):
        return self._plan.solver

    def state(self, t):
        return self._plan.state(np.minimum(np.asarray(t, dtype=float) + self._dt, self.tf))

    def control(self, t):
        return self._plan.control(np.minimum(np.asarray(t, dtype=float) + self._dt, self.tf))


def _shifted_solution(plan, dt):
    return _ShiftedPlan(plan, dt)
