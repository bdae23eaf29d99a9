"""Reproduce the paper's section 4 and print the numbers of docs/reproduction.md.

Trim; the 10 m and 20 m minimum-time dives in both formulations (rate-limited deflections as
states, and plain box bounds on the deflections), each verified by forward simulation; the effect
of the number m of cavity samples; and the quasi-steady (memoryless) cavity solution replayed in
the delay model -- all in paper mode (``mesh = "paper"``: N = 5 then N = 20, bounds at the nodes, as
the paper and docs/reproduction.md section 1) -- and the default ``segments`` mesh beside it
(section 10). The figures of docs/reproduction.md are drawn by ``python examples/figures.py --only
reproduction`` (the one figure script). Run: python examples/reproduce.py
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import replace

from supercav.manoeuvres.dive import DiveConfig, solve_dive
from supercav.manoeuvres.verify import verify_dive
from supercav.vehicle import trim

DEG = 180.0 / math.pi
PAPER = {10.0: (2.29, 193.8), 20.0: (3.27, 276.0)}  # paper section 4: t_f [s], x [m]


def row(label, r, v=None):
    s = r.summary()
    out = {"case": label, "status": s["status"], "t_f_s": round(s["final_time_s"], 4),
           "x_m": round(s["horizontal_distance_m"], 2),
           "max_pitch_deg": round(s["max_pitch_deg"], 3),
           "V_f_mps": round(s["final_speed_mps"], 3),
           "stages": [(st["nodes"], st["iterations"], round(st["build_time_s"], 2),
                       round(st["solve_time_s"], 2), round(st["final_time_s"], 4))
                      for st in s["stages"]]}
    if v is not None:
        out.update(depth_err_m=round(v.depth_error_m, 4), pitch_err_deg=round(v.pitch_error_deg, 4),
                   speed_err_rel=float(f"{v.speed_error_rel:.2e}"),
                   local_defect_max=[float(f"{d:.2e}") for d in v.local_defect_max],
                   max_h0_sim_mm=round(1000 * v.max_h0_simulated_m, 3),
                   max_h0_colloc_mm=round(1000 * v.max_h0_collocated_fine_m, 3),
                   growth_rate_per_s=round(v.growth_rate_per_s, 3))
    print(json.dumps(out), flush=True)
    return out


def main(argv=None) -> int:
    tr = trim()
    print(json.dumps({"trim": {"thrust_N": tr.thrust, "delta_N_deg": tr.delta_N * DEG,
                               "delta_F_deg": tr.delta_F * DEG,
                               "residual_max": tr.residual_max}}), flush=True)
    for depth in (10.0, 20.0):
        for form in ("rate", "box"):
            cfg = DiveConfig(depth=depth, formulation=form, mesh="paper")
            r = solve_dive(cfg, tr)
            v = verify_dive(r) if r.success else None
            row(f"{depth:g} m {form}", r, v)
            # N = 5 stage alone, verified (the issue asks for both stages' mismatch)
            r5 = replace(r, stages=r.stages[:1], nodes_used=r.nodes_used[:1])
            row(f"{depth:g} m {form} N=5 only", r5, verify_dive(r5) if r5.success else None)
    for m in (6, 24):
        r = solve_dive(DiveConfig(depth=10.0, samples=m, mesh="paper"), tr)
        row(f"10 m rate m={m}", r)
    for depth in (10.0, 20.0):
        q = solve_dive(DiveConfig(depth=depth, cavity="quasi-steady", mesh="paper"), tr)
        vq = verify_dive(q, local=False) if q.success else None  # replayed in the DELAY model
        row(f"{depth:g} m quasi-steady cavity, replayed in the delay model", q, vq)
    for depth in (10.0, 20.0):  # the default mesh (segments, bounds between the nodes)
        r = solve_dive(DiveConfig(depth=depth), tr)
        row(f"{depth:g} m rate, default segments mesh", r, verify_dive(r) if r.success else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
