"""Same optimum, or a reason (issue 20 point 3), on the dive and on every built-in spec of
examples/manoeuvres (``planing`` left out: its adaptive mesh runs minutes per backend): each
stage solved with ``backend = "fatrop"`` gives IPOPT's objective to 1e-8 (relative), and a stage
FATROP did not solve names why (``backend_used`` "ipopt", ``fallback`` the reason). Slow: a
FATROP stage that does not converge costs its 50 iterations before IPOPT solves it."""

import dataclasses
from pathlib import Path

import casadi as ca
import pytest

from supercav.manoeuvres.config import DiveConfig
from supercav.manoeuvres.library import plan
from supercav.manoeuvres.spec import dive_spec

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not ca.has_nlpsol("fatrop"), reason="no fatrop plugin")]
EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "manoeuvres"
SPECS = ["climb", "no_contact", "obstacle", "s_manoeuvre", "speed_change"]


def _with_backend(spec, backend):
    return dataclasses.replace(spec, base=dataclasses.replace(spec.base, backend=backend))


def _check(spec, ipopt=None):
    """``ipopt``: the spec's plan on IPOPT if already solved (the default backend)."""
    a = plan(_with_backend(spec, "ipopt")) if ipopt is None else ipopt
    b = plan(_with_backend(spec, "fatrop"))
    sa, sb = a.summary()["stages"], b.summary()["stages"]
    assert len(sa) == len(sb) and all(s["success"] for s in sa + sb)
    for x, y, ra, rb in zip(a.stages, b.stages, sa, sb, strict=True):
        assert ra["backend_used"] == "ipopt" and ra["fallback"] is None
        assert y.objective == pytest.approx(x.objective, rel=1e-8)
        if rb["backend_used"] == "ipopt":  # FATROP did not solve it: the reason is recorded
            assert rb["fallback"] and "FATROP" in rb["fallback"]
        else:
            assert rb["backend_used"] == "fatrop" and rb["fallback"] is None
    return sb


def test_the_dive_on_fatrop():
    """The default 10 m dive (N = 5, then 8 x 5 with the bounds between the nodes): FATROP
    solves the coarse stage; on the fine stage it does not converge and IPOPT solves it."""
    stages = _check(dive_spec(DiveConfig(depth=10.0)))
    assert [s["backend_used"] for s in stages] == ["fatrop", "ipopt"]


@pytest.mark.parametrize("name", SPECS)
def test_a_builtin_spec_on_fatrop(name, builtin_plan):
    # the IPOPT side: the built-in's plan of this run (tests/conftest.py), on the default backend
    spec, res = builtin_plan(name)
    assert spec.base.backend == "ipopt"
    _check(spec, res)
