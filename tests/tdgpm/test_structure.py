"""The engine's structure: no import circle inside tdgpm (every relative import, lazy ones in
functions included), one tracer of the user's functions, the public read API of a solution."""

import ast
from pathlib import Path

import numpy as np

import supercav.tdgpm as tdgpm

PKG = Path(tdgpm.__file__).parent


def _graph():
    """module -> the tdgpm modules it imports (anywhere in its source)."""
    mods = {p.stem for p in PKG.glob("*.py")}
    out = {}
    for p in PKG.glob("*.py"):
        deps = set()
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                if node.module:
                    deps.add(node.module.split(".")[0])
                else:
                    deps.update(a.name for a in node.names)
        out[p.stem] = {d for d in deps if d in mods and d != p.stem}
    return out


def test_no_import_circle():
    graph = _graph()
    state = {}

    def visit(m, path):
        if state.get(m) == "done":
            return
        assert state.get(m) != "open", f"import circle: {' -> '.join([*path, m])}"
        state[m] = "open"
        for d in sorted(graph[m]):
            visit(d, [*path, m])
        state[m] = "done"

    for m in sorted(graph):
        visit(m, [])
    # the entry point sits above the adaptive loop, which sits above the solver
    assert "adaptive" in graph["solve"] and "solver" in graph["adaptive"]
    assert "solve" not in graph["adaptive"] and "solve" not in graph["solver"]


def test_one_tracer():
    """The adaptive loop's evaluator uses the problem's one trace (the transcription's)."""
    from supercav.tdgpm import Mesh, Solver
    from supercav.tdgpm.adaptive import ProblemEvaluator
    from supercav.tdgpm.problems import delay_problem_a

    ocp = delay_problem_a()
    solver = Solver(ocp, Mesh(breaks=(0.0, 0.5, 1.0), nodes=6))
    ev = ProblemEvaluator(ocp)
    assert ev.trace is solver.transcription.trace
    # only trace.py records past(s) calls (problem.py's size check makes the pre-trace it uses)
    callers = sorted(p.stem for p in PKG.glob("*.py") if "recording_past(" in p.read_text())
    assert callers == ["trace"], callers
    sol = solver.solve()
    f = ev.dynamics(sol.t_lg, sol.x_lg, sol.u, sol)
    assert f.shape == (sol.t_lg.size, ocp.n_states) and np.all(np.isfinite(f))


def test_public_solution_api():
    from supercav.tdgpm import Mesh, Solver
    from supercav.tdgpm.problems import delay_problem_a

    solver = Solver(delay_problem_a(), Mesh(breaks=(0.0, 0.5, 1.0), nodes=6))
    sol = solver.solve()
    assert sol.solver is solver and solver.owns(sol)
    assert sol.nlp_size == (solver.transcription.n_w, solver.transcription.n_g)
    assert sol.primal.shape == (solver.transcription.n_w,)
    lam_x, lam_g = sol.duals
    assert lam_g.shape == (solver.transcription.n_g,)
    # a warm start from another primal point keeps the duals and converges to the same optimum
    guess = {"t": sol.t, "x": sol.x * (1 + 1e-3)}
    moved = solver.with_primal(sol, guess)
    assert not np.allclose(moved.primal, sol.primal)
    again = solver.solve(guess=moved)
    assert again.success and abs(again.objective - sol.objective) < 1e-8 * abs(sol.objective)
    other = Solver(delay_problem_a(), Mesh(breaks=(0.0, 0.5, 1.0), nodes=6))
    assert not other.owns(sol)
