"""Closed-loop guidance figures and tables for docs/guidance.md.

1. The 20 m dive in a plant with mass +5 %, sigma +10 %, starting 0.3 m deep (the issue's
   acceptance case), and the same with a 200 N vertical force pulse for 0.2 s mid-dive and seeded
   measurement noise: closed loop vs open loop vs nominal plan, and the per-step solve times.
2. Delay-aware against quasi-steady (memoryless) planner in the loop on the 10 m dive with 3 deg
   deflection and angle-of-attack bounds (docs/reproduction.md section 5: the manoeuvre that
   planes), plant with mass +5 %: end errors and transom immersion.

Run: ``PYTHONPATH=src OMP_NUM_THREADS=1 python examples/guidance.py [--out docs/figures]``.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

from supercav import plots
from supercav.guidance import ForcePulse, GuidanceConfig, run_guidance
from supercav.manoeuvres.dive import DiveBounds, DiveConfig, DivePlanner

_DEG = math.pi / 180.0
KEYS = ("status", "final_time_s", "time_ratio", "depth_error_m", "pitch_error_deg",
        "deflection_error_deg", "max_immersion_m", "steps", "failed_steps")


def _line(name, s):
    row = {k: (round(s[k], 4) if isinstance(s[k], float) else s[k]) for k in KEYS}
    row["open_loop_depth_error_m"] = round(s["open_loop"]["depth_error_m"], 3)
    row["open_loop_pitch_error_deg"] = round(s["open_loop"]["pitch_error_deg"], 3)
    row["step_solve_ms"] = {k: round(v * 1e3) for k, v in s["step_solve_s"].items()}
    print(name, json.dumps(row))
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs/figures")
    ap.add_argument("--skip-comparison", action="store_true")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    dive = DiveConfig(depth=20.0)
    nominal = DivePlanner(dive).solve()
    acc = GuidanceConfig(mass=0.05, sigma=0.10, offset_depth_m=0.3)
    r = run_guidance(dive, acc, nominal=nominal)
    _line("acceptance", r.summary())
    plots.guidance_figure(r).savefig(out / "guidance_20m_mismatch.png", dpi=110)
    plots.guidance_solve_time_figure(r).savefig(out / "guidance_solve_times.png", dpi=110)

    dist = replace(acc, disturbances=(ForcePulse(1.5, 0.2, 200.0),), noise_depth_m=1e-3,
                   noise_speed_mps=0.01, noise_angle_deg=0.01, noise_rate_degps=0.05, seed=1)
    r2 = run_guidance(dive, dist, nominal=nominal)
    _line("disturbance+noise", r2.summary())
    plots.guidance_figure(r2).savefig(out / "guidance_20m_disturbance.png", dpi=110)

    if args.skip_comparison:
        return
    wide = DiveBounds(delta_N_max=3 * _DEG, delta_F_max=3 * _DEG, alpha_max=3 * _DEG)
    d10 = DiveConfig(depth=10.0, bounds=wide)
    nom10 = DivePlanner(d10).solve()
    g = GuidanceConfig(mass=0.05)
    rd = run_guidance(d10, g, nominal=nom10)
    rq = run_guidance(d10, replace(g, cavity="quasi-steady"), nominal=nom10)
    _line("10m-3deg delayed", rd.summary())
    _line("10m-3deg quasi-steady", rq.summary())
    plots.guidance_comparison_figure([rd, rq], ["delay-aware planner", "quasi-steady planner"]
                                     ).savefig(out / "guidance_delay_vs_quasi.png", dpi=110)


if __name__ == "__main__":
    main()
