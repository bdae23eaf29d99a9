"""The fallback's delay-aware linearisation (supercav.guidance.policy.Linearisation) against the
truth: a small perturbation of a plan flown by the DDE integrator (the planner's own model: its
12 cavity samples, its smoothed contact) over 0.3 s against the delay chain's linear
prediction along the same flight. The prediction error is second order in the perturbation's
size (halving the perturbation divides it by about 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from supercav.guidance.policy import DIST_ROWS, SUB_STEP_S, Linearisation, PlanFeedback
from supercav.manoeuvres.builder import build_problem
from supercav.manoeuvres.dive import DiveConfig, DivePlanner
from supercav.manoeuvres.flight import PolynomialControls, simulate
from supercav.manoeuvres.spec import dive_spec
from supercav.vehicle.forces import ContactModel

_DEG = math.pi / 180.0
T = 0.3  # s of flight compared
H = SUB_STEP_S  # s, the chain's sub-step (10 ms)
# the deviation scales the error is measured in (y, V, Theta, theta, omega)
SCALE = np.array([0.01, 0.1, 0.05 * _DEG, 0.05 * _DEG, 0.5 * _DEG])


class _Flown:
    """A plan-like reference: the flown states over [0, T] with the plan's deflections."""

    def __init__(self, res, sol):
        self.res, self.sol, self.tf, self.breaks = res, sol, float(sol.tf), sol.breaks

    def state(self, tau):
        tau = np.atleast_1d(np.asarray(tau, dtype=float))
        x6 = np.asarray(self.res.history(np.clip(tau, 0.0, T)), dtype=float).reshape(-1, 6)
        return np.column_stack([x6, np.asarray(self.sol.state(tau))[:, 6:8]])

    def control(self, tau):
        return self.sol.control(tau)


@pytest.fixture(scope="module")
def setup():
    dive = DiveConfig(depth=20.0)
    nom = DivePlanner(dive).solve()
    sol, tr = nom.solution, nom.trim
    prob = build_problem(dive_spec(dive), tr)
    params = dict(zip(prob.param_names, prob.param_defaults, strict=True))
    cuts = sorted({0.0, T} | {float(b) for b in sol.breaks if 0.0 < b < T})

    def fly(x0, rate):
        ctl = PolynomialControls.from_function(
            lambda t: np.asarray(sol.state(t))[:, 6:8] + np.outer(np.atleast_1d(t), rate),
            cuts, [12] * (len(cuts) - 1))
        return simulate(ctl, x0, (0.0, T), params=dive.params, thrust=float(tr.thrust),
                        samples=dive.samples, contact=ContactModel(params["contact_width"]))

    x0 = np.asarray(sol.state(0.0), dtype=float).reshape(-1)[:6]
    ref = fly(x0, np.zeros(2))
    lin = Linearisation(prob)
    model = lin.chain_model(_Flown(ref, sol), params, 0.0, H, int(round(T / H)))
    return fly, x0, ref, lin, model, {"dive": dive, "sol": sol, "params": params}


def test_the_dynamics_read_the_cavity_samples_at_the_fins_and_transom(setup):
    """Only the bracketing samples of the cavity enter (3 of the 11 past reads) and all six
    rigid-body states of the past; the chain spans their largest age (23 ms at 85 m/s) less
    the half sub-step (the delayed deviation is read at the sub-step's midpoint)."""
    _fly, _x0, _ref, lin, model, _ex = setup
    assert lin.reads == (3, 4, 5)
    assert list(lin.cols) == [0, 1, 2, 3, 4, 5]
    assert model.N * H >= 2.0 * 1.8 / 85.0 * 5 / 11 - H / 2
    assert model.dim == 8 + 6 * model.N


@pytest.mark.parametrize("kind", ["pitch", "rate"])
def test_linear_prediction_is_second_order_against_the_dde(setup, kind):
    """A pitch offset of the state now (the past left as it was) or a constant fin-rate
    correction, of sizes 2 eps, eps, eps/2: the deviation the DDE integrator flies over 0.3 s
    against the chain's prediction, in the LQR's deviation scales. The error is a small part of
    the deviation and falls by > 3 per halving (second order; exactly 4 for a linearisation
    without discretisation error: the chain's 10 ms sub-step leaves a small first-order part,
    0.14 % of the pitch response)."""
    fly, x0, ref, _lin, model, _ex = setup
    K = int(round(T / H))
    tg = H * np.arange(K + 1)
    x_ref = np.asarray(ref.history(tg), dtype=float).reshape(-1, 6)
    if kind == "pitch":
        e_dir, v_dir = np.array([0, 0, 0, 0, 0.08 * _DEG, 0, 0, 0]), np.zeros(2)
    else:
        e_dir, v_dir = np.zeros(8), np.array([0.0, 1.0 * _DEG])
    errs = []
    for eps in (1.0, 0.5, 0.25):
        e0, v = eps * e_dir, eps * v_dir
        res = fly(x0 + e0[:6], v)
        dx = np.asarray(res.history(tg), dtype=float).reshape(-1, 6) - x_ref
        xi = np.zeros(model.dim)
        xi[:8] = e0
        pred = [xi[:6].copy()]
        for k in range(K):
            xi = model.step(k, xi, v)
            pred.append(xi[:6].copy())
        err = np.max(np.abs(dx[:, 1:] - np.array(pred)[:, 1:]) / SCALE)
        size = np.max(np.abs(dx[:, 1:]) / SCALE)
        assert size > 0.5  # a perturbation the scales see
        assert err < 0.1 * size
        errs.append(err)
    assert errs[0] / errs[1] > 3.0 and errs[1] / errs[2] > 3.0, errs


def test_the_filter_finds_a_constant_forcing_and_the_lqr_cancels_it(setup):
    """The feedback on its own linear model as the plant: the nominal plan from 0.05 s, a
    constant forcing on omega' (0.5 rad/s^2, about a third of the acceptance mismatch's) and
    on Theta' (0.002 rad/s) from the plan's start, no noise, the feedback every 10 ms. The
    Kalman filter's forcing converges to the true one (to 2 %; measured 1e-5 relative) and,
    after 0.15 s of feedback, the LQR holds the pitch deviation under a quarter of the
    open-loop drift (measured 0.020 deg against 0.126 deg)."""
    _fly, _x0, _ref, lin, _model, ex = setup
    sol, params, b = ex["sol"], ex["params"], ex["dive"].bounds
    fb = PlanFeedback(lin, sol, 0.0, params, 0.01, 0.05, b)
    m = fb.model
    d_true = np.zeros(len(DIST_ROWS))
    d_true[DIST_ROWS.index(5)] = 0.5
    d_true[DIST_ROWS.index(3)] = 0.002
    xi_ol = np.zeros(m.dim)
    xi = np.zeros(m.dim)
    for k in range(5):  # the plan's first 50 ms flown as it is
        xi = m.step(k, xi, np.zeros(2), d_true)
        xi_ol = m.step(k, xi_ol, np.zeros(2), d_true)
    worst, worst_ol = 0.0, 0.0
    for k in range(5, 35):
        t = k * m.h
        xp = np.asarray(sol.state(t), dtype=float).reshape(-1)
        _piece, v = fb.piece(t, xp[:6] + xi[:6], xp[6:8] + xi[6:8])
        xi = m.step(k, xi, v, d_true)
        xi_ol = m.step(k, xi_ol, np.zeros(2), d_true)
        if k >= 20:  # after 0.15 s of feedback
            worst, worst_ol = max(worst, abs(xi[4])), max(worst_ol, abs(xi_ol[4]))
    assert np.allclose(fb.d, d_true, rtol=0.02, atol=1e-4), fb.d
    assert worst < 0.25 * worst_ol, (worst / _DEG, worst_ol / _DEG)
