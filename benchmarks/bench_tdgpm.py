"""Benchmark of the TDGPM engine (issue "TDGPM engine"), every number measured in this run.

(a) the paper-mode dive (N = 5 then N = 20, one global segment each), build + solve, against the
    same dive on the code before the engine (``--baseline`` commit, checked out into a temporary
    directory with ``git worktree`` and run in its own interpreter);
(b) ``DivePlanner.solve`` for a new depth without rebuilding (built at 10 m, solved at 20 m);
(c) a warm re-solve from a nearby depth (10 m -> 10.5 m, from the 10 m result);
(d) build and solve time and the peak memory (max RSS of the process) against the total number of
    nodes on meshes of segments of 5 nodes (20, 40, 80, 160 nodes), warm-started from the N = 5
    stage, for the new engine; the baseline at 20 and 40 nodes.

(a)-(c) run for this tree with the default SX kernels and with compiled kernels
(SUPERCAV_JIT=1, a fresh cache directory: one cold run that compiles, reported apart, then cached
runs), and for the ``--previous`` engine commit, interleaved round by round.

Each case runs in a fresh subprocess with OMP_NUM_THREADS = OPENBLAS_NUM_THREADS = 1 (one core);
times are CPU seconds of that process (``process_time``, robust to other load on the machine;
the compiler's CPU is reported apart) and wall seconds, printed as whole milliseconds.
Run: ``python benchmarks/bench_tdgpm.py [--repeat 3] [--baseline REV] [--previous REV] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the last commit before the engine (kernels, windows, Solver): the paper-mode reproduction
BASELINE = "fa8fdcd"
# the engine as issue 7 left it (before the speed work: compiled kernels, one trace)
PREVIOUS = "d8bc35e"

NEW_PAPER = """
import time, json, warnings, resource; warnings.filterwarnings("ignore")
from supercav.manoeuvres.dive import DiveConfig, DivePlanner
c0, w0 = time.process_time(), time.perf_counter()
P = DivePlanner(DiveConfig(depth=10.0))
cb, wb = time.process_time() - c0, time.perf_counter() - w0
c0, w0 = time.process_time(), time.perf_counter()
r = P.solve()
cs, ws = time.process_time() - c0, time.perf_counter() - w0
c0, w0 = time.process_time(), time.perf_counter()
r20 = P.solve(depth=20.0)
cn, wn = time.process_time() - c0, time.perf_counter() - w0
c0, w0 = time.process_time(), time.perf_counter()
rw = P.solve(depth=10.5, guess=r)
cw, ww = time.process_time() - c0, time.perf_counter() - w0
c0, w0 = time.process_time(), time.perf_counter()
rw2 = P.solve(depth=10.5, guess=r)  # the same again: the warm IPOPT instance exists now
cw2, ww2 = time.process_time() - c0, time.perf_counter() - w0
kids = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"build_cpu": cb, "build_wall": wb, "solve_cpu": cs, "solve_wall": ws,
                  "tf": r.solution.tf, "status": r.status,
                  "new_depth_cpu": cn, "new_depth_wall": wn, "tf20": r20.solution.tf,
                  "warm_cpu": cw, "warm_wall": ww, "warm_iter": rw.solution.iterations,
                  "warm_ok": rw.success, "warm2_cpu": cw2, "warm2_wall": ww2,
                  "tf_warm": rw.solution.tf, "tf_warm2": rw2.solution.tf,
                  "children_cpu": kids.ru_utime + kids.ru_stime}))
"""

OLD_PAPER = """
import time, json, warnings; warnings.filterwarnings("ignore")
from supercav.manoeuvres.dive import DiveConfig, solve_dive
from supercav.vehicle import trim
cfg = DiveConfig(depth=10.0)
tr = trim(cfg.params, speed=cfg.speed)
c0, w0 = time.process_time(), time.perf_counter()
r = solve_dive(cfg, tr)
c, w = time.process_time() - c0, time.perf_counter() - w0
print(json.dumps({"cpu": c, "wall": w, "tf": r.solution.tf,
                  "build_wall": sum(s.timings["build"] for s in r.stages),
                  "solve_wall": sum(s.timings["solve"] for s in r.stages)}))
"""

MESH = """
import time, json, warnings, resource, numpy as np; warnings.filterwarnings("ignore")
from supercav.manoeuvres.dive import DiveConfig, dive_problem, initial_guess, solve_dive
from supercav.tdgpm import Mesh, solve
from supercav.vehicle import trim
K = {K}
cfg = DiveConfig(depth=10.0, nodes=(5,))
tr = trim(cfg.params, speed=cfg.speed)
coarse = solve_dive(cfg, tr).solution
ocp = dive_problem(cfg, tr)
mesh = Mesh(breaks=np.linspace(0.0, 1.0, K + 1), nodes=5)
c0, w0 = time.process_time(), time.perf_counter()
{SOLVE}
c, w = time.process_time() - c0, time.perf_counter() - w0
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(json.dumps({{"cpu": c, "wall": w, "build_wall": sol.timings["build"],
                  "solve_wall": sol.timings["solve"], "ok": bool(sol.success),
                  "tf": sol.tf, "rss_mb": rss, "iter": sol.iterations}}))
"""
NEW_SOLVE = ("from supercav.tdgpm import Solver\n"
             "S = Solver(ocp, mesh, guess=coarse)\n"
             "sol = S.solve(guess=coarse)\n"
             "sol.timings['build'] = S.build_time")
OLD_SOLVE = "sol = solve(ocp, mesh=mesh, guess=coarse)"


def run(code: str, src: Path, **extra_env) -> dict:
    # one core: no OpenMP/BLAS worker threads in either code (MUMPS otherwise spins a second one)
    env = dict(os.environ, PYTHONPATH=str(src), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               SUPERCAV_JIT="0")
    env.update(extra_env)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=str(src.parent), timeout=1800)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def med(rows, key):
    return statistics.median(r[key] for r in rows)


def ms(v: float) -> int:
    return int(round(1000 * v))


def _variant(rows: list[dict], old_cpu: float) -> dict:
    """Medians of one engine variant's NEW_PAPER runs (whole ms) and its (a) ratio."""
    total = med(rows, "build_cpu") + med(rows, "solve_cpu")
    return {
        "a_build_cpu_ms": ms(med(rows, "build_cpu")), "a_solve_cpu_ms": ms(med(rows, "solve_cpu")),
        "a_total_cpu_ms": ms(total),
        "a_total_wall_ms": ms(med(rows, "build_wall") + med(rows, "solve_wall")),
        "a_speedup_cpu": round(old_cpu / total, 1),
        "b_cpu_ms": ms(med(rows, "new_depth_cpu")), "b_wall_ms": ms(med(rows, "new_depth_wall")),
        "c_cpu_ms": ms(med(rows, "warm_cpu")), "c_wall_ms": ms(med(rows, "warm_wall")),
        "c_again_cpu_ms": ms(med(rows, "warm2_cpu")) if "warm2_cpu" in rows[0] else None,
        "c_iterations": rows[0]["warm_iter"],
        "tf_s": rows[0]["tf"], "tf20_s": rows[0]["tf20"],
        "tf_spread": max(abs(r["tf"] - rows[0]["tf"]) for r in rows),
    }


def _checkout(rev: str, path: Path) -> Path:
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(path), rev],
                   check=True)
    return path / "src"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", default=BASELINE)
    ap.add_argument("--previous", default=PREVIOUS,
                    help="an earlier engine commit to run the same (a)-(c) on ('' to skip)")
    ap.add_argument("--nodes", default="20,40,80,160", help="total nodes for (d)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    report: dict = {}
    new_src = ROOT / "src"
    with tempfile.TemporaryDirectory() as tmp:
        trees = []
        try:
            trees.append(Path(tmp) / "baseline")
            old_src = _checkout(args.baseline, trees[-1])
            prev_src = None
            if args.previous:
                trees.append(Path(tmp) / "previous")
                prev_src = _checkout(args.previous, trees[-1])
            cache = Path(tmp) / "jit-cache"  # an empty kernel cache: the first jit run compiles
            jit_env = {"SUPERCAV_JIT": "1", "SUPERCAV_CACHE": str(cache)}
            cold = run(NEW_PAPER, new_src, **jit_env)
            new, jit, prev, old = [], [], [], []
            for _ in range(args.repeat):  # interleaved, so that load changes hit every side
                new.append(run(NEW_PAPER, new_src))
                jit.append(run(NEW_PAPER, new_src, **jit_env))
                if prev_src is not None:
                    prev.append(run(NEW_PAPER, prev_src))
                old.append(run(OLD_PAPER, old_src))
            old_cpu = med(old, "cpu")
            report["baseline"] = {"rev": args.baseline, "a_total_cpu_ms": ms(old_cpu),
                                  "a_total_wall_ms": ms(med(old, "wall")), "tf_s": old[0]["tf"]}
            report["sx"] = _variant(new, old_cpu)
            report["jit"] = _variant(jit, old_cpu)
            report["jit_cold"] = {
                "build_cpu_ms": ms(cold["build_cpu"]), "build_wall_ms": ms(cold["build_wall"]),
                "compiler_cpu_ms": ms(cold["children_cpu"]), "tf_s": cold["tf"]}
            if prev:
                report["previous"] = dict(_variant(prev, old_cpu), rev=args.previous)
            rows = []
            for total in (int(v) for v in args.nodes.split(",")):
                K = total // 5
                r_new = run(MESH.format(K=K, SOLVE=NEW_SOLVE), new_src)
                row = {"nodes": total, "segments": K, "build_ms": ms(r_new["build_wall"]),
                       "solve_ms": ms(r_new["solve_wall"]), "cpu_ms": ms(r_new["cpu"]),
                       "rss_mb": int(r_new["rss_mb"]), "ok": r_new["ok"],
                       "iterations": r_new["iter"]}
                if total <= 40:
                    r_old = run(MESH.format(K=K, SOLVE=OLD_SOLVE), old_src)
                    row.update(old_build_ms=ms(r_old["build_wall"]),
                               old_solve_ms=ms(r_old["solve_wall"]),
                               old_rss_mb=int(r_old["rss_mb"]))
                rows.append(row)
            report["d_mesh_scaling"] = rows
        finally:
            for t in trees:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(t)],
                               check=False)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    b = report["baseline"]
    print(f"baseline {b['rev']}: (a) {b['a_total_cpu_ms']} ms CPU ({b['a_total_wall_ms']} wall), "
          f"tf {b['tf_s']:.10f}")
    for name in ("previous", "sx", "jit"):
        if name not in report:
            continue
        v = report[name]
        label = {"previous": f"previous {v.get('rev')}", "sx": "this tree, SX VM (default)",
                 "jit": "this tree, SUPERCAV_JIT=1 (cached)"}[name]
        print(f"{label}:\n  (a) {v['a_total_cpu_ms']} ms CPU (build {v['a_build_cpu_ms']}, solve "
              f"{v['a_solve_cpu_ms']}; wall {v['a_total_wall_ms']}): {v['a_speedup_cpu']}x; "
              f"tf {v['tf_s']:.13f} / 20 m {v['tf20_s']:.13f}\n"
              f"  (b) re-solve for 20 m without rebuild: {v['b_cpu_ms']} ms CPU "
              f"({v['b_wall_ms']} wall)\n"
              f"  (c) warm re-solve 10 -> 10.5 m: {v['c_cpu_ms']} ms CPU ({v['c_wall_ms']} wall), "
              f"again {v['c_again_cpu_ms']} ms, {v['c_iterations']} iterations")
    c = report["jit_cold"]
    print(f"jit, empty cache (compiles): build {c['build_cpu_ms']} ms CPU + compiler "
          f"{c['compiler_cpu_ms']} ms CPU, build wall {c['build_wall_ms']} ms")
    print("(d) nodes segments build_ms solve_ms cpu_ms rss_MB iter ok | old build/solve/rss")
    for r in report["d_mesh_scaling"]:
        old = (f"| {r['old_build_ms']} {r['old_solve_ms']} {r['old_rss_mb']}"
               if "old_build_ms" in r else "")
        print(f"    {r['nodes']} {r['segments']} {r['build_ms']} {r['solve_ms']} {r['cpu_ms']} "
              f"{r['rss_mb']} {r['iterations']} {r['ok']} {old}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
