"""Manoeuvre library (issue 11): spec validation, the dive as a spec, the built-in manoeuvres
solved, their end conditions, constraint violations on a fine grid and forward replays."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from supercav.manoeuvres.dive import DiveBounds, DiveConfig, solve_dive
from supercav.manoeuvres.library import assess_manoeuvre, build_problem, plan
from supercav.manoeuvres.report import assess
from supercav.manoeuvres.spec import dive_spec, load_spec, spec_from_dict
from supercav.manoeuvres.verify import verify_dive
from supercav.tdgpm import MultiPhaseProblem, OptimalControlProblem
from supercav.vehicle import trim

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "manoeuvres"
DEG = math.pi / 180.0


# a steady level past at 85 m/s as samples (0.1 s back, > the 0.06 s memory at speed_min)
_PAST = {"t_s": [-0.1, -0.05, 0.0], "x_m": [-8.5, -4.25, 0.0], "depth_m": [0.0, 0.0, 0.0],
         "speed_mps": [85.0, 85.0, 85.0], "path_angle_deg": [0.0, 0.0, 0.0],
         "pitch_deg": [0.0, 0.0, 0.0], "omega_degps": [0.0, 0.0, 0.0]}


def _spec(**phase):
    return {"start": {"depth": 10.0, "speed": 85.0}, "phase": [phase or {"end": {"depth": 5.0}}]}


# ---------------------------------------------------------------- spec validation

@pytest.mark.parametrize("data, field", [
    ({"phase": [{"end": {"pitch": 0.0, "depth": 1.0}}]}, "phase[0].end.pitch"),
    ({"phase": [{"end": {"depth": 1.0, "pitch_deg": 60.0}}]}, "phase[0].end.pitch_deg"),
    ({"phase": [{"end": {"depth": 1.0, "speed": [90.0, 80.0]}}]}, "phase[0].end.speed"),
    ({"phase": [{"end": {"depth": 1.0, "speed": "trim"}}]}, "phase[0].end.speed"),
    ({"phase": [{"end": {"depth": 1.0}, "path": {"floor": [[0, 1], [0, 2]]}}]},
     "phase[0].path.floor[1][0]"),
    ({"phase": [{"end": {"depth": 1.0}, "path": {"h0_max": -0.1}}]}, "phase[0].path.h0_max"),
    ({"phase": [{"end": {"depth": 1.0}, "path": {"h0_min": 0.0}}]}, "phase[0].path.h0_min"),
    ({"phase": [{"end": {"depth": 1.0}, "path": {"h0_min": 0.002, "h0_max": 0.001}}]},
     "phase[0].path.h0_max"),
    ({"phase": [{"end": {"depth": 1.0}, "path": {"contact_limit": "soft"}}]},
     "phase[0].path.contact_limit"),
    ({"phase": [{"end": {"depth": 1.0}, "path": {"planing_wall": "left"}}]},
     "phase[0].path.planing_wall"),
    ({"phase": [{"end": {"depth": 1.0}, "duration_min_s": -0.1}]}, "phase[0].duration_min_s"),
    ({"phase": [{"end": {"depth": 1.0}, "bounds": {"delta_N_max": 0.1}}]},
     "phase[0].bounds.delta_N_max"),
    ({"phase": [{"end": {"x": 100.0}}]}, "phase[0].end.depth"),
    ({"phase": []}, "phase"),
    ({"phase": [{"end": {"depth": 1.0}}], "objective": "max_fun"}, "objective"),
    ({"phase": [{"end": {"depth": 1.0}}], "start": {"depth": -3.0}}, "start.depth"),
    ({"phase": [{"end": {"depth": 1.0}}], "solver": {"y0": -3.0}}, "solver.y0"),
    ({"phase": [{"end": {"depth": 1.0}}], "wobble": 1}, "wobble"),
    ({"phase": [{"end": {"depth": 1.0}}], "mesh": "fine"}, "mesh"),
    ({"phase": [{"end": {"depth": 1.0}}], "mesh": "auto", "tolerance": 0.5}, "tolerance"),
    ({"phase": [{"end": {"depth": 1.0}}], "mesh_iterations": 0}, "mesh_iterations"),
    ({"phase": [{"end": {"depth": 1.0}}, {"end": {"depth": 2.0}}], "mesh": "auto"}, "mesh"),
    # thrust as a control
    ({"phase": [{"end": {"depth": 1.0}}], "controls": {"thrust": {"max_N": 5e3}}},
     "controls.thrust.rate_max_N_s"),
    ({"phase": [{"end": {"depth": 1.0}}],
      "controls": {"thrust": {"min_N": 6e3, "max_N": 5e3, "rate_max_N_s": 1e3}}},
     "controls.thrust.min_N"),
    ({"phase": [{"end": {"depth": 1.0}}],
      "controls": {"thrust": {"max_N": 5e3, "rate_max_N_s": -1.0}}},
     "controls.thrust.rate_max_N_s"),
    ({"phase": [{"end": {"depth": 1.0}}],
      "controls": {"thrust": {"max_N": 5e3, "rate_max_N_s": 1e3, "rate": 1}}},
     "controls.thrust.rate"),
    ({"phase": [{"end": {"depth": 1.0}}], "controls": {"fins": 1}}, "controls.fins"),
    ({"phase": [{"end": {"depth": 1.0, "thrust_N": 3000.0}}]}, "phase[0].end.thrust_N"),
    ({"phase": [{"end": {"depth": 1.0, "thrust_N": 9000.0}}],
      "controls": {"thrust": {"max_N": 5e3, "rate_max_N_s": 1e3}}}, "phase[0].end.thrust_N"),
    ({"phase": [{"end": {"depth": 1.0, "delta_N_deg": "end_trim"}}]}, "phase[0].end"),
    ({"phase": [{"end": {"depth": 1.0, "speed": 80.0, "pitch_deg": "end_trim"}}]},
     "phase[0].end.pitch_deg"),
    ({"phase": [{"end": {"depth": 1.0, "speed": 80.0}}], "objective": "max_final_speed"},
     "objective"),
    # a given start state and its past
    ({"phase": [{"end": {"depth": 1.0}}], "start": {"state": {"pitch": 0.01}}},
     "start.state.pitch"),
    ({"phase": [{"end": {"depth": 1.0}}], "start": {"state": {"speed": 80.0}}},
     "start.state.speed"),
    ({"phase": [{"end": {"depth": 1.0}}], "start": {"state": {"pitch_deg": 25.0}}},
     "start.state.pitch_deg"),
    ({"phase": [{"end": {"depth": 1.0}}], "start": {"past": "wobbly"}}, "start.past"),
    ({"phase": [{"end": {"depth": 1.0}}], "start": {"past": _PAST | {"t_s": [-0.1, -0.1, 0.0]}}},
     r"start.past.t_s[1]"),
    ({"phase": [{"end": {"depth": 1.0}}], "start": {"past": _PAST | {"t_s": [-0.2, -0.1, -0.05]}}},
     r"start.past.t_s[2]"),
    ({"phase": [{"end": {"depth": 1.0}}], "start": {"past": _PAST | {"t_s": [-0.05, -0.01, 0.0]}}},
     r"start.past.t_s[0]"),
    ({"phase": [{"end": {"depth": 1.0}}], "start": {"past": _PAST | {"x_m": [0.0, 1.0]}}},
     r"start.past.x_m"),
    ({"phase": [{"end": {"depth": 1.0}}], "start": {"past": _PAST, "speed": 80.0}},
     r"start.speed"),
    ({"phase": [{"end": {"depth": 1.0}}],
      "start": {"past": _PAST, "state": {"omega_degps": 1.0}}}, r"start.state.omega_degps"),
    ({"phase": [{"end": {"depth": 1.0}}], "start": {"past": _PAST | {"wind": [1, 2, 3]}}},
     r"start.past.wind"),
])
def test_spec_errors_name_the_field(data, field):
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        spec_from_dict(data)


def test_spec_reads_degrees_ranges_and_trim():
    s = spec_from_dict({"start": {"depth": 20.0, "speed": 80.0}, "objective": "mix",
                        "time_weight": 1.0, "effort_weight": 0.5,
                        "phase": [{"end": {"depth": -5.0, "pitch_deg": [-1.0, 2.0],
                                           "delta_N_deg": "trim"},
                                   "bounds": {"delta_N_max_deg": 2.0}}]})
    assert s.base.y0 == -20.0 and s.base.speed == 80.0
    ph = s.phases[0]
    assert ph.end_of(4).lo == pytest.approx(-DEG) and ph.end_of(4).hi == pytest.approx(2 * DEG)
    assert ph.end_of(6).trim and ph.end_of(2) is None  # speed free
    assert ph.bounds.delta_N_max == pytest.approx(2 * DEG)
    assert (s.time_weight, s.effort_weight) == (1.0, 0.5)


def test_build_problem_kinds():
    one = build_problem(spec_from_dict(_spec()))
    two = build_problem(load_spec(EXAMPLES / "s_manoeuvre.toml"))
    assert isinstance(one, OptimalControlProblem) and isinstance(two, MultiPhaseProblem)
    assert two.n_phases == 2 and two.phases[0].n_states == 8
    nc = build_problem(load_spec(EXAMPLES / "no_contact.toml"))
    assert nc.n_states == 9  # the contact integral
    assert not nc.path_reads_past
    # pointwise immersion limits: path constraints that read the delayed cavity, no extra state
    pw = build_problem(spec_from_dict({"phase": [
        {"path": {"h0_max": 0.0, "contact_limit": "pointwise"}},
        {"duration_min_s": 0.25, "path": {"h0_min": 0.001, "planing_wall": "upper"}},
        {"end": {"depth": 10.0}}]}))
    p0, p1, p2 = pw.phases
    assert p0.n_states == 8 and p0.path_reads_past and p0.n_path == 3  # alpha, h_+, h_-
    assert p1.path_reads_past and p1.n_path == 2 and p1.g_bounds[1] == (0.001, np.inf)
    assert p1.duration_bounds == (0.25, np.inf) and p0.duration_bounds is None
    assert not p2.path_reads_past
    # the rows are the contact force's immersion: max(h_+, h_-) = Loads.h0_raw, here for a
    # pitched state over the level trim past (numbers, the delayed cavity from past(s))
    from supercav.manoeuvres.dive import delayed_track
    from supercav.vehicle import ContactModel, level_flight_history, loads

    cfg = spec_from_dict(_spec()).base
    past = level_flight_history(cfg.speed, cfg.y0)
    x = [0.0, cfg.y0, cfg.speed, 0.0, 0.02, 0.0, 0.0, 0.0]
    g = np.array(p0.call_path(0.0, x, [0.0, 0.0], past, p=p0.parameter_map()), dtype=float)
    X, ages, track = delayed_track(cfg, 0.0, x, past)
    ld = loads(X, [0.0, 0.0], track, ages, cfg.params, 3500.0, ContactModel(None))
    assert max(g[1], g[2]) == pytest.approx(float(ld.h0_raw), abs=1e-12)
    assert g[1] - g[2] == pytest.approx(2.0 * float(ld.e_T), abs=1e-12)


def test_thrust_control_spec_and_problem():
    s = load_spec(EXAMPLES / "speed_change.toml")
    assert s.thrust is not None and s.thrust.max_N == 7040.0
    c = s.phases[0].end_of(8)
    assert c.end_trim and not c.trim
    prob = build_problem(s)
    assert prob.n_states == 9 and prob.n_controls == 3  # thrust state, thrust-rate control
    # with a no-contact limit too, the contact integral comes after the thrust
    d = _spec(end={"depth": 5.0}, path={"h0_max": 0.0})
    d["controls"] = {"thrust": {"max_N": 7000.0, "rate_max_N_s": 7000.0}}
    assert build_problem(spec_from_dict(d)).n_states == 10


def test_thrust_range_must_hold_the_start_trim(tmp_path, capsys):
    from supercav.cli import main
    from supercav.manoeuvres.library import check_start

    d = _spec()
    d["controls"] = {"thrust": {"min_N": 0.0, "max_N": 3000.0, "rate_max_N_s": 1e3}}
    s = spec_from_dict(d)
    with pytest.raises(ValueError, match=r"controls\.thrust: the start trim thrust 3520"):
        check_start(s, trim(s.base.params, speed=85.0))
    bad = tmp_path / "bad.toml"
    bad.write_text('[start]\ndepth = 10.0\n[controls]\nthrust = {max_N = 3000.0, '
                   'rate_max_N_s = 1000.0}\n[[phase]]\n[phase.end]\ndepth = 5.0\n')
    out = tmp_path / "out"
    assert main(["plan", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "controls.thrust" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_simulate_with_a_thrust_history_matches_the_constant():
    """A thrust history that is constant gives the scalar-thrust flight (same rhs), and a
    lower thrust history slows the vehicle (the history is really used)."""
    from supercav.manoeuvres.flight import constant_controls, simulate

    tr = trim(DiveConfig().params, speed=85.0)
    u = constant_controls(tr.delta_N, tr.delta_F)
    x0 = (0.0, -10.0, 85.0, 0.0, 0.0, 0.0)
    a = simulate(u, x0, (0.0, 0.2), thrust=tr.thrust)
    b = simulate(u, x0, (0.0, 0.2), thrust=lambda t: tr.thrust)
    assert np.max(np.abs(a.x[-1] - b.x[-1])) < 1e-9
    c = simulate(u, x0, (0.0, 0.2), thrust=lambda t: tr.thrust * (1.0 - t))
    # linearised m dV/dt = T - D(V), D = T_trim (V / 85)^2: dV' = -T_trim t / m - dV / tau with
    # tau = m V / (2 T_trim), so dV(t) = -(T_trim / m) (tau t - tau^2 (1 - exp(-t / tau)))
    m = DiveConfig().params.m
    tau = m * 85.0 / (2.0 * tr.thrust)
    dv = tr.thrust / m * (tau * 0.2 - tau ** 2 * (1.0 - math.exp(-0.2 / tau)))
    assert b.x[-1, 2] - c.x[-1, 2] == pytest.approx(dv, rel=0.02)
    assert np.allclose(c.thrust, tr.thrust * (1.0 - c.t))


@pytest.mark.parametrize("start", [{"state": {}}, {"past": _PAST}, {"past": "steady"}])
def test_level_trim_given_as_a_start_state_is_the_default_start(start):
    """The level trim start written out (an empty start state with its steady past, or the
    trim flight as samples) gives the default start's optimum (one coarse stage, N = 5)."""
    def one(extra):
        d = {"start": {"depth": 10.0, "speed": 85.0} | extra, "mesh": "paper",
             "solver": {"nodes": [5]},
             "phase": [{"end": {"depth": 5.0, "path_angle_deg": 0.0, "pitch_deg": 0.0}}]}
        return plan(spec_from_dict(d))

    ref, got = one({}), one(start)
    assert got.spec.start is not None and ref.spec.start is None
    assert ref.solver_status == got.solver_status == "converged"
    assert abs(float(got.solution.tf) - float(ref.solution.tf)) < 1e-9
    assert np.max(np.abs(np.asarray(got.solution.x) - np.asarray(ref.solution.x))) < 1e-7


@pytest.mark.slow
def test_start_from_the_waypoint_state_and_past_is_the_s_manoeuvre_tail(builtin_plan):
    """Principle of optimality with the delay: the S-manoeuvre's second phase is the optimum
    from its waypoint state *and past*. A one-phase spec that starts from the waypoint state
    (omega 3.4 deg/s, the deflections there, the S's thrust) with phase 1's last 0.08 s as the
    sampled past (2 ms apart) finds the same duration and end state (measured: 2.3092337 against
    2.3092342 s, x 27 um apart), and its replay with that past verifies."""
    s = builtin_plan("s_manoeuvre")[1]
    assert s.solver_status == "converged"
    p1, p2 = s.phase_solutions
    t1 = float(p1.tf)
    ts = np.linspace(t1 - 0.08, t1, 41)
    X = np.asarray(p1.state(ts))
    xe = np.asarray(p1.final_state)
    past = {"t_s": [float(v) for v in ts - t1], "x_m": list(X[:, 0]), "depth_m": list(-X[:, 1]),
            "speed_mps": list(X[:, 2]), "path_angle_deg": list(X[:, 3] / DEG),
            "pitch_deg": list(X[:, 4] / DEG), "omega_degps": list(X[:, 5] / DEG)}
    past["t_s"][-1] = 0.0
    spec = spec_from_dict({
        "start": {"depth": 10.0 + (s.config.y0 - xe[1]), "past": past,
                  "state": {"delta_N_deg": xe[6] / DEG, "delta_F_deg": xe[7] / DEG,
                            "thrust_N": s.trim.thrust}},
        # the S's end: level, its (85 m/s) trim deflections as numbers
        "phase": [{"end": {"depth": -10.0, "path_angle_deg": 0.0, "pitch_deg": 0.0,
                           "omega_degps": 0.0, "delta_N_deg": s.trim.delta_N / DEG,
                           "delta_F_deg": s.trim.delta_F / DEG}}]})
    assert spec.start.omega == pytest.approx(float(xe[5]), abs=1e-12)
    assert spec.base.speed == pytest.approx(float(xe[2]), abs=1e-12)
    tail = plan(spec)
    assert tail.solver_status == "converged", tail.status
    assert float(tail.solution.tf) == pytest.approx(float(p2.tf - p2.t0), rel=1e-5)
    end = np.asarray(tail.solution.final_state)[:6]
    ref = np.asarray(p2.final_state)[:6] - np.array([float(xe[0]), 0, 0, 0, 0, 0])
    assert np.max(np.abs(end - ref)) < 1e-3
    ver = verify_dive(tail)
    assert assess_manoeuvre(tail, ver).status == "optimal"


# ---------------------------------------------------------------- the dive as a spec

@pytest.mark.parametrize("depth", [10.0, pytest.param(20.0, marks=pytest.mark.slow)])
def test_dive_spec_equals_solve_dive(depth):
    # issue 19: solve_dive(cfg) is plan(dive_spec(cfg)) (one builder, one planner); the two
    # entry points give the same optimum bit for bit, and the dive's record names its bounds
    # as the dive always did (the old test compared two builders to 1e-6)
    cfg = DiveConfig(depth=depth, mesh="paper")
    ref = solve_dive(cfg)
    res = plan(dive_spec(cfg))
    assert ref.solver_status == res.solver_status == "converged"
    assert res.solution.tf == ref.solution.tf
    assert np.array_equal(np.asarray(res.solution.x), np.asarray(ref.solution.x))
    v = res.constraint_violations()
    assert {"delta_N", "delta_F", "omega", "alpha", "rate_N", "rate_F"} <= set(v)
    assert max(v.values()) == pytest.approx(ref.bound_violation(), abs=1e-15)


# ---------------------------------------------------------------- built-in manoeuvres

def _run(builtin_plan, name):
    """The built-in's plan and replay of this run (tests/conftest.py: planned once per worker)."""
    spec, res = builtin_plan(name)
    ver = builtin_plan.replay(name)
    return spec, res, ver, assess(res, ver)


def _check_end(spec, res):
    for ph, got in zip(spec.phases, res.phases_summary(), strict=True):
        es = got["end_state"]
        keys = {0: "x_m", 1: "depth_m", 2: "speed_mps", 3: "path_angle_deg", 4: "pitch_deg",
                5: "omega_degps", 6: "delta_N_deg", 7: "delta_F_deg", 8: "thrust_N"}
        for idx, c in ph.end:
            f = 1.0 if idx in (0, 1, 2, 8) else 1.0 / DEG
            lo, hi = (c.lo * f, c.hi * f)
            if c.trim or c.end_trim:
                t = res.trim if c.trim else trim(spec.base.params, speed=ph.end_of(2).lo)
                lo = hi = {6: t.delta_N / DEG, 7: t.delta_F / DEG, 8: t.thrust}[idx]
            assert lo - 1e-6 <= es[keys[idx]] <= hi + 1e-6, (keys[idx], es[keys[idx]])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["climb", "s_manoeuvre", "obstacle"])
def test_builtin_optimal(name, builtin_plan):
    spec, res, ver, a = _run(builtin_plan, name)
    assert res.solver_status == "converged", res.status
    _check_end(spec, res)
    assert res.constraint_violation_max() <= 0.01
    assert ver.depth_error_m < 0.1 and ver.pitch_error_deg < 0.2 and ver.speed_error_rel < 0.005
    assert a.status == "optimal"


@pytest.mark.slow
def test_speed_change_optimal_with_the_planned_thrust(builtin_plan):
    """speed_change.toml: 85 -> 75 m/s while diving 10 m, thrust a control; optimal at N = 5
    then 12 x 5; the replay uses the planned thrust history (with the trim thrust instead it
    misses the speed by far more than 0.5 %)."""
    from supercav.manoeuvres.flight import simulate
    from supercav.manoeuvres.verify import _controls_of

    spec, res, ver, _ = _run(builtin_plan, "speed_change")
    a = assess_manoeuvre(res, ver)
    assert res.solver_status == "converged", res.status
    _check_end(spec, res)
    sol = res.solution
    assert sol.x[-1, 2] == pytest.approx(75.0, abs=1e-6)
    tt = np.linspace(sol.t0, sol.tf, 401)
    f = res.thrust(tt)
    assert f.min() < 0.9 * res.trim.thrust and f.max() > 1.5 * res.trim.thrust
    assert f.min() >= -1e-6 and f.max() <= 7040.0 * (1 + 1e-6)
    # the rate bounds hold everywhere (the fine stage bounds the Bernstein coefficients of the
    # rate interpolants), also for the flown rate: the slope of the thrust and deflection
    # polynomials, by finite differences inside every segment
    br = np.asarray(sol.breaks, dtype=float)
    lims = (res.spec.phases[0].bounds.rate_N_max, res.spec.phases[0].bounds.rate_F_max, 7040.0)
    for lo, hi in zip(br[:-1], br[1:], strict=True):
        tt = np.linspace(lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo), 201)
        slope = np.gradient(np.asarray(sol.state(tt))[:, [6, 7, 8]], tt, axis=0)
        rate = np.asarray(sol.control(tt))
        for j, lim in enumerate(lims):
            assert np.max(np.abs(rate[:, j])) <= lim * (1 + 1e-6)
            assert np.max(np.abs(slope[:, j])) <= lim * (1 + 1e-3)
    assert res.constraint_violation_max() <= 0.01
    assert ver.depth_error_m < 0.1 and ver.pitch_error_deg < 0.2 and ver.speed_error_rel < 0.005
    assert a.status == "optimal", a.reason
    # the same controls at the constant trim thrust: the speed is not followed
    ctl = _controls_of(res, float(sol.t0), float(sol.tf))
    const = simulate(ctl, np.asarray(sol.initial_state)[:6], (sol.t0, sol.tf),
                     params=res.config.params, thrust=res.trim.thrust)
    assert abs(const.x[-1, 2] - 75.0) / 75.0 > 0.02


def _thrust_dive(objective, tf=None, regularization=0.0):
    ph = {"end": {"depth": 10.0, "path_angle_deg": 0.0, "pitch_deg": 0.0, "omega_degps": 0.0}}
    if tf is not None:
        ph["bounds"] = {"tf_min": tf[0], "tf_max": tf[1]}
    return spec_from_dict({"name": objective, "objective": objective, "fine_segments": 12,
                           "regularization": regularization,
                           "start": {"depth": 10.0, "speed": 85.0},
                           "controls": {"thrust": {"max_N": 7040.0, "rate_max_N_s": 1000.0}},
                           "phase": [ph]})


@pytest.mark.slow
def test_max_final_speed_beats_min_time():
    """objective = "max_final_speed" (final speed free, final time bounded to [t*, 1.25 t*] of
    the min-time dive with the same thrust control): it flies the whole window (t_f at its upper
    bound), ends faster than the min-time dive (measured 106.91 against 102.29 m/s) and its
    replay verifies."""
    fast = plan(_thrust_dive("min_time"))
    assert fast.solver_status == "converged"
    t_star, v_star = float(fast.solution.tf), float(fast.solution.x[-1, 2])
    # regularised (1e-4 x the normalised rate effort): with the rates bounded between the
    # nodes the plain problem stalls at Solved_To_Acceptable_Level; 106.92117 against 106.92144
    # m/s at 1e-5
    res = plan(_thrust_dive("max_final_speed", (t_star, 1.25 * t_star), 1e-4))
    assert res.solver_status == "converged", res.status
    sol = res.solution
    assert float(sol.tf) == pytest.approx(1.25 * t_star, rel=1e-6)
    assert float(sol.x[-1, 2]) > v_star + 2.0
    # J = -V(t_f) / V0 + 1e-4 x effort, the effort at most 3 t_f (three rates at their bounds)
    j_speed = -float(sol.x[-1, 2]) / 85.0
    assert j_speed < float(res.stages[-1].objective) <= j_speed + 1e-4 * 3 * float(sol.tf)
    ver = verify_dive(res)
    assert assess_manoeuvre(res, ver).status == "optimal"


@pytest.mark.slow
def test_climb_is_up_and_s_passes_the_waypoint(builtin_plan):
    climb = builtin_plan("climb")[1]
    xs = np.asarray(climb.solution.state(np.linspace(0, climb.solution.tf, 200)))
    assert xs[-1, 1] - xs[0, 1] == pytest.approx(10.0, abs=1e-6)
    assert np.max(xs[:, 1]) <= xs[-1, 1] + 0.5  # no big overshoot above the target
    s = builtin_plan("s_manoeuvre")[1]
    ph = s.phases_summary()
    assert ph[0]["end_state"]["depth_m"] == pytest.approx(10.0, abs=1e-6)
    assert ph[1]["end_state"]["depth_m"] == pytest.approx(0.0, abs=1e-6)
    assert 0.0 < ph[0]["final_time_s"] < ph[1]["final_time_s"]


@pytest.mark.slow
def test_obstacle_clears_the_floor(builtin_plan):
    spec, res = builtin_plan("obstacle")
    sol = res.solution
    t = np.linspace(sol.t0, sol.tf, 2001)
    x = np.asarray(sol.state(t))
    pts = np.array(spec.phases[0].path.floor)
    depth = spec.base.y0 - x[:, 1]
    floor = np.interp(x[:, 0], pts[:, 0], pts[:, 1])
    assert np.max(depth - floor) <= 0.01 * 2.0  # within 1 % of the 2 m top
    assert np.min(depth) < -1.9  # it did climb over the top


# ---------------------------------------------------------------- CLI

def test_cli_plan_bad_spec_exit_2_writes_nothing(tmp_path, capsys):
    from supercav.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('[start]\ndepth = 10.0\n[[phase]]\n[phase.end]\ndepth = 5.0\npitch = 0.0\n')
    out = tmp_path / "out"
    assert main(["plan", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "phase[0].end.pitch" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.slow
def test_cli_plan_json(tmp_path, capsys):
    import json

    from supercav.cli import main

    out = tmp_path / "climb"
    rc = main(["plan", str(EXAMPLES / "climb.toml"), "--out", str(out), "--json"])
    rec = json.loads(capsys.readouterr().out)
    assert rc == 0 and rec["status"] == "optimal"
    for key in ("final_time_s", "horizontal_distance_m", "max_pitch_deg", "status", "stages",
                "verification", "phases", "constraint_violation_max"):
        assert key in rec
    assert rec["phases"][0]["end_state"]["depth_m"] == pytest.approx(-10.0, abs=1e-6)
    assert rec["constraint_violation_max"] <= 0.01
    assert json.loads((out / "result.json").read_text())["status"] == "optimal"
    assert (out / "trajectory.csv").exists()


@pytest.mark.slow
def test_cli_plan_speed_change_writes_the_thrust(tmp_path, capsys):
    import csv
    import json

    from supercav.cli import main

    out = tmp_path / "sc"
    rc = main(["plan", str(EXAMPLES / "speed_change.toml"), "--out", str(out), "--json"])
    rec = json.loads(capsys.readouterr().out)
    assert rc == 0 and rec["status"] == "optimal"
    assert rec["phases"][0]["end_state"]["thrust_N"] == pytest.approx(2741.38, abs=0.01)
    assert rec["thrust"]["max_N"] > 6000.0 and rec["thrust"]["trim_N"] == pytest.approx(
        3520.2, abs=0.1)
    assert (out / "thrust.png").stat().st_size > 0
    # the inputs that DiveConfig does not carry ([controls] thrust) are in the record: the spec
    import hashlib

    text = (EXAMPLES / "speed_change.toml").read_bytes()
    assert rec["spec"]["toml"] == text.decode() and "[controls]" in rec["spec"]["toml"]
    assert rec["spec"]["sha256"] == hashlib.sha256(text).hexdigest()
    assert json.loads((out / "result.json").read_text())["spec"] == rec["spec"]
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    assert head[-2:] == ["thrust_N", "thrust_rate_N_s"] and all(len(r) == len(head) for r in rows)
    i = head.index("thrust_N")
    assert float(rows[1][i]) == pytest.approx(3520.2, abs=0.1)
    assert float(rows[-1][i]) == pytest.approx(2741.38, abs=0.01)


# ---------------------------------------------------------------- contact: no_contact vs planing

@pytest.mark.slow
def test_no_contact_never_touches_the_wall(builtin_plan):
    spec, res, ver, a = _run(builtin_plan, "no_contact")
    assert res.solver_status == "converged", res.status
    _check_end(spec, res)
    assert res.stages[-1].n_states == 9  # the contact integral state
    for _, t, x in res._grid(40):
        assert np.max(res.h0_exact(t, x)) <= 1e-6  # exact contact model, delayed cavity
    assert ver.max_h0_simulated_m <= 1e-4
    assert res.constraint_violation_max() <= 0.01
    assert a.status == "optimal"
    # the same limit pointwise (path constraints reading the delayed cavity, no extra state):
    # the same optimum (measured 1.48725 s both; the limit is inactive at 20 deg/s)
    pw = replace(spec, phases=(replace(spec.phases[0], path=replace(
        spec.phases[0].path, contact_limit="pointwise")),))
    rp = plan(pw)
    assert rp.stages[-1].n_states == 8 and rp.solver_status == "converged"
    assert rp.solution.tf == pytest.approx(res.solution.tf, rel=1e-6)
    for _, t, x in rp._grid(40):
        assert np.max(rp.h0_exact(t, x)) <= 1e-6
    assert assess_manoeuvre(rp, verify_dive(rp)).status == "optimal"


@pytest.mark.slow
def test_planing_planes_and_its_status_is_earned():
    """planing.toml on the fixed (coarse) 8 x 5 mesh instead of its adaptive one: it touches the
    wall (planned and replayed) and its status is what the replay earns; the replay error is
    not open-loop growth (docs/manoeuvres.md: measured 9.8 mm planned / 0.79 mm replayed, replay
    0.49 m off, growth -0.69 /s, status unverified; on the shipped mesh = 'auto', ~10 min of
    CPU, it is optimal, 14.9 mm off)."""
    spec = replace(load_spec(EXAMPLES / "planing.toml"), mesh="segments")  # the coarse mesh
    res = plan(spec)
    ver = verify_dive(res)
    a = assess_manoeuvre(res, ver)
    assert res.solver_status == "converged", res.status
    _check_end(spec, res)
    h0 = max(float(np.max(res.h0_exact(t, x))) for _, t, x in res._grid(40))
    assert h0 > 1e-3  # the planned trajectory immerses the transom (planes)
    assert ver.max_h0_simulated_m > 1e-4  # and so does the forward replay with exact contact
    assert res.constraint_violation_max() <= 0.01
    assert ver.growth_rate_per_s < 1.0  # the miss is the contact's discretisation, no blow-up
    ok = ver.depth_error_m < 0.1 and ver.pitch_error_deg < 0.2 and ver.speed_error_rel < 0.005
    assert (a.status == "optimal") == ok
    if not ok:
        assert a.status == "unverified" and "replay misses" in a.reason
        assert a.exit_code == 1


@pytest.mark.slow
def test_auto_mesh_refines_to_its_tolerance():
    """mesh = 'auto': the 'segments' stages, then the hp-adaptive mesh from the fine stage until
    every segment's error estimate is within the tolerance (5 m dive, tolerance 1e-3: measured
    4 meshes, t_f 1.69386 s against 1.69804 s on the fixed 8 x 5 mesh, the bang-bang rates
    resolved better). Earned: mesh tolerance met, replay and constraints verified."""
    d = {"name": "auto5", "start": {"depth": 10.0, "speed": 85.0}, "tolerance": 1e-3,
         "phase": [{"end": {"depth": 5.0, "path_angle_deg": 0.0, "pitch_deg": 0.0,
                            "omega_degps": 0.0, "delta_N_deg": "trim", "delta_F_deg": "trim"}}]}
    res = plan(spec_from_dict(d | {"mesh": "auto"}))
    assert len(res.stages) == 3 and res.solver_status == "converged"
    seg = res.stages[1]  # the fixed 8 x 5 mesh's optimum (bit for bit plan(mesh="segments")'s)
    last = res.stages[-1]
    assert len(last.mesh_history) >= 2  # it refined
    assert last.mesh_history[-1].max_error <= 1e-3 < last.mesh_history[0].max_error
    assert res.nodes_used[-1] == sum(last.mesh.nodes)
    # the fixed mesh's optimum is feasible for the finer mesh up to its discretisation: the
    # refined minimum time is not longer, and close
    assert float(last.tf) <= float(seg.tf) + 1e-6
    assert float(last.tf) == pytest.approx(float(seg.tf), rel=5e-3)
    assert res.constraint_violation_max() <= 0.01
    assert assess_manoeuvre(res, verify_dive(res)).status == "optimal"
    stages = res.summary()["stages"]
    assert stages[-1]["segments"] == last.mesh.n_segments and stages[-1]["success"]
    # one mesh only: the tolerance is not met, and the status says so (not "IPOPT did not
    # converge": IPOPT converged on that mesh)
    one = plan(spec_from_dict(d | {"mesh": "auto", "mesh_iterations": 1}))
    a1 = assess_manoeuvre(one)
    assert one.stages[-1].status == "Mesh_Tolerance_Not_Met" and a1.status == "failed"
    assert "did not meet its tolerance" in a1.reason and "IPOPT converged" in a1.reason
    assert a1.exit_code == 1


def _fixed_time_dive(tf, objective="min_effort"):
    return spec_from_dict({"name": "fixed", "objective": objective,
                           "start": {"depth": 10.0, "speed": 85.0},
                           "phase": [{"end": {"depth": 10.0, "path_angle_deg": 0.0,
                                              "pitch_deg": 0.0, "omega_degps": 0.0,
                                              "delta_N_deg": "trim", "delta_F_deg": "trim"},
                                      "bounds": {"tf_min": tf, "tf_max": tf}}]})


def test_fixed_final_time_is_refused_where_it_is_minimised():
    with pytest.raises(ValueError, match="fixes it"):
        _fixed_time_dive(2.5, "min_time")
    with pytest.raises(ValueError, match="bounds.tf_min: equal to bounds.tf_max"):
        DiveConfig(bounds=DiveBounds(tf_min=2.0, tf_max=2.0))


@pytest.mark.slow
@pytest.mark.parametrize("tf", [2.5, 4.0])
def test_fixed_final_time_min_effort(tf):
    """tf_min = tf_max: a fixed final time (IPOPT removes the time variable). The 10 m dive in
    exactly 2.5 s and 4.0 s (the minimum time is 2.35 s) with minimum rate effort: t_f exact,
    the objective equals the effort integral recomputed on a fine grid from the rate
    interpolants, replay verified. (4.0 s failed in the coarse stage while the glide guess
    kept the rule's 2.33 s duration.)"""
    res = plan(_fixed_time_dive(tf))
    assert res.solver_status == "converged", res.status
    sol = res.solution
    assert float(sol.tf) == tf
    b = res.spec.phases[0].bounds
    t = np.linspace(0.0, tf, 20001)
    u = np.asarray(sol.control(t))
    effort = np.trapezoid((u[:, 0] / b.rate_N_max) ** 2 + (u[:, 1] / b.rate_F_max) ** 2, t)
    assert float(res.stages[-1].objective) == pytest.approx(effort, rel=1e-3)
    assert assess_manoeuvre(res, verify_dive(res)).status == "optimal"
