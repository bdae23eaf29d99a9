"""Suite-wide settings, read before any test module imports numpy / CasADi: one BLAS / OpenMP
thread per process (the suite runs on pytest-xdist workers, one per core, see pyproject.toml;
a second BLAS thread per worker would only oversubscribe the cores, and IPOPT's path - so an
optimum at its 1e-8 tolerance - depends on the BLAS thread count, docs/sweep.md)."""

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import pytest  # noqa: E402  (after the thread settings above)

_EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples",
                         "manoeuvres")


class _Builtins:
    """The built-in specs' plans and replays of this run, each computed on first use."""

    def __init__(self):
        self._plans: dict = {}
        self._replays: dict = {}

    def __call__(self, name: str):
        """``(spec, result)``: ``plan(load_spec(examples/manoeuvres/NAME.toml))``."""
        from supercav.manoeuvres.library import plan
        from supercav.manoeuvres.spec import load_spec

        name = name.removesuffix(".toml")
        if name not in self._plans:
            spec = load_spec(os.path.join(_EXAMPLES, f"{name}.toml"))
            self._plans[name] = (spec, plan(spec))
        return self._plans[name]

    def spec(self, name: str):
        """``load_spec(examples/manoeuvres/NAME.toml)`` (no solve)."""
        from supercav.manoeuvres.spec import load_spec

        return load_spec(os.path.join(_EXAMPLES, f"{name.removesuffix('.toml')}.toml"))

    def replay(self, name: str):
        """``verify_dive`` of the plan of NAME (None when its solve failed)."""
        from supercav.manoeuvres.verify import verify_dive

        name = name.removesuffix(".toml")
        if name not in self._replays:
            res = self(name)[1]
            self._replays[name] = verify_dive(res) if res.solver_status != "failed" else None
        return self._replays[name]


@pytest.fixture(scope="session")
def builtin_plan():
    """``builtin_plan(name) -> (spec, result)`` and ``builtin_plan.replay(name)``: the built-in
    spec examples/manoeuvres/NAME.toml planned (and replayed) in this run, once per pytest
    process (xdist worker), then shared by every test that reads that built-in: the library's
    checks, the builder's recorded optima, the docs' table, the figures and the report pages
    plan the same five specs (22 plans of 5 specs before). Read-only: a test that changes a
    spec builds its own with dataclasses.replace."""
    return _Builtins()


@pytest.fixture(scope="session")
def reduced_dive():
    """The reduced 10 m dive (``solve_dive(DiveConfig(depth=10.0, nodes=(4, 6)))``), solved in
    this run once per pytest process and shared by the figure, animation, report, report page
    and CLI tests that read it (six solves of it before). Read-only."""
    from supercav.manoeuvres.dive import DiveConfig, solve_dive

    result = solve_dive(DiveConfig(depth=10.0, nodes=(4, 6)))
    assert result.success, result.status
    return result


@pytest.fixture(scope="session")
def reduced_replay(reduced_dive):
    """``verify_dive`` of :func:`reduced_dive` (its forward replay), computed once."""
    from supercav.manoeuvres.verify import verify_dive

    return verify_dive(reduced_dive)
