"""Benchmark: per-step solve time of the receding-horizon guidance (supercav.manoeuvres.guidance).

Runs the closed loop of the 20 m dive in a perturbed plant (default: mass +5 %, sigma +10 %,
0.3 m off depth, the issue's acceptance case) at the default horizon mesh and reports per
in-flight step (the pre-launch plan, made while the vehicle still flies level, is reported
apart): median, 95th percentile and max solve time [ms], wall clock AND CPU (process) time --
the machine is shared, so the CPU time is the number to compare with the target --, median IPOPT
iterations, failed steps, and the loop's end errors and time.

Baseline in the same run: the same case flown by the code of another git revision
(``--baseline-rev``; default ``git merge-base HEAD main``, the code this branch started from),
extracted with ``git archive`` into a temporary directory and run in a subprocess (wall clock
only when that code predates the CPU-time field). ``--mesh-baseline`` also flies a one-segment
horizon with N = 20 nodes (the dive's own final mesh) with the current code.

Run with one core: ``OMP_NUM_THREADS=1 python benchmarks/bench_guidance.py [--case offset]
[--baseline-rev REV | --no-baseline] [--mesh-baseline] [--step-budget S] [--json]``. The baseline
child runs with the same environment (set SUPERCAV_JIT=1 to compile its kernels too: older code
reads only that; the current loop compiles them by default, ``GuidanceConfig.jit``).
Targets (issue 21, CPU per in-flight step, 50 ms period, one core): median <= 10 ms, 99th
percentile <= 40 ms, max <= 50 ms; each row says which hold. ``--step-budget 0.05`` runs the
loop under that deadline (the predictive iteration cap, and the fallback when a step runs out of
time): the step's CPU time is then bounded by the budget plus one IPOPT iteration at most.

``--anytime 0.04 [--runs 4]``: the real-time comparison of docs/guidance.md section 4 - the
acceptance case and runs 0..runs-1 of ``dive_campaign(20.0, seed=1)``, each with no step budget
(the default loop: the baseline, in the same run) and with the budget and the anytime re-solve;
per run the status, end errors, time / plant optimum, the in-flight steps converged / continued
/ without a plan, the solve's and the whole period's CPU median / p95 / p99 / max; then the
totals and the ratio of the median period CPU (no budget / budget).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if not os.environ.get("SUPERCAV_BENCH_CHILD"):  # a baseline child runs the code of PYTHONPATH
    sys.path.insert(0, str(ROOT / "src"))

# (the shim supercav.manoeuvres.guidance: a baseline revision from before the guidance package
# has the same names there)
from supercav.manoeuvres.dive import DiveConfig, DivePlanner  # noqa: E402
from supercav.manoeuvres.guidance import GuidanceConfig, run_guidance  # noqa: E402

CASES = {
    "acceptance": {"mass": 0.05, "sigma": 0.10, "offset_depth_m": 0.3},
    "offset": {"offset_depth_m": 0.3},
}


def _q(a) -> dict:
    a = np.asarray(a, dtype=float) * 1e3
    if not a.size or np.all(np.isnan(a)):
        return {"median": None, "p95": None, "p99": None, "max": None}
    return {"median": round(float(np.median(a))), "p95": round(float(np.percentile(a, 95))),
            "p99": round(float(np.percentile(a, 99))), "max": round(float(np.max(a)))}


#: ms, the issue's CPU targets per in-flight step
TARGETS = {"median": 10, "p99": 40, "max": 50}


def _targets(cpu: dict) -> dict:
    return {k: (None if cpu.get(k) is None else bool(cpu[k] <= v)) for k, v in TARGETS.items()}


def _row(name: str, r) -> dict:
    wall = r.solve_times[1:]
    cpu = np.array([getattr(s, "solve_cpu_s", float("nan")) for s in r.steps[1:]])
    its = [s.iterations for s in r.steps[1:]]
    s = r.summary()
    cpu_q = _q(cpu)
    extra = {}
    if "fallback_steps" in s:  # the code of this branch (a baseline may predate these)
        a = s["actuators"]
        extra = {"fallback_steps": s["fallback_steps"],
                 "max_command_deg": [round(v, 3) for v in a["max_command_deg"]],
                 "max_command_rate_degps": [round(v, 2) for v in a["max_command_rate_degps"]],
                 "max_flown_rate_degps": [round(v, 2) for v in a["max_flown_rate_degps"]],
                 "plant_time_ratio": round(s["plant_time_ratio"], 4),
                 "message": s["message"]}
    return {"mesh": name, "steps": len(wall), "failed": s["failed_steps"], **extra,
            "cpu_targets_met": _targets(cpu_q),
            "prelaunch_ms": round(float(r.solve_times[0] * 1e3)),
            "wall_ms": _q(wall), "cpu_ms": cpu_q,
            "median_iterations": float(np.median(its)), "max_iterations": int(np.max(its)),
            "status": s["status"], "final_time_s": round(s["final_time_s"], 4),
            "time_ratio": round(s["time_ratio"], 4),
            "depth_error_m": round(s["depth_error_m"], 4),
            "pitch_error_deg": round(s["pitch_error_deg"], 3),
            "deflection_error_deg": round(s["deflection_error_deg"], 3),
            "open_loop_depth_error_m": round(s["open_loop"]["depth_error_m"], 3)}


def _baseline(rev: str, case: str, budget: float | None = None) -> dict:
    """The same case with the code of git revision ``rev`` (subprocess, temp dir)."""
    with tempfile.TemporaryDirectory() as tmp:
        arc = Path(tmp) / "src.tar"
        subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(arc), rev, "src"],
                       check=True)
        with tarfile.open(arc) as tf:
            tf.extractall(tmp, filter="data")
        env = dict(os.environ, PYTHONPATH=str(Path(tmp) / "src"), SUPERCAV_BENCH_CHILD="1")
        extra = [] if budget is None else ["--step-budget", str(budget)]
        out = subprocess.run([sys.executable, __file__, "--case", case, "--no-baseline",
                              "--json", "--label", f"baseline: revision {rev}", *extra],
                             env=env, capture_output=True, text=True, check=True,
                             cwd=tmp)
        return json.loads(out.stdout)["rows"][0]


def _anytime_row(name: str, budget, r) -> dict:
    """One row of the real-time comparison (``--anytime``): status, end errors, time against
    the plant optimum, the in-flight steps by kind, the step's CPU (the solve; and the whole
    period's computation, measure to command) median / p99 / max [ms]."""
    s = r.summary()
    period = [st.step_cpu_s for st in r.steps[1:]]
    return {"case": name, "budget_s": budget, "status": s["status"],
            "depth_error_m": round(s["depth_error_m"], 4),
            "pitch_error_deg": round(s["pitch_error_deg"], 3),
            "deflection_error_deg": round(s["deflection_error_deg"], 3),
            "plant_time_ratio": None if not np.isfinite(s["plant_time_ratio"])
            else round(s["plant_time_ratio"], 4),
            "steps": s["steps"] - 1, "converged": s["converged_steps"],
            "continued": s["continued_steps"], "fallback": s["no_plan_steps"],
            "solve_cpu_ms": _q([st.solve_cpu_s for st in r.steps[1:]]),
            "period_cpu_ms": _q(period), "cpu_targets_met": _targets(_q(period)),
            "message": s["message"][:160]}


def anytime_table(budget: float, runs: int = 4, seed: int = 1, out=None) -> list[dict]:
    """The real-time comparison of docs/guidance.md section 4: the acceptance case and runs
    0..runs-1 of ``dive_campaign(20.0, seed=seed)`` (the issue's distributions and noise), each
    flown with no step budget (the default) and with ``max_step_cpu_s = budget`` (the anytime
    re-solve), the same plant oracle for both. Rows printed as they come (``out``)."""
    from supercav.guidance.campaign import _config_for, _nominal, dive_campaign, draw
    from supercav.guidance.loop import plant_minimum_time

    cases = []
    dive = DiveConfig(depth=20.0)
    cases.append(("acceptance", dive, DivePlanner(dive).solve(),
                  GuidanceConfig(**CASES["acceptance"], open_loop_replay=False)))
    spec = dive_campaign(20.0, runs=runs, seed=seed)
    cdive, cnom = _nominal(spec)
    for i in range(runs):
        cases.append((f"campaign seed {seed} run {i}", cdive, cnom,
                      replace(_config_for(spec, draw(spec, i)), open_loop_replay=False)))
    rows = []
    for name, dv, nom, g in cases:
        t_plant = plant_minimum_time(dv, g)
        for b in (None, budget):
            r = run_guidance(dv, replace(g, max_step_cpu_s=b), nominal=nom, plant_time=t_plant)
            rows.append(_anytime_row(name, b, r))
            if out is not None:
                print(json.dumps(rows[-1]), file=out, flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", choices=sorted(CASES), default="acceptance")
    ap.add_argument("--baseline-rev", default=None)
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--mesh-baseline", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--label", default="current code, default horizon mesh")
    ap.add_argument("--step-budget", type=float, default=None,
                    help="max_step_cpu_s of the loop (CPU budget per step), also for the baseline")
    ap.add_argument("--anytime", type=float, default=None, metavar="BUDGET",
                    help="the real-time comparison: the acceptance case and campaign runs "
                         "without a step budget and with this one (the anytime re-solve)")
    ap.add_argument("--runs", type=int, default=4, help="campaign runs of --anytime")
    args = ap.parse_args()
    if args.anytime is not None:
        rows = anytime_table(args.anytime, args.runs, out=sys.stdout)
        _anytime_summary(rows, args.anytime)
        return 0
    if os.environ.get("OMP_NUM_THREADS") != "1":
        print("note: run with OMP_NUM_THREADS=1 for one-core numbers", file=sys.stderr)
    dive = DiveConfig(depth=20.0)
    nominal = DivePlanner(dive).solve()
    base = GuidanceConfig(**CASES[args.case])
    if args.step_budget is not None:
        base = replace(base, max_step_cpu_s=args.step_budget)
    rows = [_row(args.label, run_guidance(dive, base, nominal=nominal))]
    if args.mesh_baseline:
        one = replace(base, nodes=20, breaks=(0.0, 1.0))
        rows.append(_row("current code, 1 segment x 20 nodes", run_guidance(dive, one,
                                                                             nominal=nominal)))
    if not args.no_baseline:
        rev = args.baseline_rev or subprocess.run(
            ["git", "-C", str(ROOT), "merge-base", "HEAD", "main"], check=True,
            capture_output=True, text=True).stdout.strip()
        rows.append(_baseline(rev, args.case, args.step_budget))
    if args.json:
        print(json.dumps({"case": args.case, "ipopt_tol": base.ipopt_tol, "rows": rows}))
        return 0
    print(f"case {args.case}: {CASES[args.case]}; IPOPT tol {base.ipopt_tol:g}; "
          f"period {base.period:g} s")
    for r in rows:
        print(json.dumps(r))
    if not args.no_baseline:
        a, b = rows[0]["wall_ms"]["median"], rows[-1]["wall_ms"]["median"]
        print(f"median wall ratio baseline / current: {b / a:.1f}")
    return 0


def _anytime_summary(rows: list[dict], budget: float) -> None:
    """The totals of :func:`anytime_table` per budget, with the ratio of the median period CPU
    (no budget / budget, the same run: the baseline is the default loop)."""
    for b in (None, budget):
        sel = [r for r in rows if r["budget_s"] == b]
        med = [r["period_cpu_ms"]["median"] for r in sel]
        print(json.dumps({"budget_s": b, "runs": len(sel),
                          "reached": sum(r["status"] == "reached" for r in sel),
                          "end_within_0.1m_0.2deg": sum(
                              abs(r["depth_error_m"]) < 0.1 and abs(r["pitch_error_deg"]) < 0.2
                              for r in sel),
                          "converged": sum(r["converged"] for r in sel),
                          "continued": sum(r["continued"] for r in sel),
                          "fallback": sum(r["fallback"] for r in sel),
                          "worst_period_cpu_max_ms": max(r["period_cpu_ms"]["max"] or 0
                                                         for r in sel),
                          "median_of_median_period_cpu_ms": float(np.median(med))}))
    base = [r["period_cpu_ms"]["median"] for r in rows if r["budget_s"] is None]
    cur = [r["period_cpu_ms"]["median"] for r in rows if r["budget_s"] == budget]
    print(f"median period CPU ratio, no budget / budget {budget:g} s (same run): "
          f"{float(np.median(base)) / max(float(np.median(cur)), 1e-9):.2f}")


if __name__ == "__main__":
    sys.exit(main())
