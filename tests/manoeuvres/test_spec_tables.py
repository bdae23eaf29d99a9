"""The spec's tables on the one settings mechanism (issue 19 point 5): every valid spec file
reads to the ManoeuvreSpec it read to before the move.

``tests/data/specs_d0f7e88.json`` holds the specs as the spec reader of commit d0f7e88 (its
own table code, before the tables moved onto supercav.fields) read them: every built-in spec
(examples/manoeuvres/*.toml), the documented spec block of docs/manoeuvres.md and the cases
below, which reach every key of every table (start state and past, end ranges and trims,
phase bounds over solver bounds, thrust control, the mesh keys, integers for reals). Recorded
by running this file with the old sources first on the path::

    git archive d0f7e88 src | tar -x -C /tmp/old
    PYTHONPATH=/tmp/old/src python tests/manoeuvres/test_spec_tables.py --record

The comparison is field by field over the recorded fields (a field added later to a nested
settings object does not break it), floats exactly, types too; a solver default changed later
by other work is taken as today's where the recorded spec had the recorded default
(:func:`_rebase`).
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import re
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RECORD = ROOT / "tests" / "data" / "specs_d0f7e88.json"
EXAMPLES = ROOT / "examples" / "manoeuvres"

_PAST = {"t_s": [-0.1, -0.05, 0.0], "x_m": [91.5, 95.75, 100.0], "depth_m": [3.0, 3.0, 3.0],
         "speed_mps": [85.0, 85.0, 85.0], "path_angle_deg": [0.0, 0.0, 0.0],
         "pitch_deg": [0.0, 0.0, 0.0], "omega_degps": [0.0, 0.0, 0.0]}
_PAST_TURNING = {"t_s": [-0.2, -0.1, -0.04, 0], "x_m": [-17, -8.5, -3.4, 0],
                 "depth_m": [-0.3, -0.1, -0.02, 0], "speed_mps": [84, 84.5, 84.8, 85],
                 "path_angle_deg": [1.0, 0.6, 0.2, 0], "pitch_deg": [1.2, 0.8, 0.3, 0.1],
                 "omega_degps": [-4, -3, -2.5, -1]}

#: (id, spec table): valid specs that reach every key of every table of the spec file
CASES = [
    ("minimal", {"phase": [{"end": {"depth": 1.0}}]}),
    ("integers", {"start": {"depth": 12, "speed": 90}, "time_weight": 2, "effort_weight": 1,
                  "objective": "mix", "regularization": 0, "phase": [
                      {"end": {"depth": 5, "x": 150, "speed": [80, 100], "pitch_deg": 0,
                               "omega_degps": [-1, 1]}, "duration_min_s": 1}]}),
    ("ranges_and_trims", {
        "name": "ranges", "start": {"depth": 20.0, "speed": 80.0}, "objective": "mix",
        "time_weight": 1.0, "effort_weight": 0.5, "solver": {
            "nodes": [5, 12], "samples": 10, "bounds": {"delta_N_max_deg": 2.0,
                                                        "rate_F_max_degps": 12.0}},
        "phase": [{"end": {"depth": -5.0, "pitch_deg": [-1.0, 2.0], "path_angle_deg": 0.5,
                           "delta_N_deg": "trim", "delta_F_deg": [-0.5, 1.5]},
                   "bounds": {"alpha_max_deg": 1.5}},
                  {"end": {"depth": 2.0, "speed": 82.0, "delta_N_deg": "end_trim",
                           "delta_F_deg": "end_trim"},
                   "bounds": {"omega_max_degps": 25.0, "tf_max": 30.0},
                   "duration_min_s": 0.5}]}),
    ("start_state", {
        "start": {"depth": 15.0, "speed": 85.0, "state": {
            "path_angle_deg": -2.0, "pitch_deg": -1.5, "omega_degps": 3.0, "delta_N_deg": -0.9,
            "delta_F_deg": 0.8, "thrust_N": 3520.0}},
        "phase": [{"end": {"depth": 5.0, "path_angle_deg": 0.0, "pitch_deg": 0.0}}]}),
    ("start_state_partial", {
        "start": {"state": {"pitch_deg": 0.5}, "past": "steady"},
        "phase": [{"end": {"depth": 5.0}}]}),
    ("start_past", {
        "start": {"depth": 10.0, "past": _PAST, "state": {"delta_N_deg": -0.5}},
        "phase": [{"end": {"depth": 5.0}}]}),
    ("start_past_turning", {
        "start": {"depth": 10.0, "speed": 85, "past": _PAST_TURNING,
                  "state": {"delta_F_deg": 0.7, "thrust_N": 3000}},
        "phase": [{"end": {"depth": 5.0}}]}),
    ("thrust_max_final_speed", {
        "objective": "max_final_speed", "regularization": 1e-4, "mesh": "auto",
        "tolerance": 1e-3, "mesh_iterations": 7, "fine_segments": 12, "vehicle": "paper",
        "controls": {"thrust": {"max_N": 7040.0, "rate_max_N_s": 1000}},
        "phase": [{"end": {"depth": 10.0, "speed": [60.0, 110.0], "thrust_N": [100, 7000],
                           "delta_N_deg": "trim"},
                   "bounds": {"tf_min": 1.8, "tf_max": 2.3}}]}),
    ("thrust_end_trim", {
        "mesh": "paper", "start": {"speed": 85.0},
        "controls": {"thrust": {"min_N": 500.0, "max_N": 7040.0, "rate_max_N_s": 7040.0}},
        "phase": [{"end": {"depth": 0.0, "speed": 90.0, "thrust_N": "end_trim"}}]}),
    ("path_limits", {
        "phase": [{"path": {"h0_max": 0.0, "contact_limit": "pointwise"}},
                  {"duration_min_s": 0.25, "path": {"h0_min": 0.001, "planing_wall": "upper",
                                                    "floor": [[0, 5], [150.0, -2.0]],
                                                    "ceiling": [[0.0, -30], [400, -30]]}},
                  {"end": {"depth": 10.0}, "path": {"h0_max": 0.002}}]}),
    ("min_effort_fixed_time", {
        "objective": "min_effort", "time_weight": 5.0,
        "phase": [{"end": {"depth": 10.0}, "bounds": {"tf_min": 3.0, "tf_max": 3.0}}]}),
]


def _spec_block() -> str:
    md = (ROOT / "docs" / "manoeuvres.md").read_text(encoding="utf-8")
    i = md.index("## Spec format")
    return re.search(r"```toml\n(.*?)```", md[i:], re.S).group(1)


def _inputs():
    """(id, reader) of every recorded spec."""
    from supercav.manoeuvres.spec import load_spec, spec_from_dict

    out = [(f"example:{p.stem}", lambda p=p: load_spec(p))
           for p in sorted(EXAMPLES.glob("*.toml"))]
    out.append(("docs:spec_format", lambda: spec_from_dict(tomllib.loads(_spec_block()))))
    out += [(f"case:{name}", lambda d=d: spec_from_dict(json.loads(json.dumps(d))))
            for name, d in CASES]
    return out


def _plain(x):
    """A JSON-able tree of a spec (floats kept exactly: JSON round-trips repr)."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, (tuple, list)):
        return [_plain(v) for v in x]
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, float) and not math.isfinite(x):
        return repr(x)
    if isinstance(x, enum.IntEnum):  # a state index (State.Y): JSON records its number
        return int(x)
    return x


def _same(recorded, now, where: str) -> list[str]:
    """The differences of ``now`` from ``recorded`` over the recorded keys (types too: a float
    must stay a float)."""
    if isinstance(recorded, dict):
        if not isinstance(now, dict):
            return [f"{where}: {now!r} is not a table"]
        out = []
        for k, v in recorded.items():
            if k not in now:
                out.append(f"{where}.{k}: missing")
            else:
                out += _same(v, now[k], f"{where}.{k}")
        return out
    if isinstance(recorded, list):
        if not isinstance(now, list) or len(now) != len(recorded):
            return [f"{where}: {now!r} != {recorded!r}"]
        return [d for i, (a, b) in enumerate(zip(recorded, now, strict=True))
                for d in _same(a, b, f"{where}[{i}]")]
    if type(recorded) is not type(now) or recorded != now:
        return [f"{where}: {now!r} ({type(now).__name__}) != recorded {recorded!r} "
                f"({type(recorded).__name__})"]
    return []


def _defaults() -> dict:
    from supercav.manoeuvres.config import DiveConfig

    return _plain(DiveConfig(formulation="rate"))


def _rebase(recorded, old, new):
    """``recorded`` with every leaf that equals the recorded default ``old`` at its place
    replaced by today's default ``new`` there: a default changed since d0f7e88 by other work
    (a solver or vehicle default) changes what a spec that leaves the key out reads to, and
    is not the spec reader's doing."""
    if isinstance(recorded, dict) and isinstance(old, dict) and isinstance(new, dict):
        return {k: _rebase(v, old.get(k), new.get(k)) if k in new else v
                for k, v in recorded.items()}
    return new if recorded == old and type(recorded) is type(old) else recorded


def _expected(spec: dict, old: dict, new: dict) -> dict:
    """The recorded spec over today's defaults: its solver settings (``base``) over the
    DiveConfig defaults, each phase's bounds over the DiveBounds defaults."""
    out = dict(spec, base=_rebase(spec["base"], old, new))
    out["phases"] = [dict(p, bounds=_rebase(p["bounds"], old["bounds"], new["bounds"]))
                     for p in spec["phases"]]
    return out


def _record() -> None:
    data = {"defaults": _defaults(),
            "specs": {name: _plain(read()) for name, read in _inputs()}}
    RECORD.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"recorded {len(data['specs'])} specs to {RECORD}")


INPUTS = _inputs()


@pytest.mark.parametrize("name, read", INPUTS, ids=[n for n, _ in INPUTS])
def test_every_valid_spec_reads_as_it_did_before_the_move(name, read):
    recorded = json.loads(RECORD.read_text(encoding="utf-8"))
    assert name in recorded["specs"], f"{name} not recorded (see the module docstring)"
    want = _expected(recorded["specs"][name], recorded["defaults"], _defaults())
    diff = _same(want, _plain(read()), name)
    assert not diff, "\n".join(diff[:20])


def test_the_record_covers_every_input():
    recorded = json.loads(RECORD.read_text(encoding="utf-8"))["specs"]
    assert set(recorded) == {n for n, _ in INPUTS}
    assert len([n for n in recorded if n.startswith("example:")]) >= 6


def test_rebase_moves_only_the_defaults():
    old = {"nodes": [5, 20], "bounds": {"tf_max": 20.0, "speed_min": 60.0}, "jit": False}
    new = {"nodes": [5, 30], "bounds": {"tf_max": 20.0, "speed_min": 55.0}, "jit": False}
    spec = {"nodes": [5, 20], "bounds": {"tf_max": 30.0, "speed_min": 60.0}, "jit": True,
            "extra": 1}
    assert _rebase(spec, old, new) == {"nodes": [5, 30], "bounds": {
        "tf_max": 30.0, "speed_min": 55.0}, "jit": True, "extra": 1}


# ------------------------------------------------------------- the end conditions' one reader
ONE = {"phase": [{"end": {"depth": 1.0}}]}


def _end(**end):
    from supercav.manoeuvres.spec import spec_from_dict

    return spec_from_dict({"phase": [{"end": {"depth": 1.0, "speed": 85.0} | end}]})


@pytest.mark.parametrize("end, message", [
    ({"pitch_deg": [-1.0, 50.0]}, "phase[0].end.pitch_deg[1]: must be in [-45, 45] deg (got 50.0)"),
    ({"x": [-5.0, 10.0]}, "phase[0].end.x[0]: must be in [0, 10000] m (got -5.0)"),
    ({"omega_degps": [2.0, 1.0]}, "phase[0].end.omega_degps: must be [lo, hi] with lo <= hi "
                                  "(got [2.0, 1.0])"),
    ({"speed": [80.0]}, "phase[0].end.speed: must be a number or a [lo, hi] pair (got [80.0])"),
    ({"pitch_deg": "trim"}, "phase[0].end.pitch_deg: must be a number or a [lo, hi] pair "
                            "(got 'trim')"),
    ({"delta_F_deg": "level"}, "phase[0].end.delta_F_deg: must be a number, a [lo, hi] pair "
                               "or one of 'trim', 'end_trim' (got 'level')"),
    ({"delta_N_deg": True}, "phase[0].end.delta_N_deg: must be a number in [-10, 10] deg "
                            "(got True: bool)"),
    ({"omega": 0.0}, "phase[0].end.omega: an angular rate: give it in degrees per second as "
                     "phase[0].end.omega_degps"),
    ({"pitch_degps": 0.0}, "phase[0].end.pitch_degps: wrong unit suffix: use "
                           "phase[0].end.pitch_deg"),
])
def test_an_end_condition_is_refused_in_one_line_naming_it(end, message):
    with pytest.raises(ValueError) as err:
        _end(**end)
    assert str(err.value).startswith(message), err.value


def test_an_end_condition_reads_to_si():
    from supercav.manoeuvres.spec import END_KEYS, EndCondition

    s = _end(pitch_deg=[-1, 2], omega_degps=3, delta_N_deg="trim", delta_F_deg="end_trim",
             x=[100, 200])
    deg = math.pi / 180.0
    got = dict(s.phases[0].end)
    assert got[END_KEYS["pitch_deg"][0]] == EndCondition(-deg, 2 * deg)
    assert got[END_KEYS["omega_degps"][0]] == EndCondition(3 * deg, 3 * deg)
    assert got[END_KEYS["delta_N_deg"][0]] == EndCondition(0.0, 0.0, trim=True)
    assert got[END_KEYS["delta_F_deg"][0]] == EndCondition(0.0, 0.0, end_trim=True)
    assert got[END_KEYS["x"][0]] == EndCondition(100.0, 200.0)
    assert [i for i, _ in s.phases[0].end] == sorted(got)  # by state index
    # END_KEYS (key -> state index, factor, unit, range in SI) comes from the same metadata
    assert END_KEYS["omega_degps"][1:] == (deg, "deg/s", (-180 * deg, 180 * deg))
    assert END_KEYS["thrust_N"][1:3] == (1.0, "N")


@pytest.mark.parametrize("start, message", [
    ({"past": _PAST, "state": {"pitch_deg": 0.0}},
     "start.state.pitch_deg: given by the last sample of start.past"),
    ({"past": _PAST, "speed": 80.0}, "start.speed: must equal the last sample of "
                                     "start.past.speed_mps (85 m/s) (got 80)"),
    ({"past": _PAST | {"t_s": [-0.1, -0.05, -0.01]}},
     "start.past.t_s[2]: the last sample must be 0"),
    ({"past": _PAST | {"t_s": [-0.1, -0.1, 0.0]}}, "start.past.t_s[1]: must be > "
                                                  "start.past.t_s[0]"),
    ({"past": _PAST | {"pitch_deg": [0.0, 0.0]}}, "start.past.pitch_deg: must have 3 values"),
    ({"past": {k: v[-1:] for k, v in _PAST.items()}},
     "start.past.t_s: must be a list of at least two numbers"),
    ({"past": {k: v for k, v in _PAST.items() if k != "omega_degps"}},
     "start.past.omega_degps: must be given"),
    ({"past": _PAST | {"omega_degps": 0.0}}, "start.past.omega_degps: must be a list of "
                                             "numbers in [-180, 180] deg/s"),
    ({"past": "level"}, 'start.past: must be "steady" or a table of samples (t_s, x_m'),
    ({"state": {"speed": 80.0}}, "start.state.speed: unknown key (allowed: delta_F_deg, "
                                 "delta_N_deg, omega_degps, path_angle_deg, pitch_deg, "
                                 "thrust_N) (the start speed is start.speed"),
    ({"depth": 0.0}, "start.depth: must be in (0, 10000] m (got 0.0)"),
])
def test_a_bad_start_is_refused_in_one_line_naming_the_key(start, message):
    from supercav.manoeuvres.spec import spec_from_dict

    with pytest.raises(ValueError) as err:
        spec_from_dict({"start": start, **ONE})
    assert str(err.value).startswith(message), err.value
    assert "\n" not in str(err.value)


def test_the_solver_table_is_the_dive_configuration_named_as_the_file_names_it():
    from supercav.manoeuvres.spec import spec_from_dict

    for solver, message in (({"nodes": [5, 200]}, "solver.nodes[1]: must be an integer in "
                                                  "[2, 120] (got 200)"),
                            ({"bounds": {"tf_max": 500.0}}, "solver.bounds.tf_max: must be in "
                                                           "(0, 100] s (got 500.0)"),
                            ({"guess": "glide"}, "solver.guess: not a solver setting here"),
                            ({"wobble": 1}, "solver.wobble: unknown key (allowed: ")):
        with pytest.raises(ValueError) as err:
            spec_from_dict({"solver": solver, **ONE})
        assert str(err.value).startswith(message), err.value
    s = spec_from_dict({"solver": {"nodes": [5, 12], "bounds": {"delta_N_max_deg": 2.0}},
                        "phase": [{"end": {"depth": 1.0}},
                                  {"end": {"depth": 2.0}, "bounds": {"tf_max": 30.0}}]})
    deg = math.pi / 180.0
    assert s.base.nodes == (5, 12) and s.base.formulation == "rate"
    # a phase's bounds are the solver's with the phase's keys set
    assert s.phases[0].bounds == s.base.bounds
    assert s.phases[1].bounds.delta_N_max == pytest.approx(2 * deg)
    assert s.phases[1].bounds.tf_max == 30.0 and s.base.bounds.tf_max == 20.0


if __name__ == "__main__" and "--record" in sys.argv:
    _record()
