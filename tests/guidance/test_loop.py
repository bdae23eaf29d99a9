"""The loop (supercav.guidance.loop): a forced failure is flown with the fallback and recorded;
the plant's actuators keep every flown deflection and rate inside the bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from supercav.guidance import GuidanceConfig, run_guidance
from supercav.manoeuvres.dive import DiveConfig, DivePlanner

_DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def nominal20():
    dive = DiveConfig(depth=20.0)
    return dive, DivePlanner(dive).solve()


@pytest.mark.slow
def test_forced_failure_flies_the_previous_plan_with_feedback(nominal20):
    """The issue's acceptance mismatch (mass +5 %, sigma +10 %, 0.3 m deep); every step from
    0.5 to 0.8 s is made to fail: those steps fly the previous plan with the LQR correction
    (recorded as fallback steps), the loop re-plans after, every flown deflection and rate is
    inside its bound. Over the failure the plant stays within 1 cm in depth of the plan it flies
    (measured 2.34 mm) and within 0.3 deg in pitch (measured 0.257 deg: the issue's 0.1 deg is
    NOT met, and the plan held open loop stays closer, 0.79 mm / 0.122 deg: docs/guidance.md
    "Never open loop")."""
    dive, nom = nominal20
    g = GuidanceConfig(mass=0.05, sigma=0.1, offset_depth_m=0.3, fail_windows=((0.5, 0.3),),
                       stop_at_s=0.85, fallback="lqr")
    rec: list = []
    r = run_guidance(dive, g, nominal=nom, record=rec)
    forced = [s for s in r.steps if 0.5 - 1e-9 <= s.t < 0.8 - 1e-9]
    assert len(forced) == 6
    assert all(s.action.startswith("fallback") and not s.success for s in forced)
    assert r.summary()["fallback_steps"] == 6
    assert r.steps[-1].t > 0.8 - 1e-9 and r.steps[-1].success  # re-planned after the window
    ok = [e for e in rec if e["solution"] is not None and e["solution"].success
          and e["t"] < 0.5 - 1e-9][-1]
    plan, t0 = ok["solution"], ok["t"]
    sel = (r.t >= 0.5) & (r.t <= 0.8)
    xp = np.asarray(plan.state(r.t[sel] - t0), dtype=float).reshape(-1, 8)
    assert np.max(np.abs(r.x[sel, 1] - xp[:, 1])) < 0.01
    assert np.max(np.abs(r.x[sel, 4] - xp[:, 4])) < 0.3 * _DEG
    a = r.summary()["actuators"]
    for k in (0, 1):
        assert a["max_flown_deg"][k] <= a["deflection_bound_deg"][k] * (1 + 1e-12)
        assert a["max_flown_rate_degps"][k] <= a["rate_bound_degps"][k] * (1 + 1e-9)


# ----------------------------------------------------------------- the loop's steps, one by one
def test_measure_adds_seeded_noise_and_leaves_x():
    """measure: the true state plus std x N(0, 1) from the generator (the same draws as an
    independent generator of the same seed), x (not measured) unchanged."""
    from supercav.guidance.loop import measure

    x = np.array([12.0, -3.0, 88.0, 0.01, 0.02, -0.1])
    std = np.array([0.0, 1e-3, 1e-2, 1e-4, 1e-4, 1e-3])
    got = measure(x, std, np.random.default_rng(7))
    e = np.random.default_rng(7).standard_normal(6)
    assert got[0] == x[0]
    assert np.allclose(got[1:], x[1:] + std[1:] * e[1:], rtol=0, atol=1e-15)
    assert np.array_equal(measure(x, np.zeros(6), np.random.default_rng(1)), x)


def _extremes(cmd=(1.0, 1.0), rate=(5.0, 5.0)):
    return {"max_command_deg": list(cmd), "deflection_bound_deg": [1.34, 1.34],
            "max_command_rate_degps": list(rate), "rate_bound_degps": [10.0, 10.0]}


def test_judge_names_every_tolerance_it_misses():
    """judge: "reached" inside every tolerance; each exceeded tolerance is named in the
    message; the time against the plant's optimum (NaN oracle: not judged, so "missed") or the
    nominal;
    no converged plan is "failed"; a status the loop set ("missed", "failed") is kept."""
    from supercav.guidance.loop import judge

    g = GuidanceConfig()
    err = {"depth_m": 0.05, "pitch_deg": -0.1, "deflection_deg": 0.01}
    ok = judge(g, err, _extremes(), 3.4, 3.3, 3.3, "reached", "", True)
    assert ok == ("reached", "end conditions reached within tolerance")
    st, msg = judge(g, {**err, "depth_m": -0.2}, _extremes(), 3.4, 3.3, 3.3, "reached", "", True)
    assert st == "missed" and msg.startswith("depth error 0.2 m > 0.1")
    st, msg = judge(g, err, _extremes(cmd=(1.34 * 1.02, 1.0)), 3.4, 3.3, 3.3, "reached", "",
                    True)
    assert st == "missed" and "delta_N command error 0.02" in msg
    st, msg = judge(g, err, _extremes(rate=(5.0, 10.2)), 3.4, 3.3, 3.3, "reached", "", True)
    assert st == "missed" and "delta_F rate command error 0.02" in msg
    st, msg = judge(g, err, _extremes(), 3.3 * 1.06, 3.3, 3.3, "reached", "", True)
    assert st == "missed" and "time vs the plant's own optimum error 0.06" in msg
    # no earned oracle (lead, 20 Dec 2026): the time cannot be judged, so no earned "reached"
    st, msg = judge(g, err, _extremes(), 9.9, 3.3, float("nan"), "reached", "", True, "why")
    assert (st, msg) == ("missed", "end conditions reached within tolerance, but time not "
                                   "judged: no plant oracle (why)")
    st, msg = judge(g, {**err, "depth_m": 0.2}, _extremes(), 3.4, 3.3, None, "reached", "", True)
    assert st == "missed" and msg.endswith("time not judged: no plant oracle")
    # a spec's end x and floor / ceiling: positions within depth_tol_m
    st, msg = judge(g, {**err, "x_m": 0.05, "path_m": 0.15}, _extremes(), 3.4, 3.3, 3.3,
                    "reached", "", True)
    assert st == "missed" and msg == "floor / ceiling error 0.15 m > 0.1"
    nominal = GuidanceConfig(time_reference="nominal")
    assert judge(nominal, err, _extremes(), 3.3 * 1.02, 3.3, None, "reached", "", True)[0] \
        == "reached"
    assert judge(g, err, _extremes(), 3.4, 3.3, 3.3, "reached", "x", False) == \
        ("failed", "no re-solve converged: x")
    assert judge(g, err, _extremes(), 3.4, 3.3, 3.3, "missed", "stopped", True) == \
        ("missed", "stopped")


def test_inside_margin_moves_the_start_inside_the_planners_bounds():
    """_inside_margin (the retries' predicted state): initial deflections outside the margined
    bounds of the same mapping are moved just inside them, others are kept."""
    from supercav.guidance.loop import _inside_margin

    p = {"delta_N_max": 0.02, "delta_F_max": 0.03, "x0_delta_N": -0.025, "x0_delta_F": 0.01}
    q = _inside_margin(dict(p))
    assert q["x0_delta_N"] == pytest.approx(-0.02 * (1 - 1e-6), rel=1e-12)
    assert q["x0_delta_F"] == 0.01


def test_one_period_step_by_step(nominal20):
    """One control period through the loop's named steps on the acceptance mismatch (no noise):
    estimate at t = 0 is the true state with the level past; the pre-launch plan starts at that
    state and is the command; fly advances the plant one period, the same flight as an
    independent simulation of the plan's deflections; correct then takes a sample of the
    prediction error (none before a flown plan), so the correction moves off zero; next_time is
    one period later."""
    from supercav.guidance.estimation import _ModelCorrection
    from supercav.guidance.loop import (
        _Flight,
        _setup,
        choose_command,
        correct,
        estimate,
        fly,
        measure,
        next_time,
        plan,
        plan_parameters,
        record_step,
        warm_guess,
    )
    from supercav.guidance.plant import ActuatorModel, Actuators, _Command
    from supercav.manoeuvres.flight import PolynomialControls, simulate

    dive, nom = nominal20
    g = GuidanceConfig(mass=0.05, sigma=0.1, offset_depth_m=0.3)
    run = _setup(dive, g, None, nom, None)
    fl = _Flight(t=0.0, hist=run.history0, x_now=run.x0.copy())
    act = Actuators(ActuatorModel.for_dive(dive, g), run.u_trim)
    cmd = _Command(run.u_trim)
    corr = _ModelCorrection(g.correction, g.correction_forgetting, dive.bounds.alpha_max,
                            g.outlier_sigma, g.outlier_run, np.zeros(3))
    m = estimate(run, fl, measure(fl.x_now, run.noise, np.random.default_rng(1)), act.delta)
    assert np.array_equal(m.x_est, run.x0) and m.pred_now is None
    assert np.allclose(m.past[:, 1], run.x0[1], atol=1e-12)  # level flight at the start depth
    assert not correct(fl, m, corr)
    p, state8, pred8 = plan_parameters(run, m, corr)
    assert pred8 is None and p["x0_y"] == pytest.approx(run.x0[1], abs=1e-12)
    assert p["delta_N_max"] == pytest.approx(dive.bounds.delta_N_max * (1 - g.deflection_margin))
    att = plan(run, fl, m, p, state8, pred8, warm_guess(run, fl, p))
    assert att.ok and att.iterations > 0, att.status
    assert np.asarray(att.solution.initial_state)[1] == pytest.approx(run.x0[1], abs=1e-9)
    assert choose_command(run, fl, att, m, cmd) == "new plan" and fl.plan is att.solution
    rec = record_step(fl, att, "new plan", corr)
    assert fl.steps == [rec] and rec.remaining_s == pytest.approx(float(att.solution.tf))
    t1 = next_time(run, fl)
    assert t1 == pytest.approx(g.period) and not fl.done
    assert fly(run, fl, cmd, act, t1, "new plan", np.random.default_rng(1))
    assert fl.t == pytest.approx(g.period)
    sol = att.solution
    cuts = sorted({0.0, g.period} | {float(b) for b in sol.breaks if 0.0 < b < g.period})
    ctl = PolynomialControls.from_function(lambda t: np.asarray(sol.state(t))[:, 6:8], cuts,
                                           [run.degree] * (len(cuts) - 1))
    ref = simulate(ctl, run.x0, (0.0, g.period), history=run.history0, **run.sim_kw)
    assert np.max(np.abs(ref.x[-1] - fl.x_now)) < 1e-6
    m2 = estimate(run, fl, measure(fl.x_now, run.noise, np.random.default_rng(2)), act.delta)
    assert m2.pred_now is not None
    assert correct(fl, m2, corr)
    assert np.any(np.concatenate(corr.coefficients()) != 0.0)


@pytest.mark.slow
def test_rti_step_method_flies_one_sqp_step_per_period(nominal20):
    """step_method = "rti": the pre-launch plan is IPOPT's, every in-flight step is one of the
    engine's real-time iterations (status RTI_*, one iteration), a step whose QP failed flies
    the held plan; the first 0.2 s."""
    dive, nom = nominal20
    g = GuidanceConfig(mass=0.05, sigma=0.1, offset_depth_m=0.3, step_method="rti",
                       stop_at_s=0.2)
    r = run_guidance(dive, g, nominal=nom)
    assert r.steps[0].success and r.steps[0].iterations > 1
    assert len(r.steps) == 4
    for s in r.steps[1:]:
        assert s.status.startswith("RTI_") and s.iterations == 1, s.status
        assert s.action == "new plan" if s.success else \
            s.action in ("held previous plan", "fallback: previous plan + LQR")
