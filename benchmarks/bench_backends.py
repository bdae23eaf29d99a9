"""Benchmark of the solver backends (issue 20 point 4): IPOPT (the default) against FATROP on the
stage layout (docs/tdgpm.md, "Stage layout and backends"), every number measured in this run.

(a) the paper-mode 10 m dive cold, both stages (N = 5 then N = 20, one segment each): build +
    solve; (b) a warm re-solve of its final stage at 10.5 m from the 10 m solution; (c) the
    160-node dive (N = 5, then 32 segments x 5 nodes), cold, both stages; (d) the fine stage
    alone on 4, 8, 16, 32 segments x 5 nodes from the N = 5 solution: build, solve, iterations,
    CPU per iteration, peak RSS.

Each case runs in a fresh subprocess with one BLAS/OpenMP thread; CPU seconds of that process
(``process_time``) and wall seconds. FATROP runs with at most ``--fatrop-iter`` iterations; a
FATROP solve that does not converge falls back to IPOPT (the engine's behaviour) and its time
includes both; the FATROP part is reported apart (its own ``time_total`` and iterations).
Run: ``python benchmarks/bench_backends.py [--fatrop-iter 30] [--segments 4,8,16,32] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CASE = r'''
import json, resource, time
import numpy as np
from supercav.manoeuvres.dive import DiveConfig, dive_parameters, dive_problem, initial_guess
from supercav.vehicle import trim
from supercav.tdgpm import Mesh, Solver
be, case, segs, fmax = {be!r}, {case!r}, {segs!r}, {fmax!r}
cfg = DiveConfig(depth=10.0)
tr = trim()
kw = dict(backend=be, fatrop_options={{"max_iter": fmax}})
def fine_mesh():
    return cfg.nodes[1] if segs == 1 else Mesh(breaks=tuple(np.linspace(0, 1, segs + 1)), nodes=5)
def info(sol):
    st = sol.stats
    return {{"it": sol.iterations, "backend": st.get("backend"), "ok": bool(sol.success),
            "fatrop_it": st.get("fatrop_iterations"), "fatrop_s": st.get("fatrop_time"),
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


def run(be: str, case: str, segs: int, fmax: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", SUPERCAV_JIT="0")
    code = CASE.format(be=be, case=case, segs=segs, fmax=fmax)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def _row(name, res, key="cpu"):
    i, f = res["ipopt"], res["fatrop"]
    ratio = f[key] / i[key] if i[key] > 0 else float("nan")
    its = lambda r: "+".join(str(s["it"]) for s in r["stages"])  # noqa: E731
    used = "/".join(s["backend"] or "?" for s in f["stages"])
    fat = "; ".join(f"FATROP {s['fatrop_it']} it. in {s['fatrop_s']:.2f} s, not converged"
                    for s in f["stages"] if s.get("fallback"))
    return (f"| {name} | {1000 * i[key]:.0f} ms ({its(i)} it.) | {1000 * f[key]:.0f} ms "
            f"({its(f)} it., {used}) | {ratio:.2f} | {i['tf']:.10f} / {f['tf']:.10f} | "
            f"{fat or '-'} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
        res = {be: run(be, case, segs, args.fatrop_iter) for be in ("ipopt", "fatrop")}
        report[name] = res
        print(_row(name, res), flush=True)
        if case == "fine":
            for be in ("ipopt", "fatrop"):
                r = res[be]
                st = r["stages"][0]
                per = (st["fatrop_s"] / st["fatrop_it"] if be == "fatrop" and st.get("fallback")
                       else r["solve"] / max(st["it"], 1))
                print(f"|   {be}: n_w {r['n_w']}, build {1000 * r['build']:.0f} ms, solve "
                      f"{1000 * r['solve']:.0f} ms, {1000 * per:.1f} ms per "
                      f"{'FATROP ' if be == 'fatrop' and st.get('fallback') else ''}iteration, "
                      f"RSS {r['rss_mb']:.0f} MB | | | | | |", flush=True)
    if args.json:
        print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
