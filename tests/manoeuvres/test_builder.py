"""The one problem builder and planner (issue 19): the optima of the two builders it replaced,
recorded before the change (tests/data/optima_98d4bc7.json, written by commit 98d4bc7's
``solve_dive`` and ``plan``), and the parametric start the guidance horizon builds on."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from supercav.manoeuvres.builder import ParametricStart, build_problem, start_parameter
from supercav.manoeuvres.dive import DiveConfig, DivePlanner, dive_problem, solve_dive
from supercav.manoeuvres.planner import Planner
from supercav.manoeuvres.spec import dive_spec, load_spec
from supercav.vehicle.model import SUPERCAVITATING
from supercav.vehicle.states import State

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples" / "manoeuvres"
RECORD = json.loads((ROOT / "tests" / "data" / "optima_98d4bc7.json").read_text())
# planing.toml (mesh = "auto") costs ~10 min of CPU: recorded, checked by hand (report), not here
SPECS = sorted(n for n in RECORD["specs"] if n != "planing.toml")


def _record() -> dict:
    return RECORD


# ------------------------------------------------------------- the optima before issue 19

@pytest.mark.parametrize("mesh", ["paper", "segments"])
@pytest.mark.parametrize("depth", [10.0, 20.0])
@pytest.mark.slow
def test_dives_equal_the_recorded_optima(mesh, depth):
    # acceptance: paper-mode dives equal today's to 1e-12 (the default's too: the same NLP)
    ref = _record()["dives"][f"{mesh}_{depth:g}"]
    res = solve_dive(DiveConfig(depth=depth, mesh=mesh))
    assert res.solver_status == ref["status"] == "converged"
    assert abs(res.solution.tf - ref["tf"]) <= 1e-12
    assert np.max(np.abs(np.asarray(res.solution.x) - np.asarray(ref["x"]))) <= 1e-12
    assert np.max(np.abs(np.asarray(res.solution.t) - np.asarray(ref["t"]))) <= 1e-12


_QUICK = ["climb.toml", "no_contact.toml", "obstacle.toml"]


@pytest.mark.parametrize("name", [n if n in _QUICK else pytest.param(n, marks=pytest.mark.slow)
                                  for n in SPECS])
@pytest.mark.slow
def test_builtin_specs_equal_the_recorded_final_times(name, builtin_plan):
    # acceptance: every built-in spec within 1e-9 s of today's t_f (the plan of this run that
    # the library's and the docs' tests read too, tests/conftest.py)
    ref = _record()["specs"][name]
    res = builtin_plan(name)[1]
    assert res.solver_status == ref["status"]
    assert abs(res.solution.tf - ref["tf"]) <= 1e-9


def test_dive_problem_is_the_spec_builder():
    # one builder: the dive's problem is build_problem(dive_spec(config)), parameters included
    cfg = DiveConfig(depth=12.0)
    a, b = dive_problem(cfg), build_problem(dive_spec(cfg))
    assert a.param_names == b.param_names and a.param_defaults == b.param_defaults
    assert repr(a.bounds_at()) == repr(b.bounds_at())
    assert list(a.state_scale) == list(b.state_scale) == [255.0, 12.0, 85.0, 0.05, 0.05, 0.5,
                                                          cfg.bounds.delta_N_max,
                                                          cfg.bounds.delta_F_max]
    # the dive's depth is a runtime parameter: its end depth and y bounds follow it
    bd = a.bounds_at({"depth": 30.0})
    assert bd.xf[State.Y][0] == pytest.approx(cfg.y0 - 30.0)
    assert bd.x[State.Y] == pytest.approx((cfg.y0 - 45.0, cfg.y0 + 15.0))


def test_box_formulation_is_a_dive_spec_option():
    cfg = DiveConfig(depth=10.0, formulation="box", mesh="paper", nodes=(5, 12))
    spec = dive_spec(cfg)
    prob = build_problem(spec)
    assert prob.n_states == 6 and prob.n_controls == 2
    res = solve_dive(cfg)
    assert res.solver_status == "converged"
    # deflections are the controls; the box bound holds at the LG nodes
    d = res.controls(res.solution.t[1:-1])
    assert np.max(np.abs(d[:, 0])) <= cfg.bounds.delta_N_max * (1 + 1e-6)
    assert 2.0 < res.solution.tf < 2.6
    with pytest.raises(ValueError, match="rate formulation"):
        build_problem(spec, start=ParametricStart())


# ------------------------------------------------------------------ the parametric start

def _level_past():
    def history(s, p):  # the level past at the start height x0_y, runtime speed "v_past"
        h = list(SUPERCAVITATING.level_history(p["v_past"], 0.0)(s))
        h[State.Y] = h[State.Y] + p[start_parameter(State.Y)]
        return h + [p[start_parameter(State.DELTA_N)] + 0.0 * s,
                          p[start_parameter(State.DELTA_F)] + 0.0 * s]
    return history


def _correction(t, x, u, p):  # dV/dt += bias (0 by default)
    return [0.0, 0.0, p["bias"]]


@pytest.mark.parametrize("which", ["dive", "climb"])
@pytest.mark.slow
def test_parametric_start_equals_the_fixed_start(which):
    if which == "dive":
        spec = dive_spec(DiveConfig(depth=10.0, mesh="paper"))
    else:
        spec = replace(load_spec(EXAMPLES / "climb.toml"), mesh="paper")
    cfg = spec.base
    fixed = Planner(spec).solve()
    start = ParametricStart(history=_level_past(), correction=_correction,
                            parameters={"v_past": cfg.speed, "bias": 0.0})
    planner = Planner(spec, start=start)
    names = set(planner.problem.param_names)
    assert {start_parameter(i) for i in range(8)} | {"v_past", "bias"} <= names
    res = planner.solve()
    assert fixed.solver_status == res.solver_status == "converged"
    assert abs(res.solution.tf - fixed.solution.tf) <= 1e-9
    assert np.max(np.abs(np.asarray(res.solution.x) - np.asarray(fixed.solution.x))) <= 1e-9
    # the hooks are live: a start (and past) 1 m deeper starts there; a braking bias takes longer
    deeper = planner.solve(parameters={start_parameter(State.Y): cfg.y0 - 1.0})
    assert deeper.solver_status == "converged"
    assert deeper.solution.x[0][State.Y] == pytest.approx(cfg.y0 - 1.0, abs=1e-9)
    slower = planner.solve(parameters={"bias": -5.0})
    assert slower.solver_status == "converged"
    assert slower.solution.tf > fixed.solution.tf + 1e-3


def test_dive_planner_resolves_without_rebuilding():
    planner = DivePlanner(DiveConfig(mesh="paper"))
    solvers = list(planner.solvers)
    a = planner.solve(depth=15.0)
    b = planner.solve(depth=15.0, guess=a)
    assert planner.solvers == solvers  # the same compiled solvers
    assert b.warm_started and abs(b.solution.tf - a.solution.tf) < 1e-7
    assert a.config.depth == 15.0 and a.spec.preset == "dive"
    with pytest.raises(ValueError, match="bounds.pitch_max is built into the planner"):
        planner.solve(bounds=replace(planner.config.bounds, pitch_max=0.2))
    spec_planner = Planner(load_spec(EXAMPLES / "climb.toml"))
    with pytest.raises(ValueError, match="only for the dive"):
        spec_planner.solve(depth=5.0)


def test_progress_hears_every_stage():
    heard = []
    res = solve_dive(DiveConfig(depth=10.0, mesh="paper"), progress=heard.append)
    assert res.solver_status == "converged"
    assert heard[0] == "stage 1/2: 5 nodes" and heard[2] == "stage 2/2: 20 nodes"
    assert heard[-1].startswith("stage 2/2: Solve_Succeeded in ")
