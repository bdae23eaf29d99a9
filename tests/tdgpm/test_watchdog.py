"""The wall-clock limit of a solver call (tdgpm/watchdog.py): a call that returns gives the same
outputs as in the process; one that does not return is killed at the limit; one that raises
gives its message."""

import os
import time

import casadi as ca
import numpy as np
import pytest

from supercav.tdgpm.watchdog import TimeLimit, run_limited

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")


class _Sleepy(ca.Callback):
    """y = 2 x, after ``delay`` seconds (a stand-in for a solver that does not return)."""

    def __init__(self, delay):
        ca.Callback.__init__(self)
        self.delay = delay
        self.construct("sleepy", {})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def eval(self, arg):
        time.sleep(self.delay)
        return [2 * arg[0]]


def test_a_returning_call_gives_the_in_process_outputs_and_stats():
    x = ca.SX.sym("x", 2)
    nlp = ca.nlpsol("s", "ipopt", {"x": x, "f": ca.sumsqr(x - ca.DM([1.0, 2.0]))},
                    {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False})
    ref = nlp(x0=[0.0, 0.0])
    out, stats, cpu = run_limited(nlp, {"x0": [0.0, 0.0]}, 30.0)
    np.testing.assert_array_equal(out["x"], np.array(ref["x"]).ravel())
    assert stats["success"] and stats["iter_count"] == nlp.stats()["iter_count"]
    assert cpu >= 0.0


def test_a_call_that_does_not_return_is_killed_at_the_limit():
    f = _Sleepy(60.0)
    tic = time.perf_counter()
    with pytest.raises(TimeLimit, match="within 0.5 s"):
        run_limited(f, {"i0": 1.0}, 0.5)
    assert time.perf_counter() - tic < 10.0


def test_a_call_that_raises_gives_its_message():
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [x])
    with pytest.raises(RuntimeError):
        run_limited(f, {"no_such_input": 1.0}, 10.0)
    out, _st, _cpu = run_limited(_Sleepy(0.0), {"i0": 3.0}, 10.0)
    assert out["o0"].tolist() == [6.0]
