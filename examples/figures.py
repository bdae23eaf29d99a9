"""Regenerate every figure of docs/figures by one script (issue 22).

Sections (``--only`` one of them; each heavy result is computed once and reused):

- ``dive``: ``dive_trajectory.png`` (the 10 m and 20 m dives in paper mode, the method of
  docs/reproduction.md section 1; depth positive down) and the figures every run writes, for
  the default (``segments``) 10 m dive: ``result_dive_trajectory.png``,
  ``result_dive_states.png``, ``result_dive_controls.png`` (its between-node rate overshoot
  marked), ``result_dive_cavity.png``; with ``--animate`` ``dive_animation.gif``;
- ``reproduction`` (docs/reproduction.md section 1, paper mode; the dive section's 10 / 20 m
  dives reused): ``dive_{pitch,cavitator,fins}.png``, ``dive_{cavitator,fins}_box.png``
  (box formulation), ``dive_pitch_quasi_steady.png``, ``dive_delay_effect_{10,20}m.png``
  (both optima replayed in the delay model);
- ``manoeuvres``: every built-in spec of examples/manoeuvres/ (climb, s_manoeuvre, obstacle,
  no_contact, speed_change; planing with ``--planing``, about 10 minutes of CPU):
  ``result_<name>_*.png``, and the overviews ``manoeuvre_paths.png`` (climb, S, obstacle),
  ``manoeuvre_speed_change.png`` and, with ``--planing``, ``manoeuvre_contact.png``;
- ``simulate``: ``simulate_fin_step.png``, `supercav simulate`'s flight from level trim with a
  0.2 deg fin step at 0.5 s;
- ``sweep``: ``sweep_{time,pitch,planing,status}.png`` of examples/sweep_envelope.toml (20
  paper-mode dives on ``--workers`` Dask workers), or of a finished sweep folder
  (``--sweep-from DIR``, no solve);
- ``guidance`` (docs/guidance.md; examples/guidance.py's runs on the paper-mode dive that
  `supercav guide` flies, the 20 m one reused as the nominal plan):
  ``guidance_20m_mismatch.png``, ``guidance_solve_times.png``,
  ``guidance_20m_disturbance.png``, ``guidance_delay_vs_quasi.png``;
- ``campaign``: ``guidance_campaign_{end_errors,time_ratio,step_times}.png`` by
  guidance.campaign's public functions, of a finished campaign folder (``--campaign-from
  DIR``, no flight) or of a tiny campaign flown here (``--campaign-runs N`` runs of the 10 m
  dive with the issue's distributions, into ``--campaign-out``);
- ``tdgpm``: ``tdgpm_convergence.png`` (examples/tdgpm_convergence.py).

Every figure is written atomically with the usual file mode (plots.save_figure). Prints each
result's status. Run from the repository root: ``PYTHONPATH=src OMP_NUM_THREADS=1 python
examples/figures.py [--out docs/figures] [--only SECTION] [--planing] [--animate]
[--sweep-from DIR] [--campaign-from DIR | --campaign-runs N]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import tempfile
from pathlib import Path

from supercav import plots
from supercav.io import write_bytes_atomic

ROOT = Path(__file__).resolve().parents[1]
SPECS = ("climb", "s_manoeuvre", "obstacle", "no_contact", "speed_change")
SECTIONS = ("dive", "reproduction", "manoeuvres", "simulate", "sweep", "guidance", "campaign",
            "tdgpm")
#: results shared between the sections (each solved once)
_DIVES: dict = {}


def _dive(depth: float, **kw):
    """The dive of ``DiveConfig(depth=depth, **kw)``, solved once per run of this script."""
    from supercav.manoeuvres.dive import DiveConfig, solve_dive

    key = (depth, tuple(sorted(kw.items())))
    if key not in _DIVES:
        r = solve_dive(DiveConfig(depth=depth, **kw))
        print(f"dive {depth:g} m {kw or ''}: {r.solver_status}, t_f = "
              f"{float(r.solution.tf):.4f} s, bound violation between the nodes "
              f"{100 * r.bound_violation():.2f} %", flush=True)
        _DIVES[key] = r
    return _DIVES[key]


def _write(figures: dict, out: Path, prefix: str, skip=()) -> None:
    for name, write in figures.items():
        if name in skip:
            continue
        write(out / f"{prefix}_{name}")


def dive_figures(out: Path, animate: bool = False) -> None:
    plots.save_figure(plots.trajectory_figure([_dive(10.0, mesh="paper"),
                                               _dive(20.0, mesh="paper")]),
                      out / "dive_trajectory.png")
    d10 = _dive(10.0)  # the default dive (segments mesh): what `supercav dive` writes
    _write(plots.result_figures(d10), out, "result_dive")
    if animate:
        from supercav.animation import animate as _animate

        _animate(d10, out / "dive_animation.gif")


def reproduction_figures(out: Path) -> None:
    """The figures of docs/reproduction.md section 1 (examples/reproduce.py's), paper mode."""
    from supercav.manoeuvres.verify import verify_dive

    rate = [_dive(10.0, mesh="paper"), _dive(20.0, mesh="paper")]
    box = [_dive(d, formulation="box", mesh="paper") for d in (10.0, 20.0)]
    quasi = [_dive(d, cavity="quasi-steady", mesh="paper") for d in (10.0, 20.0)]
    for name, fn in (("pitch", plots.pitch_figure), ("cavitator", plots.cavitator_figure),
                     ("fins", plots.fin_figure)):
        plots.save_figure(fn(rate), out / f"dive_{name}.png")
    plots.save_figure(plots.cavitator_figure(box), out / "dive_cavitator_box.png")
    plots.save_figure(plots.fin_figure(box), out / "dive_fins_box.png")
    plots.save_figure(plots.pitch_figure([rate[0], quasi[0]],
                                         labels=["delayed cavity", "quasi-steady cavity"]),
                      out / "dive_pitch_quasi_steady.png")
    for r, q in zip(rate, quasi, strict=True):
        if not (r.success and q.success):
            print(f"dive_delay_effect_{r.config.depth:g}m.png: not drawn (a dive failed)")
            continue
        vs = [verify_dive(r), verify_dive(q, local=False)]  # both replayed in the delay model
        plots.save_figure(plots.replay_figure(vs, labels=["delay-aware optimum",
                                                          "quasi-steady optimum"]),
                          out / f"dive_delay_effect_{r.config.depth:g}m.png")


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


def sweep_figures(out: Path, sweep_from: str | None = None, workers: int = 1,
                  sweep_out: str | None = None) -> None:
    """The envelope sweep's maps (docs/sweep.md), as `supercav sweep --plot` draws them; the
    sweep's rows are kept in ``sweep_out`` (default: a temporary folder, named)."""
    from supercav import sweep

    if sweep_from is not None:
        table = sweep.read_results(sweep_from)
    else:
        folder = Path(sweep_out or tempfile.mkdtemp(prefix="sweep-"))
        table = sweep.run(ROOT / "examples" / "sweep_envelope.toml", workers=workers,
                          out=folder)
        print(f"sweep rows in {folder}", flush=True)
    rows = table.to_pylist()
    counts = {s: sum(r["status"] == s for r in rows) for s in {r["status"] for r in rows}}
    print(f"sweep: {len(rows)} cases, {counts}", flush=True)
    for r in rows:
        if r["status"] not in ("optimal", "acceptable"):
            print(f"  {r['case_id']} depth {r['depth']:g} m, speed {r['speed']:g} m/s: "
                  f"{r['status']}: {r['message']}", flush=True)
    for name, fig in plots.sweep_figures(table, "depth", "speed").items():
        plots.save_figure(fig, out / name)


def guidance_figures(out: Path) -> None:
    """examples/guidance.py's runs (docs/guidance.md) on the paper-mode dive `supercav guide`
    flies (cli.guide), the 20 m one reused as the nominal."""
    from dataclasses import replace

    from supercav.guidance import ForcePulse, GuidanceConfig, run_guidance
    from supercav.manoeuvres.dive import DiveBounds, DiveConfig

    deg = math.pi / 180.0
    nominal = _dive(20.0, mesh="paper")
    acc = GuidanceConfig(mass=0.05, sigma=0.10, offset_depth_m=0.3)
    r = run_guidance(nominal.config, acc, nominal=nominal)
    print(f"guidance (mass +5 %, sigma +10 %, 0.3 m deep): {r.summary()['status']}", flush=True)
    plots.save_figure(plots.guidance_figure(r), out / "guidance_20m_mismatch.png")
    plots.save_figure(plots.guidance_solve_time_figure(r), out / "guidance_solve_times.png")
    dist = replace(acc, disturbances=(ForcePulse(1.5, 0.2, 200.0),), noise_depth_m=1e-3,
                   noise_speed_mps=0.01, noise_angle_deg=0.01, noise_rate_degps=0.05, seed=1)
    r2 = run_guidance(nominal.config, dist, nominal=nominal)
    print(f"guidance (+ 200 N pulse, noise): {r2.summary()['status']}", flush=True)
    plots.save_figure(plots.guidance_figure(r2), out / "guidance_20m_disturbance.png")
    wide = DiveBounds(delta_N_max=3 * deg, delta_F_max=3 * deg, alpha_max=3 * deg)
    d10 = DiveConfig(depth=10.0, bounds=wide, mesh="paper")
    nom10 = _dive(10.0, bounds=wide, mesh="paper")
    g = GuidanceConfig(mass=0.05)
    rd = run_guidance(d10, g, nominal=nom10)
    rq = run_guidance(d10, replace(g, cavity="quasi-steady"), nominal=nom10)
    print(f"guidance 10 m, 3 deg: delayed {rd.summary()['status']}, quasi-steady "
          f"{rq.summary()['status']}", flush=True)
    plots.save_figure(plots.guidance_comparison_figure(
        [rd, rq], ["delay-aware planner", "quasi-steady planner"]),
        out / "guidance_delay_vs_quasi.png")


def campaign_figures(out: Path, campaign_from: str | None = None, runs: int = 3,
                     campaign_out: str | None = None, workers: int = 1) -> None:
    """The campaign figures by guidance.campaign's public functions: of a finished campaign
    folder, or of a tiny campaign flown here (``runs`` runs of the 10 m dive with the issue's
    distributions; about a minute per run on one core)."""
    from supercav.guidance import campaign as cp

    if campaign_from is None:
        folder = Path(campaign_out or tempfile.mkdtemp(prefix="campaign-"))
        spec = cp.dive_campaign(depth=10.0, runs=runs, seed=1)
        cp.run_campaign(spec, out=folder, workers=workers, progress=True)
    else:
        folder = Path(campaign_from)
    table = cp.read_campaign(folder)
    summary = cp.summarise(table)
    print(f"campaign {folder}: {summary['runs']} runs, {summary['counts']}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for path in cp.campaign_figures(tmp, table):
            write_bytes_atomic(out / f"guidance_campaign_{Path(path).name}",
                               Path(path).read_bytes())


def tdgpm_figure(out: Path) -> None:
    """examples/tdgpm_convergence.py's figure (docs/tdgpm_validation.md)."""
    spec = importlib.util.spec_from_file_location("tdgpm_convergence",
                                                  ROOT / "examples" / "tdgpm_convergence.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(["--out", str(out / "tdgpm_convergence.png")])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures"))
    ap.add_argument("--only", choices=SECTIONS, action="append", default=None,
                    help="this section only (repeatable; default: all)")
    ap.add_argument("--planing", action="store_true", help="also plan planing.toml (~10 min)")
    ap.add_argument("--animate", action="store_true", help="also write dive_animation.gif")
    ap.add_argument("--workers", type=int, default=1, help="Dask workers of the sweep and the "
                                                           "tiny campaign (default 1)")
    ap.add_argument("--sweep-from", metavar="DIR", default=None,
                    help="draw the sweep maps from this finished sweep folder (no solve)")
    ap.add_argument("--sweep-out", metavar="DIR", default=None,
                    help="folder of the sweep flown otherwise (default: a temporary one)")
    ap.add_argument("--campaign-from", metavar="DIR", default=None,
                    help="draw the campaign figures from this finished campaign folder")
    ap.add_argument("--campaign-runs", metavar="N", type=int, default=3,
                    help="runs of the tiny campaign flown otherwise (default 3)")
    ap.add_argument("--campaign-out", metavar="DIR", default=None,
                    help="folder of the tiny campaign (default: a temporary one)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    only = set(args.only or SECTIONS)
    if "dive" in only:
        dive_figures(out, args.animate)
    if "reproduction" in only:
        reproduction_figures(out)
    if "simulate" in only:
        simulate_figure(out)
    if "manoeuvres" in only:
        manoeuvre_figures(out, args.planing)
    if "sweep" in only:
        sweep_figures(out, args.sweep_from, args.workers, args.sweep_out)
    if "guidance" in only:
        guidance_figures(out)
    if "campaign" in only:
        campaign_figures(out, args.campaign_from, args.campaign_runs, args.campaign_out,
                         args.workers)
    if "tdgpm" in only:
        tdgpm_figure(out)


if __name__ == "__main__":
    main()
