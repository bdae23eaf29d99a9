"""supercav.sweep and ``supercav sweep``: real files, a real Dask LocalCluster of 2 worker
processes, real subprocesses (no mocks). Coarse meshes (nodes = 4, 8) keep the solves short."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from supercav import sweep
from supercav.cli import main
from supercav.manoeuvres.dive import DiveConfig

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _fresh_process(code: str, arg, timeout: float):
    """The JSON that ``code`` prints, run in a fresh one-thread Python process with ``arg`` as
    JSON in sys.argv[1] (the single runs a sweep's rows are compared with)."""
    env = dict(os.environ, PYTHONPATH=SRC, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", code, json.dumps(arg)], env=env,
                          capture_output=True, text=True, check=True, timeout=timeout)
    return json.loads(done.stdout)


NODES = (4, 8)

GRID = """
[base]
nodes = [4, 8]
[axes]
depth = [5.0, 10.0, 15.0]
speed = [80.0, 85.0, 90.0, 95.0]
"""

# the grid of the row / file / plot / resume tests: 2 depths x 2 speeds in the default mesh
# (IPOPT to 1e-10: a worker's planner was built, and its NLP scaled, at its first case, a fresh
# build at the case's own values; on this mesh the two IPOPT paths at the default 1e-8 ended
# up to 1.2e-7 apart in t_f, measured 2.2745460 against 2.2745457 s)
SMALL = """
[base]
nodes = [4, 8]
"ipopt.tol" = 1e-10
[axes]
depth = [5.0, 15.0]
speed = [80.0, 95.0]
"""

# the same grid in paper mode (one global segment per stage): for the runs that test the
# driver, not the optimum (verify = false: every row is "unverified" in either mode)
GRID_PAPER = GRID.replace("nodes = [4, 8]", 'nodes = [4, 8]\nmesh = "paper"')

# a sweep over a manoeuvre spec: climb.toml from two start depths to three end depths, on a
# small fine mesh (4 x 5 nodes)
CLIMB = Path(__file__).resolve().parents[1] / "examples" / "manoeuvres" / "climb.toml"
SPEC_SWEEP = f"""
[base]
spec = "{CLIMB}"
fine_segments = 4
[axes]
"start.depth" = [20.0, 30.0]
"phase[0].end.depth" = [-4.0, -6.0, -8.0]
"""

# an impossible dive: 40 m in at most 1 s with |pitch| <= 1 deg
IMPOSSIBLE = """
[[cases]]
depth = 40.0
speed = 85.0
"bounds.pitch_max_deg" = 1.0
"bounds.tf_max" = 1.0
"""


def _write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------------------------------
# Sweep files (no cluster)
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("text, field", [
    ("[axes]\ndepth = []\n", "axes.depth"),
    ("[axes]\ndepht = [5.0]\n", "depht"),
    ("[axes]\ndepth = 5.0\n", "axes.depth"),
    ("[axes]\ndepth = [5.0, 'deep']\n", "axes.depth"),
    ("[axes]\ndepth = [5.0, -1.0]\n", "axes.depth[1]"),
    ("[axes]\n\"bounds.delta_N_max_deg\" = ['wide']\n", "bounds.delta_N_max_deg"),
    ("[axes]\n\"bounds.delta_X_max_deg\" = [1.0]\n", "bounds.delta_X_max_deg"),
    ("[axes]\n\"params.sigma\" = [2.0]\n", "sigma"),
    ("[axes]\n\"params.colour\" = [1.0]\n", "params.colour"),
    ("[base]\nformulation = 'fast'\n[axes]\ndepth = [5.0]\n", "formulation"),
    ("[base]\nnodes = 5\n[axes]\ndepth = [5.0]\n", "nodes"),
    ("[sweep]\nverify = 'yes'\n[axes]\ndepth = [5.0]\n", "sweep.verify"),
    ("[sweep]\nworkers = 3\n[axes]\ndepth = [5.0]\n", "sweep.workers"),
    ("[axis]\ndepth = [5.0]\n", "axis"),
    ("[base]\nnodes = [4, 8]\n", "axes"),
    ("[axes]\ndepth = [5.0\n", "TOML"),
    ("[[cases]]\ndepth = 5.0\n[[cases]]\ndepth = 5.0\n", "cases[1]"),
])
def test_malformed_sweep_file_exits_2_naming_the_field(tmp_path, capsys, text, field):
    out = tmp_path / "out"
    code = main(["sweep", str(_write(tmp_path, text)), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("supercav: error:")
    assert field in err
    assert not out.exists()  # before any work, nothing written


def test_spec_expands_product_and_cases_with_filled_columns():
    spec = sweep.spec_from_dict({
        "base": {"nodes": [4, 8], "bounds": {"delta_N_max_deg": 1.3}},
        "axes": {"depth": [5.0, 10.0], "speed": [80.0, 90.0, 100.0]},
        "cases": [{"depth": 20.0, "bounds.delta_N_max_deg": 1.1}],
    })
    cases = spec.case_list()
    assert len(cases) == 2 * 3 + 1
    assert spec.columns == ["depth", "speed", "bounds.delta_N_max_deg"]
    assert [c.values["speed"] for c in cases[:3]] == [80.0, 90.0, 100.0]
    # the case that does not set the speed gets the base (default) value in its column
    assert cases[-1].values["speed"] == DiveConfig().speed
    # the case's override replaces the base's value of the same bound
    cfg = sweep.build_config(cases[-1].config)
    assert cfg.bounds.delta_N_max == pytest.approx(math.radians(1.1))
    assert math.isclose(sweep.build_config(cases[0].config).bounds.delta_N_max,
                        math.radians(1.3))
    assert cases[0].values["bounds.delta_N_max_deg"] == pytest.approx(1.3)
    assert len({c.case_id for c in cases}) == len(cases)


def test_nested_axis_table_reads_like_the_dotted_key():
    a = sweep.spec_from_dict({"axes": {"bounds": {"rate_N_max_degps": [5.0, 10.0]}}})
    b = sweep.spec_from_dict({"axes": {"bounds.rate_N_max_degps": [5.0, 10.0]}})
    assert a.case_list() == b.case_list() and a.columns == ["bounds.rate_N_max_degps"]


def test_structure_key_ignores_runtime_parameters_only():
    spec = sweep.spec_from_dict({"axes": {"depth": [5.0, 10.0], "speed": [80.0, 90.0],
                                          "cavity": ["delayed", "quasi-steady"]}})
    keys = {sweep._structure_key(c.config) for c in spec.case_list()}
    assert len(keys) == 2  # one per cavity model, shared across depth and speed


# ------------------------------------------------------------------------------------------
# On a real LocalCluster of 2 worker processes
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    cluster = sweep.local_cluster(2)
    assert isinstance(cluster, LocalCluster)
    c = Client(cluster)
    c.wait_for_workers(2)
    info = c.scheduler_info()["workers"]
    assert len(info) == 2 and all(w["nthreads"] == 1 for w in info.values())
    assert len(set(c.run(os.getpid).values())) == 2  # two processes
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def grid_run(client, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("grid")
    path = _write(tmp, SMALL)
    out = tmp / "out"
    seen = []
    table = sweep.run(path, client=client, out=out,
                      progress=lambda row, done, total: seen.append((done, total)))
    return table, out, path, seen


def _single_runs(cases):
    """``solve_dive(...).summary()`` of each (depth, speed), one call each, in a fresh process
    with single-threaded BLAS like the Dask workers (the nanny's default environment): IPOPT's
    path, and so the optimum at its 1e-8 tolerance, depends on the BLAS thread count (up to
    3e-8 relative in t_f at N = 20, docs/sweep.md)."""
    code = ("import json, sys\n"
            "from supercav.manoeuvres.dive import DiveConfig, solve_dive\n"
            "cases = json.loads(sys.argv[1])\n"
            f"print(json.dumps([solve_dive(DiveConfig(depth=d, speed=v, nodes={NODES!r}, "
            "ipopt_options=(('ipopt.tol', 1e-10),)))"
            ".summary() for d, v in cases]))\n")
    return _fresh_process(code, cases, timeout=600)


@pytest.mark.slow
def test_grid_rows_match_single_solve_dive_runs(grid_run):
    table, out, _path, seen = grid_run
    rows = table.to_pylist()
    assert table.num_rows == 4 and [r["index"] for r in rows] == list(range(4))
    assert seen[-1] == (4, 4)
    assert len({r["worker"] for r in rows}) == 2  # both worker processes took cases
    refs = _single_runs([(r["depth"], r["speed"]) for r in rows])
    for r, s in zip(rows, refs, strict=True):
        assert r["status"] == "optimal", r["message"]
        assert s["status"] == "converged"  # the solver status; the row earns "optimal"
        for k in ("final_time_s", "horizontal_distance_m"):
            assert r[k] == pytest.approx(s[k], rel=1e-8), k
        # the peak pitch is an interior value: on the default 8 x 5 mesh two IPOPT paths to the
        # same optimum (t_f equal to 1e-8) differ there by up to 2e-6 relative (measured
        # 6.583231 against 6.583243 deg, 15 m / 80 m/s), within IPOPT's tolerance
        assert r["max_pitch_deg"] == pytest.approx(s["max_pitch_deg"], rel=1e-5)
        # the worker's planner was built (scaled) for its first case, so IPOPT's path and
        # iteration count may differ from a fresh build; the optimum may not
        assert r["iterations"] > 0
        assert r["depth_error_m"] < 0.1 and r["pitch_error_deg"] < 0.2
        assert r["speed_error_rel"] < 0.005
        assert r["planed"] is (r["max_immersion_m"] > 0.0)
        assert r["attempts"] == 1


@pytest.mark.slow
def test_grid_files_parquet_and_summary(grid_run):
    table, out, _path, _seen = grid_run
    assert sweep.read_results(out).equals(table)
    parts = sorted((out / "results").glob("part-*.parquet"))
    assert sum(pq.read_table(p).num_rows for p in parts) == 4
    assert not list((out / "results").glob(".*"))  # no temporary files left
    lines = (out / "summary.csv").read_text().splitlines()
    head = lines[0].split(",")
    assert len(lines) == 5
    for col in ("case_id", "depth", "speed", "status", "final_time_s",
                "horizontal_distance_m", "max_pitch_deg", "max_immersion_m", "planed",
                "iterations", "build_s", "solve_s", "depth_error_m", "worker", "message"):
        assert col in head
    assert json.loads((out / "sweep.json").read_text())["axes"] == ["depth", "speed"]


@pytest.mark.slow
def test_plot_redraws_maps_from_saved_results(grid_run, capsys):
    _table, out, _path, _seen = grid_run
    for f in out.glob("sweep_*.png"):
        f.unlink()
    assert main(["sweep", "--plot", str(out), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["cases"] == 4
    for name in ("sweep_time.png", "sweep_pitch.png", "sweep_planing.png",
                 "sweep_status.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_existing_results_need_resume_and_the_same_sweep(grid_run, tmp_path, capsys):
    _table, out, path, _seen = grid_run
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err
    other = _write(tmp_path, SMALL.replace("15.0", "16.0"))
    assert main(["sweep", str(other), "--out", str(out), "--resume"]) == 2
    assert "different sweep" in capsys.readouterr().err
    # resuming a complete sweep computes nothing and changes no file
    before = sorted(p.name for p in (out / "results").iterdir())
    table = sweep.run(path, client=None, out=out, resume=True)  # no cluster is started
    assert table.num_rows == 4
    assert sorted(p.name for p in (out / "results").iterdir()) == before


@pytest.mark.slow
def test_driver_killed_and_resumed_gives_every_case_once(client, tmp_path, capsys):
    text = GRID_PAPER + "[sweep]\nverify = false\n" + IMPOSSIBLE
    path = _write(tmp_path, text)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=SRC)
    proc = subprocess.Popen([sys.executable, "-m", "supercav.cli", "sweep", str(path),
                             "--out", str(out), "--json"], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while not list((out / "results").glob("part-*.parquet")):
            assert proc.poll() is None, "the sweep ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)  # the driver, mid-run
        proc.wait()
    finally:
        try:  # its orphaned local-cluster processes (same session, started by this test)
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    before = {p.name: p.read_bytes() for p in (out / "results").glob("part-*.parquet")}
    done_before = [cid for name in before
                   for cid in pq.read_table(out / "results" / name).column("case_id").to_pylist()]
    assert 0 < len(done_before) < 13
    address = client.scheduler.address
    code = main(["sweep", str(path), "--out", str(out), "--resume", "--scheduler", address,
                 "--json"])
    rec = json.loads(capsys.readouterr().out)
    assert code == 1  # unverified (verify = false) and one failed case: not all optimal
    assert rec["cases"] == 13 and rec["counts"] == {"unverified": 12, "failed": 1}
    parts = sorted((out / "results").glob("part-*.parquet"))
    ids = [cid for p in parts for cid in pq.read_table(p).column("case_id").to_pylist()]
    assert sorted(ids) == [f"c{i:04d}" for i in range(13)]  # every case exactly once
    for name, data in before.items():  # rows saved before the kill were kept as they were
        assert (out / "results" / name).read_bytes() == data
    rows = {r["case_id"]: r for r in sweep.read_results(out).to_pylist()}
    bad = rows["c0012"]
    assert bad["status"] == "failed" and "refused before solving" in bad["message"]
    assert "cannot be reached" in bad["message"]  # named before any solve (issue 18)
    assert bad["depth"] == 40.0 and math.isnan(bad["final_time_s"])
    assert all("IPOPT converged" in r["message"] for k, r in rows.items() if k != "c0012")


@pytest.mark.slow
def test_worker_killed_mid_case_is_retried_once(client, tmp_path):
    text = GRID_PAPER.replace("[axes]", "[sweep]\nverify = false\n[axes]")
    killed = []

    def kill_a_busy_worker(row, done, total):
        if killed:
            return
        for addr, keys in client.processing().items():
            if keys:
                pid = client.run(os.getpid, workers=[addr])[addr]
                os.kill(pid, signal.SIGKILL)
                killed.append(addr)
                return

    table = sweep.run(_write(tmp_path, text), client=client, progress=kill_a_busy_worker)
    client.wait_for_workers(2)  # the nanny restarted the killed worker
    rows = table.to_pylist()
    assert killed
    assert sorted(r["case_id"] for r in rows) == [f"c{i:04d}" for i in range(12)]
    assert any(r["attempts"] == 2 for r in rows)
    assert all(r["status"] == "unverified" and "IPOPT converged" in r["message"]
               for r in rows)


# ------------------------------------------------------------------------------------------
# Sweeps over a manoeuvre spec ([base] spec = FILE)
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("axis, words", [
    ('"phase[0].end.depht" = [-5.0]', "phase[0].end.depht"),
    ('"phase[1].end.depth" = [-5.0]', "phase[1].end.depth"),
    ('"start.colour" = [1.0]', "start.colour"),
    ('"phase[0].bounds.delta_N_max_deg" = [50.0]', "delta_N_max_deg"),
])
def test_spec_sweep_with_an_unknown_or_bad_key_exits_2_naming_it(tmp_path, capsys, axis,
                                                                  words):
    text = f'[base]\nspec = "{CLIMB}"\n[axes]\n{axis}\n'
    out = tmp_path / "out"
    assert main(["sweep", str(_write(tmp_path, text)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err
    assert not out.exists()


def test_spec_sweep_cases_are_the_spec_with_the_keys_set():
    spec = sweep.spec_from_dict({"base": {"spec": str(CLIMB), "fine_segments": 4},
                                 "axes": {"start": {"depth": [20.0, 30.0]},
                                          "phase[0].end.depth": [-4.0, -6.0, -8.0]}})
    cases = spec.case_list()
    assert len(cases) == 6 and spec.columns == ["start.depth", "phase[0].end.depth"]
    data = cases[4].spec["data"]  # (30 m, -6 m): the axes' product in order
    assert cases[4].values == {"start.depth": 30.0, "phase[0].end.depth": -6.0}
    assert data["start"]["depth"] == 30.0 and data["phase"][0]["end"]["depth"] == -6.0
    assert data["fine_segments"] == 4 and data["phase"][0]["end"]["delta_N_deg"] == "trim"


def _single_plans(texts):
    """``plan(load_spec(file)).summary()`` of each spec text, in a fresh process with one BLAS
    thread like the workers (see _single_runs)."""
    code = ("import json, sys, pathlib, tempfile\n"
            "from supercav.manoeuvres.library import plan\n"
            "from supercav.manoeuvres.spec import load_spec\n"
            "out = []\n"
            "for text in json.loads(sys.argv[1]):\n"
            "    p = pathlib.Path(tempfile.mkdtemp()) / 'climb.toml'\n"
            "    p.write_text(text)\n"
            "    out.append(plan(load_spec(p)).summary())\n"
            "print(json.dumps(out))\n")
    return _fresh_process(code, texts, timeout=900)


@pytest.mark.slow
def test_spec_sweep_rows_equal_single_plans_of_the_same_specs(client, tmp_path):
    table = sweep.run(_write(tmp_path, SPEC_SWEEP), client=client, out=tmp_path / "out")
    rows = table.to_pylist()
    assert [(r["start.depth"], r["phase[0].end.depth"]) for r in rows] == \
        [(a, b) for a in (20.0, 30.0) for b in (-4.0, -6.0, -8.0)]
    base = CLIMB.read_text()
    assert "depth = 20.0" in base and "depth = -10.0" in base
    texts = ["fine_segments = 4\n" + base.replace("depth = 20.0", f"depth = {a}")
             .replace("depth = -10.0", f"depth = {b}")
             for a, b in ((r["start.depth"], r["phase[0].end.depth"]) for r in rows)]
    for r, s in zip(rows, _single_plans(texts), strict=True):
        assert s["status"] == "converged" and r["status"] == "optimal", r["message"]
        for k in ("final_time_s", "horizontal_distance_m", "max_pitch_deg"):
            assert r[k] == pytest.approx(s[k], rel=1e-8), k
        assert r["constraint_violation_max"] == pytest.approx(s["constraint_violation_max"],
                                                              rel=1e-6, abs=1e-9)
        assert r["depth_error_m"] < 0.1 and r["iterations"] > 0
    # deeper end, longer climb (an independent sanity check of the keys reaching the spec)
    for a in (20.0, 30.0):
        t = [r["final_time_s"] for r in rows if r["start.depth"] == a]
        assert t[0] < t[1] < t[2]


@pytest.mark.parametrize("argv, words", [
    (["sweep"], "FILE"),
    (["sweep", "x.toml", "--plot", "d"], "not both"),
    (["sweep", "x.toml", "--workers", "0"], "--workers"),
    (["sweep", "x.toml", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler"),
    (["sweep", "--plot", "no-such-dir"], "no results"),
])
def test_bad_sweep_command_lines_exit_2(tmp_path, monkeypatch, capsys, argv, words):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err


@pytest.mark.slow
def test_unreachable_scheduler_exits_2_before_any_work(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["sweep", str(_write(tmp_path, GRID)), "--out", str(out),
                 "--scheduler", "tcp://127.0.0.1:1"])
    assert code == 2 and "--scheduler" in capsys.readouterr().err
    assert not out.exists()
