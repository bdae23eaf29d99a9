"""The one settings mechanism (supercav.fields): every settings object declares its fields with
one helper, is read by one reader and gives one error form, ``key: must be in [a, b] (got c)``,
``FILE: key: ...`` from a file, exit 2 at the CLI.

The property test draws, for every numeric field of every settings object a file can set, a
value outside the field's declared range and checks that the reader refuses it with one line
naming the key as the file spells it (an end condition also as a ``[lo, hi]`` pair with one end
outside, naming that end; a list column with one sample outside, naming the sample); the range
itself is checked independently (a value inside it is accepted)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supercav import fields as F
from supercav.cli import main
from supercav.guidance.campaign import campaign_spec_from_dict, load_campaign
from supercav.guidance.config import (
    CampaignDive,
    ForcePulse,
    GuidanceConfig,
    MonteCarlo,
    NoiseStd,
    PulseDraw,
    guidance_config_from_dict,
    load_guidance_config,
)
from supercav.manoeuvres.config import (
    DiveBounds,
    DiveConfig,
    ReplayThresholds,
    config_from_dict,
    load_config,
)
from supercav.manoeuvres.spec import (
    EndTable,
    PastSamples,
    PathLimits,
    PhaseSpec,
    SpecFile,
    StartState,
    StartTable,
    ThrustControl,
    spec_from_dict,
)
from supercav.vehicle.params import VehicleParams, load_params, params_from_dict

ONE_PHASE = [{"end": {"depth": 1.0}}]


def _with_thrust(table: dict):
    return spec_from_dict({**table, "phase": ONE_PHASE})


def _with_path(table: dict):
    return spec_from_dict({"phase": [{"end": {"depth": 1.0}, **table["phase[0]"]}]})


def _with_end(table: dict):
    phase = table["phase[0]"]
    return spec_from_dict({"phase": [{**phase, "end": {"depth": 1.0, **phase.get("end", {})}}]})


def _nest(path: str, table: dict) -> dict:
    for part in reversed(path.split(".")) if path else ():
        table = {part: table}
    return table


# (settings class, its table's prefix in the file, reader of a whole file table, other keys the
# table needs to be valid)
OBJECTS = [
    (DiveConfig, "", config_from_dict, {}),
    (DiveBounds, "bounds", config_from_dict, {}),
    (ReplayThresholds, "acceptance", config_from_dict, {}),
    (VehicleParams, "", params_from_dict, {}),
    (GuidanceConfig, "", guidance_config_from_dict, {}),
    (ForcePulse, "disturbance", guidance_config_from_dict, {"start_s": 1.0, "duration_s": 0.2}),
    (CampaignDive, "dive", campaign_spec_from_dict, {}),
    (MonteCarlo, "monte_carlo", campaign_spec_from_dict, {}),
    (NoiseStd, "monte_carlo.noise", campaign_spec_from_dict, {}),
    (PulseDraw, "monte_carlo.pulse", campaign_spec_from_dict, {}),
    (ThrustControl, "controls.thrust", _with_thrust, {"max_N": 5000.0, "rate_max_N_s": 1e4}),
    (PathLimits, "phase[0].path", _with_path, {}),
    (SpecFile, "", _with_thrust, {}),
    (StartTable, "start", _with_thrust, {}),
    (StartState, "start.state", _with_thrust, {}),
    (PhaseSpec, "phase[0]", _with_end, {}),
    (EndTable, "phase[0].end", _with_end, {}),
]
CASES = [(cls, where, reader, extra, key, f) for cls, where, reader, extra in OBJECTS
         for key, f in F.numeric_fields(cls)]


def _edge_range(f):
    m = f.metadata
    _, _, factor = F.edge_key(f)
    lo = None if m["lo"] is None else m["lo"] / factor
    hi = None if m["hi"] is None else m["hi"] / factor
    return lo, hi, m["lo_open"], m["hi_open"]


@st.composite
def outside(draw, f):
    """A value outside the field's range, in the file's unit."""
    lo, hi, lo_open, hi_open = _edge_range(f)
    sides = [s for s, b in (("below", lo), ("above", hi)) if b is not None]
    side = draw(st.sampled_from(sides))
    if f.metadata["kind"] == "int":
        if side == "below":
            return draw(st.integers(int(lo) - 10**6, int(lo) - 1))
        return draw(st.integers(int(hi) + 1, int(hi) + 10**6))
    if side == "below":
        return draw(st.floats(min_value=lo - 1e6 - abs(lo), max_value=lo,
                              exclude_max=not lo_open, allow_nan=False))
    return draw(st.floats(min_value=hi, max_value=hi + 1e6 + abs(hi), exclude_min=not hi_open,
                          allow_nan=False))


@pytest.mark.parametrize("cls, where, reader, extra, key, f", CASES,
                         ids=[f"{c[0].__name__}.{c[4]}" for c in CASES])
@settings(max_examples=8, deadline=None)
@given(data=st.data())
def test_an_out_of_range_number_is_refused_naming_the_key(cls, where, reader, extra, key, f,
                                                          data):
    value = data.draw(outside(f))
    name = f"{where}.{key}" if where else key
    if f.metadata["kind"] == "condition" and data.draw(st.booleans()):
        # an end condition as a [lo, hi] pair with one end outside: that end is named
        lo, hi, _, _ = _edge_range(f)
        i = data.draw(st.integers(0, 1))
        pair = [(lo + hi) / 2.0] * 2
        pair[i] = value
        value, name = pair, f"{name}[{i}]"
    with pytest.raises(ValueError) as err:
        reader(_nest(where, {**extra, key: value}))
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{name}: must be"), msg
    lo, hi, _, _ = _edge_range(f)
    for bound in (lo, hi):  # the allowed range is named
        if bound is not None:
            assert f"{bound:g}" in msg, msg


@pytest.mark.parametrize("cls, where, reader, extra, key, f", CASES,
                         ids=[f"{c[0].__name__}.{c[4]}" for c in CASES])
def test_a_number_inside_the_range_is_accepted(cls, where, reader, extra, key, f):
    """The other side of the property: the declared range is the accepted one (the default,
    and the closed ends, are read back)."""
    lo, hi, lo_open, hi_open = _edge_range(f)
    default = F._default(f)
    _, _, factor = F.edge_key(f)
    values = [] if default is None or f.metadata["required"] else \
        [default / factor if factor != 1.0 else default]
    if f.name in ("I_z", "R_N", "l_MC", "l_F", "sigma"):
        values = values[:1]  # bounded by other fields too (I_z by m and L, R_N < R, ...)
    else:
        values += [b for b, open_ in ((lo, lo_open), (hi, hi_open))
                   if b is not None and not open_ and math.isfinite(b)]
    for v in values:
        if f.metadata["kind"] == "int":
            v = int(v)
        try:
            reader(_nest(where, {**extra, key: v}))
        except ValueError as exc:  # a cross-field check may refuse it: never this field's range
            assert not str(exc).startswith(f"{where + '.' if where else ''}{key}: must be in "
                                           f"{F.range_text(f)}"), exc


# the list fields: every sample of a column is a number in the field's range
LIST_OBJECTS = [(PastSamples, "start.past", _with_thrust, {
    "t_s": [-0.1, -0.05, 0.0], "x_m": [-8.5, -4.25, 0.0], "depth_m": [0.0, 0.0, 0.0],
    "speed_mps": [85.0, 85.0, 85.0], "path_angle_deg": [0.0, 0.0, 0.0],
    "pitch_deg": [0.0, 0.0, 0.0], "omega_degps": [0.0, 0.0, 0.0]})]
LIST_CASES = [(cls, where, reader, good, key, f) for cls, where, reader, good in LIST_OBJECTS
              for key, f in F.file_keys(cls).items() if f.metadata["kind"] == "reals"]


@pytest.mark.parametrize("cls, where, reader, good, key, f", LIST_CASES,
                         ids=[f"{c[0].__name__}.{c[4]}" for c in LIST_CASES])
@settings(max_examples=8, deadline=None)
@given(data=st.data())
def test_a_list_with_one_number_out_of_range_is_refused_naming_it(cls, where, reader, good,
                                                                  key, f, data):
    """One sample outside the column's range: one line naming that sample (``key[i]``); the
    list with every sample inside the range is accepted."""
    bad = data.draw(outside(f))
    i = data.draw(st.integers(0, len(good[key]) - 1))
    column = list(good[key])
    column[i] = bad
    with pytest.raises(ValueError) as err:
        reader(_nest(where, {**good, key: column}))
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{where}.{key}[{i}]: must be in "), msg
    lo, hi, _, _ = _edge_range(f)
    assert f"{lo:g}" in msg and f"{hi:g}" in msg, msg
    assert reader(_nest(where, good)).start.past is not None


def test_every_settings_object_declares_its_fields_with_the_helper():
    for cls, *_ in OBJECTS + LIST_OBJECTS:
        for key, f in F.file_keys(cls).items():
            assert f.metadata.get("setting"), (cls.__name__, key)
            assert f.metadata["doc"], (cls.__name__, key)
    assert len(CASES) > 90  # the numeric fields of all of them


def test_angles_are_degrees_at_the_edge_and_bare_radian_names_refused():
    f = {x.name: x for x in __import__("dataclasses").fields(DiveBounds)}["delta_N_max"]
    assert F.edge_key(f) == ("delta_N_max_deg", "deg", math.pi / 180)
    cfg = config_from_dict({"bounds": {"delta_N_max_deg": 2.0}})
    assert cfg.bounds.delta_N_max == math.radians(2.0)
    with pytest.raises(ValueError, match=r"^bounds\.delta_N_max: an angle: give it in degrees "
                                         r"as bounds\.delta_N_max_deg"):
        config_from_dict({"bounds": {"delta_N_max": 0.02}})
    with pytest.raises(ValueError, match=r"^bounds\.omega_max_deg: wrong unit suffix: use "
                                         r"bounds\.omega_max_degps"):
        config_from_dict({"bounds": {"omega_max_deg": 10}})
    p = params_from_dict({"fin_wedge_half_angle_deg": 3.0})
    assert p.fin_wedge_half_angle == math.radians(3.0)


def test_types_are_never_coerced():
    for data, key in (({"depth": True}, "depth: must be a number"),
                      ({"jit": 1}, "jit: must be true or false"),
                      ({"mesh": "fine"}, "mesh: must be one of 'paper', 'segments', 'auto'"),
                      ({"nodes": 5}, "nodes: must be a list of integers in [2, 120]"),
                      ({"nodes": [5, 2.5]}, "nodes[1]: must be an integer in [2, 120]")):
        with pytest.raises(ValueError) as err:
            config_from_dict(data)
        assert str(err.value).startswith(key), err.value
    assert config_from_dict({"contact_width": 0.002}).contact_width == (0.002,)


def test_tables_aliases_and_required_keys():
    g = guidance_config_from_dict({"mismatch": {"mass": "+5%"}, "offset": {"pitch": 0.2},
                                   "disturbance": [{"start_s": 1.0, "duration_s": 0.1},
                                                   {"start_s": 2.0, "duration_s": 0.1,
                                                    "force_y_N": 50.0}]})
    assert g.mass == pytest.approx(0.05) and g.offset_pitch_deg == 0.2
    assert g.disturbances == (ForcePulse(1.0, 0.1), ForcePulse(2.0, 0.1, 50.0))
    with pytest.raises(ValueError, match=r"^disturbance\[1\]\.duration_s: must be given"):
        guidance_config_from_dict({"disturbance": [{"start_s": 1.0, "duration_s": 0.1},
                                                   {"start_s": 2.0}]})
    with pytest.raises(ValueError, match=r"^mismatch\.mass: must be in \[-0.5, 0.5\] "
                                         r"\(got 0.6\)"):
        guidance_config_from_dict({"mismatch": {"mass": "60%"}})


def test_spreads_of_a_campaign():
    spec = campaign_spec_from_dict({"monte_carlo": {"mismatch": {"sigma": 0.1, "mass": {
        "low": -0.02, "high": 0.04}}, "offset": {"depth": 0.3}}})
    assert spec.mismatch == (("sigma", -0.1, 0.1), ("mass", -0.02, 0.04))  # the file's order
    assert spec.offset == (("depth", -0.3, 0.3),)
    for table, msg in (({"mismatch": {"mass": 0.6}}, r"^monte_carlo\.mismatch\.mass: must be "
                                                     r"in \[0, 0\.5\]"),
                       ({"mismatch": {"mass": {"low": 0.1, "high": 0.0}}},
                        r"^monte_carlo\.mismatch\.mass\.high: must be in \[0\.1, 0\.5\]"),
                       ({"offset": {"depth": {"low": 0.1}}},
                        r"^monte_carlo\.offset\.depth\.high: must be given"),
                       ({"pulse": {"window_s": [2.0, 1.0]}},
                        r"^monte_carlo\.pulse\.window_s: must be \[start, end\]")):
        with pytest.raises(ValueError, match=msg):
            campaign_spec_from_dict({"monte_carlo": table})


@pytest.mark.parametrize("loader, text, key", [
    (load_config, "[bounds]\ntf_max = 500.0\n", "bounds.tf_max: must be in (0, 100] s"),
    (load_params, "g = 0.0\n", "g: must be in [9.7, 9.9] m/s^2"),
    (load_guidance_config, "period = 2.0\n", "period: must be in [0.005, 1] s"),
    (load_campaign, "[monte_carlo]\nruns = 0\n", "monte_carlo.runs: must be an integer in "
                                                  "[1, 100000]"),
])
def test_a_file_error_names_the_file_then_the_key(tmp_path, loader, text, key):
    path = tmp_path / "settings.toml"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        loader(path)
    assert str(err.value).startswith(f"{path}: {key}"), err.value


@pytest.mark.parametrize("argv, text, key", [
    (["dive", "--config"], "[bounds]\ndelta_N_max_deg = 12.0\n",
     "bounds.delta_N_max_deg: must be in (0, 10] deg (got 12.0)"),
    (["dive", "--vehicle"], "kappa = 5.0\n", "kappa: must be in [0.1, 2] (got 5.0)"),
    (["guide", "--config"], "actuator_lag_s = 1.0\n",
     "actuator_lag_s: must be in [0, 0.5] s (got 1.0)"),
    (["guide"], "[monte_carlo.pulse]\nprobability = 2.0\n",
     "monte_carlo.pulse.probability: must be in [0, 1] (got 2.0)"),
    (["sweep"], "[sweep]\nverify = 1\n[axes]\ndepth = [5.0]\n",
     "sweep.verify: must be true or false (got 1: int)"),
    (["plan"], "[[phase]]\n[phase.end]\ndepth = 2000.0\n",
     "phase[0].end.depth: must be in [-1000, 1000] m (got 2000.0)"),
    (["plan"], "[start.state]\nomega_degps = 200\n[[phase]]\nend = {depth = 5.0}\n",
     "start.state.omega_degps: must be in [-180, 180] deg/s (got 200)"),
    (["plan"], "[start.past]\nt_s = [-0.1, 0.5]\n[[phase]]\nend = {depth = 5.0}\n",
     "start.past.t_s[1]: must be in [-10, 0] s (got 0.5)"),
    (["plan"], "fine_segments = 30\n[[phase]]\nend = {depth = 5.0}\n",
     "fine_segments: must be an integer in [1, 24] (got 30)"),
    (["plan"], "[[phase]]\nend = {depth = 5.0, pitch = 0.1}\n",
     "phase[0].end.pitch: an angle: give it in degrees as phase[0].end.pitch_deg"),
    (["plan"], "[[phase]]\nend = {depth = 5.0}\nduration = 1.0\n",
     "phase[0].duration: unknown key (allowed: bounds, duration_min_s, end, path)"),
])
def test_the_cli_exits_2_with_one_line_naming_the_file_and_the_key(tmp_path, capsys, argv,
                                                                     text, key):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main([*argv, str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("supercav: error:"), err
    assert str(path) in err and key in err, err
    assert not out.exists()
