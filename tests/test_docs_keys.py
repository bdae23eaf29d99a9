"""The documented keys are the accepted keys.

Each parser is asked which keys it accepts the way a user finds out: it is given an unknown key
and its one-line error names the allowed ones. Those sets are compared with the keys the docs
list: the tables of docs/config.md (dive configuration, [bounds], [acceptance], vehicle file,
guidance configuration, [mismatch], [offset], [[disturbance]]; the guidance defaults too) and
the spec-format block of docs/manoeuvres.md (which must itself be a valid spec). The example
TOML files the README and the docs name must load.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path

import pytest

from supercav.manoeuvres.config import DiveConfig, config_from_dict
from supercav.manoeuvres.guidance import (
    GuidanceConfig,
    guidance_config_from_dict,
    load_guidance_config,
)
from supercav.manoeuvres.spec import load_spec, spec_from_dict

ROOT = Path(__file__).resolve().parents[1]
CONFIG_MD = (ROOT / "docs" / "config.md").read_text(encoding="utf-8")
MANOEUVRES_MD = (ROOT / "docs" / "manoeuvres.md").read_text(encoding="utf-8")
PROBE = "no_such_key_zz"
ONE_PHASE = [{"end": {"depth": 1.0}}]


def allowed(parse, data) -> set[str]:
    """The keys a parser accepts at the level of ``PROBE`` in ``data``, from its error line."""
    with pytest.raises(ValueError) as err:
        parse(data)
    msg = str(err.value)
    assert PROBE in msg, msg
    m = re.search(r"\(allowed: ([^)]*)\)", msg)
    assert m, f"the error does not list the allowed keys: {msg}"
    return {k.strip() for k in m.group(1).split(",")}


def doc_rows(md: str, heading: str) -> dict[str, dict[str, str]]:
    """{key: {column: cell}} of the first markdown table after the heading that starts with
    ``heading`` (the key: the backticked first column)."""
    lines = md.splitlines()
    start = next(i for i, line in enumerate(lines)
                 if line.startswith("#") and line.lstrip("# ").startswith(heading))
    out: dict[str, dict[str, str]] = {}
    header: list[str] = []
    for line in lines[start + 1:]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if not header:
                header = cells
                continue
            m = re.fullmatch(r"`([^`]+)`", cells[0])
            if m:
                out[m.group(1)] = dict(zip(header, cells, strict=False))
        elif header or line.startswith("#"):
            break
    assert out, f"no key table under {heading!r}"
    return out


def doc_table(md: str, heading: str) -> dict[str, str]:
    """{key: default} of the table under ``heading``."""
    return {k: row["default"] for k, row in doc_rows(md, heading).items()}


def _toml_value(text: str) -> str:
    """A documented default as TOML ('x' -> "x"; lists, numbers, booleans as they are)."""
    if text.startswith("'"):
        return '"' + text.strip("'") + '"'
    return text


def _file_of_defaults(md: str, heading: str, skip=()) -> str:
    """A TOML table setting every documented key to its documented default (unset, required
    and table rows left out)."""
    lines = []
    for key, row in doc_rows(md, heading).items():
        d = row["default"]
        if key in skip or d in ("unset", "required", "(table)", "none", "{}", "[]"):
            continue
        lines.append(f"{key} = {_toml_value(d)}")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ docs/config.md is generated
def test_docs_config_md_is_the_generated_reference():
    from supercav.settings_reference import committed_reference, reference_markdown

    # regenerate with: python -m supercav.settings_reference docs/config.md
    assert committed_reference(ROOT / "docs" / "config.md") == reference_markdown()


# --------------------------------------- every documented key accepted, every accepted documented
def _campaign(table):
    from supercav.guidance.campaign import campaign_spec_from_dict

    return campaign_spec_from_dict(table)


def _sweep(table):
    from supercav.sweep import spec_from_dict as sweep_from_dict

    return sweep_from_dict(table)


def _vehicle(table):
    from supercav.vehicle import params_from_dict

    return params_from_dict(table)


# (heading in docs/config.md, reader, probe, keys the reader accepts that are other tables)
KEY_TABLES = [
    ("Dive configuration", config_from_dict, {PROBE: 1}, {"bounds", "acceptance", "ipopt"}),
    ("`[bounds]` table", config_from_dict, {"bounds": {PROBE: 1}}, set()),
    ("`[acceptance]` table", config_from_dict, {"acceptance": {PROBE: 1}}, set()),
    ("Vehicle file", _vehicle, {PROBE: 1}, set()),
    ("Guidance configuration", guidance_config_from_dict, {PROBE: 1},
     {"mismatch", "offset", "disturbance"}),
    ("`[mismatch]` table", guidance_config_from_dict, {"mismatch": {PROBE: 1}}, set()),
    ("`[offset]` table", guidance_config_from_dict, {"offset": {PROBE: 1}}, set()),
    ("`[[disturbance]]` tables", guidance_config_from_dict, {"disturbance": {PROBE: 1}}, set()),
    ("Campaign file", _campaign, {"dive": {PROBE: 1}}, set()),
    ("`[monte_carlo]` table", _campaign, {"monte_carlo": {PROBE: 1}},
     {"mismatch", "offset", "noise", "pulse"}),
    ("`[monte_carlo.mismatch]` table", _campaign, {"monte_carlo": {"mismatch": {PROBE: 1}}},
     set()),
    ("`[monte_carlo.offset]` table", _campaign, {"monte_carlo": {"offset": {PROBE: 1}}}, set()),
    ("`[monte_carlo.noise]` table", _campaign, {"monte_carlo": {"noise": {PROBE: 1}}}, set()),
    ("`[monte_carlo.pulse]` table", _campaign, {"monte_carlo": {"pulse": {PROBE: 1}}}, set()),
    ("Manoeuvre spec", spec_from_dict, {PROBE: 1, "phase": ONE_PHASE},
     {"start", "solver", "controls"}),
    ("`[start]` table", spec_from_dict, {"start": {PROBE: 1}, "phase": ONE_PHASE}, {"state"}),
    ("`[start.state]` table", spec_from_dict, {"start": {"state": {PROBE: 1}},
                                               "phase": ONE_PHASE}, set()),
    ("`[start.past]` table", spec_from_dict, {"start": {"past": {PROBE: 1}}, "phase": ONE_PHASE},
     set()),
    ("`[[phase]]` tables", spec_from_dict, {"phase": [{PROBE: 1}]}, {"end", "bounds", "path"}),
    ("`[phase.end]` table", spec_from_dict, {"phase": [{"end": {PROBE: 1}}]}, set()),
    ("`[phase.path]` table", spec_from_dict, {"phase": [{"end": {"depth": 1.0},
                                                         "path": {PROBE: 1}}]}, set()),
    ("`[controls.thrust]` table", spec_from_dict, {"controls": {"thrust": {PROBE: 1}},
                                                   "phase": ONE_PHASE}, set()),
    ("Sweep file (", _sweep, {"sweep": {PROBE: 1}}, set()),
    ("Sweep file: the other tables", _sweep, {PROBE: 1}, {"sweep"}),
]


@pytest.mark.parametrize("heading, reader, probe, tables", KEY_TABLES,
                         ids=[t[0] for t in KEY_TABLES])
def test_documented_keys_are_the_accepted_keys(heading, reader, probe, tables):
    assert set(doc_table(CONFIG_MD, heading)) == allowed(reader, probe) - tables
    for t in tables:  # each other table is documented under its own heading
        assert any(f"[{p}{t}]" in CONFIG_MD
                   for p in ("", "[", "monte_carlo.", "start.", "phase.", "controls.")), t


def test_the_spec_solver_keys_named_in_config_md_are_the_accepted_ones():
    refused = {"depth", "y0", "speed", "formulation", "final_speed", "mesh", "guess"}
    accepted = allowed(spec_from_dict, {"solver": {PROBE: 1}, "phase": ONE_PHASE})
    text = CONFIG_MD.partition("The `[solver]` table takes")[2].partition(": the start")[0]
    named, _, not_named = text.partition("; not ")
    assert set(re.findall(r"`(\w+)`", named)) == accepted - refused - {"bounds", "acceptance",
                                                                         "ipopt"}
    assert set(re.findall(r"`(\w+)`", not_named)) == refused


def test_the_controls_table_has_the_one_documented_key():
    assert allowed(spec_from_dict, {"controls": {PROBE: 1}, "phase": ONE_PHASE}) == {"thrust"}
    assert "`thrust` is the one key of `[controls]`" in CONFIG_MD


def test_a_file_of_the_documented_spec_defaults_reads_as_the_defaults():
    """Every documented default of the spec's tables written out (the end depth the last phase
    needs added) reads to the spec of a file that leaves them all out."""
    from supercav.manoeuvres.spec import ManoeuvreSpec, StartState

    text = _file_of_defaults(CONFIG_MD, "Manoeuvre spec")
    text += "[start]\n" + _file_of_defaults(CONFIG_MD, "`[start]` table")
    text += "[start.state]\n" + _file_of_defaults(CONFIG_MD, "`[start.state]` table")
    text += "[[phase]]\n" + _file_of_defaults(CONFIG_MD, "`[[phase]]` tables")
    text += "[phase.end]\ndepth = 5.0\n" + _file_of_defaults(CONFIG_MD, "`[phase.end]` table")
    text += "[phase.path]\n" + _file_of_defaults(CONFIG_MD, "`[phase.path]` table")
    for line in ("objective = ", "fine_segments = ", "past = ", "pitch_deg = ",
                 "duration_min_s = ", "contact_limit = "):
        assert line in text, line  # each table wrote its defaults
    got = spec_from_dict(tomllib.loads(text))
    bare = spec_from_dict({"start": {"state": {}}, "phase": [{"end": {"depth": 5.0}}]})
    assert got == bare
    assert got.start == StartState() and got.base == DiveConfig(formulation="rate")
    for f in dataclasses.fields(ManoeuvreSpec):  # the documented top-level defaults
        if f.default is not dataclasses.MISSING and f.name not in ("start", "thrust"):
            assert getattr(got, f.name) == f.default, f.name


def test_a_file_of_the_documented_dive_defaults_reads_as_the_defaults():
    text = _file_of_defaults(CONFIG_MD, "Dive configuration")
    text += "[bounds]\n" + _file_of_defaults(CONFIG_MD, "`[bounds]` table")
    text += "[acceptance]\n" + _file_of_defaults(CONFIG_MD, "`[acceptance]` table")
    cfg = config_from_dict(tomllib.loads(text))
    d = DiveConfig()
    for name in ("depth", "y0", "speed", "nodes", "samples", "formulation", "cavity",
                 "contact_width", "guess", "mesh", "tolerance", "jit", "acceptance"):
        assert getattr(cfg, name) == getattr(d, name), name
    for f in dataclasses.fields(d.bounds):  # degrees at the edge: 6 significant digits
        assert getattr(cfg.bounds, f.name) == pytest.approx(getattr(d.bounds, f.name),
                                                            rel=1e-6), f.name


def test_a_file_of_the_documented_guidance_defaults_reads_as_the_defaults():
    g = guidance_config_from_dict(tomllib.loads(_file_of_defaults(CONFIG_MD,
                                                                  "Guidance configuration")))
    assert g == GuidanceConfig()
    # and the defaults that the file left out are the documented "unset" (None) ones
    for key, row in doc_rows(CONFIG_MD, "Guidance configuration").items():
        if row["default"] == "unset":
            assert getattr(GuidanceConfig(), key) is None, key


def test_a_file_of_the_documented_campaign_defaults_reads_as_the_defaults():
    from supercav.guidance.campaign import CampaignSpec

    text = "[dive]\n" + _file_of_defaults(CONFIG_MD, "Campaign file")
    text += "[monte_carlo]\n" + _file_of_defaults(CONFIG_MD, "`[monte_carlo]` table")
    text += "[monte_carlo.pulse]\n" + _file_of_defaults(CONFIG_MD, "`[monte_carlo.pulse]` table")
    spec = _campaign(tomllib.loads(text))
    assert (spec.depth, spec.speed, spec.runs, spec.seed) == (20.0, None, 20, 1)
    assert spec.guidance == CampaignSpec().guidance
    assert dict(spec.pulse) == {"probability": 0.0, "force_y_N": 0.0, "duration_s": 0.2,
                                "window_s": (0.5, 2.5)}


def test_every_documented_key_has_a_unit_an_allowed_range_and_a_meaning():
    for heading, *_ in KEY_TABLES:
        for key, row in doc_rows(CONFIG_MD, heading).items():
            assert row["unit"] and row["meaning"], (heading, key)
            assert row["allowed"], (heading, key)


def test_vehicle_file_keys_documented_are_the_accepted_keys(tmp_path):
    """Every parameter is documented once, under the name the file takes (an angle as
    NAME_deg: the bare radian name is refused), and a file with each documented key at its
    default loads to the default parameters."""
    import math

    from supercav.vehicle import VehicleParams
    from supercav.vehicle.presets import resolve_vehicle

    documented = set(doc_table(CONFIG_MD, "Vehicle file"))
    names = {f.name for f in dataclasses.fields(VehicleParams)}
    default = VehicleParams()
    lines = []
    for n in sorted(names):
        both = {n, n + "_deg"} & documented
        assert len(both) == 1, (n, both)
        key = both.pop()
        value = getattr(default, n)
        if key.endswith("_deg"):
            value = math.degrees(value)
            with pytest.raises(ValueError, match=f"{n}: an angle"):
                _vehicle({n: 0.0})
        lines.append(f"{key} = {value!r}" if not isinstance(value, str) else f'{key} = "{value}"')
    good = tmp_path / "good.toml"
    good.write_text("\n".join(lines) + "\n")
    assert resolve_vehicle(str(good)) == default
    assert documented <= names | {n + "_deg" for n in names}


def test_guidance_offset_table_keys_work_as_documented():
    g = guidance_config_from_dict({"offset": {"depth": 0.3, "pitch": 0.5, "speed": 1.0}})
    h = guidance_config_from_dict({"offset_depth_m": 0.3, "offset_pitch_deg": 0.5,
                                   "offset_speed_mps": 1.0})
    assert (g.offset_depth_m, g.offset_pitch_deg, g.offset_speed_mps) == (0.3, 0.5, 1.0)
    assert g == h


# --------------------------------------------------------- docs/manoeuvres.md, spec format
def _spec_block() -> str:
    i = MANOEUVRES_MD.index("## Spec format")
    return re.search(r"```toml\n(.*?)```", MANOEUVRES_MD[i:], re.S).group(1)


def _sections(block: str) -> dict[str, str]:
    """The block's text per TOML table header ('' for the top), comments included."""
    out: dict[str, list[str]] = {"": []}
    cur = ""
    for line in block.splitlines():
        m = re.match(r"\s*\[\[?([\w.]+)\]\]?", line)
        if m:
            cur = m.group(1)
            out.setdefault(cur, [])
        out[cur].append(line)
    return {k: "\n".join(v) for k, v in out.items()}


def test_the_documented_spec_format_is_a_valid_spec():
    spec = spec_from_dict(tomllib.loads(_spec_block()))
    assert spec.name == "climb" and spec.thrust is not None


@pytest.mark.parametrize("section, probe, extra", [
    ("", {PROBE: 1, "phase": ONE_PHASE}, {"start", "solver", "phase", "controls"}),
    ("start", {"start": {PROBE: 1}, "phase": ONE_PHASE}, set()),
    ("start", {"start": {"state": {PROBE: 1}}, "phase": ONE_PHASE}, set()),
    ("start", {"start": {"past": {PROBE: 1}}, "phase": ONE_PHASE}, set()),
    ("controls", {"controls": {PROBE: 1}, "phase": ONE_PHASE}, set()),
    ("controls", {"controls": {"thrust": {PROBE: 1}}, "phase": ONE_PHASE}, set()),
    ("phase", {"phase": [{PROBE: 1}]}, {"end", "bounds", "path"}),
    ("phase.end", {"phase": [{"end": {PROBE: 1}}]}, set()),
    ("phase.path", {"phase": [{"end": {"depth": 1.0}, "path": {PROBE: 1}}]}, set()),
])
def test_every_accepted_spec_key_is_in_the_spec_format_block(section, probe, extra):
    words = set(re.findall(r"[A-Za-z_]\w*", _sections(_spec_block())[section]))
    keys = allowed(spec_from_dict, probe) - extra
    assert keys <= words, f"[{section}] accepts undocumented keys: {sorted(keys - words)}"


def test_every_solver_key_the_spec_accepts_is_named_in_its_solver_comment():
    refused = {"depth", "y0", "speed", "formulation", "final_speed", "mesh", "guess"}
    accepted = allowed(spec_from_dict, {"solver": {PROBE: 1}, "phase": ONE_PHASE}) - refused
    words = set(re.findall(r"[A-Za-z_]\w*", _sections(_spec_block())["solver"]))
    assert accepted <= words, sorted(accepted - words)
    for key in refused:  # and the refused ones are refused, naming the field
        with pytest.raises(ValueError, match=f"solver.{key}"):
            spec_from_dict({"solver": {key: 1}, "phase": ONE_PHASE})


def test_the_commented_spec_keys_are_accepted_keys():
    block = _spec_block()
    commented = set(re.findall(r"#\s*([A-Za-z_]\w*)\s*=", block))
    accepted = set()
    for probe in ({PROBE: 1, "phase": ONE_PHASE},
                  {"start": {PROBE: 1}, "phase": ONE_PHASE},
                  {"start": {"state": {PROBE: 1}}, "phase": ONE_PHASE},
                  {"phase": [{"end": {"depth": 1.0}, "path": {PROBE: 1}}]}):
        accepted |= allowed(spec_from_dict, probe)
    assert commented <= accepted, sorted(commented - accepted)


# ----------------------------------------------------------------------- shipped examples
def test_the_readme_guidance_example_is_shipped_and_loads():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    names = re.findall(r"--config (\S+\.toml)", readme)
    assert "examples/guidance/disturbed.toml" in names
    for name in names:
        g = load_guidance_config(ROOT / name)
        assert g.disturbances and g.noise_depth_m > 0 and g.actuator_delay_s > 0 and g.mass > 0


def test_every_example_spec_loads():
    for path in sorted((ROOT / "examples" / "manoeuvres").glob("*.toml")):
        assert load_spec(path).phases
