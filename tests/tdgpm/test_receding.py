"""The vehicle-free receding horizon (supercav.tdgpm.receding) on x' = -x(t - tau) + u + d(t):
the measured state and the measured past (a Chebyshev series in age) as runtime parameters,
the shifted warm start, the deadline and the fallback. The plant is integrated independently
(RK4 on a fine grid with the delay read from its own recorded trajectory)."""

import numpy as np
import pytest

from supercav.tdgpm import Mesh
from supercav.tdgpm.receding import RecedingHorizon, chebyshev_past, shift_plan

TAU, H, DT, U_MAX = 0.3, 1.0, 0.05, 2.0


def _controller(**kw):
    return RecedingHorizon(
        n_states=1, n_controls=1, horizon=H, memory=TAU, past_degree=8,
        dynamics=lambda t, x, u, past, p: [-past(t - TAU)[0] + u[0]],
        running_cost=lambda t, x, u, p: x[0] ** 2 + 0.1 * u[0] ** 2,
        terminal_cost=lambda t0, x0, tf, xf, p: 5.0 * xf[0] ** 2,
        mesh=Mesh(breaks=(0.0, 0.3, 0.6, 1.0), nodes=6),
        control_bounds=([-U_MAX], [U_MAX]), solver_options={"bound_controls": True}, **kw)


class Plant:
    """x' = -x(t - TAU) + u(t) + d(t), x = 1 for t <= 0, RK4 with step h (TAU/h integer: the
    delayed value is a grid value, the midpoint the mean of its neighbours)."""

    def __init__(self, h=0.001, disturbance=lambda t: 0.0):
        self.h, self.d = h, disturbance
        self.t, self.x = [0.0], [1.0]
        self.lag = int(round(TAU / h))

    def x_at(self, s):
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return np.where(s <= 0.0, 1.0, np.interp(s, self.t, self.x))

    def fly(self, u, duration):
        """Fly the control u(t_rel) (t_rel from now) for ``duration`` s."""
        t0 = self.t[-1]
        for _ in range(int(round(duration / self.h))):
            t, x, h = self.t[-1], self.x[-1], self.h
            k = len(self.t) - 1

            def delayed(j):  # x at grid index j - lag (the history before 0)
                return 1.0 if j - self.lag < 0 else self.x[j - self.lag]

            xd0, xd1 = delayed(k), delayed(k + 1) if k + 1 - self.lag < len(self.x) else \
                self.x[-1]
            xdm = 0.5 * (xd0 + xd1)

            def f(tt, xd):
                return -xd + float(u(tt - t0)) + self.d(tt)

            k1 = f(t, xd0)
            k2 = f(t + h / 2, xdm)
            k3 = f(t + h / 2, xdm)
            k4 = f(t + h, xd1)
            self.x.append(x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
            self.t.append(t + h)

    def past(self):
        now = self.t[-1]
        return lambda s: self.x_at(now + np.asarray(s))[:, None]


def _run(ctrl, plant, steps):
    out = []
    for k in range(steps):
        st = ctrl.step([plant.x[-1]], plant.past(), dt=DT if k else 0.0)
        out.append(st)
        plan = st.plan
        plant.fly(lambda t, plan=plan: plan.control(np.array([t]))[0, 0], DT)
    return out


def test_chebyshev_past_reproduces_a_smooth_past():
    coef = chebyshev_past(lambda s: np.column_stack([np.sin(3 * s), np.exp(s)]), 2, TAU, 8)
    xi = np.linspace(-1, 1, 101)
    s = -(xi + 1) * TAU / 2
    from numpy.polynomial import chebyshev as C
    np.testing.assert_allclose(C.chebval(xi, coef[0]), np.sin(3 * s), atol=1e-10)
    np.testing.assert_allclose(C.chebval(xi, coef[1]), np.exp(s), atol=1e-10)


def test_closed_loop_reaches_its_target_through_a_pulse():
    """From x = 1 (history 1) to 0, with an unmodelled pulse d = 1.5 on [0.6, 0.8] s: the loop
    re-plans every 50 ms from the measured state and past and ends within 0.01 of 0 at 2.25 s,
    every command inside its bounds, no fallback."""
    ctrl = _controller()
    plant = Plant(disturbance=lambda t: 1.5 if 0.6 <= t < 0.8 else 0.0)
    steps = _run(ctrl, plant, 45)
    assert not any(s.fallback for s in steps)
    assert abs(plant.x[-1]) < 0.01
    t = np.array(plant.t)
    x = np.array(plant.x)
    assert x[(t > 0.8) & (t < 0.9)].max() > 0.1  # the pulse did push it away
    for s in steps:
        u = s.plan.control(np.linspace(0.0, DT, 11))
        assert np.abs(u).max() <= U_MAX * (1 + 1e-6)


def test_the_shift_is_exact_on_a_plan_flown_without_disturbance():
    ctrl = _controller()
    plant = Plant()
    first = ctrl.step([1.0], plant.past())
    plan = first.plan
    plant.fly(lambda t: plan.control(np.array([t]))[0, 0], DT)
    # the plant flew the plan: its state is the plan's at DT (to the plan's own accuracy)
    assert plant.x[-1] == pytest.approx(float(plan.state(np.array([DT]))[0, 0]), abs=1e-4)
    g = shift_plan(plan, DT, H)
    t = g["t"][g["t"] <= H - DT]
    np.testing.assert_allclose(g["x"][: t.size], plan.state(t + DT), atol=1e-14)
    np.testing.assert_allclose(g["u"][: t.size], plan.control(t + DT), atol=1e-14)
    # the re-plan from the shifted plan: the measured state is the guess's start, and IPOPT
    # needs only a few iterations from it
    x_plan = float(plan.state(np.array([DT]))[0, 0])
    second = ctrl.step([x_plan], lambda s: np.where(
        DT + np.asarray(s) <= 0, 1.0, plan.state(np.maximum(DT + np.asarray(s), 0.0))[:, 0]
    )[:, None], dt=DT)
    assert not second.fallback and second.iterations <= 10
    assert float(second.plan.state(np.array([0.0]))[0, 0]) == pytest.approx(x_plan, abs=1e-12)


def test_a_failed_step_flies_the_previous_plan_shifted():
    ctrl = _controller()
    plant = Plant()
    first = ctrl.step([1.0], plant.past())
    ctrl.deadline_cpu_s = 1e-9  # nothing fits: IPOPT stops at once
    st = ctrl.step([0.9], plant.past(), dt=DT)
    assert st.fallback and st.status.startswith("fallback")
    t = np.linspace(0.0, H - DT, 21)
    np.testing.assert_allclose(st.plan.control(t), first.plan.control(t + DT), atol=1e-14)
    # the next step (deadline lifted) warm-starts from it and succeeds
    ctrl.deadline_cpu_s = None
    nxt = ctrl.step([0.9], plant.past(), dt=DT)
    assert not nxt.fallback


def test_the_iteration_cap_is_predicted_from_the_cpu_per_iteration():
    ctrl = _controller(deadline_cpu_s=0.5)
    plant = Plant()
    ctrl.step([1.0], plant.past())
    cap = ctrl.iteration_cap()
    per = max(ctrl._per_iter[-5:])
    assert cap == max(int(0.5 / per), 1)


def test_rti_method_closes_the_loop_too():
    ctrl = _controller(method="rti")
    plant = Plant()
    steps = _run(ctrl, plant, 30)
    assert not any(s.fallback for s in steps)
    assert abs(plant.x[-1]) < 0.02


def test_reserved_parameter_names_are_refused():
    with pytest.raises(ValueError, match="reserved"):
        _controller(parameters={"x0_0": 1.0})


def test_an_unsettled_rti_qp_hands_the_step_to_ipopt():
    ctrl = _controller(method="rti")
    plant = Plant()
    ctrl.step([1.0], plant.past())
    ctrl.solver.rti_engine.qp_max_iter = 0  # no active-set iteration: the QP cannot settle
    st = ctrl.step([0.95], plant.past(), dt=DT)
    assert not st.fallback and st.status == "Solve_Succeeded"
    assert float(st.plan.state(np.array([0.0]))[0, 0]) == pytest.approx(0.95, abs=1e-9)
