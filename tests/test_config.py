"""Dive configuration readers: units unmistakable, booleans never numbers, ranges named, the
generated reference in docs/config.md in step with the dataclasses (issue 8)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from supercav import _validate as V
from supercav.manoeuvres.config import (
    MAX_NODES,
    WALL_TIME_DEFAULT_S,
    DiveBounds,
    DiveConfig,
    check_trim,
    committed_reference,
    config_from_dict,
    mesh_estimate,
    reference_markdown,
)
from supercav.vehicle import params_from_dict, trim

DOCS = Path(__file__).resolve().parents[1] / "docs" / "config.md"


def test_docs_config_md_is_the_generated_reference():
    # regenerate with: python -m supercav.settings_reference docs/config.md
    assert committed_reference(DOCS) == reference_markdown()


def test_every_field_is_documented():
    text = reference_markdown()
    for f in ("depth", "nodes", "contact_width", "tf_guess"):
        assert f"| `{f}` |" in text
    for key in ("delta_N_max_deg", "rate_N_max_degps", "omega_max_degps", "speed_min",
                "tf_max"):
        assert f"| `{key}` |" in text
    for key in ("depth_m", "pitch_deg", "speed_rel", "m", "sigma", "planing"):
        assert f"| `{key}` |" in text


@pytest.mark.parametrize("table, key, suggestion", [
    ({"delta_N_max": 1.34}, "bounds.delta_N_max", "bounds.delta_N_max_deg"),
    ({"alpha_max": 0.01}, "bounds.alpha_max", "bounds.alpha_max_deg"),
    ({"omega_max": 0.3}, "bounds.omega_max", "bounds.omega_max_degps"),
    ({"rate_F_max_deg": 10}, "bounds.rate_F_max_deg", "bounds.rate_F_max_degps"),
])
def test_bare_radian_keys_are_refused_with_the_suggested_key(table, key, suggestion):
    with pytest.raises(ValueError) as exc:
        config_from_dict({"bounds": table})
    assert key in str(exc.value) and suggestion in str(exc.value)


def test_degrees_are_converted_and_checked_in_degrees():
    cfg = config_from_dict({"bounds": {"delta_N_max_deg": 2.0, "omega_max_degps": 30}})
    assert cfg.bounds.delta_N_max == pytest.approx(math.radians(2.0), rel=1e-15)
    assert cfg.bounds.omega_max == pytest.approx(math.radians(30.0), rel=1e-15)
    with pytest.raises(ValueError, match=r"bounds.delta_N_max_deg: must be in \(0, 10\] deg "
                                         r"\(got 76.8\)"):
        config_from_dict({"bounds": {"delta_N_max_deg": 76.8}})


@pytest.mark.parametrize("data, key", [
    ({"depth": True}, "depth"), ({"samples": True}, "samples"), ({"nodes": [5, True]}, "nodes"),
    ({"speed": "85"}, "speed"), ({"bounds": {"tf_max": False}}, "bounds.tf_max"),
    ({"acceptance": {"depth_m": True}}, "acceptance.depth_m"), ({"nodes": 5}, "nodes"),
    ({"bounds": {"tf_max": 1e308}}, "bounds.tf_max"), ({"y0": math.nan}, "y0"),
    ({"contact_width": [0.001, math.inf]}, "contact_width"),
    ({"ipopt": {"max_iter": True}}, "ipopt.max_iter"), ({"ipopt": {"tol": math.nan}}, "ipopt.tol"),
])
def test_booleans_and_non_finite_values_are_refused(data, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        config_from_dict(data)


def test_vehicle_booleans_are_not_numbers():
    with pytest.raises(ValueError, match="m: must be a number"):
        params_from_dict({"m": True})
    with pytest.raises(ValueError, match="planing: must be one of"):
        params_from_dict({"planing": 1})
    assert params_from_dict({"m": 25}).m == 25.0


def test_mesh_limit_refused_with_the_estimate():
    with pytest.raises(ValueError) as exc:
        DiveConfig(nodes=(5, 200))
    text = str(exc.value)
    t, gb = mesh_estimate(200)
    assert f"[2, {MAX_NODES}]" in text and f"{gb:.1f} GB" in text and f"{t:.0f} s" in text
    # the estimate reproduces the measurements it was fitted to within 25 %
    for n, (t_meas, gb_meas) in {60: (7.7, 0.209), 80: (15.3, 0.288), 120: (47.2, 0.508)}.items():
        t, gb = mesh_estimate(n)
        assert t == pytest.approx(t_meas, rel=0.25) and gb == pytest.approx(gb_meas, rel=0.25)


def test_default_wall_clock_limit_is_finite_and_overridable():
    assert dict(DiveConfig().ipopt_options) == {"ipopt.max_wall_time": WALL_TIME_DEFAULT_S}
    cfg = config_from_dict({"ipopt": {"max_wall_time": 5.0}})
    assert dict(cfg.ipopt_options)["ipopt.max_wall_time"] == 5.0


def test_cross_field_ranges():
    with pytest.raises(ValueError, match=r"final_speed: must be in \[bounds.speed_min"):
        DiveConfig(final_speed=120.0)
    with pytest.raises(ValueError, match=r"tf_guess: must be in \[bounds.tf_min"):
        DiveConfig(tf_guess=0.1)
    with pytest.raises(ValueError, match="speed_min: must be < speed_max"):
        DiveBounds(speed_min=120.0)


def test_trim_outside_the_deflection_bound_is_refused():
    cfg = DiveConfig(speed=65.0)
    tr = trim(cfg.params, speed=65.0)
    assert abs(math.degrees(tr.delta_N)) > 1.34  # independent: the trim itself
    with pytest.raises(ValueError, match=r"trim delta_N -1.5\d* deg at 65 m/s lies outside the "
                                         r"\+-1.34 deg bound bounds.delta_N_max_deg"):
        check_trim(cfg, tr)
    check_trim(DiveConfig(), trim())  # 85 m/s: inside


def test_validate_helpers():
    assert V.real(3, "x", 0, 5) == 3.0
    with pytest.raises(ValueError, match=r"x: must be in \(0, 5\] m \(got 0\)"):
        V.real(0, "x", 0, 5, "m", lo_open=True)
    with pytest.raises(ValueError, match="bool"):
        V.integer(True, "n", 2)
    with pytest.raises(ValueError, match="integer"):
        V.integer(2.0, "n", 2)
    assert V.boolean(False, "flag") is False
    with pytest.raises(ValueError, match="true or false"):
        V.boolean(0, "flag")
