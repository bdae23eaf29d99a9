"""Same optimum, or a reason (issue 20 point 3): on every problem of docs/tdgpm_validation.md the
fatrop backend's objective equals IPOPT's to 1e-8 (relative), or the engine says why FATROP
could not give it (``stats["fatrop_fallback"]``, on stderr) and the result is IPOPT's.

Each case pins which of the two happens (measured, docs/tdgpm_validation.md section 6), so a
FATROP result that silently differs, a fallback without a reason, or a change in which problems
FATROP solves all fail here."""

import casadi as ca
import numpy as np
import pytest

from supercav.tdgpm import Mesh, Solver
from supercav.tdgpm import problems as P

pytestmark = pytest.mark.skipif(not ca.has_nlpsol("fatrop"), reason="no fatrop plugin")

TIGHT = {"ipopt.tol": 1e-12}
HALVES = (0.0, 0.5, 1.0)
# name: (problem, mesh, IPOPT options, Solver keywords, what the fatrop backend does)
CASES = {
    # section 1: problems without delay
    "brachistochrone N=20": (P.brachistochrone, 20, {}, {}, "fallback"),
    "brachistochrone N=10": (P.brachistochrone, 10, {}, {}, "fallback"),
    "Bryson-Denham 3 x 6": (P.bryson_denham, Mesh(breaks=(0, 1 / 3, 2 / 3, 1), nodes=6), TIGHT,
                            {}, "fallback"),
    "Bryson-Denham N=30": (P.bryson_denham, 30, {}, {}, "fallback"),
    "LQ free end N=20": (P.lq_free_end, 20, {}, {}, "fatrop"),
    "LQ fixed end N=20": (P.lq_fixed_end, 20, {}, {}, "fatrop"),
    # section 2: problems with a delay
    "A 2 x 8": (P.delay_problem_a, Mesh(breaks=HALVES, nodes=8), {}, {}, "fatrop"),
    "A 2 x 12": (P.delay_problem_a, Mesh(breaks=HALVES, nodes=12), {}, {}, "fatrop"),
    "B 2 x 8": (P.delay_problem_b, Mesh(breaks=HALVES, nodes=8), {}, {}, "fatrop"),
    "B 2 x 12": (P.delay_problem_b, Mesh(breaks=HALVES, nodes=12), {}, {}, "fatrop"),
    "C abs. break, 16": (P.delay_problem_c, Mesh(breaks=[0.5], nodes=16, absolute=True), {}, {},
                         "fatrop"),
    "C abs. break, 32": (P.delay_problem_c, Mesh(breaks=[0.5], nodes=32, absolute=True), {}, {},
                         "fatrop"),
    # section 3: the convergence points the tests re-measure
    "A global 8": (P.delay_problem_a, 8, TIGHT, {}, "fatrop"),
    "A global 16": (P.delay_problem_a, 16, TIGHT, {}, "fatrop"),
    "A global 32": (P.delay_problem_a, 32, TIGHT, {}, "fatrop"),
    **{f"A 2 x {n}": (P.delay_problem_a, Mesh(breaks=HALVES, nodes=n), TIGHT, {},
                      "fatrop") for n in (2, 3, 4, 5, 6)},
    # section 5 / 6 / between-node bounds: the sensitivity, RTI and bound_states problems
    "bang-bang 3 x 6": (P.bang_bang, Mesh(breaks=(0, .3, .6, 1), nodes=6), {}, {}, "fatrop"),
    # at tol 1e-8 on both sides the two optima differ by 2.0e-8 (each within its tolerance)
    "jerk-limited 6 x 5, bound_states": (P.jerk_limited_move, Mesh(np.linspace(0, 1, 7), 5),
                                         {"ipopt.tol": 1e-10}, {"bound_states": (1, 2)},
                                         "fatrop"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_fatrop_gives_ipopts_optimum_or_says_why_not(name, capfd):
    make, mesh, options, kw, expect = CASES[name]
    ref = Solver(make(), mesh, options=options or None, **kw).solve()
    solver = Solver(make(), mesh, options=options or None, backend="fatrop", **kw)
    sol = solver.solve()
    assert ref.success and sol.success, (ref.status, sol.status)
    assert sol.objective == pytest.approx(ref.objective, rel=1e-8, abs=1e-12)
    if expect == "fatrop":
        assert sol.stats["backend"] == "fatrop" and "fatrop_fallback" not in sol.stats
        assert solver.fallback_reason is None
    else:
        reason = sol.stats["fatrop_fallback"]
        assert sol.stats["backend"] == "ipopt" and "FATROP did not converge" in reason
        assert solver.fallback_reason == reason  # the solver's next solves go to IPOPT
        assert "falls back to IPOPT" in capfd.readouterr().err
        again = solver.solve()
        assert again.stats["backend"] == "ipopt" and again.stats["fatrop_fallback"] == reason
        assert again.objective == pytest.approx(ref.objective, rel=1e-8, abs=1e-12)


def test_the_adaptive_loop_tries_fatrop_until_it_falls_back():
    """mesh = "auto" with backend fatrop: on Bryson-Denham (11 meshes) FATROP is tried on the
    first mesh only, the later ones go to IPOPT and say why; on the brachistochrone FATROP
    solves every mesh. Both end at IPOPT's adaptive optimum (1e-8)."""
    import supercav.tdgpm.solver as SV
    from supercav.tdgpm import solve

    setups = []
    orig = SV.Solver._setup_fatrop

    def counted(self):
        setups.append(self)
        orig(self)

    for make, fatrop_everywhere in ((P.bryson_denham, False), (P.brachistochrone, True)):
        setups.clear()
        ref = solve(make(), mesh="auto", tolerance=1e-6)
        SV.Solver._setup_fatrop = counted
        try:
            sol = solve(make(), mesh="auto", tolerance=1e-6, backend="fatrop")
        finally:
            SV.Solver._setup_fatrop = orig
        assert len(sol.mesh_history) > 1 and sol.success
        assert sol.objective == pytest.approx(ref.objective, rel=1e-8)
        if fatrop_everywhere:
            assert len(setups) == len(sol.mesh_history) and sol.stats["backend"] == "fatrop"
        else:
            assert len(setups) == 1 and sol.stats["backend"] == "ipopt"
            assert sol.stats["fatrop_fallback"].startswith("an earlier mesh: FATROP")
