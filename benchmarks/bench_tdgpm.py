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

``--backends``: the solver backends (issue 20 point 4): IPOPT (the default) against FATROP on
the stage layout (docs/tdgpm.md, "Stage layout and backends"), every number measured in this run.

(a) the paper-mode 10 m dive cold, both stages (N = 5 then N = 20, one segment each): build +
    solve; (b) a warm re-solve of its final stage at 10.5 m from the 10 m solution; (c) the
    160-node dive (N = 5, then 32 segments x 5 nodes), cold, both stages; (d) the fine stage
    alone on 4, 8, 16, 32 segments x 5 nodes from the N = 5 solution: build, solve, iterations,
    CPU per iteration, peak RSS.

Each case runs in a fresh subprocess with one BLAS/OpenMP thread; CPU seconds of that process
(``process_time``) and wall seconds. FATROP runs with at most ``--fatrop-iter`` iterations; a
FATROP solve that does not converge falls back to IPOPT (the engine's behaviour) and its time
includes both; the FATROP part is reported apart (its own ``time_total`` and iterations).
Run: ``python benchmarks/bench_tdgpm.py --backends [--fatrop-iter 30] [--segments 4,8,16,32]
[--json]``.

``--rti``: the real-time iteration (docs/tdgpm.md, "Real-time iteration"): per-call CPU of one
RTI step (``Solver.rti``) against IPOPT's warm re-solve of the same NLP in the same process, on
the dive's N = 5 stage, its final N = 20 stage (``dive20``: the warm re-solve of the targets),
its fine stage on 8 x 5 nodes (``dive8x5bs``: with the deflections bounded on their
Bernstein coefficients, ``bound_states=(6, 7)``) and a horizon-sized NLP (the dive problem
on one 12-node segment: 8 states, 2 controls, delayed reads). (a) a drifting parameter (depth
10 m + 0.05 m per call, 20 calls; RTI one step per call from its previous step, IPOPT a warm
re-solve from its previous solution): median and max CPU per call; (b) a jump 10 -> 10.5 m:
IPOPT's warm re-solve against RTI steps until the KKT residual is <= 1e-9, the objective
against IPOPT's at a tight tolerance (1e-12, no bound relaxation). SX kernels and, with
``--jit``, compiled kernels (a cached kernel directory; the first run compiles).
Run: ``python benchmarks/bench_tdgpm.py --rti [--jit] [--cases dive5,horizon12,dive8x5]
[--json]``.

``--profile``: where the time of the paper-mode dive goes (issue 20 point 3), SX kernels and
compiled kernels (a cached kernel directory), each in a fresh subprocess: (a) cold, both stages
(N = 5 then N = 20): the problem, each stage's build (its kernel derivatives apart) and solve
(IPOPT iterations; the NLP evaluations from CasADi's counters; the search direction, i.e. MUMPS,
from IPOPT's own timing statistics in a second, identical run); (b) the warm re-solve of the
N = 20 stage at 10.5 m from the 10 m solution, the same split. Then the cheap levers, each
against IPOPT's default in the same process: IPOPT options for the warm re-solve and for the
cold N = 20 stage (iterations, median CPU of 5 runs, t_f against the default and against a
tol 1e-12 solve), and ``expand`` of the Hessian. Run: ``python benchmarks/bench_tdgpm.py
--profile [--json]``.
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


BACKENDS_CASE = r'''
import json, resource, time
import numpy as np
from supercav.manoeuvres.dive import DiveConfig, dive_parameters, dive_problem, initial_guess
from supercav.vehicle import trim
from supercav.tdgpm import Mesh, Solver
be, case, segs, fmax = {be!r}, {case!r}, {segs!r}, {fmax!r}
_pt = time.process_time


def _cpu():  # this process and its children: a FATROP solve runs in a forked child
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return _pt() + ru.ru_utime + ru.ru_stime


time.process_time = _cpu
cfg = DiveConfig(depth=10.0)
tr = trim()
kw = dict(backend=be, fatrop_options={{"max_iter": fmax}})
def fine_mesh():
    return cfg.nodes[1] if segs == 1 else Mesh(breaks=tuple(np.linspace(0, 1, segs + 1)), nodes=5)
def info(sol):
    st = sol.stats
    return {{"it": sol.iterations, "backend": st.get("backend"), "ok": bool(sol.success),
            "fatrop_it": st.get("fatrop_iterations"), "fatrop_s": st.get("fatrop_time"),
            "fatrop_cpu": st.get("fatrop_cpu_s"),
            "fallback": st.get("fatrop_fallback")}}
out = {{}}
c0, w0 = time.process_time(), time.perf_counter()
prob = dive_problem(cfg, tr)
g0 = initial_guess(cfg, tr)
p0, p1 = dive_parameters(cfg, tr, 0), dive_parameters(cfg, tr, 1)
if case == "fine":
    coarse = Solver(prob, cfg.nodes[0], guess=g0, parameters=p0).solve(p0, guess=g0)
    c0, w0 = time.process_time(), time.perf_counter()
    S = Solver(prob, fine_mesh(), guess=coarse, parameters=p1, **kw)
    out["build"] = time.process_time() - c0
    c1 = time.process_time()
    sol = S.solve(p1, guess=coarse)
    out["solve"] = time.process_time() - c1
    out["stages"] = [info(sol)]
    out["n_w"] = S.transcription.n_w
else:
    S0 = Solver(prob, cfg.nodes[0], guess=g0, parameters=p0, **kw)
    a = S0.solve(p0, guess=g0)
    S1 = Solver(prob, fine_mesh(), guess=g0, parameters=p1, **kw)
    sol = S1.solve(p1, guess=a)
    out["stages"] = [info(a), info(sol)]
    if case == "warm":
        q = dict(p1, depth=10.5)
        c0, w0 = time.process_time(), time.perf_counter()
        sol = S1.solve(q, guess=sol)
        out["stages"] = [info(sol)]
out["cpu"] = time.process_time() - c0
out["wall"] = time.perf_counter() - w0
out["tf"] = float(sol.tf)
out["rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
'''


def backends_run(be: str, case: str, segs: int, fmax: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", SUPERCAV_JIT="0")
    code = BACKENDS_CASE.format(be=be, case=case, segs=segs, fmax=fmax)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def _backends_row(name, res, key="cpu"):
    i, f = res["ipopt"], res["fatrop"]
    ratio = f[key] / i[key] if i[key] > 0 else float("nan")
    its = lambda r: "+".join(str(s["it"]) for s in r["stages"])  # noqa: E731
    used = "/".join(s["backend"] or "?" for s in f["stages"])
    fat = "; ".join(f"{s['fallback']}" + (f", its CPU {s['fatrop_cpu']:.2f} s"
                                           if s.get("fatrop_cpu") is not None else "")
                    for s in f["stages"] if s.get("fallback"))
    return (f"| {name} | {1000 * i[key]:.0f} ms ({its(i)} it.) | {1000 * f[key]:.0f} ms "
            f"({its(f)} it., {used}) | {ratio:.2f} | {i['tf']:.10f} / {f['tf']:.10f} | "
            f"{fat or '-'} |")


def backends_main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="IPOPT against FATROP on the stage layout")
    ap.add_argument("--backends", action="store_true")
    ap.add_argument("--fatrop-iter", type=int, default=30)
    ap.add_argument("--segments", default="4,8,16,32")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    report = {}
    cases = [("(a) cold dive, both stages (paper mode)", "cold", 1),
             ("(b) warm re-solve 10 -> 10.5 m (final stage)", "warm", 1),
             ("(c) 160-node dive (32 x 5), both stages", "cold", 32)]
    cases += [(f"(d) fine stage, {s} x 5 nodes", "fine", s)
              for s in (int(v) for v in args.segments.split(","))]
    print("| case | IPOPT CPU | FATROP CPU (backend used) | ratio | t_f IPOPT / FATROP | "
          "FATROP part |")
    print("|---|---:|---:|---:|---|---|")
    for name, case, segs in cases:
        res = {be: backends_run(be, case, segs, args.fatrop_iter) for be in ("ipopt", "fatrop")}
        report[name] = res
        print(_backends_row(name, res), flush=True)
        if case == "fine":
            for be in ("ipopt", "fatrop"):
                r = res[be]
                st = r["stages"][0]
                fell = be == "fatrop" and st.get("fallback") and st.get("fatrop_it")
                per = (st["fatrop_cpu"] / st["fatrop_it"] if fell
                       else r["solve"] / max(st["it"], 1))
                print(f"|   {be}: n_w {r['n_w']}, build {1000 * r['build']:.0f} ms, solve "
                      f"{1000 * r['solve']:.0f} ms, {1000 * per:.1f} ms per "
                      f"{'FATROP ' if fell else ''}iteration, "
                      f"RSS {r['rss_mb']:.0f} MB | | | | | |", flush=True)
    if args.json:
        print(json.dumps(report, indent=1))
    return 0


RTI_CASE = r"""
import json, resource, statistics, time, warnings
import numpy as np
warnings.filterwarnings("ignore")
from supercav.manoeuvres.dive import DiveConfig, dive_parameters, dive_problem, initial_guess
from supercav.vehicle import trim
from supercav.tdgpm import Mesh, Solver
case, jit = {case!r}, {jit!r}
TIGHT = {{"ipopt.tol": 1e-12, "ipopt.bound_relax_factor": 0.0}}
cfg = DiveConfig(depth=10.0)
tr = trim()
prob = dive_problem(cfg, tr)
g0 = initial_guess(cfg, tr)
p0 = dive_parameters(cfg, tr, 0)
S0 = Solver(prob, cfg.nodes[0], guess=g0, parameters=p0, jit=jit)
coarse = S0.solve(p0, guess=g0)
if case == "dive5":
    S, p1 = S0, p0
else:
    mesh = {{"horizon12": 12, "dive20": cfg.nodes[1]}}.get(
        case, Mesh(breaks=tuple(np.linspace(0, 1, 9)), nodes=5))
    p1 = dive_parameters(cfg, tr, 1)
    S = Solver(prob, mesh, guess=coarse, parameters=p1, jit=jit,
               bound_states=(6, 7) if case.endswith("bs") else ())
ref = S.solve(p1, guess=coarse)
out = {{"case": case, "jit": jit, "n_w": S.transcription.n_w, "n_g": S.transcription.n_g,
        "ref_ok": bool(ref.success)}}
# (a) a drifting depth, one call per value
ip, rt, rt_eval, rt_qp, kkt, fails = [], [], [], [], [], 0
si, sr = ref, ref
for k in range(1, 21):
    q = dict(p1, depth=10.0 + 0.05 * k)
    c0 = time.process_time()
    si = S.solve(q, guess=si)
    ip.append(time.process_time() - c0)
    c0 = time.process_time()
    nr = S.rti(q, guess=sr)
    rt.append(time.process_time() - c0)
    st = nr.stats["rti"]
    rt_eval.append(st.cpu_eval); rt_qp.append(st.cpu_qp); kkt.append(st.kkt_residual)
    if nr.success:
        sr = nr
    else:
        fails += 1
final_q = dict(p1, depth=11.0)
tight = S.solve(final_q, guess=si, options=TIGHT)
out["a"] = {{"ipopt_med": statistics.median(ip), "ipopt_max": max(ip),
             "rti_med": statistics.median(rt), "rti_max": max(rt),
             "rti_eval_med": statistics.median(rt_eval), "rti_qp_med": statistics.median(rt_qp),
             "rti_failed": fails, "kkt_last": kkt[-1], "kkt_med": statistics.median(kkt),
             "rti_rel_obj": abs(sr.objective / tight.objective - 1),
             "ipopt_rel_obj": abs(si.objective / tight.objective - 1)}}
# (b) a jump 10 -> 10.5 m
q = dict(p1, depth=10.5)
tight = S.solve(q, guess=ref, options=TIGHT)
c0 = time.process_time()
w = S.solve(q, guess=ref)
cw = time.process_time() - c0
E = S.rti_engine
c0 = time.process_time()
it = E.iterate(q, guess=ref, tol=1e-9, max_steps=15)
cr = time.process_time() - c0
steps = it.stats.get("rti_steps", ())
out["b"] = {{"ipopt_cpu": cw, "ipopt_iter": w.iterations, "ipopt_ok": bool(w.success),
             "ipopt_rel_obj": abs(w.objective / tight.objective - 1),
             "rti_cpu": cr, "rti_steps": len(steps), "rti_status": it.status,
             "rti_rel_obj": abs(it.objective / tight.objective - 1),
             "rti_kkt": [s.kkt_residual for s in steps]}}
out["rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""


def _one_thread_run(code: str, jit: bool, cache: str | None) -> str:
    """stdout of ``code`` run in a fresh one-thread Python (the kernels compiled or not, the
    kernel cache ``cache``); its last line is the case's JSON."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", SUPERCAV_JIT="1" if jit else "0")
    if cache:
        env["SUPERCAV_CACHE"] = cache
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    return out.stdout


def _print_load_start():
    load = os.getloadavg()
    print(f"load average at start: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} "
          f"({os.cpu_count()} cores)")
    return load


def _finish(report: dict, as_json: bool, lead: str = "") -> int:
    """Print the load at the end (and the report as JSON with ``--json``)."""
    load = os.getloadavg()
    report["load_end"] = load
    print(f"{lead}load average at end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    if as_json:
        print(json.dumps(report, indent=1))
    return 0


def rti_run(case: str, jit: bool, cache: str | None) -> dict:
    stdout = _one_thread_run(RTI_CASE.format(case=case, jit=jit), jit, cache)
    return json.loads(stdout.strip().splitlines()[-1])


def rti_main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="real-time iteration against IPOPT's warm re-solve")
    ap.add_argument("--rti", action="store_true")
    ap.add_argument("--jit", action="store_true", help="also with compiled kernels")
    ap.add_argument("--cases", default="dive5,horizon12,dive8x5")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    report = {"load_start": _print_load_start()}
    variants = [False, True] if args.jit else [False]
    print("| NLP (n_w) | kernels | (a) IPOPT warm median / max | (a) RTI step median / max "
          "(eval, QP) | ratio (median) | RTI failed | (b) IPOPT warm | (b) RTI to 1e-9 | "
          "rel. objective vs tight IPOPT (b: IPOPT / RTI) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---|")
    for case in args.cases.split(","):
        for jit in variants:
            r = rti_run(case, jit, None)
            report[f"{case}{'_jit' if jit else ''}"] = r
            a, b = r["a"], r["b"]
            print(f"| {case} ({r['n_w']}) | {'compiled' if jit else 'SX'} | "
                  f"{1e3 * a['ipopt_med']:.1f} / {1e3 * a['ipopt_max']:.1f} ms | "
                  f"{1e3 * a['rti_med']:.1f} / {1e3 * a['rti_max']:.1f} ms "
                  f"({1e3 * a['rti_eval_med']:.1f}, {1e3 * a['rti_qp_med']:.1f}) | "
                  f"{a['rti_med'] / a['ipopt_med']:.2f} | {a['rti_failed']} / 20 | "
                  f"{1e3 * b['ipopt_cpu']:.1f} ms ({b['ipopt_iter']} it.) | "
                  f"{1e3 * b['rti_cpu']:.1f} ms ({b['rti_steps']} steps, {b['rti_status']}) | "
                  f"{b['ipopt_rel_obj']:.1e} / {b['rti_rel_obj']:.1e} |", flush=True)
    return _finish(report, args.json)



PROFILE_CASE = r"""
import json, statistics, sys, time, warnings
warnings.filterwarnings("ignore")
import supercav.tdgpm.kernels as K
derive = [0.0]
_orig = K._Unit._derive
def _timed(self):
    c = time.process_time(); r = _orig(self); derive[0] += time.process_time() - c; return r
K._Unit._derive = _timed
from supercav.manoeuvres.dive import DiveConfig, dive_parameters, dive_problem, initial_guess
from supercav.vehicle import trim
from supercav.tdgpm import Solver
jit, timing = {jit!r}, {timing!r}
T = time.process_time
EV = ("nlp_hess_l", "nlp_jac_g", "nlp_g", "nlp_f", "nlp_grad_f")
def evals(st):
    return {{k: [st.get("t_proc_" + k, 0.0), st.get("n_call_" + k, 0)] for k in EV}}
TS = {{"ipopt.print_timing_statistics": "yes", "ipopt.print_level": 3}} if timing else None
out = {{}}
c = T(); cfg = DiveConfig(depth=10.0, mesh="paper"); tr = trim()
prob = dive_problem(cfg, tr); g0 = initial_guess(cfg, tr)
p0, p1 = dive_parameters(cfg, tr, 0), dive_parameters(cfg, tr, 1)
out["problem"] = T() - c
sols = []
for k, (N, p, g) in enumerate(((cfg.nodes[0], p0, g0), (cfg.nodes[1], p1, None))):
    d0 = derive[0]; c = T()
    S = Solver(prob, N, guess=g0, parameters=p, jit=jit)
    build = T() - c
    c = T(); sol = S.solve(p, guess=g if g is not None else sols[-1][1], options=TS)
    solve = T() - c
    sols.append((S, sol))
    out[f"stage{{k + 1}}"] = {{"build": build, "derive": derive[0] - d0, "solve": solve,
                             "it": sol.iterations, "n_w": S.transcription.n_w,
                             "evals": evals(sol.stats), "tf": sol.tf}}
S1, b = sols[-1]
q = dict(p1, depth=10.5)
S1.solve(q, guess=b, options=TS)  # the warm IPOPT instance
ts = []
for _ in range(1 if timing else 5):
    c = T(); w = S1.solve(q, guess=b, options=TS); ts.append(T() - c)
out["warm"] = {{"solve": statistics.median(ts), "it": w.iterations, "evals": evals(w.stats),
               "tf": w.tf}}
if not timing:
    tight = S1.solve(q, guess=b, options={{"ipopt.tol": 1e-12}})
    S0 = sols[0][0]; a = sols[0][1]
    levers = {{}}
    warm_opts = {{"default": {{}}, "mu_init 1e-9": {{"ipopt.mu_init": 1e-9}},
                 "mu_init 1e-6": {{"ipopt.mu_init": 1e-6}},
                 "nlp_scaling_method none": {{"ipopt.nlp_scaling_method": "none"}},
                 "mumps_scaling 0, permuting 0": {{"ipopt.mumps_scaling": 0,
                                                   "ipopt.mumps_permuting_scaling": 0}},
                 "mumps_pivot_order 7 (auto)": {{"ipopt.mumps_pivot_order": 7}}}}
    for name, o in warm_opts.items():
        S1.solve(q, guess=b, options=o or None)
        tt = []
        for _ in range(5):
            c = T(); r = S1.solve(q, guess=b, options=o or None); tt.append(T() - c)
        levers["warm: " + name] = {{"cpu": statistics.median(tt), "it": r.iterations,
                                   "ok": bool(r.success), "tf": r.tf,
                                   "rel_default": abs(r.tf / w.tf - 1),
                                   "rel_tight": abs(r.tf / tight.tf - 1)}}
    cold_opts = {{"default": {{}}, "mu_init 1e-3": {{"ipopt.mu_init": 1e-3}},
                 "mu_init 1e-2, bound_push/frac 1e-3": {{"ipopt.mu_init": 1e-2,
                                                         "ipopt.bound_push": 1e-3,
                                                         "ipopt.bound_frac": 1e-3}},
                 "mu_init 1e-4, bound_push/frac 1e-5": {{"ipopt.mu_init": 1e-4,
                                                         "ipopt.bound_push": 1e-5,
                                                         "ipopt.bound_frac": 1e-5}},
                 "mu_strategy adaptive": {{"ipopt.mu_strategy": "adaptive"}}}}
    tight2 = S1.solve(p1, guess=a, options={{"ipopt.tol": 1e-12}})
    for name, o in cold_opts.items():
        S1.solve(p1, guess=a, options=o or None)
        tt = []
        for _ in range(3):
            c = T(); r = S1.solve(p1, guess=a, options=o or None); tt.append(T() - c)
        c1 = S0.solve(p0, guess=g0, options=o or None)
        levers["cold N = 20 stage: " + name] = {{
            "cpu": statistics.median(tt), "it": r.iterations, "ok": bool(r.success), "tf": r.tf,
            "rel_default": abs(r.tf / b.tf - 1), "rel_tight": abs(r.tf / tight2.tf - 1),
            "stage1_it": c1.iterations, "stage1_rel": abs(c1.tf / a.tf - 1)}}
    H = S1._derivs["hess_lag"]
    wv, lam, pv = b._extra["w"], b._extra["lam_g"], S1.ocp.parameter_values(p1)
    def per_call(f, n=20):
        f(wv, pv, 1.0, lam); c = T()
        for _ in range(n): f(wv, pv, 1.0, lam)
        return (T() - c) / n
    c = T(); He = H.expand(); t_exp = T() - c
    levers["expand"] = {{"hess_ms": 1e3 * per_call(H), "hess_expanded_ms": 1e3 * per_call(He),
                        "expand_ms": 1e3 * t_exp}}
    out["levers"] = levers
print(json.dumps(out))
"""

_TIMING_KEYS = ("OverallAlgorithm", "ComputeSearchDirection", "UpdateHessian",
                "Function Evaluations")


def _timing_blocks(text: str) -> list[dict]:
    """IPOPT's timing statistics blocks (CPU seconds) in the order of the solves."""
    blocks, cur = [], None
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("Timing Statistics"):
            cur = {}
            blocks.append(cur)
            continue
        if cur is None:
            continue
        for key in _TIMING_KEYS:
            if s.startswith(key + "."):
                cur[key] = float(s.split(":", 1)[1].split("(")[0])
    return blocks


def profile_run(jit: bool, timing: bool, cache: str | None) -> tuple[dict, list[dict]]:
    stdout = _one_thread_run(PROFILE_CASE.format(jit=jit, timing=timing), jit, cache)
    return json.loads(stdout.strip().splitlines()[-1]), _timing_blocks(stdout)


def profile_main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="where the dive's time goes, and the cheap levers")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    report = {"load_start": _print_load_start()}
    for jit in (False, True):
        label = "compiled" if jit else "SX"
        r, _ = profile_run(jit, False, None)
        _, blocks = profile_run(jit, True, None)
        report[label] = {"run": r, "ipopt_timing": blocks}
        ms_ = lambda v: f"{1e3 * v:.0f}"  # noqa: E731
        print(f"\n### {label} kernels\n")
        print(f"problem (trim, dynamics, guess): {ms_(r['problem'])} ms CPU")
        print("| part | CPU [ms] | iterations | NLP evaluations [ms] (Hessian: calls x ms) | "
              "IPOPT search direction (MUMPS) [ms] | rest [ms] |")
        print("|---|---:|---:|---|---:|---:|")
        total = r["problem"]
        for k, name in enumerate(("stage1", "stage2")):
            st = r[name]
            total += st["build"] + st["solve"]
            print(f"| {name} build (N = {5 if k == 0 else 20}, {st['n_w']} variables) | "
                  f"{ms_(st['build'])} | | kernel derivatives {ms_(st['derive'])} | | |")
        for k, name in enumerate(("stage1", "stage2", "warm")):
            st = r[name]
            ev = st["evals"]
            tev = sum(v[0] for v in ev.values())
            h = ev["nlp_hess_l"]
            # the blocks: stage 1, stage 2, the warm instance's first solve, the warm solve
            blk = blocks[-1 if name == "warm" else k] if len(blocks) >= 3 else {}
            sd = blk.get("ComputeSearchDirection", float("nan"))
            label2 = {"stage1": "stage1 solve", "stage2": "stage2 solve",
                      "warm": "warm re-solve 10 -> 10.5 m (N = 20)"}[name]
            print(f"| {label2} | {ms_(st['solve'])} | {st['it']} | {ms_(tev)} ({h[1]} x "
                  f"{1e3 * h[0] / max(h[1], 1):.2f}) | {ms_(sd)} | "
                  f"{ms_(st['solve'] - tev - sd)} |")
        print(f"| cold total (problem + both stages) | {ms_(total)} | | | | |")
        if "levers" in r:
            print("\n| lever | CPU [ms] | iterations | t_f vs default | t_f vs tol 1e-12 |")
            print("|---|---:|---:|---:|---:|")
            for name, v in r["levers"].items():
                if name == "expand":
                    continue
                extra = (f" (N = 5 stage: {v['stage1_it']} it., t_f {v['stage1_rel']:.1e})"
                         if "stage1_it" in v else "")
                print(f"| {name}{extra} | {ms_(v['cpu'])} | {v['it']} | {v['rel_default']:.1e} |"
                      f" {v['rel_tight']:.1e} |")
            e = r["levers"]["expand"]
            print(f"| expand the N = 20 Hessian | {e['hess_ms']:.2f} -> "
                  f"{e['hess_expanded_ms']:.2f} ms per call | | expand itself "
                  f"{e['expand_ms']:.0f} ms | |")
    return _finish(report, args.json, "\n")


def main(argv=None) -> int:
    if "--profile" in (sys.argv[1:] if argv is None else argv):
        return profile_main(argv)
    if "--rti" in (sys.argv[1:] if argv is None else argv):
        return rti_main(argv)
    if "--backends" in (sys.argv[1:] if argv is None else argv):
        return backends_main(argv)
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
