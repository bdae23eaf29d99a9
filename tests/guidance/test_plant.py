"""The plant's actuators (supercav.guidance.plant): rate limit, saturation, lag, quantisation,
delay, checked against the closed forms of each; a command inside the limits is flown exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from supercav.guidance.plant import ActuatorModel, Actuators, SampledControls, _Command
from supercav.manoeuvres.flight import PolynomialControls, simulate
from supercav.vehicle import DEFAULT, trim

_DEG = math.pi / 180.0


class _Ramp:
    """A plan-like piece: deflections d0 + rate * t (rad, rad/s) for t in [0, tf]."""

    def __init__(self, d0, rate, tf):
        self.d0, self.rate, self.tf = np.asarray(d0, float), np.asarray(rate, float), float(tf)
        self.breaks = np.array([0.0, tf])

    def state(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        x = np.zeros((t.size, 8))
        x[:, 6:8] = self.d0 + t[:, None] * self.rate
        return x


def _model(**kw):
    return ActuatorModel(delta_max=(1.34 * _DEG, 1.34 * _DEG),
                         rate_max=(10.0 * _DEG, 10.0 * _DEG), **kw)


def test_a_command_past_the_rate_limit_is_flown_at_the_limit():
    cmd = _Command([0.0, 0.0])
    cmd.add(0.0, 0.05, _Ramp([0.0, 0.0], [20 * _DEG, -15 * _DEG], 0.05))
    act = Actuators(_model(), [0.0, 0.0])
    ctl = act.fly(cmd, 0.0, 0.05, 3)
    assert isinstance(ctl, SampledControls)
    t = np.linspace(0.0, 0.05, 11)
    flown = ctl.values(t)
    # the rate limiter from rest: delta = -+ 10 deg/s * t exactly (the command runs ahead)
    assert np.allclose(flown[:, 0], 10 * _DEG * t, atol=1e-12)
    assert np.allclose(flown[:, 1], -10 * _DEG * t, atol=1e-12)
    ext = act.extremes()
    assert ext["max_command_rate_degps"] == pytest.approx([20.0, 15.0], rel=1e-9)
    assert ext["max_flown_rate_degps"] == pytest.approx([10.0, 10.0], rel=1e-9)
    assert ext["limited_s"] == pytest.approx(0.05)
    # the next period continues from where the fins are (0.5 deg), not from the command (1 deg)
    cmd.add(0.05, 0.1, _Ramp([0.5 * _DEG, -0.5 * _DEG], [0.0, 0.0], 0.05))
    ctl2 = act.fly(cmd, 0.05, 0.1, 3)
    assert ctl2.values([0.1])[0] == pytest.approx([0.5 * _DEG, -0.5 * _DEG], abs=1e-12)


def test_saturation_at_the_deflection_bound():
    cmd = _Command([0.0, 0.0])
    cmd.add(0.0, 0.3, _Ramp([1.2 * _DEG, 0.0], [5 * _DEG, 0.0], 0.3))  # 1.2 -> 2.7 deg
    act = Actuators(_model(), [1.2 * _DEG, 0.0])
    ctl = act.fly(cmd, 0.0, 0.3, 3)
    v = ctl.values(np.linspace(0.0, 0.3, 31))[:, 0]
    assert np.max(v) == pytest.approx(1.34 * _DEG, abs=1e-15)
    t_hit = (1.34 - 1.2) / 5.0  # s, when the command crosses the bound
    assert ctl.values([0.5 * t_hit])[0, 0] == pytest.approx(1.2 * _DEG + 2.5 * _DEG * t_hit,
                                                            abs=1e-12)
    assert act.extremes()["max_command_deg"][0] == pytest.approx(2.7, rel=1e-9)
    assert act.extremes()["max_flown_deg"][0] == pytest.approx(1.34, rel=1e-12)


def test_a_command_inside_the_limits_is_flown_exactly():
    cmd = _Command([0.0, 0.0])
    plan = _Ramp([0.1 * _DEG, -0.2 * _DEG], [4 * _DEG, 3 * _DEG], 0.05)
    cmd.add(0.0, 0.05, plan)
    act = Actuators(_model(), [0.1 * _DEG, -0.2 * _DEG])
    ctl = act.fly(cmd, 0.0, 0.05, 3)
    assert isinstance(ctl, PolynomialControls)  # the exact command, no sampling
    t = np.linspace(0.0, 0.05, 7)
    assert np.allclose(ctl.values(t), plan.state(t)[:, 6:8], atol=1e-14)
    assert act.extremes()["limited_s"] == 0.0


def test_first_order_lag_step_response():
    cmd = _Command([0.0, 0.0])
    cmd.add(0.0, 0.2, _Ramp([1.0 * _DEG, 0.0], [0.0, 0.0], 0.2))  # a 1 deg step at t = 0
    m = ActuatorModel(delta_max=(0.1, 0.1), rate_max=(10.0, 10.0), lag_s=0.02, dt=1e-4)
    act = Actuators(m, [0.0, 0.0])
    ctl = act.fly(cmd, 0.0, 0.2, 3)
    t = np.array([0.01, 0.02, 0.06])
    # zero-order hold of the exact first-order response: 1 - exp(-t / tau) on the grid
    assert ctl.values(t)[:, 0] == pytest.approx(1.0 * _DEG * (1 - np.exp(-t / 0.02)), rel=1e-9)


def test_quantisation_and_delay():
    cmd = _Command([0.0, 0.0])
    cmd.add(0.0, 0.1, _Ramp([0.0, 0.0], [5 * _DEG, 0.0], 0.1))
    # (rate limit far away: the fins reach each quantum within one 1 ms grid step)
    m = ActuatorModel(delta_max=(0.1, 0.1), rate_max=(10.0, 10.0), quantum=0.1 * _DEG,
                      delay_s=0.02)
    act = Actuators(m, [0.0, 0.0])
    ctl = act.fly(cmd, 0.0, 0.1, 3)
    # before the delay has passed the fins see the command's value before t = 0 (trim 0)
    assert ctl.values([0.015])[0, 0] == pytest.approx(0.0, abs=1e-15)
    # at 0.06 s the command of 0.04 s, 0.2 deg, is a multiple of the quantum
    assert ctl.values([0.06])[0, 0] == pytest.approx(0.2 * _DEG, abs=1e-12)
    grid = ctl.values(np.arange(0.0, 0.1, 1e-3))[:, 0] / (0.1 * _DEG)
    assert np.allclose(grid, np.round(grid), atol=1e-9)


def test_the_simulator_flies_sampled_controls():
    """SampledControls drive flight.simulate like any schedule: a constant one is the constant
    control."""
    tr = trim(DEFAULT, speed=85.0)
    x0 = [0.0, -10.0, 85.0, 0.0, float(tr.pitch), 0.0]
    tt = np.linspace(0.0, 0.02, 21)
    sc = SampledControls(tt, np.tile([tr.delta_N, tr.delta_F], (21, 1)))
    from supercav.manoeuvres.flight import constant_controls

    a = simulate(sc, x0, (0.0, 0.02), thrust=tr.thrust)
    b = simulate(constant_controls(tr.delta_N, tr.delta_F), x0, (0.0, 0.02), thrust=tr.thrust)
    assert np.allclose(a.x[-1], b.x[-1], atol=1e-9)
