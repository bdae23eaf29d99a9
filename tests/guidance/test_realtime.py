"""The real-time step (docs/guidance.md section 4): under a CPU budget an attempt that runs out
passes its last primal-dual iterate on as the next attempt's warm start (shifted in time like a
converged plan), and every step's CPU, by the loop's own accounting, stays within the budget
plus one iteration's estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from supercav.guidance import GuidanceConfig, run_guidance
from supercav.guidance.horizon import X0
from supercav.guidance.loop import OUT_OF_BUDGET
from supercav.manoeuvres.dive import DiveConfig, DivePlanner

# each test flies a short budgeted flight (about 5 s): the quick loop leaves them out
pytestmark = pytest.mark.slow

BUDGET = 0.04
#: the samples of the horizon's shift (RecedingHorizon.shifted: 8 per node of the mesh)
SAMPLES = 8 * sum(GuidanceConfig().nodes) + 1


@pytest.fixture(scope="module")
def short_flight():
    """The acceptance case (mass +5 %, sigma +10 %, 0.3 m deep) flown 0.4 s under a 40 ms
    step budget with the anytime re-solve; IPOPT's iteration cap 4 makes every in-flight
    attempt run out before it converges (the re-solves need about 14 iterations)."""
    dive = DiveConfig(depth=20.0)
    nom = DivePlanner(dive).solve()
    g = GuidanceConfig(mass=0.05, sigma=0.10, offset_depth_m=0.3, max_step_cpu_s=BUDGET,
                       max_iter=4, stop_at_s=0.4, open_loop_replay=False)
    rec: list = []
    r = run_guidance(dive, g, nominal=nom, record=rec)
    return r, rec


def test_an_out_of_budget_attempt_is_the_next_attempts_warm_start(short_flight):
    """A step that runs out is recorded "continued" and flies the fallback (no plan adopted);
    the next attempt starts from THAT iterate: its multipliers are the iterate's (not the last
    converged plan's) and its primal point is the iterate's own trajectory from one period on,
    packed on the horizon's points (computed here independently through the horizon's
    dictionary shift and the solver's pack)."""
    r, rec = short_flight
    hz_solver = rec[1]["solution"]._extra["solver"]
    pairs = [k for k in range(1, len(r.steps) - 1)
             if r.steps[k].kind == "continued" and r.steps[k + 1].warm_from == "iterate"]
    assert pairs, [(s.kind, s.warm_from, s.status) for s in r.steps]
    for k in pairs:
        step, it, nxt = r.steps[k], rec[k]["solution"], rec[k + 1]
        assert not step.success and step.action.startswith("fallback")
        assert it.status in OUT_OF_BUDGET and not it.success
        guess = nxt["guess"]
        # the duals: the iterate's own
        np.testing.assert_array_equal(guess._extra["lam_g"], it._extra["lam_g"])
        np.testing.assert_array_equal(guess._extra["lam_x"], it._extra["lam_x"])
        ok_k = [j for j in range(k) if rec[j]["solution"] is not None
                and rec[j]["solution"].success][-1]
        last_ok = rec[ok_k]["solution"]
        assert not np.allclose(guess._extra["lam_g"], last_ok._extra["lam_g"])
        # the primal: the iterate's trajectory from dt to its end, on the new horizon
        dt = nxt["t"] - rec[k]["t"]
        tf_new = float(it.tf) - dt
        tt = np.linspace(0.0, tf_new, SAMPLES)
        xs = np.asarray(it.state(tt + dt), dtype=float)
        xs[:, 0] -= xs[0, 0]  # the dive's x is relative to now
        d = {"t": tt, "x": xs, "u": np.asarray(it.control(tt + dt), dtype=float), "tf": tf_new}
        w_ref = hz_solver.pack(d, nxt["parameters"], check=False)
        np.testing.assert_allclose(guess._extra["w"], w_ref, rtol=1e-6, atol=1e-9)
        # and it is not the last converged plan shifted to now
        dt_ok = nxt["t"] - rec[ok_k]["t"]
        tt_ok = np.linspace(0.0, float(last_ok.tf) - dt_ok, SAMPLES)
        xs_ok = np.asarray(last_ok.state(tt_ok + dt_ok), dtype=float)
        xs_ok[:, 0] -= xs_ok[0, 0]
        w_plan = hz_solver.pack({"t": tt_ok, "x": xs_ok, "tf": float(last_ok.tf) - dt_ok,
                                 "u": np.asarray(last_ok.control(tt_ok + dt_ok), dtype=float)},
                                nxt["parameters"], check=False)
        assert np.max(np.abs(guess._extra["w"] - w_plan)) > 1e-6

def test_a_converged_attempt_clears_the_iterate_and_the_step_kinds_add_up(short_flight):
    """Every in-flight step is one of converged / continued / fallback; after a converged
    step the next attempt starts from that plan, never from an older iterate."""
    r, _rec = short_flight
    s = r.summary()
    inflight = r.steps[1:]
    assert s["converged_steps"] + s["continued_steps"] + s["no_plan_steps"] == len(inflight)
    assert s["continued_steps"] >= 1
    for a, b in zip(r.steps[:-1], r.steps[1:], strict=True):
        if a.kind == "converged":
            assert b.warm_from == "plan"
        if b.warm_from == "iterate":
            assert a.kind == "continued"


def test_every_step_within_its_budget_plus_one_iteration(short_flight):
    """The loop's own accounting (recorded process CPU, not a timed assertion of the machine):
    every in-flight attempt's CPU is at most the step budget plus the estimate of one
    iteration's CPU the step's caps were set with (the predictive cap never starts an iteration
    that cannot end before the deadline; the first in-flight attempt, before any estimate, is
    capped at half the budget and must end within it)."""
    r, _rec = short_flight
    checked = 0
    for st in r.steps[1:]:
        if st.iterations <= 0:  # no attempt (the budget reserved for the fallback's feedback)
            assert st.solve_cpu_s < 0.005
            continue
        if not math.isfinite(st.iteration_cpu_s):  # the first attempt: half the budget as
            assert st is r.steps[1]  # its cap, no estimate yet
            assert st.solve_cpu_s <= BUDGET
        else:
            assert st.solve_cpu_s <= BUDGET + st.iteration_cpu_s, (st.t, st.solve_cpu_s,
                                                                    st.iteration_cpu_s)
        checked += 1
    assert checked >= 4


def test_without_a_budget_no_iterate_is_passed_on():
    """The anytime re-solve is a mode of the budgeted loop: with no budget (the default) an
    attempt stopped by IPOPT's iteration cap is retried as before and never recorded
    "continued"."""
    dive = DiveConfig(depth=20.0)
    nom = DivePlanner(dive).solve()
    g = GuidanceConfig(mass=0.05, sigma=0.10, offset_depth_m=0.3, max_iter=4, stop_at_s=0.15,
                       open_loop_replay=False, retry="none")
    r = run_guidance(dive, g, nominal=nom)
    assert all(s.kind != "continued" and s.warm_from != "iterate" for s in r.steps)


def test_frozen_continuation_resumes_the_same_nlp():
    """``anytime_resume = "frozen"`` (measured, not the default): the next attempt is the same
    NLP again - the out-of-budget iterate itself as the start (its primal and dual point
    unchanged) and the parameters that iterate was made with, not the new measurement."""
    dive = DiveConfig(depth=20.0)
    nom = DivePlanner(dive).solve()
    g = GuidanceConfig(mass=0.05, sigma=0.10, offset_depth_m=0.3, max_step_cpu_s=BUDGET,
                       max_iter=4, stop_at_s=0.2, open_loop_replay=False,
                       anytime_resume="frozen")
    rec: list = []
    r = run_guidance(dive, g, nominal=nom, record=rec)
    pairs = [k for k in range(1, len(r.steps) - 1)
             if r.steps[k].kind == "continued" and r.steps[k + 1].warm_from == "iterate (frozen)"]
    assert pairs
    for k in pairs:
        it, nxt = rec[k]["solution"], rec[k + 1]
        assert nxt["guess"] is it
        made = nxt["solution"]._extra["parameters"]
        assert made == it._extra["parameters"]
        # the measurement moved on (the state now differs), the attempt did not follow it
        assert any(nxt["parameters"][k] != made[k] for k in X0[1:6])
