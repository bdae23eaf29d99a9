"""Property test over every command's options (issue 18): 500 generated command lines, valid
and invalid values of every option of trim, simulate, dive, plan, sweep and guide, config files
with good and bad keys, junk tokens. Every one ends with exit 0, 1 or 2, never a traceback; exit
2 is exactly one line naming what is wrong and writes nothing. ``--check`` stops each command
after its input checks, so no solve runs (derandomized: CI sees the same examples)."""

from __future__ import annotations

import contextlib
import io
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from supercav.cli import main

pytestmark = pytest.mark.slow
EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "manoeuvres"

_num = st.one_of(st.sampled_from(["0", "-1", "1e308", "nan", "inf", "1_0", "\u0665", "x", "",
                                  "-0", "1e-400", "5,20", "=", "--json"]),
                 st.floats(-1e6, 1e6, allow_nan=False).map(repr),
                 st.integers(-10**6, 10**6).map(str))


def _value(good):
    """A good value seven times in eight, else a bad one."""
    return st.integers(0, 7).flatmap(lambda i: _num if i == 0 else good)


_TOML_VALUES = st.one_of(st.floats(allow_nan=True).map(
    lambda v: "nan" if v != v else ("inf" if v == float("inf") else "-inf"
                                    if v == float("-inf") else repr(v))),
    st.integers(-1000, 1000).map(str), st.sampled_from(["true", '"text"', "[1, 2]", "{}"]))
_CONFIG_KEYS = ["depth", "y0", "speed", "samples", "nodes", "tolerance", "mesh", "bogus", "backend",
                "[bounds]\ndelta_N_max_deg", "[bounds]\ntf_max", "[ipopt]\nmax_iter",
                "[ipopt]\noutput_file", "[ipopt]\nprint_level", "[acceptance]\ndepth_m"]
_GUIDE_KEYS = ["period", "seed", "noise_depth_m", "bogus", "[mismatch]\nmass",
               "[offset]\ndepth", "[[disturbance]]\nstart_s"]
_VEHICLE_KEYS = ["m", "g", "L", "I_z", "kappa", "sigma", "R", "bogus"]


def _toml(keys):
    return st.lists(st.tuples(st.sampled_from(keys), _TOML_VALUES), max_size=3).map(
        lambda items: "\n".join(f"{k} = {v}" for k, v in items) + "\n")


_OPTIONS = {
    "trim": [("--speed", st.floats(50, 300).map(repr)), ("--pitch", st.floats(-25, 25).map(repr)),
             ("--vehicle", st.sampled_from(["paper", "dk2003", "VEHICLE", "nope"])),
             ("--json", None)],
    "simulate": [("--duration", st.floats(0.01, 60).map(repr)),
                 ("--fin-step", st.floats(-10, 10).map(repr)),
                 ("--cavitator-step", st.floats(-10, 10).map(repr)),
                 ("--step-time", st.floats(0, 60).map(repr)),
                 ("--step-duration", st.floats(0.01, 60).map(repr)),
                 ("--speed", st.floats(50, 300).map(repr)), ("--out", st.just("OUT/t.csv")),
                 ("--vehicle", st.sampled_from(["paper", "VEHICLE"])), ("--json", None)],
    "dive": [("--depth", st.floats(1, 100).map(repr)), ("--speed", st.floats(60, 110).map(repr)),
             ("--nodes", st.sampled_from(["5,20", "4,6", "5,200", "1"])),
             ("--samples", st.integers(3, 24).map(str)),
             ("--formulation", st.sampled_from(["rate", "box", "spline"])),
             ("--cavity", st.sampled_from(["delayed", "quasi-steady"])),
             ("--mesh", st.sampled_from(["paper", "auto"])),
             ("--tolerance", st.floats(1e-4, 0.1).map(repr)), ("--jit", None),
             ("--config", st.just("CONFIG")), ("--vehicle", st.just("VEHICLE")),
             ("--json", None), ("--no-verify", None), ("--force", None),
             ("--overwrite-failed", None),
             ("--backend", st.sampled_from(["ipopt", "fatrop", "hpipm"]))],
    "plan": [("--json", None), ("--force", None),
             ("--backend", st.sampled_from(["ipopt", "fatrop", "hpipm"]))],
    "sweep": [("--workers", st.integers(0, 100).map(str)), ("--resume", None),
              ("--json", None), ("--max-cases", st.integers(0, 5000).map(str)),
              ("--force", None)],
    "guide": [("--depth", st.floats(1, 100).map(repr)),
              ("--mismatch", st.sampled_from(["mass=+5%", "mass=5%,mass=1%", ",,", "sigma=0.1",
                                              "bogus=1", "mass", "fin_lift=+500%"])),
              ("--offset", st.sampled_from(["depth=0.3", "pitch=0.2,speed=1", "depth=100",
                                            "depth=1,depth=2"])),
              ("--period", st.floats(0.001, 2).map(repr)), ("--nodes", st.integers(0, 30).map(str)),
              ("--seed", st.integers(-5, 10**6).map(str)),
              ("--cavity", st.sampled_from(["delayed", "quasi-steady", "x"])),
              ("--config", st.just("GUIDE")), ("--json", None), ("--force", None)],
}
_POSITIONAL = {"plan": st.sampled_from(["climb.toml", "s_manoeuvre.toml", "SPEC", "missing.toml"]),
               "sweep": st.sampled_from(["SWEEP", "missing.toml"])}


@st.composite
def command_lines(draw):
    cmd = draw(st.sampled_from(sorted(_OPTIONS)))
    argv = [cmd]
    if cmd in _POSITIONAL:
        argv.append(draw(_POSITIONAL[cmd]))
    for name, good in draw(st.lists(st.sampled_from(_OPTIONS[cmd]), max_size=4,
                                    unique_by=lambda o: o[0])):
        argv.append(name)
        if good is not None:
            argv.append(draw(_value(good)))
    if draw(st.integers(0, 9)) == 0:
        argv.append(draw(st.sampled_from(["--bogus", "junk", "--depth", "-"])))
    files = {"CONFIG": draw(_toml(_CONFIG_KEYS)), "GUIDE": draw(_toml(_GUIDE_KEYS)),
             "VEHICLE": draw(_toml(_VEHICLE_KEYS)), "SPEC": draw(_toml(
                 ["name", "objective", "mesh", "[start]\ndepth", "[start]\nspeed"]))
             + "[[phase]]\n[phase.end]\ndepth = 5.0\n",
             "SWEEP": "[base]\nnodes = [4, 6]\n" + draw(_toml(["samples", "speed", "bogus"]))
             + "[axes]\ndepth = [5.0, 10.0]\n"}
    return argv, files


@settings(max_examples=500, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(command_lines())
def test_no_command_line_gives_a_traceback(case):
    argv, files = case
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, text in files.items():
            (tmp / f"{name}.toml").write_text(text)
        args = []
        for a in argv:
            if a in files:
                a = str(tmp / f"{a}.toml")
            elif a.endswith(".toml") and (EXAMPLES / a).exists():
                a = str(EXAMPLES / a)
            elif a.startswith("OUT/"):
                a = str(tmp / "o" / a[4:])
            args.append(a)
        if argv[0] != "trim":
            args.append("--check")
        if argv[0] in ("dive", "plan", "guide", "sweep"):
            args += ["--out", str(tmp / "o")]
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(args)
        text = err.getvalue()
        event(f"{argv[0]} exit {code}")
        assert code in (0, 1, 2), (args, code, text)
        assert "Traceback" not in text and "internal error" not in text, (args, text)
        if code == 2:
            lines = text.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("supercav: error: "), (args, text)
            assert not (tmp / "o").exists() or not any((tmp / "o").iterdir()), args
