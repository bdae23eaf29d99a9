"""The hand-assembled derivatives of the kernel NLP against CasADi's own AD of the same NLP.

``supercav.tdgpm.kernels.assemble`` builds grad f, jac g and the Lagrangian Hessian from the
kernels' local derivatives scattered into the global sparsity; here CasADi differentiates the
assembled f and g as one MX graph instead (an independent computation), on problems with state
and control delays, a history, path constraints, free times and runtime parameters, on one and
on several segments (where the delayed values are looked up in windows of segments).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest


def _problem_mixed(parametric: bool):
    """Two states, two controls, a state-dependent state delay, a control delay, a path
    constraint, free tf. Not a published problem: it exercises every input of every kernel."""
    from supercav.tdgpm import OptimalControlProblem

    def dyn(t, x, u, past, p=None):
        k = 0.3 if p is None else p["k"]
        return [x[1] + k * past(t - 0.4 - 0.1 * ca.sin(x[0]))[0],
                u[0] - 0.2 * past(t - 0.25)[1] * x[0] + 0.1 * past.control(t - 0.3)[1]]

    kw = dict(
        n_states=2, n_controls=2,
        history=lambda s, *p: [1.0 + 0.0 * s, 0.5 * s],
        control_history=lambda s, *p: [0.0, 0.2 + 0.0 * s],
        running_cost=lambda t, x, u, *p: u[0] ** 2 + 0.5 * u[1] ** 2 + x[0] ** 2,
        terminal_cost=lambda t0, x0, tf, xf, *p: tf + xf[1] ** 2,
        path_constraints=lambda t, x, u, *p: [x[0] * u[1] + u[0]],
        path_bounds=([-2.0], [2.0]),
        t0=0.0, tf=(0.8, 3.0), final_state=[0.0, None],
    )
    if parametric:
        return OptimalControlProblem(dynamics=dyn, parameters={"k": 0.3, "x0": 1.0},
                                     initial_state=lambda p: [p["x0"], 0.0], **kw)
    return OptimalControlProblem(dynamics=lambda t, x, u, past: dyn(t, x, u, past),
                                 initial_state=[1.0, 0.0], **kw)


@pytest.mark.parametrize("parametric", [False, True])
@pytest.mark.parametrize("mesh", ["one", "four"])
def test_assembled_derivatives_match_casadi_ad(parametric, mesh):
    from supercav.tdgpm import Mesh, build_transcription

    ocp = _problem_mixed(parametric)
    m = Mesh(nodes=6) if mesh == "one" else Mesh(breaks=[0, 0.2, 0.5, 0.8, 1.0], nodes=[4, 5, 4, 6])
    tr = build_transcription(ocp, m)
    nlp = tr.nlp
    w = ca.MX.sym("w", tr.n_w)
    p = ca.MX.sym("p", ocp.n_parameters)
    lam = ca.MX.sym("lam", nlp.n_g)
    lf = ca.MX.sym("lf")
    f, g = nlp.f(w, p), nlp.g(w, p)
    ref = ca.Function("ref", [w, p, lf, lam],
                      [ca.gradient(f, w), ca.jacobian(g, w),
                       ca.triu(ca.hessian(lf * f + ca.dot(lam, g), w)[0])])
    rng = np.random.default_rng(3)
    w0 = rng.uniform(0.2, 1.2, tr.n_w)
    p0 = rng.uniform(0.2, 0.8, ocp.n_parameters)
    l0 = rng.normal(size=nlp.n_g)
    gr, jac, hess = (np.asarray(ca.DM(v).full()) for v in ref(w0, p0, 0.7, l0))
    _f, gr2 = nlp.grad_f(w0, p0)
    g2, jac2 = nlp.jac_g(w0, p0)
    hess2 = nlp.hess_lag(w0, p0, 0.7, l0)
    assert np.allclose(np.asarray(g2).ravel(), np.asarray(nlp.g(w0, p0)).ravel(), atol=1e-13)
    scale = 1.0 + np.abs(jac).max()
    assert np.abs(np.asarray(ca.DM(gr2).full()) - gr).max() < 1e-11 * (1 + np.abs(gr).max())
    assert np.abs(np.asarray(ca.DM(jac2).full()) - jac).max() < 1e-11 * scale
    assert np.abs(np.asarray(ca.DM(hess2).full()) - hess).max() < 1e-10 * (1 + np.abs(hess).max())


def test_windows_are_local_on_long_meshes():
    """With a short delay on a mesh of many short segments a delayed value couples only a few
    segments: windows of the segments the delay reaches back into plus a margin, and a
    bounded number of Jacobian entries per row however long the mesh."""
    from supercav.tdgpm import Mesh, OptimalControlProblem, build_transcription

    ocp = OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [-past(t - 0.05)[0] + u[0]],
        history=lambda s: [1.0], running_cost=lambda t, x, u: x[0] ** 2 + u[0] ** 2,
        t0=0.0, tf=2.0, initial_state=[1.0])
    per_row = []
    for K in (4, 16, 64):
        tr = build_transcription(ocp, Mesh(breaks=np.linspace(0, 1, K + 1), nodes=4))
        # own segment, the ones the delay reaches back into, one segment of margin
        assert max(len(w) for w in tr.windows) <= math.ceil(0.05 / (2.0 / K)) + 2
        per_row.append(tr.nlp.jac_g.sparsity_out(1).nnz() / tr.nlp.n_g)
    assert per_row[-1] <= 1.3 * per_row[1]  # (all-segment lookups would grow it ~4x)


@pytest.mark.parametrize("nested", [False, True])
def test_past_reading_path_constraints_derivatives_match_casadi_ad(nested):
    """Path constraints that read the past (a state-dependent delay, a control delay and, with
    ``nested``, a delayed time that reads another delayed value) at the nodes and at bound
    points, across segments and the history: the assembled derivatives equal CasADi's AD."""
    from supercav.tdgpm import Mesh, OptimalControlProblem, Transcription
    from supercav.tdgpm.solve import initial_guess

    base = _problem_mixed(False)

    def path(t, x, u, past):
        z = past(t - 0.3 - 0.1 * ca.cos(x[1]))
        s = t - 0.2 - 0.1 * past(t - 0.35)[0] ** 2 if nested else t - 0.45
        return [x[0] * u[1] + u[0], z[0] * x[1] + past(s)[1] ** 2 + past.control(t - 0.3)[0]]

    ocp = OptimalControlProblem(n_states=2, n_controls=2, dynamics=base.dynamics,
                                history=base.history, control_history=base.control_history,
                                running_cost=base.running_cost,
                                terminal_cost=base.terminal_cost, path_constraints=path,
                                path_bounds=([-2.0, -5.0], [2.0, 5.0]), t0=0.0, tf=(0.8, 3.0),
                                initial_state=[1.0, 0.0], final_state=[0.0, None])
    assert ocp.path_reads_past
    tr = Transcription(ocp, Mesh(breaks=[0, 0.2, 0.5, 0.8, 1.0], nodes=[4, 5, 4, 6]),
                       bound_points=3, bound_path=True)
    assert tr.traces[0].path_past and tr.traces[0].nested == nested
    T, X, U = initial_guess(tr, None)
    p0 = tr._p(None)
    Z = tr.lifted_values(T, X, U, p0)
    nlp = tr.build(tr.windows_for(T, X, U, Z, p0))
    w = ca.MX.sym("w", tr.n_w)
    p = ca.MX.sym("p", 0)
    lam = ca.MX.sym("lam", nlp.n_g)
    f, g = nlp.f(w, p), nlp.g(w, p)
    ref = ca.Function("ref", [w, p, lam], [ca.jacobian(g, w),
                                           ca.triu(ca.hessian(f + ca.dot(lam, g), w)[0])])
    rng = np.random.default_rng(5)
    w0 = rng.uniform(0.2, 1.2, tr.n_w)
    l0 = rng.normal(size=nlp.n_g)
    jac, hess = (np.asarray(ca.DM(v).full()) for v in ref(w0, [], l0))
    _g, jac2 = nlp.jac_g(w0, [])
    hess2 = nlp.hess_lag(w0, [], 1.0, l0)
    assert len(tr.path_bound_rows) == 4  # every segment's 3 points x 2 rows
    assert np.abs(np.asarray(ca.DM(jac2).full()) - jac).max() < 1e-11 * (1 + np.abs(jac).max())
    assert np.abs(np.asarray(ca.DM(hess2).full()) - hess).max() < 1e-10 * (1 + np.abs(hess).max())
