"""Multi-phase problems: phases linked by state and time continuity, delayed values that reach
back across a phase boundary into the earlier phase's polynomial."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest


def _phase(dynamics, t0, tf, initial_state=None, final_state=None, **kw):
    from supercav.tdgpm import OptimalControlProblem

    return OptimalControlProblem(
        n_states=1, n_controls=1, dynamics=dynamics, history=lambda s: [1.0],
        running_cost=lambda t, x, u: x[0] ** 2 + u[0] ** 2, t0=t0, tf=tf,
        initial_state=initial_state, final_state=final_state, **kw)


def test_split_phase_identity_delay_problem_a():
    """Delay problem A split into two phases at t = 1 (the second phase's past(t - 1) lies in
    the first phase) has the one-phase optimum to 1e-9 and the same trajectory."""
    from supercav.tdgpm import Mesh, MultiPhaseProblem, solve
    from supercav.tdgpm.problems import DELAY_A_J

    def dyn(t, x, u, past):
        return [t * x[0] + past(t - 1.0)[0] + u[0]]

    one = solve(_phase(dyn, 0.0, 2.0, [1.0]), mesh=Mesh(breaks=[0, 0.5, 1], nodes=12))
    two = solve(MultiPhaseProblem((_phase(dyn, 0.0, 1.0, [1.0]), _phase(dyn, 1.0, 2.0))),
                mesh=[12, 12])
    assert one.success and two.success
    assert two.objective == pytest.approx(one.objective, rel=1e-9)
    assert two.objective == pytest.approx(DELAY_A_J, rel=1e-9)
    t = np.linspace(0.0, 2.0, 41)
    assert np.abs(two.state(t) - one.state(t)).max() < 1e-8
    assert two.boundary_times.tolist() == pytest.approx([0.0, 1.0, 2.0])
    assert two.phases[1].initial_state[0] == pytest.approx(two.phases[0].final_state[0])


def test_two_phase_delay_problem_against_method_of_steps(R):
    """Phase 1 on [0, 1]: x' = x(t - 1) + u; phase 2 on [1, 2]: x' = t x + x(t - 1) + u; x = 1
    for t <= 0, J = int_0^2 x^2 + u^2. Reference: the method-of-steps BVP (Pontryagin, solved
    by scipy's solve_bvp in conftest.mos_reference with a1(s) = 0, a2(s) = s + 1)."""
    from supercav.tdgpm import MultiPhaseProblem, solve

    ref = R.mos_reference(lambda s: 0.0 * s, lambda s: s + 1.0)
    j_ref = float(ref.sol(1.0)[4])
    p1 = _phase(lambda t, x, u, past: [past(t - 1.0)[0] + u[0]], 0.0, 1.0, [1.0])
    p2 = _phase(lambda t, x, u, past: [t * x[0] + past(t - 1.0)[0] + u[0]], 1.0, 2.0)
    sol = solve(MultiPhaseProblem((p1, p2)), mesh=[12, 12])
    assert sol.success
    assert sol.objective == pytest.approx(j_ref, rel=1e-8)
    x_ref, _u = R.mos_state(ref, np.array([0.5, 1.0, 1.5, 2.0]))
    assert np.abs(sol.state([0.5, 1.0, 1.5, 2.0])[:, 0] - x_ref).max() < 1e-7


def test_free_phase_boundary_and_interior_waypoint():
    """A waypoint at a free phase boundary: min int u^2, x' = u, x(0) = 0, x(T1) = 1 with T1 in
    [0.2, 0.8], x(1) = 0. Closed form: straight lines; J = 1/T1 + 1/(1 - T1), so T1* = 1/2,
    J* = 4."""
    from supercav.tdgpm import MultiPhaseProblem, OptimalControlProblem, solve

    def ph(t0, tf, x0, xf):
        return OptimalControlProblem(n_states=1, n_controls=1,
                                     dynamics=lambda t, x, u, past: [u[0]],
                                     running_cost=lambda t, x, u: u[0] ** 2,
                                     t0=t0, tf=tf, initial_state=x0, final_state=xf)

    sol = solve(MultiPhaseProblem((ph(0.0, (0.2, 0.8), [0.0], [1.0]),
                                   ph((0.2, 0.8), 1.0, None, [0.0]))), mesh=[4, 4])
    assert sol.success
    assert sol.boundary_times[1] == pytest.approx(0.5, abs=1e-7)
    assert sol.objective == pytest.approx(4.0, rel=1e-8)
    # a minimum phase duration (one row T_2 - T_1 >= 0.65) moves the boundary: T1 = 0.35
    sol = solve(MultiPhaseProblem((ph(0.0, (0.2, 0.8), [0.0], [1.0]),
                                   replace(ph((0.2, 0.8), 1.0, None, [0.0]),
                                           duration=(0.65, 10.0)))), mesh=[4, 4])
    assert sol.success
    assert sol.boundary_times[1] == pytest.approx(0.35, abs=1e-7)
    assert sol.objective == pytest.approx(1 / 0.35 + 1 / 0.65, rel=1e-7)  # active row


def test_phase_errors():
    from supercav.tdgpm import MultiPhaseProblem, OptimalControlProblem, solve

    a = _phase(lambda t, x, u, past: [u[0]], 0.0, 1.0, [1.0])
    b = OptimalControlProblem(n_states=2, n_controls=1, dynamics=lambda t, x, u, past: [u[0], 0],
                              t0=1.0, tf=2.0)
    with pytest.raises(ValueError, match="every phase needs 1 / 1"):
        MultiPhaseProblem((a, b))
    with pytest.raises(ValueError, match="do not overlap"):
        MultiPhaseProblem((a, _phase(lambda t, x, u, past: [u[0]], 1.5, 2.0)))
    with pytest.raises(ValueError, match="one per phase"):
        solve(MultiPhaseProblem((a, _phase(lambda t, x, u, past: [u[0]], 1.0, 2.0))), mesh=5)


def test_collapsed_phase_as_a_guess():
    """A phase the optimiser shrinks to nothing: x' = u from 0 to 1 in minimum time, phase 1
    with |u| <= 0.1, phase 2 with |u| <= 1, the boundary free: T1* = 0 (to the duration row's
    minimum), t_f* = 1. Its solution, and a guess whose boundary times are equal, seed a re-solve
    on another mesh (the zero-length phase is widened to the minimum duration, no ValueError);
    boundary times that decrease by more than round-off stay a ValueError."""
    from supercav.tdgpm import MultiPhaseProblem, OptimalControlProblem, solve

    def ph(t0, tf, x0, xf, umax):
        return OptimalControlProblem(n_states=1, n_controls=1,
                                     dynamics=lambda t, x, u, past: [u[0]],
                                     terminal_cost=lambda t0_, x0_, tf_, xf_: tf_,
                                     t0=t0, tf=tf, initial_state=x0, final_state=xf,
                                     control_bounds=([-umax], [umax]))

    prob = MultiPhaseProblem((ph(0.0, (0.0, 2.0), [0.0], None, 0.1),
                              ph((0.0, 2.0), (0.0, 4.0), None, [1.0], 1.0)))
    first = solve(prob, mesh=[3, 3])
    assert first.success
    assert first.boundary_times[1] == pytest.approx(0.0, abs=1e-6)
    assert first.boundary_times[-1] == pytest.approx(1.0, abs=1e-6)
    again = solve(prob, mesh=[4, 5], guess=first)
    assert again.success and again.boundary_times[-1] == pytest.approx(1.0, abs=1e-6)
    equal = solve(prob, mesh=[3, 3], guess={"T": [0.0, 0.0, 1.0]})
    assert equal.success and equal.boundary_times[-1] == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(ValueError, match="boundary times must increase"):
        solve(prob, mesh=[3, 3], guess={"T": [0.0, 0.5, 0.4]})
