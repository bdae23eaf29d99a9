"""Tests of the cavity snapshot (supercav.manoeuvres.snapshot) and the dive figures
(supercav.plots)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.figure import Figure

from supercav import plots
from supercav.manoeuvres.dive import DiveBounds, DiveConfig, solve_dive
from supercav.manoeuvres.snapshot import (
    cavity_snapshot,
    time_of_max_immersion,
    transom_immersion,
)
from supercav.vehicle import DEFAULT

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"  # PNG specification, section 5.2


@pytest.fixture(scope="module")
def dive(reduced_dive):
    """A reduced 10 m dive (nodes 4, 6: about 1 s; solved in this run, tests/conftest.py)."""
    return reduced_dive


def _eq2_radius(age, V, p=DEFAULT):
    """Paper eq. 2-3 written out independently (Logvinovich half-length, model-notes sec. 3)."""
    C_d = p.C_x0 * (1.0 + p.sigma)  # paper sec. 2.2
    k = (1.0 + 50.0 * p.sigma) / (1.0 + 56.2 * p.sigma)  # paper eq. 3
    R_m = p.R_N * math.sqrt(C_d / (k * p.sigma))  # paper eq. 3
    t_m = p.R_N * (1.92 / p.sigma - 3.0) / V  # L_h / V, Logvinovich
    inner = 1.0 - (1.0 - (p.R_N / R_m) ** 2) * np.abs(1.0 - np.asarray(age) / t_m) ** (
        2.0 / p.kappa)
    return R_m * np.sqrt(np.maximum(inner, 0.0))


def _level_stub(speed=85.0, y0=-10.0, tf=1.0):
    """A DiveResult look-alike whose whole trajectory is straight level flight."""
    cfg = DiveConfig(speed=speed, y0=y0)

    def state(s):
        s = np.asarray(s, dtype=float)
        out = np.zeros(s.shape + (6,))
        out[..., 0], out[..., 1], out[..., 2] = speed * s, y0, speed
        return out

    sol = SimpleNamespace(t0=0.0, tf=tf, initial_state=np.array([0.0, y0, speed, 0, 0, 0]),
                          state=state)
    return SimpleNamespace(config=cfg, solution=sol)


# ------------------------------------------------------------------------------------- snapshot
def test_snapshot_level_flight_is_symmetric_and_follows_eq2():
    stub = _level_stub()
    t, V = 0.6, 85.0
    snap = cavity_snapshot(stub, t, m=61)
    up = snap["upper_y"] - snap["centre_y"]
    lo = snap["lower_y"] - snap["centre_y"]
    np.testing.assert_allclose(up, -lo, atol=1e-15)  # symmetric about the straight track
    np.testing.assert_allclose(snap["upper_x"], snap["lower_x"], atol=1e-12)  # sections vertical
    # Track: the cavitator l_MC ahead of the mass centre, moving back at V with the age.
    x_N = V * t + DEFAULT.l_MC
    np.testing.assert_allclose(snap["cavitator"], [x_N, -10.0], atol=1e-12)
    np.testing.assert_allclose(snap["centre_x"], x_N - V * snap["ages"], atol=1e-12)
    np.testing.assert_allclose(snap["centre_y"], -10.0, atol=1e-12)
    # Ages span the paper's window [0, 2L/V] (sec. 3.2); radii are eq. 2 (independent copy).
    assert snap["ages"][-1] == pytest.approx(2.0 * DEFAULT.L / V, rel=1e-12)
    np.testing.assert_allclose(up, _eq2_radius(snap["ages"], V), rtol=1e-12, atol=1e-15)
    assert up[0] == pytest.approx(DEFAULT.R_N, rel=1e-12)  # eq. 2: R(0) = R_N
    # Body: transom corners L behind the cavitator at +-R, the nose disk +-R_N.
    bx, by = snap["body_x"], snap["body_y"]
    assert bx.min() == pytest.approx(x_N - DEFAULT.L, abs=1e-12)
    assert by.max() == pytest.approx(-10.0 + DEFAULT.R, abs=1e-12)
    assert by.min() == pytest.approx(-10.0 - DEFAULT.R, abs=1e-12)
    nose = np.isclose(bx, x_N)
    np.testing.assert_allclose(np.sort(np.abs(by[nose] + 10.0)), DEFAULT.R_N, atol=1e-12)


def test_snapshot_of_the_dive_at_t0_is_the_trim_cavity(dive):
    snap = cavity_snapshot(dive, 0.0, m=40)
    # At t0 the whole window is the trim level flight (pitch 0): symmetric, eq. 2 radii.
    np.testing.assert_allclose(snap["upper_y"] - snap["centre_y"],
                               snap["centre_y"] - snap["lower_y"], atol=1e-9)
    np.testing.assert_allclose(snap["upper_y"] - snap["centre_y"],
                               _eq2_radius(snap["ages"], dive.config.speed), rtol=1e-6)


@pytest.mark.parametrize("fraction", [0.3, 0.6])
def test_snapshot_matches_the_model_cavity_at_the_transom(dive, fraction):
    """Mid-dive, the drawn outline (eq. 4 boundary points, linearly interpolated in the current
    body frame) gives the same offset e and radius R_c at the transom as the model's own
    cavity_section_at_station (which interpolates centre, angle and age, then applies eq. 2)."""
    from supercav.manoeuvres.snapshot import _past_function
    from supercav.vehicle import cavity_section_at_station, sample_ages

    m = 200
    t = fraction * dive.solution.tf
    past = _past_function(dive)
    X = past(t)
    ages = sample_ages(X[2], DEFAULT, m)
    sec = cavity_section_at_station(X, [past(t - a) for a in ages], ages, DEFAULT.L, DEFAULT)
    snap = cavity_snapshot(dive, t, m=m)
    th = X[4]
    tx, ty, nx, ny = math.cos(th), math.sin(th), -math.sin(th), math.cos(th)
    xN, yN = snap["cavitator"]
    lateral = []
    for side in ("upper", "lower"):
        px, py = snap[f"{side}_x"], snap[f"{side}_y"]
        axial = (xN - px) * tx + (yN - py) * ty
        lateral.append(np.interp(DEFAULT.L, axial, (px - xN) * nx + (py - yN) * ny))
    e, R_c = 0.5 * (lateral[0] + lateral[1]), 0.5 * (lateral[0] - lateral[1])
    # Measured: |e| is 4-9 mm mid-dive (the cavity is off the body axis), the two e agree to
    # 1e-8 m and R_c to 6e-6 m (the chord error of the boundary interpolation, O(1/m^2)).
    assert abs(float(sec.e)) > 1e-3
    assert e == pytest.approx(float(sec.e), abs=1e-7)
    assert R_c == pytest.approx(float(sec.R_c), abs=5e-5)


def test_transom_gap_in_trim_flight_is_closed_form(dive):
    # Steady level flight: e_T = 0 and R_c(L) = eq. 2 at age L/V, so h0_raw = R - R(L/V).
    expected = DEFAULT.R - float(_eq2_radius(DEFAULT.L / dive.config.speed, dive.config.speed))
    assert transom_immersion(dive, [0.0], raw=True)[0] == pytest.approx(expected, abs=1e-9)
    assert transom_immersion(dive, [0.0])[0] == 0.0  # a gap: no immersion


def test_time_of_max_immersion_is_the_grid_maximum(dive):
    tf = dive.solution.tf
    t_star = time_of_max_immersion(dive, n=41)
    grid = np.linspace(0.0, tf, 41)
    h = transom_immersion(dive, grid, raw=True)
    assert t_star in grid
    assert transom_immersion(dive, [t_star], raw=True)[0] == pytest.approx(h.max(), abs=1e-12)
    assert h.max() > h[0]  # the manoeuvre brings the hull closer to the wall than trim flight


@pytest.mark.parametrize("bad", [-0.1, 1e3, math.nan])
def test_snapshot_rejects_times_outside_the_dive(dive, bad):
    with pytest.raises(ValueError, match="t must be"):
        cavity_snapshot(dive, bad)


# -------------------------------------------------------------------------------------- figures
def _labelled(fig):
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    for label in (ax.get_xlabel(), ax.get_ylabel()):
        assert "[" in label and "]" in label, label  # a unit in brackets
    return ax


def test_trajectory_figure_plots_y_against_x(dive, tmp_path):
    ax = _labelled(plots.trajectory_figure(dive))
    line = ax.get_lines()[0]
    x, y = line.get_xdata(), line.get_ydata()
    # Boundary conditions of the dive (DiveConfig defaults: y0 = -10 m, depth 10 m), drawn as
    # the depth below the surface (positive down, the axis pointing down).
    assert y[0] == pytest.approx(10.0, abs=1e-9)
    assert y[-1] == pytest.approx(20.0, abs=1e-9)
    assert ax.get_ylabel() == plots.DEPTH_LABEL and ax.yaxis_inverted()
    assert x[-1] - x[0] == pytest.approx(dive.summary()["horizontal_distance_m"], rel=1e-12)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["Δh = 10 m"]
    path = tmp_path / "trajectory.png"
    plots.trajectory_figure(dive).savefig(path)
    assert path.stat().st_size > 1000 and path.read_bytes()[:8] == PNG_SIGNATURE


def test_trajectory_figure_several_results_and_labels(dive):
    ax = plots.trajectory_figure([dive, dive], labels=["a", "b"]).axes[0]
    assert len(ax.get_lines()) == 2
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b"]
    with pytest.raises(ValueError, match="labels"):
        plots.trajectory_figure([dive, dive], labels=["a"])
    with pytest.raises(ValueError, match="results"):
        plots.trajectory_figure([])


def test_pitch_figure_is_in_degrees(dive, tmp_path):
    ax = _labelled(plots.pitch_figure(dive))
    assert "deg" in ax.get_ylabel()
    y = ax.get_lines()[0].get_ydata()
    # Same 401-point grid as DiveResult.summary(), which reports the maximum in degrees.
    assert np.max(np.abs(y)) == pytest.approx(dive.summary()["max_pitch_deg"], rel=1e-12)
    plots.pitch_figure(dive).savefig(tmp_path / "p.png")
    assert (tmp_path / "p.png").read_bytes()[:8] == PNG_SIGNATURE


@pytest.mark.parametrize("make, column, trim_name", [
    (plots.cavitator_figure, 0, "delta_N"), (plots.fin_figure, 1, "delta_F")])
def test_control_figures_start_at_trim_in_degrees(dive, tmp_path, make, column, trim_name):
    ax = _labelled(make(dive))
    assert "deg" in ax.get_ylabel()
    y = ax.get_lines()[0].get_ydata()
    # Rate formulation: the deflections start and end at the trim values (dive.py end conditions).
    trim_deg = math.degrees(getattr(dive.trim, trim_name))
    assert y[0] == pytest.approx(trim_deg, abs=1e-6)
    assert y[-1] == pytest.approx(trim_deg, abs=1e-6)
    # At the collocation nodes the plotted curve respects the deflection bound (it is enforced
    # there only; between the nodes the interpolant may overshoot it).
    sol = dive.solution
    nodes = np.asarray(sol.x)[:, 6 + column]
    bound = getattr(DiveBounds(), f"{trim_name}_max")  # rad, the default deflection bound
    assert np.max(np.abs(nodes)) <= bound * (1.0 + 1e-6)
    t_plot = ax.get_lines()[0].get_xdata()
    np.testing.assert_allclose(np.interp(sol.t, t_plot, y), np.degrees(nodes), atol=0.05)
    path = tmp_path / "c.png"
    make(dive).savefig(path)
    assert path.stat().st_size > 1000


def test_cavity_figure_is_exaggerated_and_labelled(dive, tmp_path):
    fig = plots.cavity_figure(dive, exaggeration=4.0)
    ax = _labelled(fig)
    assert "×4" in ax.get_ylabel() and "positive down" in ax.get_ylabel()
    assert ax.yaxis_inverted() and ax.get_aspect() == pytest.approx(4.0)
    t_star = time_of_max_immersion(dive)
    assert f"t = {t_star:.3f} s" in ax.get_title()
    fig.savefig(tmp_path / "cavity.png")
    assert (tmp_path / "cavity.png").read_bytes()[:8] == PNG_SIGNATURE
    with pytest.raises(ValueError, match="exaggeration"):
        plots.cavity_figure(dive, t=0.0, exaggeration=0.0)


def test_replay_figure_plots_the_depth_error_column():
    from types import SimpleNamespace

    from supercav.plots import replay_figure

    t = (0.0, 1.0, 2.0)
    err = ((0.0, 0.0, 0, 0, 0, 0), (0.0, 0.01, 0, 0, 0, 0), (0.0, -0.02, 0, 0, 0, 0))
    v = SimpleNamespace(replay_t=t, replay_error=err)
    fig = replay_figure([v, v], labels=["a", "b"])
    ax = fig.axes[0]
    assert "[m]" in ax.get_ylabel() and "[s]" in ax.get_xlabel()
    # column 1 = the height error y_sim - y_colloc: drawn as the depth error (sign turned)
    assert list(ax.lines[0].get_ydata()) == [-0.0, -0.01, 0.02]
    assert "positive: deeper" in ax.get_ylabel()
    with pytest.raises(ValueError, match="labels"):
        replay_figure([v], labels=["a", "b"])


# ------------------------------------------------------------- figures from the result (issue 22)
def _panel_excess(ax) -> float | None:
    """The 'largest excess N %' a panel states, as a fraction (None: no excess stated)."""
    import re

    for txt in ax.texts:
        m = re.search(r"largest (?:floor / ceiling )?excess ([0-9.e+-]+) %", txt.get_text())
        if m:
            return float(m.group(1)) / 100.0
    return None


@pytest.fixture(scope="module")
def paper_dive():
    """The 10 m dive in paper mode (N = 5, 20): its rates overshoot between the nodes."""
    result = solve_dive(DiveConfig(mesh="paper"))
    assert result.success, result.status
    return result


def test_controls_figure_shows_the_between_node_overshoot_of_paper_mode(paper_dive):
    fig = plots.controls_figure(paper_dive)
    axes = fig.axes
    assert [a.get_ylabel() for a in axes] == ["cavitator δ_N [deg]", "fin δ_F [deg]",
                                              "dδ_N/dt [deg/s]", "dδ_F/dt [deg/s]"]
    # The stated excesses are the dive's own between-node check on the same grid (one global
    # segment: 401 one-sided points), which is written independently in dive.bound_violation.
    stated = [_panel_excess(a) for a in axes]
    assert all(v is not None for v in stated)
    assert max(stated) == pytest.approx(paper_dive.bound_violation(points=401), rel=2e-3)
    assert max(stated) > 0.2  # measured 37 %: the paper mode's N = 20 rate polynomial
    # The drawn rate is the flown one: the slope of the drawn deflection (finite differences).
    d_line, r_line = axes[0].get_lines()[0], axes[2].get_lines()[0]
    t, d = d_line.get_xdata(), d_line.get_ydata()
    slope = np.gradient(d, t)
    rate = np.interp(t, r_line.get_xdata(), r_line.get_ydata())
    inner = slice(5, -5)
    assert np.max(np.abs(slope[inner] - rate[inner])) < 0.02 * np.max(np.abs(rate))
    # Every point beyond the bound is marked, and only those.
    bound = math.degrees(paper_dive.config.bounds.rate_N_max)
    marks = [ln for ln in axes[2].get_lines() if ln.get_marker() == "x" and len(ln.get_xdata())]
    marked = np.concatenate([ln.get_ydata() for ln in marks])
    y = r_line.get_ydata()
    assert marked.size == int(np.sum(np.abs(y) > bound * (1 + 1e-6)))
    assert np.all(np.abs(marked) > bound)


def test_states_figure_has_bounds_and_depth_convention(paper_dive):
    fig = plots.states_figure(paper_dive)
    axes = fig.axes
    assert axes[0].get_ylabel() == plots.DEPTH_LABEL and axes[0].yaxis_inverted()
    depth = axes[0].get_lines()[0].get_ydata()
    assert depth[0] == pytest.approx(10.0, abs=1e-9) and depth[-1] == pytest.approx(20.0,
                                                                                    abs=1e-9)
    b = paper_dive.config.bounds
    # the alpha panel: the bound lines drawn at +-alpha_max [deg]
    levels = {round(float(ln.get_ydata()[0]), 9) for ln in axes[4].get_lines()
              if ln.get_linestyle() == "--"}
    assert levels == {round(math.degrees(b.alpha_max), 9), round(-math.degrees(b.alpha_max), 9)}
    assert "10 m dive" in fig._suptitle.get_text()


@pytest.fixture(scope="module")
def obstacle(builtin_plan):
    res = builtin_plan("obstacle")[1]  # planned in this run (tests/conftest.py)
    assert res.success
    return res


def test_overview_of_plans_that_keep_off_the_wall_has_two_panels(obstacle):
    # no contact limit and the transom never reaches the wall: depth and pitch only
    raw = obstacle.loads_exact(obstacle.solution.t, np.asarray(obstacle.solution.x))["h0_raw"]
    assert float(np.max(raw)) < 0.0
    assert len(plots.manoeuvre_figure([obstacle]).axes) == 2
    assert len(plots.states_figure(obstacle).axes) == 5


def test_path_figure_draws_the_floor_and_states_its_excess(obstacle):
    fig = plots.path_figure(obstacle)
    ax = fig.axes[0]
    assert "'obstacle'" in ax.get_title() and "Δh" not in ax.get_title()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "floor" in labels
    floor = next(ln for ln in ax.get_lines() if ln.get_label() == "floor")
    # the floor of the spec, 10 m start depth added: 2 m above the path between 150 and 250 m
    assert np.interp(200.0, floor.get_xdata(), floor.get_ydata()) == pytest.approx(8.0)
    assert np.interp(50.0, floor.get_xdata(), floor.get_ydata()) == pytest.approx(15.0)
    # the stated floor excess is the library's constraint check on the same grid
    assert _panel_excess(ax) == pytest.approx(obstacle.constraint_violations()["phase0.floor"],
                                              rel=2e-3)
    assert ax.yaxis_inverted()


def test_result_figures_write_pngs_with_the_usual_mode(obstacle, tmp_path):
    import os

    writers = plots.result_figures(obstacle)
    assert list(writers) == ["trajectory.png", "states.png", "controls.png", "cavity.png"]
    old = os.umask(0o022)
    try:
        for name, write in writers.items():
            write(tmp_path / name)
    finally:
        os.umask(old)
    for name in writers:
        p = tmp_path / name
        assert p.read_bytes()[:8] == PNG_SIGNATURE and p.stat().st_size > 10_000
        assert p.stat().st_mode & 0o777 == 0o644
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_save_figure_follows_the_umask(tmp_path):
    import os

    fig = plots.sweep_status_figure([{"depth": 1.0, "speed": 80.0, "status": "optimal"}])
    old = os.umask(0o077)
    try:
        plots.save_figure(fig, tmp_path / "a.png")
    finally:
        os.umask(old)
    assert (tmp_path / "a.png").stat().st_mode & 0o777 == 0o600


def test_simulation_figure_of_a_level_trim_flight(tmp_path):
    from supercav.manoeuvres.flight import simulate_from_trim

    tr, res = simulate_from_trim(duration=0.3, d_delta_F=math.radians(0.2), step_time=0.1)
    fig = plots.simulation_figure(res, bounds=DiveBounds())
    ax0 = fig.axes[0]
    assert ax0.get_ylabel() == plots.DEPTH_LABEL
    y = ax0.get_lines()[0].get_ydata()
    assert y[0] == pytest.approx(-res.x[0, 1])  # depth = -y
    fin = fig.axes[3].get_lines()[1].get_ydata()  # delta_F steps by 0.2 deg at 0.1 s
    assert fin[-1] - fin[0] == pytest.approx(0.2, abs=1e-9)
    plots.save_figure(fig, tmp_path / "sim.png")
    assert (tmp_path / "sim.png").read_bytes()[:8] == PNG_SIGNATURE


def test_box_formulation_controls_have_no_rate_panels():
    res = solve_dive(DiveConfig(nodes=(4, 8), formulation="box"))
    assert res.success
    fig = plots.controls_figure(res)
    assert [a.get_ylabel() for a in fig.axes] == ["cavitator δ_N [deg]", "fin δ_F [deg]"]
    # the drawn deflection is the control interpolant (the box formulation's control)
    line = fig.axes[0].get_lines()[0]
    t = line.get_xdata()
    np.testing.assert_allclose(line.get_ydata(), np.degrees(np.asarray(
        res.solution.control(t))[:, 0]), atol=1e-9)


def test_the_sweep_commands_maps_have_the_usual_mode(tmp_path):
    """The four maps `supercav sweep` writes (cli.sweep._save_maps, the one writer of the sweep
    command and of `sweep --plot`) are 0666 less the umask (issue 22: they were 0600)."""
    import os

    from supercav.cli.sweep import _save_maps

    rows = [{"case_id": f"c{i}", "depth": d, "speed": v, "status": s, "final_time_s": t,
             "max_pitch_deg": p, "planed": False, "max_immersion_m": -0.001,
             "transom_clearance_m": None if t is None else 0.002}
            for i, (d, v, s, t, p) in enumerate([(5.0, 80.0, "optimal", 1.7, 5.0),
                                                  (10.0, 80.0, "optimal", 2.4, 7.0),
                                                  (5.0, 90.0, "optimal", 1.6, 5.5),
                                                  (10.0, 90.0, "failed", None, None)])]
    old = os.umask(0o022)
    try:
        names = _save_maps(rows, tmp_path, ["depth", "speed"])
    finally:
        os.umask(old)
    assert sorted(names) == ["sweep_pitch.png", "sweep_planing.png", "sweep_status.png",
                             "sweep_time.png"]
    for n in names:
        p = tmp_path / n
        assert p.read_bytes()[:8] == PNG_SIGNATURE
        assert p.stat().st_mode & 0o777 == 0o644


@pytest.mark.slow
def test_states_figure_draws_the_transom_immersion_against_its_limit(builtin_plan):
    """The no-contact spec (h0_max = 0): its states figure gets a sixth panel, the transom
    immersion h0 in mm along the plan (the library's exact contact model) with the forbidden side
    of h0_max shaded; the plotted curve is the library's own h0 along the same times, and the
    excess the panel states (if any) is the constraint check's (relative to CONTACT_SCALE)."""
    spec, res = builtin_plan("no_contact")  # planned in this run (tests/conftest.py)
    assert spec.phases[0].path.h0_max == 0.0
    assert res.success
    fig = plots.states_figure(res)
    axes = fig.axes
    assert len(axes) == 6 and "immersion" in axes[5].get_ylabel()
    h0 = next(ln for ln in axes[5].get_lines() if ln.get_label().startswith("h0, transom"))
    t = np.asarray(h0.get_xdata())
    x = np.asarray(res.solution.state(t), dtype=float)
    raw = res.loads_exact(t, x)["h0_raw"]  # < 0: the gap to the wall
    assert np.allclose(h0.get_ydata(), 1e3 * raw, rtol=1e-9, atol=1e-9)
    assert np.allclose(np.maximum(raw, 0.0), res.h0_exact(t, x), atol=1e-12)
    assert float(np.max(raw)) < 0.0 < -float(np.min(raw))  # the plan keeps a gap
    levels = {float(ln.get_ydata()[0]) for ln in axes[5].get_lines()
              if ln.get_linestyle() == "--"}
    assert levels == {0.0}  # the h0_max line, in mm
    stated = _panel_excess(axes[5])
    check = res.constraint_violations()["phase0.h0"]
    if stated is None:
        assert check < 1e-5  # at the panel's marking threshold (1e-6) on another grid
    else:
        assert stated == pytest.approx(check, rel=0.05)
    # the overview figure gets the immersion panel too, the limit dashed at 0 mm
    over = plots.manoeuvre_figure([res])
    assert len(over.axes) == 3 and "immersion" in over.axes[2].get_ylabel()
    line = over.axes[2].get_lines()[0]
    assert np.allclose(line.get_ydata(), 1e3 * res.loads_exact(
        line.get_xdata(), np.asarray(res.solution.state(line.get_xdata())))["h0_raw"])
    assert any(ln.get_label() == "h0_max = 0 mm" for ln in over.axes[2].get_lines())
    # the same plan drawn against a spec without contact limits: five panels
    climb = builtin_plan.spec("climb")  # the spec only, no solve
    assert len(plots.states_figure(res, spec=climb).axes) == 5


def test_sweep_status_map_tells_refused_cases_from_failed_ones():
    """A case refused by an input check (a 'failed' row whose message starts 'refused before
    solving', e.g. the trim's authority at 70 m/s) is not drawn as 'no solution found'; the
    time curves name a group whose every case is missing by its crosses."""
    rows = [{"depth": 5.0, "speed": 70.0, "status": "failed", "final_time_s": None,
             "message": "refused before solving: speed: the trim delta_N ..."},
            {"depth": 10.0, "speed": 70.0, "status": "failed", "final_time_s": None,
             "message": "IPOPT: Maximum_Iterations_Exceeded"},
            {"depth": 5.0, "speed": 80.0, "status": "optimal", "final_time_s": 2.0,
             "message": ""},
            {"depth": 10.0, "speed": 80.0, "status": "acceptable", "final_time_s": 2.7,
             "message": ""}]
    ax = plots.sweep_status_figure(rows).axes[0]
    labels = {t.get_text() for t in ax.get_legend().get_texts()}
    assert labels == {"refused before solving (1)", "failed (1)", "optimal (1)",
                      "acceptable (1)"}
    ax = plots.sweep_time_figure(rows).axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "initial speed V0 = 70 m/s" in labels and "initial speed V0 = 80 m/s" in labels
    assert "no solution or refused (× at the axis)" in labels


@pytest.mark.parametrize("make, name", [(plots.cavitator_figure, "delta_N_max"),
                                        (plots.fin_figure, "delta_F_max")])
def test_deflection_figures_draw_the_bound_and_say_the_mesh(dive, make, name):
    ax = make(dive).axes[0]
    b = math.degrees(getattr(dive.config.bounds, name))
    levels = sorted(round(float(ln.get_ydata()[0]), 9) for ln in ax.get_lines()
                    if ln.get_linestyle() == "--")
    assert levels == [round(-b, 9), round(b, 9)]
    lo, hi = ax.get_ylim()
    assert lo < -b and hi > b  # both bounds in view
    assert f"bound ±{b:.3g}°" in [t.get_text() for t in ax.get_legend().get_texts()]
    assert ax.get_title().endswith("(segments mesh, rate formulation)")
    assert plots.trajectory_figure(dive).axes[0].get_title() == \
        "Optimal diving trajectories (segments mesh, rate formulation)"


@pytest.mark.slow
def test_guidance_figures_use_the_depth_convention_and_draw_the_bounds():
    """A short closed loop (the 5 m paper-mode dive stopped after 0.2 s): the guidance figure
    draws depth positive down (axis down, the common label: the old figure said "depth y [m]"
    with -10...-30), the deflections and their rates with their bounds, and the comparison
    figure names its quantities."""
    from supercav.guidance import GuidanceConfig, run_guidance

    dive = DiveConfig(depth=5.0, mesh="paper")
    from supercav.guidance import ForcePulse

    r = run_guidance(dive, GuidanceConfig(stop_at_s=0.2, jit=False, mass=0.05,
                                          disturbances=(ForcePulse(0.05, 0.1, 100.0),)))
    fig = plots.guidance_figure(r)
    axes = fig.axes
    assert len(axes) == 4
    assert axes[0].get_ylabel() == plots.DEPTH_LABEL and axes[0].yaxis_inverted()
    closed = next(ln for ln in axes[0].get_lines() if ln.get_label() == "closed loop (plant)")
    assert np.allclose(closed.get_ydata(), -r.x[:, 1])  # depth = -y
    assert min(closed.get_ydata()) >= 10.0 - 0.5  # starts near 10 m deep, not at -10
    b = dive.bounds
    for ax, v in ((axes[2], b.delta_N_max), (axes[3], b.rate_N_max)):
        levels = sorted(round(float(ln.get_ydata()[0]), 9) for ln in ax.get_lines()
                        if ln.get_linestyle() == "--" and ln.get_color() == "0.5")
        assert levels == [round(-math.degrees(v), 9), round(math.degrees(v), 9)]
        assert any("(δ_N and δ_F)" in t.get_text() for t in ax.get_legend().get_texts())
    assert "deg/s" in axes[3].get_ylabel()
    assert "force pulse 100 N up" in [t.get_text() for t in axes[0].get_legend().get_texts()]
    span = axes[2].patches[0].get_bbox()  # the pulse's time window, in data coordinates
    assert (span.x0, span.x1) == pytest.approx((0.05, 0.15))
    cmp_ = plots.guidance_comparison_figure([r], ["delay-aware planner"])
    assert "positive: deeper" in cmp_.axes[0].get_ylabel()
    assert "5 m dive" in cmp_._suptitle.get_text()
