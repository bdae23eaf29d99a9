"""Issue 21 point 3, "never open loop": over a forced 0.3 s failure the default fallback (the
previous plan with the delay-aware TV-LQR, supercav.guidance.policy) keeps the plant within
1 cm / 0.1 deg of the plan it flies; the plan held open loop does not (docs/guidance.md
"3. Never open loop")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from supercav.guidance import GuidanceConfig, run_guidance
from supercav.manoeuvres.dive import DiveConfig, DivePlanner

_DEG = math.pi / 180.0
#: the issue's documented measurement noise
NOISE = {"noise_depth_m": 0.001, "noise_speed_mps": 0.01, "noise_angle_deg": 0.01,
         "noise_rate_degps": 0.05}


@pytest.fixture(scope="module")
def nominal20():
    dive = DiveConfig(depth=20.0)
    return dive, DivePlanner(dive).solve()


def _forced(dive, nom, **kw):
    """The acceptance mismatch (mass +5 %, sigma +10 %, 0.3 m deep), every step from 0.5 to
    0.8 s made to fail: the run, and the largest distance (depth m, pitch rad) of the plant from
    the plan made at 0.45 s over [0.5, 0.8] s."""
    g = GuidanceConfig(mass=0.05, sigma=0.1, offset_depth_m=0.3, fail_windows=((0.5, 0.3),),
                       stop_at_s=0.85, **kw)
    rec: list = []
    r = run_guidance(dive, g, nominal=nom, record=rec)
    ok = [e for e in rec if e["solution"] is not None and e["solution"].success
          and e["t"] < 0.5 - 1e-9][-1]
    plan, t0 = ok["solution"], ok["t"]
    assert t0 == pytest.approx(0.45)
    sel = (r.t >= 0.5) & (r.t <= 0.8)
    xp = np.asarray(plan.state(r.t[sel] - t0), dtype=float).reshape(-1, 8)
    return r, np.max(np.abs(r.x[sel, 1] - xp[:, 1])), np.max(np.abs(r.x[sel, 4] - xp[:, 4]))


@pytest.mark.slow
def test_the_fallback_holds_the_plan_within_1cm_and_0p1deg(nominal20):
    """The defaults (fallback "lqr", its feedback every 10 ms): the six forced steps fly the
    fallback and are recorded, the loop re-plans after; the plant stays within 1 cm / 0.1 deg
    of the plan (measured 1.0 mm / 0.090 deg, most of it the 0.075 deg the plan had drifted
    before the first failed step); the plan held open loop drifts farther in pitch (0.128 deg,
    outside 0.1 deg). Every flown deflection and rate is inside its bound."""
    dive, nom = nominal20
    g = GuidanceConfig()
    assert g.fallback == "lqr" and g.fallback_period == pytest.approx(0.01)
    r, dy, dth = _forced(dive, nom)
    forced = [s for s in r.steps if 0.5 - 1e-9 <= s.t < 0.8 - 1e-9]
    assert len(forced) == 6
    assert all(s.action == "fallback: previous plan + LQR" and not s.success for s in forced)
    assert r.summary()["fallback_steps"] == 6
    assert r.steps[-1].t > 0.8 - 1e-9 and r.steps[-1].success
    assert dy < 0.01 and dth < 0.1 * _DEG, (dy, dth / _DEG)
    a = r.summary()["actuators"]
    for k in (0, 1):
        assert a["max_flown_deg"][k] <= a["deflection_bound_deg"][k] * (1 + 1e-12)
        assert a["max_flown_rate_degps"][k] <= a["rate_bound_degps"][k] * (1 + 1e-9)
    r_hold, _dy_hold, dth_hold = _forced(dive, nom, fallback="hold")
    assert all(s.action == "held previous plan" for s in r_hold.steps
               if 0.5 - 1e-9 <= s.t < 0.8 - 1e-9)
    assert dth_hold > 0.1 * _DEG > dth


@pytest.mark.slow
def test_the_fallback_holds_the_plan_under_noise(nominal20):
    """The same forced failure with the documented measurement noise (seed 1): still within
    1 cm / 0.1 deg (measured 1.8 mm / 0.066 deg; the held plan 4.0 mm / 0.195 deg)."""
    dive, nom = nominal20
    _r, dy, dth = _forced(dive, nom, **NOISE)
    assert dy < 0.01 and dth < 0.1 * _DEG, (dy, dth / _DEG)
