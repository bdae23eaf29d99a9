"""Parameters: defaults = paper Table 1 + notes; TOML loading; validation messages."""

import dataclasses

import pytest

from supercav.vehicle import DEFAULT, VehicleParams, load_params, params_from_dict


def test_defaults_are_table_1():
    # paper Table 1: R, R_N, L, l_MC, l_F, d_F, m; notes §1: I_z; paper §2.2/§4: kappa, sigma
    p = DEFAULT
    assert (p.R, p.R_N, p.L, p.l_MC, p.l_F, p.d_F, p.m) == (0.0508, 0.0191, 1.8, 1.09, 1.44,
                                                           0.07, 22.7)
    assert p.I_z == 3.956 and p.sigma == 0.03 and p.kappa == 0.85 and p.C_x0 == 0.82
    assert p.rho == 1000.0 and p.g == 9.81 and p.planing == "paper"
    assert p.cavity_length == "logvinovich"
    assert p.C_d == pytest.approx(0.82 * 1.03)  # paper §2.2: C_d = 0.82 (1 + sigma)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.R = 1.0  # type: ignore[misc]


def test_toml_load_and_override(tmp_path):
    f = tmp_path / "v.toml"
    f.write_text('m = 25.0\nsigma = 0.04\nplaning = "paryshev"\n')
    p = load_params(f)
    assert p.m == 25.0 and p.sigma == 0.04 and p.planing == "paryshev"
    assert p.R == DEFAULT.R and p.I_z == DEFAULT.I_z  # untouched fields keep the defaults


def test_unknown_key_and_unreadable_file(tmp_path):
    f = tmp_path / "v.toml"
    f.write_text("mass = 3.0\n")
    with pytest.raises(ValueError, match="mass"):
        load_params(f)
    with pytest.raises(ValueError, match="missing.toml: cannot read"):
        load_params(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("m = = 3\n")
    with pytest.raises(ValueError, match="bad.toml: not valid TOML"):
        load_params(bad)
    with pytest.raises(ValueError, match="wingspan"):
        params_from_dict({"wingspan": 1.0})


@pytest.mark.parametrize(
    "field,value",
    [("R", 0.0), ("R_N", -1.0), ("R_N", 0.06), ("L", 0.0), ("l_MC", 1.8), ("l_MC", 0.0),
     ("l_F", 2.0), ("d_F", 0.0), ("m", -22.7), ("I_z", 0.0), ("rho", 0.0), ("sigma", 0.0),
     ("sigma", -0.03), ("kappa", 0.0), ("fin_chord", 0.0), ("C_w", -0.001), ("g", -9.81),
     ("fin_cd0", -1.0), ("planing", "wagner"), ("cavity_length", "foo"), ("m", float("nan"))],
)
def test_invalid_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        VehicleParams(**{field: value})


def test_cavity_narrower_than_hull_rejected():
    # sigma = 0.5 gives R_m = R_N sqrt(C_d/(k sigma)) ~ 0.026 m < R = 0.0508 m (eq. 3)
    with pytest.raises(ValueError, match="sigma"):
        VehicleParams(sigma=0.5)
