"""The backend at the edges (issue 20 point 2): ``DiveConfig(backend=...)``, ``backend`` in a
dive TOML, ``[solver] backend`` in a spec, ``--backend`` on ``dive`` and ``plan``; a bad value is
one line naming the field and its choices, exit 2, before any work; the result records which
backend solved each stage and why it fell back."""

import contextlib
import io
import json

import casadi as ca
import pytest

from supercav.cli import main
from supercav.manoeuvres.config import _BACKENDS, DiveConfig, config_from_dict
from supercav.manoeuvres.dive import solve_dive
from supercav.manoeuvres.report import config_record
from supercav.manoeuvres.spec import spec_from_dict
from supercav.tdgpm.solver import BACKENDS

ONE_PHASE = [{"end": {"depth": 1.0}}]
needs_fatrop = pytest.mark.skipif(not ca.has_nlpsol("fatrop"), reason="no fatrop plugin")


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def test_the_config_names_the_engines_backends():
    assert _BACKENDS == BACKENDS
    assert DiveConfig().backend == "ipopt"


def test_backend_in_a_dive_file_and_in_a_specs_solver_table():
    assert config_from_dict({"backend": "fatrop"}).backend == "fatrop"
    spec = spec_from_dict({"solver": {"backend": "fatrop"}, "phase": ONE_PHASE})
    assert spec.base.backend == "fatrop"
    assert spec_from_dict({"phase": ONE_PHASE}).base.backend == "ipopt"
    assert config_record(DiveConfig(backend="fatrop"))["backend"] == "fatrop"


@pytest.mark.parametrize("make", [
    lambda: DiveConfig(backend="hpipm"),
    lambda: config_from_dict({"backend": "hpipm"}),
    lambda: spec_from_dict({"solver": {"backend": "hpipm"}, "phase": ONE_PHASE})])
def test_a_bad_backend_names_the_field_and_its_choices(make):
    with pytest.raises(ValueError, match=r"backend: must be one of 'ipopt', 'fatrop' "
                                         r"\(got 'hpipm'\)"):
        make()


@pytest.mark.parametrize("cmd", ["dive", "plan"])
def test_a_bad_backend_option_exits_2_naming_it_before_any_work(tmp_path, cmd):
    out = tmp_path / "never"
    spec = tmp_path / "s.toml"
    spec.write_text('[start]\nspeed = 85.0\n[[phase]]\n[phase.end]\ndepth = 1.0\n')
    argv = [cmd, *([str(spec)] if cmd == "plan" else []), "--backend", "hpipm", "--out",
            str(out)]
    code, _stdout, stderr = _run(argv)
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "--backend" in lines[0] and "'ipopt', 'fatrop'" in lines[0]
    assert not out.exists()


@pytest.mark.parametrize("cmd", ["dive", "plan"])
def test_a_bad_backend_in_the_file_exits_2_naming_it(tmp_path, cmd):
    out = tmp_path / "never"
    f = tmp_path / "f.toml"
    if cmd == "dive":
        f.write_text('backend = "hpipm"\n')
        argv = ["dive", "--config", str(f)]
    else:
        f.write_text('[start]\nspeed = 85.0\n[solver]\nbackend = "hpipm"\n[[phase]]\n'
                     '[phase.end]\ndepth = 1.0\n')
        argv = ["plan", str(f)]
    code, _stdout, stderr = _run([*argv, "--out", str(out)])
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "backend: must be one of 'ipopt', 'fatrop'" in lines[0], stderr
    assert not out.exists()


@needs_fatrop
def test_the_dive_on_fatrop_records_the_backend_of_each_stage():
    """The paper-mode 10 m dive on one N = 5 stage: FATROP solves it (the stage layout takes
    the coarse stage, tests/tdgpm/test_fatrop.py) to IPOPT's t_f; the stage says so."""
    kw = {"depth": 10.0, "nodes": (5,), "mesh": "paper"}
    a = solve_dive(DiveConfig(**kw))
    b = solve_dive(DiveConfig(backend="fatrop", **kw))
    sa, sb = a.summary()["stages"], b.summary()["stages"]
    assert [s["backend_used"] for s in sa] == ["ipopt"]
    assert [s["backend_used"] for s in sb] == ["fatrop"]
    assert sb[0]["fallback"] is None and sa[0]["fallback"] is None
    assert b.solution.tf == pytest.approx(a.solution.tf, rel=1e-8)


@needs_fatrop
def test_dive_backend_fatrop_on_the_cli_writes_backend_used(tmp_path):
    out = tmp_path / "out"
    code, stdout, _stderr = _run(["dive", "--nodes", "5", "--mesh", "paper", "--backend",
                                  "fatrop", "--no-verify", "--json", "--out", str(out)])
    rec = json.loads(stdout)
    assert code in (0, 1)  # paper mode holds the bounds at the nodes only, no replay
    assert rec["config"]["backend"] == "fatrop"
    assert [s["backend_used"] for s in rec["stages"]] == ["fatrop"]
