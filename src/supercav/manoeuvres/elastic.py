"""Exact l1 elastic end conditions of a one-phase problem (issue 21 point 2, docs/guidance.md
"Always feasible"): a transform of an :class:`~supercav.tdgpm.OptimalControlProblem` that knows
nothing of vehicles. Used by the one builder (``build_problem(..., elastic={i: w_i})``) for the
guidance horizon.

For each end condition i (weight w_i per unit of its scale s_i) two more states: e_i with
e_i' = x_i' and e_i(tf) = target_i (the condition moved onto e_i, so x_i - e_i = c_i, the end
violation, is constant), and the slack a_i >= 0 with a_i' = 0; the path rows a_i -+ (x_i - e_i)
>= 0 make a_i >= |c_i|, and J += sum w_i a_i / s_i. Exact (a solution of the hard problem is
one of the elastic problem) when w_i exceeds |nu_i| s_i, nu_i the hard problem's end-condition
multiplier.
"""

from __future__ import annotations

from collections.abc import Mapping

from ..tdgpm import OptimalControlProblem

__all__ = ["elastic_end"]


def _of_p(prob: OptimalControlProblem, name: str):
    """The problem's entry ``name`` as a callable of p (a constant entry wrapped)."""
    v = getattr(prob, name)
    if callable(v) and not isinstance(v, (list, tuple)):
        return v
    return lambda p: v


def elastic_end(prob: OptimalControlProblem, weights: Mapping[int, float]
                ) -> OptimalControlProblem:
    """``prob`` (with runtime parameters) with the end conditions of the states in ``weights``
    ({state index: w_i}) elastic (module docstring); the states are [x, e, a] (n + 2k), the
    path rows the problem's then [a_j - c_j, a_j + c_j] >= 0 per condition."""
    if not prob.param_names:
        raise ValueError("elastic: the problem needs runtime parameters")
    n = int(prob.n_states)
    idx = tuple(int(i) for i in sorted(weights))
    if any(not 0 <= i < n for i in idx):
        raise ValueError(f"elastic: state indices must lie in [0, {n - 1}], got {idx}")
    wts = [float(weights[i]) for i in idx]
    k = len(idx)
    scale = list(prob.state_scale) if prob.state_scale is not None else [1.0] * n
    base_dyn, base_hist = prob.dynamics, prob.history
    base_final, base_bounds = _of_p(prob, "final_state"), _of_p(prob, "state_bounds")
    base_init = _of_p(prob, "initial_state")
    base_path, base_terminal = prob.path_constraints, prob.terminal_cost
    reads_past = prob.path_reads_past
    base_pb = _of_p(prob, "path_bounds")

    def path_bounds(p):
        lo, hi = ([], []) if base_path is None else base_pb(p)
        return list(lo) + [0.0] * (2 * k), list(hi) + [None] * (2 * k)

    def dynamics(t, x, u, past, p):
        f = list(base_dyn(t, x, u, past, p))
        return f + [f[i] for i in idx] + [0.0] * k

    def history(s, p):
        h = list(base_hist(s, p)) if base_hist is not None else [0.0 * s] * n
        return h + [0.0 * s] * (2 * k)

    def final_state(p):
        fs = list(base_final(p) or [None] * n)
        tg = [fs[i] for i in idx]
        for i in idx:
            fs[i] = None
        return fs + tg + [None] * k

    def initial_state(p):
        x0 = base_init(p)
        return list(x0 or [None] * n) + [None] * (2 * k)

    def state_bounds(p):
        bd = base_bounds(p)
        lo, hi = (bd if bd is not None else ([None] * n, [None] * n))
        return list(lo) + [None] * k + [0.0] * k, list(hi) + [None] * (2 * k)

    def slack_rows(x):
        rows = []
        for j, i in enumerate(idx):
            c = x[i] - x[n + j]
            rows += [x[n + k + j] - c, x[n + k + j] + c]
        return rows

    if reads_past:
        def path(t, x, u, past, p):
            return list(base_path(t, x, u, past, p)) + slack_rows(x)
    else:
        def path(t, x, u, p):
            rows = [] if base_path is None else list(base_path(t, x, u, p))
            return rows + slack_rows(x)

    def terminal(t0, xa, tf, xb, p):
        j0 = 0.0 if base_terminal is None else base_terminal(t0, xa, tf, xb, p)
        return j0 + sum(w * xb[n + k + j] / scale[i]
                        for j, (i, w) in enumerate(zip(idx, wts, strict=True)))

    u_lo_hi = prob.control_bounds
    return OptimalControlProblem(
        n_states=n + 2 * k, n_controls=prob.n_controls, dynamics=dynamics, history=history,
        running_cost=prob.running_cost, terminal_cost=terminal, t0=prob.t0, tf=prob.tf,
        initial_state=initial_state, final_state=final_state, state_bounds=state_bounds,
        control_bounds=u_lo_hi, path_constraints=path,
        path_bounds=path_bounds,
        state_scale=scale + [scale[i] for i in idx] + [scale[i] for i in idx],
        control_scale=prob.control_scale, control_history=prob.control_history,
        parameters=dict(zip(prob.param_names, prob.param_defaults, strict=True)),
        duration=prob.duration)

