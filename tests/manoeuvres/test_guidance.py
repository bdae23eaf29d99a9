"""Receding-horizon guidance (supercav.manoeuvres.guidance): configuration, the simulator's
external-force hook, the loop in a perturbed plant, and the CLI's bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from supercav.cli import main
from supercav.manoeuvres.dive import DiveConfig, DivePlanner
from supercav.manoeuvres.flight import constant_controls, simulate
from supercav.manoeuvres.guidance import (
    ForcePulse,
    GuidanceConfig,
    RecedingHorizon,
    guidance_config_from_dict,
    load_guidance_config,
    parse_assignments,
    plant_params,
    run_guidance,
)
from supercav.vehicle import DEFAULT, trim

_DEG = math.pi / 180.0
#: the loop as it was before issue 21 (no actuator saturation, bounds at the nodes only, the held
#: plan flown open loop, time judged against the nominal optimum): the slow tests below measure
#: that loop; the new defaults are tested in tests/guidance/
LEGACY = {"actuator_saturate": False, "bound_points": 0, "bound_controls": False,
          "fallback": "hold", "time_reference": "nominal", "deflection_margin": 0.0}


# ---------------------------------------------------------------------------- configuration
def test_parse_assignments_percent_and_fraction():
    out = parse_assignments("mass=+5%, sigma=0.1", ("mass", "sigma"), "--mismatch", True)
    assert out == {"mass": pytest.approx(0.05), "sigma": pytest.approx(0.1)}
    with pytest.raises(ValueError, match="--mismatch: unknown key 'volume'"):
        parse_assignments("volume=1", ("mass",), "--mismatch", True)
    with pytest.raises(ValueError, match=r"--offset.depth: not a number"):
        parse_assignments("depth=3%", ("depth",), "--offset", False)


@pytest.mark.parametrize("kw, field", [({"period": 0.0}, "period"), ({"mass": 0.9}, "mass"),
                                       ({"nodes": (4, 4)}, "nodes"), ({"seed": -1}, "seed"),
                                       ({"breaks": (0.0, 0.5)}, "breaks"),
                                       ({"cavity": "none"}, "cavity"),
                                       ({"max_step_cpu_s": 0.0}, "max_step_cpu_s")])
def test_config_errors_name_the_field(kw, field):
    with pytest.raises(ValueError, match=rf"^{field}"):
        GuidanceConfig(**kw)


def test_toml_reader(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text('period = 0.04\nseed = 7\nnoise_depth_m = 0.001\n'
                    '[mismatch]\nmass = "+5%"\nsigma = 0.1\n[offset]\ndepth = 0.3\n'
                    '[[disturbance]]\nstart_s = 1.5\nduration_s = 0.2\nforce_y_N = 200.0\n')
    g = load_guidance_config(path)
    assert (g.period, g.seed, g.noise_depth_m) == (0.04, 7, 0.001)
    assert g.mass == pytest.approx(0.05) and g.sigma == pytest.approx(0.1)
    assert g.offset_depth_m == 0.3
    assert g.disturbances == (ForcePulse(1.5, 0.2, 200.0),)
    with pytest.raises(ValueError, match=r"^disturbance\.force: unknown key \(allowed: "):
        guidance_config_from_dict({"disturbance": [{"start_s": 1, "duration_s": 1, "force": 2}]})
    with pytest.raises(ValueError, match=r"^colour: unknown key \(allowed: "):
        guidance_config_from_dict({"colour": 1})


def test_plant_params_relative_errors():
    p = plant_params(DiveConfig(), GuidanceConfig(mass=0.05, sigma=-0.1, fin_lift=0.02))
    assert p.m == pytest.approx(DEFAULT.m * 1.05)
    assert p.sigma == pytest.approx(DEFAULT.sigma * 0.9)
    assert p.fin_chord == pytest.approx(DEFAULT.fin_chord * 1.02)
    assert p.I_z == DEFAULT.I_z and p.C_x0 == DEFAULT.C_x0


# ---------------------------------------------------------------------------- force hook
def test_external_force_changes_path_angle_by_F_over_mV():
    """A vertical force F on level trim flight adds Theta' = F/(m V) (velocity frame): over a
    short time the path-angle difference is F t/(m V) to first order."""
    tr = trim(DEFAULT, speed=85.0)
    x0 = [0.0, -10.0, 85.0, 0.0, float(tr.pitch), 0.0]
    u = constant_controls(tr.delta_N, tr.delta_F)
    F, T = 200.0, 2e-3
    base = simulate(u, x0, (0.0, T), thrust=tr.thrust)
    none = simulate(u, x0, (0.0, T), thrust=tr.thrust, external_force=None)
    pushed = simulate(u, x0, (0.0, T), thrust=tr.thrust, external_force=lambda t: (0.0, F))
    assert np.array_equal(base.x, none.x)
    d_theta = pushed.x[-1, 3] - base.x[-1, 3]
    assert d_theta == pytest.approx(F * T / (DEFAULT.m * 85.0), rel=2e-2)
    # along the path the force acts only through the small path angle it creates (second order):
    # |dV| ~ F sin(dTheta) T / m ~ 1e-6 m/s
    assert abs(pushed.x[-1, 2] - base.x[-1, 2]) < 1e-5


# ---------------------------------------------------------------------------- the loop
@pytest.fixture(scope="module")
def nominal20():
    # the paper-mode nominal these cases were measured with (issue 19 made mesh 'segments' the
    # DiveConfig default; with it, seed 2 of the noise case ended 0.58 m off)
    dive = DiveConfig(depth=20.0, mesh="paper")
    return dive, DivePlanner(dive).solve()


@pytest.mark.slow
def test_horizon_reproduces_the_nominal_from_its_start(nominal20):
    """The receding-horizon problem at t = 0 with the level past is the dive itself: its optimum
    is the nominal one up to the coarser horizon mesh (19 nodes in 4 segments vs N = 20)."""
    dive, nom = nominal20
    g = GuidanceConfig()
    h = RecedingHorizon(dive, nom.trim, nom, g.nodes, g.history_degree, None, 1e-8, g.breaks)
    sol = h.solve(dict(h.defaults), nom.solution)
    assert sol.success
    assert abs(sol.tf / nom.solution.tf - 1.0) < 0.015
    xf = np.asarray(sol.final_state)
    assert xf[1] == pytest.approx(dive.y0 - dive.depth, abs=1e-9)


@pytest.mark.slow
def test_horizon_continuation_reaches_the_direct_optimum(nominal20):
    """RecedingHorizon.continuation (the loop's pre-launch and in-flight retries) from the
    nominal start (the nominal problem, solved from the nominal plan) to a state 0.3 m deeper,
    pitched 0.05 deg and 0.2 m/s faster, in 2 steps, ends at the optimum the direct solve from the
    nominal plan finds (same t_f, same end state); every intermediate step is reported."""
    dive, nom = nominal20
    g = GuidanceConfig()
    h = RecedingHorizon(dive, nom.trim, nom, g.nodes, g.history_degree, None, 1e-8, g.breaks)
    h.set_limits(None, 1000)
    p = dict(h.defaults)
    p["x0_y"] -= 0.3
    p["x0_V"] += 0.2
    p["x0_theta"] += 0.05 * _DEG
    past = np.array([[p[f"c{i}_{j}"] for j in range(h.degree + 1)] for i in range(6)])
    past[1, 0] -= 0.3  # the constant Chebyshev term: the level past moved with the state
    past[2, 0] += 0.2
    past[4, 0] += 0.05 * _DEG
    p.update({f"c{i}_{j}": float(past[i, j]) for i in range(6) for j in range(h.degree + 1)})
    direct = h.solve(p, nom.solution)
    sol, status, its = h.continuation(h.defaults, p, nom.solution, 2)
    assert direct.success and sol.success
    assert status.count("Solve_Succeeded") == 3 and its > 0
    assert sol.tf == pytest.approx(direct.tf, abs=1e-6)
    assert np.asarray(sol.initial_state)[1] == pytest.approx(p["x0_y"], abs=1e-9)
    assert np.allclose(sol.final_state, direct.final_state, atol=1e-8)


@pytest.mark.slow
@pytest.mark.parametrize("cap", ["max_solve_cpu_s", "max_step_cpu_s"])
def test_failed_solves_hold_the_plan(nominal20, cap):
    """With every in-flight solve starved (IPOPT CPU cap 1 us, per attempt or per step) each
    step fails and the loop keeps applying the pre-launch plan: over the first 0.5 s the closed
    loop is then the open-loop replay of that plan, checked against an independent simulation;
    no exception."""
    dive, nom = nominal20
    # anytime off: a starved attempt's iterate is not passed on (the anytime re-solve has its
    # own tests, tests/guidance/test_realtime.py)
    g = GuidanceConfig(**{cap: 1e-6}, offset_depth_m=0.3, stop_at_s=0.5, anytime=False,
                       **LEGACY)
    rec: list = []
    r = run_guidance(dive, g, nominal=nom, record=rec)
    assert r.status in ("reached", "missed")
    if cap == "max_step_cpu_s":  # the budget is spent by the first attempt: no retry
        assert all("no retry (step CPU budget" in s.status for s in r.steps[1:])
    assert r.summary()["failed_steps"] == len(r.steps) - 1
    assert r.steps[0].success and all(not s.success for s in r.steps[1:])
    assert all(s.action == "held previous plan" for s in r.steps[1:])
    plan = rec[0]["solution"]
    from supercav.manoeuvres.flight import PolynomialControls

    x0 = r.x[0]
    ctl = PolynomialControls.from_function(
        lambda t: np.asarray(plan.state(np.clip(t, 0.0, plan.tf)))[:, 6:8],
        list(plan.breaks), [7] * (len(plan.breaks) - 1))
    ref = simulate(ctl, x0, (0.0, float(r.t[-1])), thrust=nom.trim.thrust, samples=16,
                   t_eval=[float(r.t[-1])])
    assert np.max(np.abs(ref.x[-1, :2] - r.x[-1, :2])) < 1e-5


def _plant_minimum_time(dive, g):
    """The plant's own minimum time: the dive over the remaining depth planned with the
    plant's TRUE parameters (its own trim) -- what a perfectly informed guidance could do --
    on the dive's default mesh ("segments": its bounds held between the nodes; the lead's
    decision of 20 Dec 2026: the plant's earned-optimal plan, not the paper mesh's)."""
    from dataclasses import replace

    own = DivePlanner(replace(dive, params=plant_params(dive, g), mesh="segments")).solve(
        depth=dive.depth - g.offset_depth_m)
    assert own.success
    return float(own.solution.tf)


@pytest.mark.slow
def test_mismatch_case_reaches_the_end_state_near_the_plants_own_optimum(nominal20):
    """Issue 9/21's acceptance case on the default loop (saturating actuators, rate bounds
    between the nodes, 2.5 % deflection margin): mass +5 %, sigma +10 %, 0.3 m off depth. The
    open-loop plan misses by metres; the closed loop ends within 0.1 m, 0.2 deg and 0.05 deg with
    every command within 1 % of its bound; no guidance can meet 3 % of the NOMINAL time with
    this plant (its own minimum time, solved with its true parameters, is more than 3 % over);
    the loop's time is within 6 % of that plant optimum (measured 1.045 against the plant's
    plan on the default mesh, 1.055 against the paper mesh's; docs/guidance.md section 5). The
    oracle is that plan only when it earns "optimal" (the lead's decision, 20 Dec 2026).
    The only full 20 m closed loop of the guidance tests."""
    dive, nom = nominal20
    g = GuidanceConfig(mass=0.05, sigma=0.10, offset_depth_m=0.3)
    s = run_guidance(dive, g, nominal=nom).summary()
    assert abs(s["open_loop"]["depth_error_m"]) > 1.0
    assert abs(s["depth_error_m"]) < 0.1
    assert abs(s["pitch_error_deg"]) < 0.2
    assert s["deflection_error_deg"] < 0.05
    a = s["actuators"]
    for k in (0, 1):
        assert a["max_command_deg"][k] <= 1.01 * a["deflection_bound_deg"][k]
        assert a["max_command_rate_degps"][k] <= 1.01 * a["rate_bound_degps"][k]
    t_plant = _plant_minimum_time(dive, g)
    t_nom = float(nom.solution.tf)
    assert t_plant / t_nom > 1.03  # no guidance can meet 3 % of the nominal with this plant
    assert 0.99 * t_plant < s["final_time_s"] < 1.06 * t_plant
    oracle = s["plant_oracle"]  # the loop's own oracle: the plant's plan through the pipeline
    assert oracle["mesh"] == "segments"
    if oracle["status"] == "optimal":
        assert t_plant == pytest.approx(s["plant_time_s"], rel=1e-9)
        # "reached" exactly when the time is within 5 % of the plant's optimum
        assert (s["status"] == "reached") == (s["final_time_s"] <= 1.05 * t_plant)
    else:  # measured: "unverified" (its replay misses the depth by 0.147 m): no oracle, so
        # the time cannot be judged and the run is not an earned "reached"
        assert math.isnan(s["plant_time_s"]) and s["status"] == "missed"
        assert "time not judged: no plant oracle" in s["message"]


@pytest.mark.slow
def test_disturbance_and_noise_case(nominal20):
    """The acceptance case plus a 200 N upward pulse for 0.2 s at 0.3 s and seeded measurement
    noise (seed 1), its first 0.8 s on the default loop: no exception; the plan before launch
    exists (with seed 1's first measurement its solve once failed with MUMPS's METIS ordering and
    the loop flew trim: it is continued from the nominal start, _prelaunch_retry); every failed
    step is recorded with the action taken; the same seed gives the same noise (first measured
    state); a stopped run is "missed". (Whole noisy dives: docs/guidance.md, campaign.)"""
    dive, nom = nominal20
    seed = 1
    g = GuidanceConfig(mass=0.05, sigma=0.10, offset_depth_m=0.3,
                       disturbances=(ForcePulse(0.3, 0.2, 200.0),), noise_depth_m=0.001,
                       noise_speed_mps=0.01, noise_angle_deg=0.01, noise_rate_degps=0.05,
                       seed=seed, stop_at_s=0.8)
    rec: list = []
    r = run_guidance(dive, g, nominal=nom, record=rec)
    s = r.summary()
    assert s["status"] == "missed" and "stop_at_s" in s["message"]
    assert r.steps[0].success and r.steps[0].action == "new plan", r.steps[0].status
    assert r.t[-1] == pytest.approx(0.8) == s["final_time_s"]
    assert len(r.steps) == 16
    assert len(s["failures"]) == s["failed_steps"]
    assert all(f["action"] in ("held previous plan", "held trim",
                               "fallback: previous plan + LQR") for f in s["failures"])
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(6)
    x0 = rec[0]["x_true"]
    assert rec[0]["x_meas"][1] == pytest.approx(x0[1] + 0.001 * e[1], abs=1e-12)
    assert rec[0]["x_meas"][2] == pytest.approx(x0[2] + 0.01 * e[2], abs=1e-12)


@pytest.mark.slow
def test_staged_retry_flies_plans_from_the_measured_state(nominal20):
    """retry = "staged" (docs/guidance.md, "When a solve fails"), the first second of run 1 of
    the issue's campaign (dive_campaign(20, seed=1): its mismatch, offsets and measurement noise;
    its first attempts fail from 0.7 s): a failed step is re-solved from the plan's own
    prediction with the lagged correction, then from the measured state; a flown staged plan
    starts at the measured state (not at the prediction) and its correction lies between the
    lagged one and the new one; a failed staged retry holds the previous plan."""
    from dataclasses import replace

    from supercav.guidance.campaign import _config_for, dive_campaign, draw

    dive, nom = nominal20
    spec = dive_campaign(20.0, runs=20, seed=1)
    g = replace(_config_for(spec, draw(spec, 1)), retry="staged", stop_at_s=1.0)
    rec: list = []
    r = run_guidance(dive, g, nominal=nom, record=rec)
    s = r.summary()
    staged = [(k, st) for k, st in enumerate(r.steps) if "staged retry" in st.status]
    assert staged  # some steps failed and were retried
    for k, st in staged:
        if not st.success:
            assert st.action in ("held previous plan", "fallback: previous plan + LQR")
            continue
        sol, meas = rec[k]["solution"], rec[k]["x_meas"]
        x0 = np.asarray(sol.initial_state, dtype=float)
        assert x0[1] == pytest.approx(meas[1], abs=1e-9)  # depth: the measured state
        assert x0[4] == pytest.approx(meas[4], abs=1e-9)  # pitch
        new = rec[k]["parameters"]
        # the correction the flown plan before it was solved with (the lagged one)
        prev = next(rec[j]["solution"] for j in range(k - 1, -1, -1) if r.steps[j].success)
        used = sol.parameters
        for key in ("bias_omega", "slope_omega"):
            lo, hi = sorted((prev.parameters[key], new[key]))
            assert lo - 1e-12 <= used[key] <= hi + 1e-12
    assert s["status"] in ("reached", "missed") and r.t[-1] == pytest.approx(s["final_time_s"])


def test_model_correction_recovers_an_affine_error():
    """The recursive least squares of the loop's model correction, fed the prediction errors
    of an exactly affine model error z' = b + a alpha_F, recovers b and a."""
    from supercav.manoeuvres.guidance import _ModelCorrection

    b_true, a_true = np.array([-0.8, 0.03, 0.9]), np.array([0.2, 1.5, -300.0])
    c = _ModelCorrection("affine", 0.9, 1.0 * _DEG)
    rng = np.random.default_rng(0)
    for _ in range(200):
        alpha = float(rng.uniform(-1.0, 1.0)) * _DEG
        used = c.value(alpha)
        c.update(alpha, b_true + a_true * alpha - used, used)
    b, a = c.coefficients()
    assert np.allclose(b, b_true, rtol=1e-6, atol=1e-9)
    assert np.allclose(a, a_true, rtol=1e-6)
    c0 = _ModelCorrection("none", 0.9, _DEG)
    c0.update(0.01, [1.0, 1.0, 1.0], [0.0, 0.0, 0.0])
    assert np.all(np.concatenate(c0.coefficients()) == 0.0)


def test_model_correction_skips_a_transient_and_learns_a_persistent_change():
    """The outlier test of the model correction: a 4-sample burst (a force pulse) far outside
    the residuals' spread leaves the estimate where the same samples without the burst put it;
    a change that lasts ``outlier_run`` samples is learned."""
    from supercav.manoeuvres.guidance import _ModelCorrection

    b_true, a_true = np.array([-0.8, 0.03, 0.9]), np.array([0.2, 1.5, -300.0])
    rng = np.random.default_rng(3)
    alphas = rng.uniform(-1.0, 1.0, 40) * _DEG
    jitter = rng.standard_normal((40, 3)) * np.array([0.01, 1e-4, 0.05])

    def feed(c, burst=(), shift=None):
        taken = []
        for i, alpha in enumerate(alphas):
            used = c.value(alpha)
            target = b_true + a_true * alpha + jitter[i]
            if i in burst:
                target = target + np.array([0.0, 0.04, 0.0])  # +2.3 deg/s of Theta'
            if shift is not None and i >= shift:
                target = target + np.array([0.0, 0.04, 0.0])
            taken.append(c.update(alpha, target - used, used))
        return taken

    clean = _ModelCorrection("affine", 0.9, _DEG, 4.0, 6)
    feed(clean)
    pulsed = _ModelCorrection("affine", 0.9, _DEG, 4.0, 6)
    taken = feed(pulsed, burst=range(20, 24))
    assert taken[20:24] == [False] * 4 and all(taken[:20]) and all(taken[24:])
    # the same estimate as without the burst, up to the 4 samples it did not see
    assert np.allclose(pulsed.theta, clean.theta, rtol=0.02, atol=1e-3)
    ungated = _ModelCorrection("affine", 0.9, _DEG)
    feed(ungated, burst=range(20, 24))
    assert abs(ungated.theta[0, 1] - clean.theta[0, 1]) > 10 * abs(pulsed.theta[0, 1]
                                                                   - clean.theta[0, 1])
    shifted = _ModelCorrection("affine", 0.9, _DEG, 4.0, 6)
    taken = feed(shifted, shift=20)
    assert taken[20:25] == [False] * 5 and all(taken[25:])  # taken from the 6th in a row on
    b, _a = shifted.coefficients()
    assert 0.03 < b[1] - b_true[1] < 0.045  # most of the new level learned in 15 samples


def test_model_correction_prior_weighs_noisy_outputs():
    """With measurement noise s_z per sample the output z starts (and is capped) at the
    covariance min(P0, (PRIOR_z / s_z)^2); without noise all outputs have P0."""
    from supercav.manoeuvres.guidance import _ModelCorrection

    c = _ModelCorrection("affine", 0.9, _DEG)
    assert np.allclose(c.p0, _ModelCorrection.P0)
    s = np.array([0.28, 0.28 * _DEG, 1.4 * _DEG])
    n = _ModelCorrection("affine", 0.9, _DEG, noise_rate=s)
    assert np.allclose(n.p0, np.minimum(_ModelCorrection.P0, (_ModelCorrection.PRIOR / s) ** 2))
    # one sample at alpha = 0: the bias moves by p0 / (lam + p0) of the target
    n.update(0.0, [1.0, 0.01, 1.0], [0.0, 0.0, 0.0])
    assert n.theta[0, 1] == pytest.approx(0.01 * n.p0[1] / (0.9 + n.p0[1]))


def test_model_correction_shrink_by_confidence():
    """The planner's correction shrunk by its confidence: without measurement noise it is the
    estimate itself; with noise each coefficient is multiplied by s^2 / (s^2 + n^2 P_jj)
    (s the output's prior scale, n one sample's noise, P_jj its covariance entry), computed
    here from the first sample's posterior covariance of an independent Bayesian linear
    regression; as varied samples accumulate the factor approaches 1."""
    from supercav.manoeuvres.guidance import _ModelCorrection

    amax = 10 * _DEG
    clean = _ModelCorrection("affine", 0.9, amax)
    clean.update(0.5 * amax, [0.5, 0.02, 2.0], [0.0, 0.0, 0.0])
    assert np.array_equal(np.concatenate(clean.coefficients(True)),
                          np.concatenate(clean.coefficients(False)))
    s = np.array([0.28, 0.28 * _DEG, 1.4 * _DEG])
    c = _ModelCorrection("affine", 0.9, amax, noise_rate=s)
    assert np.array_equal(np.concatenate(c.coefficients(True)), np.zeros(6))  # no sample yet
    phi = np.array([1.0, 0.5])
    c.update(0.5 * amax, [0.5, 0.02, 2.0], [0.0, 0.0, 0.0])
    b, a = c.coefficients(False)
    bs, as_ = c.coefficients(True)
    for z in range(3):
        # covariance (normalised) after one sample with forgetting lam, information form:
        # (lam P0^-1 + phi phi^T)^-1 (its trace stays under the cap 2 p0)
        P = np.linalg.inv(np.eye(2) / c.p0[z] * 0.9 + np.outer(phi, phi))
        assert np.allclose(P, c.P[z], rtol=1e-9)
        f = c.PRIOR[z] ** 2 / (c.PRIOR[z] ** 2 + s[z] ** 2 * np.diag(P))
        assert bs[z] == pytest.approx(b[z] * f[0], rel=1e-9)
        assert as_[z] == pytest.approx(a[z] * f[1], rel=1e-9)
    assert bs[1] / b[1] < 0.7  # Theta' is noise-dominated: strongly shrunk at first
    rng = np.random.default_rng(3)
    for _ in range(60):
        al = rng.uniform(-1.0, 1.0) * amax
        c.update(al, [0.5, 0.02, 2.0], [0.0, 0.0, 0.0])
    b, _a = c.coefficients(False)
    bs, _as = c.coefficients(True)
    assert 0.85 < bs[1] / b[1] < 1.0  # more confident: closer to the estimate


def test_model_correction_telescoped_variance_against_monte_carlo():
    """The one-period prediction error of a plan started from a noisy measurement carries that
    measurement's error with a minus sign and the next one's with a plus sign: the samples'
    noise telescopes (e_k - e_{k-1}) / T. Monte Carlo over 400 seeded runs of 40 samples (a
    constant true error rate, bias-only fit, forgetting 0.9): the spread of the fitted bias is
    about (1 - lam) of the independent-noise variance the fit's covariance gives (n^2 P), and
    the telescoped variance (n^2 P / n_eff, n_eff = min(samples, 1 / (1 - lam))) lies within
    3x of it and not below it, where the independent one overstates it more than 5x."""
    from supercav.manoeuvres.guidance import _ModelCorrection

    T, sigma, truth = 0.05, 0.01 * _DEG, np.array([0.0, -0.004, 0.0])
    n = np.sqrt(2.0) * sigma / T  # one sample's noise (a difference of two measurements)
    noise_rate = np.array([1e-3, n, 1e-3])
    rng = np.random.default_rng(11)
    est, var_ind = [], None
    for _ in range(400):
        c = _ModelCorrection("bias", 0.9, _DEG, outlier_sigma=None, noise_rate=noise_rate)
        e = rng.standard_normal(41) * sigma
        for k in range(1, 41):
            err = truth.copy()
            err[1] += (e[k] - e[k - 1]) / T
            c.update(0.0, err, [0.0, 0.0, 0.0])
        est.append(c.theta[0, 1])
        var_ind = c.P[1][0, 0] * n ** 2
    emp = float(np.var(est))
    tele = var_ind / min(c.samples, 1.0 / (1.0 - c.lam))
    assert np.mean(est) == pytest.approx(truth[1], abs=3 * np.sqrt(emp / 400) + 1e-12)
    assert emp <= tele <= 3.0 * emp
    assert var_ind > 5.0 * emp
    # the shrink factors follow: the telescoped one is closer to 1
    b_ind = c.coefficients(True)[0][1] / c.theta[0, 1]
    b_tel = c.coefficients("telescoped")[0][1] / c.theta[0, 1]
    s2 = c.PRIOR[1] ** 2
    assert b_ind == pytest.approx(s2 / (s2 + var_ind), rel=1e-9)
    assert b_tel == pytest.approx(s2 / (s2 + tele), rel=1e-9)
    assert b_ind < b_tel < 1.0


def test_state_filter_gain_and_noise_reduction():
    """The loop's scalar Kalman filters: without measurement noise the estimate is the
    measurement; with noise r and process noise q per period the gain converges to the
    steady-state value L = (-rho^2 + sqrt(rho^4 + 4 rho^2)) / 2, rho = q / r, and on a state the
    prediction follows exactly the estimate's error std is sqrt(L / (2 - L)) r (analytic)."""
    from supercav.manoeuvres.guidance import _StateFilter

    f0 = _StateFilter(np.zeros(6), np.full(6, 1e-3))
    y = np.arange(6.0)
    f0.update(y)
    assert np.array_equal(f0.update(y + 1.0, y), y + 1.0)
    r = np.array([0.0, 1e-3, 1e-2, 1e-4, 1e-4, 1e-3])
    q = np.array([0.0, 3e-4, 1e-3, 1e-4, 1e-3, 1e-2])
    f = _StateFilter(r, q)
    rng = np.random.default_rng(5)
    truth = np.zeros(6)
    est = f.update(truth + r * rng.standard_normal(6))
    errs = []
    for k in range(4000):
        est = f.update(truth + r * rng.standard_normal(6), est)  # a perfect model: pred = est
        if k > 100:
            errs.append(est - truth)
    rho = q[1:] / r[1:]
    L = (-rho ** 2 + np.sqrt(rho ** 4 + 4 * rho ** 2)) / 2
    assert np.allclose(f.gain[1:], L, rtol=1e-6)
    sd = np.std(np.array(errs)[:, 1:], axis=0)
    assert np.allclose(sd, np.sqrt(L / (2 - L)) * r[1:], rtol=0.1)


# ---------------------------------------------------------------------------- CLI
@pytest.mark.parametrize("argv, field", [
    (["--mismatch", "mass=abc"], "--mismatch.mass"),
    (["--mismatch", "mass=+80%"], "mass"),
    (["--offset", "roll=1"], "--offset"),
    (["--period", "0"], "--period"),
    (["--nodes", "1"], "nodes"),
])
def test_cli_bad_input(tmp_path, capsys, argv, field):
    out = tmp_path / "o"
    assert main(["guide", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and field in err
    assert not out.exists()


@pytest.mark.slow
def test_cli_guide_writes_result(tmp_path, capsys):
    import json

    out = tmp_path / "g"
    cfg = tmp_path / "short.toml"  # the first 0.3 s: the CLI's files, not the flight, are tested
    cfg.write_text("stop_at_s = 0.3\n")
    rc = main(["guide", "--offset", "depth=0.3", "--config", str(cfg), "--out", str(out),
               "--json"])
    rec = json.loads(capsys.readouterr().out)
    assert rc == 1 and rec["status"] == "missed"  # stopped at 0.3 s
    for key in ("status", "final_time_s", "depth_error_m", "pitch_error_deg",
                "deflection_error_deg", "max_immersion_m", "steps", "failed_steps"):
        assert key in rec
    assert set(rec["open_loop"]) >= {"depth_error_m", "pitch_error_deg"}
    assert set(rec["step_solve_s"]) == {"median", "p95", "max"}
    for name in ("result.json", "trajectory.csv", "guidance.png", "solve_times.png",
                 "report.html"):
        assert (out / name).is_file()
    saved = json.loads((out / "result.json").read_text())
    assert saved["status"] == rec["status"]
    # the record reproduces the run (issue 18): every input of the flight, the versions
    g = saved["guidance_config"]
    assert g["offset_depth_m"] == 0.3 and g["seed"] == 1 and g["mass"] == 0.0
    assert g["stop_at_s"] == 0.3
    assert {"disturbances", "noise_depth_m", "period", "cavity"} <= set(g)
    assert saved["provenance"]["argv"][1:4] == ["guide", "--offset", "depth=0.3"]
    assert "casadi" in saved["provenance"]["versions"]
    from supercav.export import verify_set

    assert verify_set(out)
