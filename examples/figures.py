"""Regenerate the figures of docs/figures that are drawn from results (issue 22).

- the dive: ``dive_trajectory.png`` (the 10 m and 20 m paper-mode dives, depth positive down)
  and the figures every run writes, for the default 10 m dive: ``result_dive_trajectory.png``,
  ``result_dive_states.png``, ``result_dive_controls.png`` (its between-node rate overshoot
  marked), ``result_dive_cavity.png``;
- every built-in spec of examples/manoeuvres/ (climb, s_manoeuvre, obstacle, no_contact,
  speed_change; planing with ``--planing``, about 10 minutes of CPU): ``result_<name>_*.png``,
  and the overviews ``manoeuvre_paths.png`` (climb, S, obstacle), ``manoeuvre_speed_change.png``
  and, with ``--planing``, ``manoeuvre_contact.png`` (no_contact and planing);
- ``simulate_fin_step.png``: `supercav simulate`'s flight from level trim with a 0.2 deg fin
  step at 0.5 s;
- with ``--animate``: ``dive_animation.gif`` (the 10 m dive).

Prints each result's status and final time. Run from the repository root:
``PYTHONPATH=src OMP_NUM_THREADS=1 python examples/figures.py [--out docs/figures] [--planing]
[--only dive|manoeuvres|simulate]``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from supercav import plots

ROOT = Path(__file__).resolve().parents[1]
SPECS = ("climb", "s_manoeuvre", "obstacle", "no_contact", "speed_change")


def _write(figures: dict, out: Path, prefix: str, skip=()) -> None:
    for name, write in figures.items():
        if name in skip:
            continue
        write(out / f"{prefix}_{name}")


def dive_figures(out: Path, animate: bool = False) -> None:
    from supercav.manoeuvres.dive import DiveConfig, solve_dive

    d10, d20 = solve_dive(DiveConfig(depth=10.0)), solve_dive(DiveConfig(depth=20.0))
    for r in (d10, d20):
        print(f"dive {r.config.depth:g} m: {r.solver_status}, t_f = {float(r.solution.tf):.4f} s,"
              f" bound violation between the nodes {100 * r.bound_violation():.2f} %",
              flush=True)
    plots.save_figure(plots.trajectory_figure([d10, d20]), out / "dive_trajectory.png")
    _write(plots.result_figures(d10), out, "result_dive")
    if animate:
        from supercav.animation import animate as _animate

        _animate(d10, out / "dive_animation.gif")


def manoeuvre_figures(out: Path, planing: bool = False) -> None:
    from supercav.manoeuvres.library import plan
    from supercav.manoeuvres.spec import load_spec

    results = {}

    def one(name):
        res = plan(load_spec(ROOT / "examples" / "manoeuvres" / f"{name}.toml"))
        print(f"{name}: {res.solver_status}, t_f = {float(res.solution.tf):.4f} s, constraint "
              f"violation {100 * res.constraint_violation_max():.2f} %", flush=True)
        results[name] = res
        _write(plots.result_figures(res), out, f"result_{name}", skip=("cavity.png",))

    for name in SPECS:
        one(name)
    plots.save_figure(plots.manoeuvre_figure([results[n] for n in
                                              ("climb", "s_manoeuvre", "obstacle")]),
                      out / "manoeuvre_paths.png")
    plots.save_figure(plots.thrust_figure([results["speed_change"]]),
                      out / "manoeuvre_speed_change.png")
    if planing:  # last: about 10 minutes of CPU
        one("planing")
        plots.save_figure(plots.manoeuvre_figure([results["no_contact"], results["planing"]]),
                          out / "manoeuvre_contact.png")


def simulate_figure(out: Path) -> None:
    from supercav.manoeuvres.config import DiveBounds
    from supercav.manoeuvres.flight import simulate_from_trim

    _, res = simulate_from_trim(duration=2.0, d_delta_F=math.radians(0.2), step_time=0.5)
    print(f"simulate: {res.message}", flush=True)
    plots.save_figure(plots.simulation_figure(
        res, bounds=DiveBounds(), title="Forward simulation from level trim: +0.2° fin step at "
        "0.5 s (open loop)"), out / "simulate_fin_step.png")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures"))
    ap.add_argument("--planing", action="store_true", help="also plan planing.toml (~10 min)")
    ap.add_argument("--animate", action="store_true", help="also write dive_animation.gif")
    ap.add_argument("--only", choices=("dive", "manoeuvres", "simulate"), default=None)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.only in (None, "dive"):
        dive_figures(out, args.animate)
    if args.only in (None, "simulate"):
        simulate_figure(out)
    if args.only in (None, "manoeuvres"):
        manoeuvre_figures(out, args.planing)


if __name__ == "__main__":
    main()
