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

from supercav.manoeuvres.config import config_from_dict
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


def doc_table(md: str, heading: str) -> dict[str, str]:
    """{key: default} of the first markdown table after the heading that starts with
    ``heading`` (first column: the backticked key, second: its default)."""
    start = next(i for i, line in enumerate(md.splitlines())
                 if line.startswith("#") and line.lstrip("# ").startswith(heading))
    out: dict[str, str] = {}
    seen_table = False
    for line in md.splitlines()[start + 1:]:
        if line.startswith("|"):
            seen_table = True
            cells = [c.strip() for c in line.strip("|").split("|")]
            m = re.fullmatch(r"`([^`]+)`", cells[0])
            if m:
                out[m.group(1)] = cells[1]
        elif seen_table or line.startswith("#"):
            break
    assert out, f"no key table under {heading!r}"
    return out


# ------------------------------------------------------------------- docs/config.md, dive part
def test_dive_keys_documented_are_the_accepted_keys():
    top = allowed(config_from_dict, {PROBE: 1})
    tables = {"bounds", "acceptance", "ipopt"}
    assert set(doc_table(CONFIG_MD, "Dive configuration")) == top - tables
    assert set(doc_table(CONFIG_MD, "`[bounds]` table")) == allowed(
        config_from_dict, {"bounds": {PROBE: 1}})
    assert set(doc_table(CONFIG_MD, "`[acceptance]` table")) == allowed(
        config_from_dict, {"acceptance": {PROBE: 1}})
    for t in tables:
        assert f"`[{t}]` table" in CONFIG_MD


def test_vehicle_file_keys_documented_are_the_accepted_keys(tmp_path):
    """Every parameter the vehicle file's parser names is documented once, under the name the
    file takes (an angle as NAME_deg: the bare radian name is refused), and a file with each
    documented key at its default loads to the default parameters."""
    import math

    from supercav.vehicle import VehicleParams
    from supercav.vehicle.presets import resolve_vehicle

    documented = set(doc_table(CONFIG_MD, "Vehicle file"))
    bad = tmp_path / "v.toml"
    bad.write_text(f"{PROBE} = 1.0\n")
    with pytest.raises(ValueError) as err:
        resolve_vehicle(str(bad))
    names = set(re.findall(r"'(\w+)'", str(err.value).split("allowed:", 1)[1]))
    assert names == {f.name for f in dataclasses.fields(VehicleParams)}
    default = VehicleParams()
    lines = []
    for n in sorted(names):
        both = {n, n + "_deg"} & documented
        assert len(both) == 1, (n, both)
        key = both.pop()
        value = getattr(default, n)
        if key.endswith("_deg"):
            value = math.degrees(value)
        lines.append(f"{key} = {value!r}" if not isinstance(value, str) else f'{key} = "{value}"')
    good = tmp_path / "good.toml"
    good.write_text("\n".join(lines) + "\n")
    assert resolve_vehicle(str(good)) == default
    assert documented <= {n for n in names} | {n + "_deg" for n in names}


# ------------------------------------------------------------ docs/config.md, guidance part
def _guidance_default(value) -> str:
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(str(v) for v in value) + "]"
    return f"{value:g}" if isinstance(value, float) else str(value)


def test_guidance_keys_documented_are_the_accepted_keys_with_their_defaults():
    top = allowed(guidance_config_from_dict, {PROBE: 1})
    tables = {"mismatch", "offset", "disturbance"}
    doc = doc_table(CONFIG_MD, "Guidance configuration")
    assert set(doc) == top - tables
    defaults = GuidanceConfig()
    for key, text in doc.items():
        assert text == _guidance_default(getattr(defaults, key)), key
    assert set(doc_table(CONFIG_MD, "`[mismatch]` table")) == allowed(
        guidance_config_from_dict, {"mismatch": {PROBE: 1}})
    assert set(doc_table(CONFIG_MD, "`[offset]` table")) == allowed(
        guidance_config_from_dict, {"offset": {PROBE: 1}})
    assert set(doc_table(CONFIG_MD, "`[[disturbance]]` tables")) == allowed(
        guidance_config_from_dict, {"disturbance": {PROBE: 1}})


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
