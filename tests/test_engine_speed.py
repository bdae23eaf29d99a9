"""Correctness of the engine's speed measures (benchmarks/README.md, "TDGPM engine"): compiled
kernels (``jit``) give the same derivatives and the same optimum as CasADi's SX virtual machine,
are cached on disk and fall back silently without a C compiler or from a corrupt cache file; the
transcription's reuse of the problem's own trace gives the same NLP as a fresh trace. Nothing
here asserts a time."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest


def _problem(parametric: bool = True):
    """Delay problem A (x' = t x + x(t - 1) + u) with a gain parameter, a state-dependent
    delayed sample, a control delay, a path constraint and a free final time: every kernel."""
    from supercav.tdgpm import OptimalControlProblem

    def dyn(t, x, u, past, p):
        return [t * x[0] + p["k"] * past(t - 1.0)[0] + u[0]
                + 0.05 * past(t - 0.3 - 0.05 * ca.sin(x[0]))[0] * past.control(t - 0.5)[0]]

    return OptimalControlProblem(
        n_states=1, n_controls=1, dynamics=dyn,
        history=lambda s, p: [1.0 + 0.0 * s],
        control_history=lambda s, p: [0.0 * s],
        running_cost=lambda t, x, u, p: x[0] ** 2 + u[0] ** 2,
        terminal_cost=lambda t0, x0, tf, xf, p: 0.1 * tf,
        path_constraints=lambda t, x, u, p: [x[0] + u[0]],
        path_bounds=([-5.0], [5.0]),
        t0=0.0, tf=(1.5, 2.5), initial_state=[1.0],
        parameters={"k": 1.0},
    )


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    """A fresh, empty kernel cache (for the tests of the cache's mechanics)."""
    monkeypatch.setenv("SUPERCAV_CACHE", str(tmp_path))
    return tmp_path / "kernels"


@pytest.fixture(scope="module")
def _shared_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("jit-shared")


@pytest.fixture()
def shared_cache(_shared_dir, monkeypatch):
    """One kernel cache for the tests of this file that check what compiled kernels compute,
    not how the cache works: the test problem's kernels are compiled once per module, not
    once per test."""
    monkeypatch.setenv("SUPERCAV_CACHE", str(_shared_dir))
    return _shared_dir / "kernels"


def _mesh():
    from supercav.tdgpm import Mesh

    return Mesh(breaks=[0.0, 0.25, 0.5, 1.0], nodes=[4, 5, 5])


def _values(nlp, n_w, n_p, seed=0):
    rng = np.random.default_rng(seed)
    w = rng.uniform(0.2, 1.0, n_w)
    w[0], w[1] = 0.0, 0.8  # t0 = 0, tf inside its bounds (scaled)
    p = np.array([1.1])[:n_p]
    lam = rng.normal(size=nlp.n_g)
    return [np.array(nlp.grad_f(w, p)[1]).ravel(),
            ca.DM(nlp.jac_g(w, p)[1]),
            ca.DM(nlp.hess_lag(w, p, 0.7, lam)),
            np.array(nlp.g(w, p)).ravel()]


@pytest.mark.slow
def test_compiled_kernels_give_the_sx_derivatives(shared_cache):
    cache = shared_cache
    from supercav.tdgpm.transcription import Transcription

    ocp = _problem()
    out = {}
    for jit in (False, True):
        tr = Transcription(ocp, _mesh())
        tr.jit = jit
        from supercav.tdgpm.solve import initial_guess

        T, X, U = initial_guess(tr, None)
        p = tr._p(None)
        tr.build(tr.windows_for(T, X, U, tr.lifted_values(T, X, U, p), p))
        out[jit] = (tr.nlp.n_compiled, _values(tr.nlp, tr.n_w, ocp.n_parameters))
    assert out[False][0] == 0
    assert out[True][0] > 0  # a C compiler is on this machine: the kernels were compiled
    assert sorted(cache.glob("k_*.so"))
    for a, b in zip(out[False][1], out[True][1], strict=True):
        if isinstance(a, ca.DM):
            assert a.sparsity() == b.sparsity()
            a, b = np.array(a.nonzeros()), np.array(b.nonzeros())
        np.testing.assert_allclose(b, a, rtol=1e-13, atol=1e-13)


@pytest.mark.slow
def test_jit_same_optimum_cached_and_without_compiler(shared_cache, monkeypatch):
    cache = shared_cache
    from supercav.tdgpm import Solver

    ref = Solver(_problem(), _mesh(), jit=False).solve(parameters={"k": 0.9})
    assert ref.success
    s1 = Solver(_problem(), _mesh(), jit=True)
    assert s1.transcription.nlp.n_compiled > 0
    files = sorted(cache.glob("k_*.so"))
    sol1 = s1.solve(parameters={"k": 0.9})
    assert sol1.success
    assert sol1.objective == pytest.approx(ref.objective, rel=1e-10)
    assert sol1.tf == pytest.approx(ref.tf, rel=1e-9)
    # a second solver (a new process would do the same) loads the cached libraries
    s2 = Solver(_problem(), _mesh(), jit=True)
    assert s2.transcription.nlp.n_compiled == s1.transcription.nlp.n_compiled
    assert sorted(cache.glob("k_*.so")) == files
    assert s2.solve(parameters={"k": 0.9}).objective == pytest.approx(sol1.objective, rel=1e-12)
    # no compiler and no cache: the SX kernels, silently, and the same optimum
    monkeypatch.setenv("SUPERCAV_CACHE", str(cache.parent / "empty"))
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setenv("PATH", str(cache.parent / "no-bin"))
    s3 = Solver(_problem(), _mesh(), jit=True)
    assert s3.transcription.nlp.n_compiled == 0
    assert s3.solve(parameters={"k": 0.9}).objective == pytest.approx(ref.objective, rel=1e-10)


_CORRUPT = """
import json, sys
sys.path.insert(0, {tests!r})
from test_engine_speed import _mesh, _problem
from supercav.tdgpm import Solver
s = Solver(_problem(), _mesh(), jit=True)
print(json.dumps({{"n": s.transcription.nlp.n_compiled, "J": s.solve().objective}}))
"""


@pytest.mark.slow
def test_corrupt_cache_file_is_rebuilt(cache):
    """A cache file that is not a loadable library is compiled again (in a fresh process: a
    library already loaded in this one stays mapped)."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    from supercav.tdgpm import Solver

    s1 = Solver(_problem(), _mesh(), jit=True)
    n = s1.transcription.nlp.n_compiled
    ref = s1.solve().objective
    for f in cache.glob("k_*.so"):
        f.unlink()  # a new file: the mapped one stays valid in this process
        f.write_bytes(b"not a shared library")
    code = _CORRUPT.format(tests=str(Path(__file__).parent))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=dict(os.environ, SUPERCAV_CACHE=str(cache.parent)), timeout=600,
                         check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["n"] == n
    assert res["J"] == pytest.approx(ref, rel=1e-12)
    assert all(f.read_bytes()[:4] == b"\x7fELF" for f in cache.glob("k_*.so"))
    assert not list(cache.glob(".build-*"))  # no temporary build directories left behind


def test_environment_switches_jit(shared_cache, monkeypatch):
    from supercav.tdgpm import Solver
    from supercav.tdgpm.kernels import jit_enabled

    monkeypatch.setenv("SUPERCAV_JIT", "0")
    assert not jit_enabled()
    assert Solver(_problem(), 6).transcription.nlp.n_compiled == 0
    monkeypatch.setenv("SUPERCAV_JIT", "1")
    assert jit_enabled() and not jit_enabled(False)
    assert Solver(_problem(), 6).transcription.nlp.n_compiled > 0


def test_reused_trace_gives_the_fresh_trace_nlp():
    """The transcription reuses the problem's size-check trace of the user's functions; the NLP
    (and so the optimum) is that of a fresh trace of the same functions."""
    from supercav.tdgpm import Solver

    a = _problem()
    b = _problem()
    object.__setattr__(b, "_pretrace", None)  # force the transcription's own trace
    sa = Solver(a, _mesh(), jit=False)
    sb = Solver(b, _mesh(), jit=False)
    va = _values(sa.transcription.nlp, sa.transcription.n_w, 1)
    vb = _values(sb.transcription.nlp, sb.transcription.n_w, 1)
    for x, y in zip(va, vb, strict=True):
        if isinstance(x, ca.DM):
            assert x.sparsity() == y.sparsity()
            x, y = np.array(x.nonzeros()), np.array(y.nonzeros())
        np.testing.assert_allclose(x, y, rtol=1e-14, atol=1e-14)
    assert sa.solve().objective == pytest.approx(sb.solve().objective, rel=1e-12)


def test_reused_trace_still_rejects_an_mx_delayed_time():
    from supercav.tdgpm import OptimalControlProblem, solve

    ocp = OptimalControlProblem(
        n_states=1, n_controls=1,
        dynamics=lambda t, x, u, past: [past(ca.vertcat(t - 1.0, t - 0.5))[0] + u[0]],
        running_cost=lambda t, x, u: u[0] ** 2, t0=0.0, tf=1.0, initial_state=[1.0])
    with pytest.raises(ValueError, match="scalar"):
        solve(ocp, mesh=4)


@pytest.mark.slow
def test_dive_same_optimum_with_compiled_kernels(monkeypatch):
    """The dive's coarse stage (N = 5) with compiled kernels: the SX optimum (bitwise in practice;
    asserted to 1e-12), and a re-solve for another depth the same as the SX planner's. It uses
    the machine's kernel cache (SUPERCAV_CACHE or ~/.cache/supercav, as every command does), so
    the dive's kernels are compiled once per machine (102 s under load from an empty cache) and
    loaded afterwards; the compile and cache mechanics are tested above on a smaller problem."""
    from supercav.manoeuvres.dive import DiveConfig, DivePlanner

    out = {}
    for jit in ("0", "1"):  # "1": by the config key jit = true (the environment says off)
        monkeypatch.setenv("SUPERCAV_JIT", "0")
        planner = DivePlanner(DiveConfig(depth=10.0, nodes=(5,), jit=jit == "1"))
        out[jit] = (planner.solvers[0].transcription.nlp.n_compiled,
                    planner.solve(), planner.solve(depth=15.0))
    assert out["0"][0] == 0 and out["1"][0] > 0
    for k in (1, 2):
        a, b = out["0"][k], out["1"][k]
        assert a.success and b.success
        assert b.solution.tf == pytest.approx(a.solution.tf, rel=1e-12)
        assert b.solution.iterations == a.solution.iterations


def test_jit_config_key_is_validated():
    from supercav.manoeuvres.config import DiveConfig, config_from_dict

    assert DiveConfig().jit is False and config_from_dict({"jit": True}).jit is True
    for bad in (1, "yes", None):
        with pytest.raises(ValueError, match="jit: must be true or false"):
            config_from_dict({"jit": bad})
