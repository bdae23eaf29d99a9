"""Path constraints that read the past, ``path_constraints(t, x, u, past)``: at the LG nodes and
(``bound_path``) at the bound points, across a phase boundary.

Problem: x' = u, x = 0 for t <= 0, x(0) = x(2) = 0, J = int_0^2 (-x + u^2 / 2) dt, subject to
x(t - 1) <= C + K t for t in [0, 2], i.e. x(s) <= L(s) = C + K (1 + s) on s in [0, 1] (the
bound is read at the node's time t, the state at t - 1). Closed form (Pontryagin, convex
problem, so the conditions are sufficient): lambda = -u, lambda' = 1 - mu; off the constraint
x'' = -1; on the boundary arc x = L, u = K, mu = 1 >= 0; entry and exit tangent (u continuous):
the parabola from x(0) = 0 touches L at a = sqrt(2 (C + K)), the arc runs to b with
C + 3 K - (2 - b)^2 / 2 = 0 (x(2) = 0), b < 1 (the arc ends before the constraint does). The
same constraint read without the delay, x(t) <= C + K t, is violated by this optimum
(``test_closed_form_is_distinct``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

C, K = 0.25, 0.1
A = math.sqrt(2.0 * (C + K))  # entry of the boundary arc (0.837)
B = 2.0 - math.sqrt(2.0 * (C + 3.0 * K))  # exit (0.951)


def _line(s):
    return C + K * (1.0 + s)


def _closed_form(t):
    t = np.asarray(t, dtype=float)
    return np.where(t <= A, _line(A) + K * (t - A) - (t - A) ** 2 / 2,
                    np.where(t <= B, _line(t), _line(B) + K * (t - B) - (t - B) ** 2 / 2))


def _control(t):
    return K - (t - A) if t <= A else (K if t <= B else K - (t - B))


def _j_delayed() -> float:
    def f(t):
        return -float(_closed_form(t)) + 0.5 * _control(t) ** 2
    return sum(quad(f, lo, hi, limit=200)[0] for lo, hi in ((0.0, A), (A, B), (B, 2.0)))


def _phase(t0, tf, initial=None, final=None):
    from supercav.tdgpm import OptimalControlProblem

    return OptimalControlProblem(
        n_states=1, n_controls=1, dynamics=lambda t, x, u, past: [u[0]],
        history=lambda s: [0.0], running_cost=lambda t, x, u: -x[0] + 0.5 * u[0] ** 2,
        t0=t0, tf=tf, initial_state=initial, final_state=final,
        path_constraints=lambda t, x, u, past: [past(t - 1.0)[0] - K * t],
        path_bounds=([None], [C]))


def test_closed_form_is_distinct():
    assert 0.0 < A < B < 1.0
    assert float(_closed_form(2.0)) == pytest.approx(0.0, abs=1e-15)
    # the delay matters: the optimum breaks the undelayed reading x(t) <= C + K t
    t = np.linspace(0.0, 2.0, 201)
    assert np.max(_closed_form(t) - (C + K * t)) > 0.05


def test_reads_past_detected_and_three_arg_form_unchanged():
    from supercav.tdgpm import OptimalControlProblem

    assert _phase(0.0, 2.0, [0.0], [0.0]).path_reads_past
    q = OptimalControlProblem(n_states=1, n_controls=1, dynamics=lambda t, x, u, past: [u[0]],
                              path_constraints=lambda t, x, u: [x[0]], path_bounds=([None], [C]))
    assert not q.path_reads_past


@pytest.mark.parametrize("bound_points", [0, 6])
def test_delayed_path_constraint_optimum(bound_points):
    """Breaks at the junctions a, b and at 1 + a, 1 + b (the nodes there read x(t - 1) at the
    LG times of the boundary arc's segment): the piecewise-quadratic optimum is exact on the
    mesh, so J to the solver tolerance; with ``bound_path`` the constraint also holds at the
    bound points (the delayed value read between the nodes: the excess between the nodes,
    7e-7 at the nodes only, goes to 1e-8) and the optimum is the same."""
    from supercav.tdgpm import Mesh, solve

    mesh = Mesh(breaks=(A, B, 1.0 + A, 1.0 + B), nodes=6, absolute=True)
    sol = solve(_phase(0.0, 2.0, [0.0], [0.0]), mesh=mesh, bound_points=bound_points,
                bound_path=bound_points > 0)
    assert sol.success
    assert sol.objective == pytest.approx(_j_delayed(), abs=1e-7)  # IPOPT tol 1e-8
    t = np.linspace(0.0, 2.0, 401)
    assert np.abs(sol.state(t)[:, 0] - _closed_form(t)).max() < 3e-5  # flat J: sqrt(tol)
    s = np.linspace(0.0, 1.0, 201)
    gap = sol.state(s)[:, 0] - _line(s)
    assert -3e-5 < gap.max() < (1e-8 if bound_points else 1e-6)  # active on [a, b]


def test_bound_points_read_the_past_between_the_nodes():
    """An unaligned uniform mesh: the constraint on x(t - 1) at the nodes only lets the
    polynomial of x rise above C between the delayed node times; with the bound points (which
    read the delayed value between the nodes) the excess over L(s) on s in [0, 1] shrinks, and J
    is within the discretisation error of the closed form."""
    from supercav.tdgpm import Mesh, solve

    mesh = Mesh(breaks=tuple(np.linspace(0.0, 1.0, 5)), nodes=4)
    nodes_only = solve(_phase(0.0, 2.0, [0.0], [0.0]), mesh=mesh)
    both = solve(_phase(0.0, 2.0, [0.0], [0.0]), mesh=mesh, bound_points=12, bound_path=True)
    assert nodes_only.success and both.success
    s = np.linspace(0.0, 1.0, 2001)
    over_nodes = np.max(nodes_only.state(s)[:, 0] - _line(s))
    over_both = np.max(both.state(s)[:, 0] - _line(s))
    # the bound points give a smaller feasible set: no better objective, smaller excess
    assert both.objective >= nodes_only.objective - 1e-12
    assert over_both < 0.5 * over_nodes
    assert both.objective == pytest.approx(_j_delayed(), abs=2e-3)


def test_two_phases_the_constraint_reads_the_earlier_phase():
    """The problem split at t = 1: phase 2's x(t - 1) lies in phase 1 (phase 1's reads the
    history, x = 0 <= C + K t); same optimum as the closed form, with bound points as well."""
    from supercav.tdgpm import Mesh, MultiPhaseProblem, solve

    prob = MultiPhaseProblem((_phase(0.0, 1.0, [0.0]), _phase(1.0, 2.0, None, [0.0])))
    m1 = Mesh(breaks=(0.0, A, B, 1.0), nodes=6)
    sol = solve(prob, mesh=[m1, m1], bound_points=5,
                bound_path=True)
    assert sol.success
    assert sol.objective == pytest.approx(_j_delayed(), abs=1e-7)  # IPOPT tol 1e-8
    t = np.linspace(0.0, 2.0, 201)
    assert np.abs(sol.state(t)[:, 0] - _closed_form(t)).max() < 3e-5  # flat J: sqrt(tol)


def test_bound_path_point_count():
    """``bound_path`` = an integer: the path constraints at that many points per segment (the
    state bounds keep ``bound_points``); the same points give the same optimum as True."""
    from supercav.tdgpm import Mesh, solve

    mesh = Mesh(breaks=tuple(np.linspace(0.0, 1.0, 5)), nodes=4)
    same = solve(_phase(0.0, 2.0, [0.0], [0.0]), mesh=mesh, bound_points=12, bound_path=True)
    count = solve(_phase(0.0, 2.0, [0.0], [0.0]), mesh=mesh, bound_points=2, bound_path=12)
    assert same.success and count.success
    assert count.objective == pytest.approx(same.objective, abs=1e-9)
    with pytest.raises(ValueError, match="bound_path"):
        solve(_phase(0.0, 2.0, [0.0], [0.0]), mesh=mesh, bound_path=0.5)
