"""Vehicle presets (paper, dk2003): parameters, resolution by name or file, trims."""

import math

import pytest

from supercav.vehicle import (
    DEFAULT,
    PRESETS,
    level_flight_history,
    loads,
    resolve_vehicle,
    sample_ages,
    trim,
    trim_comparison,
)
from supercav.vehicle.cavity import drag_coefficient
from supercav.vehicle.presets import dk_linear_trim, preset_speed

DK = PRESETS["dk2003"].params


def test_paper_preset_is_default():
    assert resolve_vehicle("paper") is DEFAULT
    assert preset_speed("paper") == 85.0 and preset_speed("dk2003") == 75.0


def test_dk_body_from_published_constants():
    # model-notes §1: cone L/3 + cylinder 2L/3, radius R, density 2 x water:
    # m = 22.70 kg, mass centre 17L/28 = 1.0929 m, I_z about the mass centre 3.956 kg m^2
    assert (DK.R, DK.R_N, DK.L, DK.sigma, DK.C_x0, DK.fin_n, DK.g) == (
        0.0508, 0.0191, 1.8, 0.03, 0.82, 0.5, 9.81)
    assert DK.m == pytest.approx(22.70, abs=5e-3)
    assert DK.l_MC == pytest.approx(1.0929, abs=1e-4)
    assert DK.I_z == pytest.approx(3.956, abs=1e-3)
    assert DK.l_F == DK.L and DK.fin_lift == "linear-dk" and DK.planing == "paryshev"


def test_resolve_errors_and_files(tmp_path):
    with pytest.raises(ValueError, match="unknown preset 'dk2004'.*paper, dk2003"):
        resolve_vehicle("dk2004")
    with pytest.raises(ValueError, match="missing.toml: cannot read"):
        resolve_vehicle(str(tmp_path / "missing.toml"))
    f = tmp_path / "v.toml"
    f.write_text("m = 25.0\nfin_drag_model = \"friction+wedge\"\nfin_wedge_half_angle_deg = 5.0\n")
    p = resolve_vehicle(str(f))
    assert p.m == 25.0 and p.fin_drag_model == "friction+wedge" and p.R == DEFAULT.R
    assert p.fin_wedge_half_angle == pytest.approx(math.radians(5.0))
    assert resolve_vehicle(f) == p
    f.write_text("fin_wedge_half_angle = 0.1\n")  # an angle without its unit: refused
    with pytest.raises(ValueError, match="fin_wedge_half_angle_deg"):
        resolve_vehicle(f)
    f.write_text("fin_lift = \"linear\"\n")
    with pytest.raises(ValueError, match="fin_lift"):
        resolve_vehicle(f)
    with pytest.raises(ValueError, match="unknown preset"):
        trim_comparison(["nope"])


def test_linear_dk_fin_force_by_hand():
    # rotating state: the fin sees alpha_F = theta + delta_F - Theta_F with omega in Theta_F
    V = 75.0
    ages = sample_ages(V, DK, 41)
    hist = level_flight_history(V, -10.0, 0.0)
    past = [hist(-a) for a in ages]
    om, dF = 0.3, 0.05
    ld = loads([0.0, -10.0, V, 0.0, 0.0, om], (0.0, dF), past, ages, DK, 0.0)
    arm = -(1.8 - DK.l_MC)
    vx, vy = V, om * arm
    aF = dF - math.atan2(vy, vx)
    q = 0.5 * 1000 * (vx * vx + vy * vy)
    N = q * 0.82 * 1.03 * math.pi * 0.0191**2 * 0.25 * aF  # one fin: n/2 of the linear lift
    assert ld.alpha_F == pytest.approx(aF, rel=1e-12)
    assert ld.F_F_y == pytest.approx(N * math.cos(dF), rel=1e-12)  # plate normal, no drag
    assert ld.F_F_x == pytest.approx(-N * math.sin(dF), rel=1e-12)
    assert ld.M_F == pytest.approx(arm * N * math.cos(dF), rel=1e-12)


@pytest.fixture(scope="module")
def dk_trim():
    return trim(DK, speed=75.0)


def test_dk_trim_closed_form(dk_trim):
    # no hull contact, level: the cavitator carries m g (l_F - l_MC)/l_F = (11/28) m g and the
    # fin pair (17/28) m g. Our disk: lift = Q sin(-d_N) cos(d_N); linear-dk fins: pair normal
    # force n Q d_F along the plate normal, so lift n Q d_F cos d_F, drag n Q d_F sin d_F.
    t = dk_trim
    assert t.success and t.residual_max < 1e-6
    W = DK.m * 9.81
    Q = 0.5 * 1000 * 75.0**2 * drag_coefficient(DK) * math.pi * 0.0191**2
    assert math.sin(2 * t.delta_N) == pytest.approx(-2 * W * 11 / 28 / Q, rel=1e-9)
    assert 0.5 * Q * t.delta_F * math.cos(t.delta_F) == pytest.approx(W * 17 / 28, rel=1e-9)
    T = Q * math.cos(t.delta_N) ** 2 + 0.5 * Q * t.delta_F * math.sin(t.delta_F)
    assert t.thrust == pytest.approx(T, rel=1e-9)
    assert math.degrees(t.delta_N) == pytest.approx(-1.8425, abs=1e-3)
    assert math.degrees(t.delta_F) == pytest.approx(5.7195, abs=1e-3)


def test_dk_trim_against_benchmark_linear_model(dk_trim):
    # the benchmark's linear forces give d_N = -(11/28) W/Q, d_F = (17/28) W/(n Q); the
    # nonlinear forms differ by (2/3) d_N^2 = 0.07 % and 1 - cos d_F = 0.5 %
    dN, dF = dk_linear_trim(DK, 75.0)
    assert dk_trim.delta_N == pytest.approx(dN, rel=1e-3)
    assert dk_trim.delta_F == pytest.approx(dF, rel=6e-3)


def test_trim_comparison_rows(dk_trim):
    rows = {r["vehicle"]: r for r in trim_comparison()}
    assert list(rows) == ["paper", "dk2003"]
    p = rows["paper"]
    assert p["published_thrust_N"] == 3890.0 and p["published_delta_N_deg"] == -0.903
    assert p["published_delta_F_deg"] == 0.770 and p["success"]
    assert p["thrust_N"] == pytest.approx(trim().thrust, rel=1e-12)
    assert p["thrust_gap_rel"] == pytest.approx(-0.095, abs=1e-3)
    d = rows["dk2003"]
    assert d["published_thrust_N"] is None and d["thrust_gap_rel"] is None
    assert d["delta_F_deg"] == pytest.approx(math.degrees(dk_trim.delta_F), rel=1e-12)
    assert d["linear_delta_F_deg"] == pytest.approx(math.degrees(dk_linear_trim(DK, 75)[1]))
