"""``supercav guide``: closed-loop receding-horizon guidance of the dive, or of a single-phase
manoeuvre spec (``supercav guide examples/manoeuvres/climb.toml``), in a perturbed plant
(supercav.guidance); exit 0 reached, 1 missed or failed, 2 bad input. The flight runs under the
supervisor (interruptible, bounded in time) and its outputs are one atomic set. The positional
SPEC.toml is told apart by its tables: ``[[phase]]`` a manoeuvre spec (one flight of it),
``[dive]`` / ``[guidance]`` / ``[monte_carlo]`` a campaign spec (a Monte Carlo campaign)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from typing import Any

from . import output
from .common import PROG, CliError, integer, json_safe, number, print_table, read_toml, warn
from .supervisor import RUN, set_phase, supervised

HELP = "closed-loop receding-horizon guidance of the dive or a spec in a perturbed plant"
GUIDE_MAX_WALL_S = 3600.0  # s of wall clock a flight may take (a noisy 20 m flight: 20-300 s)
MAX_PULSES = 100
MAX_PULSE_FORCE_N = 1.0e4  # N; 45 times the paper vehicle's weight (223 N)
MAX_PULSE_DURATION_S = 20.0
# largest measurement-noise standard deviations: 10 x the documented noise and more
NOISE_LIMITS = {"noise_depth_m": (1.0, "m"), "noise_speed_mps": (5.0, "m/s"),
                "noise_angle_deg": (5.0, "deg"), "noise_rate_degps": (50.0, "deg/s")}


CAMPAIGN_FILES = ("campaign.json", "summary.json", "run.json", "report.html", "end_errors.png",
                  "time_ratio.png", "step_times.png")


def setup(p: argparse.ArgumentParser) -> None:
    from supercav.manoeuvres.config import MAX_DEPTH_M, MIN_DEPTH_M

    p.add_argument("spec", nargs="?", metavar="SPEC.toml", default=None,
                   help="told apart by its tables: a manoeuvre spec ([[phase]], one phase; "
                        "examples/manoeuvres/climb.toml, obstacle.toml) flies that manoeuvre "
                        "once; a campaign spec ([dive], [guidance], [monte_carlo] "
                        "distributions; examples/guidance/dive20_campaign.toml) runs a Monte "
                        "Carlo campaign")
    p.add_argument("--monte-carlo", metavar="N", default=None, type=integer(1, 100_000),
                   help="run a Monte Carlo campaign of N flights (of a campaign SPEC.toml; of "
                        "a manoeuvre SPEC.toml or the --depth dive with the issue's "
                        "distributions), one Parquet row each")
    p.add_argument("--workers", metavar="K", default=None, type=integer(0, 64),
                   help="campaign: worker processes of a local Dask cluster (default 2; 0: "
                        "in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="campaign: address of an existing Dask scheduler (trusted completely)")
    p.add_argument("--resume", action="store_true",
                   help="campaign: keep the runs already in --out, fly only the missing ones")

    p.add_argument("--depth", metavar="M", default=None,
                   type=number(MIN_DEPTH_M, MAX_DEPTH_M, "m"),
                   help="depth change [m] of the dive (default 20; not with a manoeuvre spec)")
    p.add_argument("--mismatch", metavar="K=V,...", default=None,
                   help="plant parameter errors, relative (+5%% or 0.05): mass, inertia, sigma, "
                        "cavitator_drag, fin_lift (default none)")
    p.add_argument("--offset", metavar="K=V,...", default=None,
                   help="initial offsets: depth (m, deeper), pitch (deg), speed (m/s) "
                        "(default none)")
    p.add_argument("--period", metavar="S", default=None,
                   type=number(0.005, 1.0, "s"), help="control period [s] (default 0.05)")
    p.add_argument("--nodes", metavar="N", default=None, type=integer(2, 20),
                   help="LG nodes in each of the horizon's 4 graded segments (default 4,4,5,6)")
    p.add_argument("--seed", metavar="N", default=None, type=integer(0, 2**31 - 1),
                   help="seed of the measurement noise (default 1)")
    p.add_argument("--cavity", choices=["delayed", "quasi-steady"], default=None,
                   help="cavity model of the planner in the loop (default delayed)")
    p.add_argument("--config", metavar="FILE.toml",
                   help="guidance TOML (GuidanceConfig keys, [mismatch], [offset], "
                        "[[disturbance]] start_s duration_s force_y_N); options above override")
    output.add_options(p, "out/guide", "result.json, trajectory.csv and the figures")
    p.add_argument("--json", action="store_true", help="print one JSON object (default: table)")


def assignments(text: str, keys, option: str, relative: bool) -> dict[str, float]:
    """``K=V,...`` with every item a known key given once (a repeated key or an empty item is
    refused: which one was meant is not for us to guess)."""
    from supercav.manoeuvres import guidance as gd

    items = [s.strip() for s in str(text).split(",")]
    if not any(items) or any(not s for s in items):
        raise CliError(f"{option} must be K=V items separated by commas (keys: "
                       f"{', '.join(keys)}), got {text!r}")
    seen = set()
    for item in items:
        key, sep, _ = item.partition("=")
        key = key.strip()
        if not sep:
            raise CliError(f"{option}: {item!r} has no '=' (write K=V; keys: "
                           f"{', '.join(keys)})")
        if key in seen:
            raise CliError(f"{option}: the key {key!r} is given twice")
        seen.add(key)
    try:
        return gd.parse_assignments(text, keys, option, relative)
    except ValueError as exc:
        raise CliError(str(exc)) from None


def guidance_config(args: argparse.Namespace, inputs: dict[str, bytes]):
    from supercav.manoeuvres import guidance as gd

    g = gd.GuidanceConfig()
    if args.config:
        table, inputs["config"] = read_toml(args.config, "--config")
        pulses = table.get("disturbance")
        if isinstance(pulses, list) and len(pulses) > MAX_PULSES:
            raise CliError(f"--config: {len(pulses)} [[disturbance]] pulses; at most "
                           f"{MAX_PULSES}")
        try:
            g = gd.guidance_config_from_dict(table, g)
        except ValueError as exc:
            raise CliError(f"--config {args.config}: {exc}") from None
    kw: dict[str, Any] = {}
    if args.mismatch is not None:
        kw.update(assignments(args.mismatch, gd.MISMATCH_KEYS, "--mismatch", True))
    if args.offset is not None:
        for k, v in assignments(args.offset, gd.OFFSET_KEYS, "--offset", False).items():
            kw[gd.OFFSET_KEYS[k][0]] = v
    for name in ("period", "seed", "nodes"):
        if getattr(args, name) is not None:
            kw[name] = getattr(args, name)
    if args.cavity is not None:
        kw["cavity"] = args.cavity
    try:
        g = gd.guidance_config_from_dict(kw, g)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    check_physics(g)
    return g


def check_physics(g) -> None:
    """Pulses and noise a vehicle could meet (ForcePulse and GuidanceConfig check only that
    they are finite)."""
    for j, p in enumerate(g.disturbances):
        for name, v, hi, unit in (("force_y_N", p.force_y_N, MAX_PULSE_FORCE_N, "N"),
                                  ("force_x_N", p.force_x_N, MAX_PULSE_FORCE_N, "N"),
                                  ("duration_s", p.duration_s, MAX_PULSE_DURATION_S, "s")):
            if abs(v) > hi:
                raise CliError(f"disturbance[{j}].{name} must be in [-{hi:g}, {hi:g}] {unit}, "
                               f"got {v:g}")
        if p.start_s > 100.0:
            raise CliError(f"disturbance[{j}].start_s = {p.start_s:g} s lies after any flight "
                           "(bounds.tf_max is at most 100 s): it would never act")
    for name, (hi, unit) in NOISE_LIMITS.items():
        v = getattr(g, name)
        if v > hi:
            raise CliError(f"{name} must be in [0, {hi:g}] {unit}, got {v:g}")


def run(args: argparse.Namespace) -> int:
    from supercav.manoeuvres.checks import check_dive_physics
    from supercav.manoeuvres.dive import DiveConfig

    spec = None
    inputs: dict[str, bytes] = {}
    if args.spec is not None:
        table, data = read_toml(args.spec, "SPEC.toml")
        if not is_manoeuvre_spec(table, args.spec):
            return run_campaign(args)
        spec = manoeuvre_spec(args, data)
        inputs["spec"] = data
        if args.monte_carlo is not None:
            return run_campaign(args, manoeuvre=data)
    elif args.monte_carlo is not None:
        return run_campaign(args)
    for name in ("workers", "scheduler"):
        if getattr(args, name) is not None:
            raise CliError(f"--{name} belongs to a campaign (--monte-carlo N)")
    if args.resume:
        raise CliError("--resume belongs to a campaign (--monte-carlo N)")
    g = guidance_config(args, inputs)
    if spec is None:
        # the horizon is built on the paper dive
        dive = DiveConfig(depth=20.0 if args.depth is None else args.depth, mesh="paper")
        try:
            check_dive_physics(dive)
        except ValueError as exc:
            raise CliError(str(exc)) from None
        target, what = dive, f"a {dive.depth:g} m dive"
    else:
        target, what = spec, f"the spec {spec.name!r}"
        dive = spec.base
    late = [p for p in g.disturbances if p.start_s > dive.bounds.tf_max]
    if late:
        warn(f"{len(late)} disturbance pulse(s) start after bounds.tf_max = "
             f"{dive.bounds.tf_max:g} s, past the end of any flight: they never act")
    out, lock = output.claim(args.out, args.force)
    with lock:
        if args.check:
            print(f"{PROG}: inputs OK (guidance of {what}, --out {out})")
            return 0
        return supervised(lambda: _work(args, target, g, out, inputs),
                          limits={"flying": (GUIDE_MAX_WALL_S,
                                             "supercav.cli.guide.GUIDE_MAX_WALL_S")})


def is_manoeuvre_spec(table: dict, path: str) -> bool:
    """Whether the TOML ``table`` of SPEC.toml is a manoeuvre spec (``[[phase]]``) rather than
    a campaign spec (``[dive]``, ``[guidance]``, ``[monte_carlo]``); neither: exit 2."""
    if "phase" in table:
        return True
    if any(k in table for k in ("dive", "guidance", "monte_carlo")):
        return False
    raise CliError(f"SPEC.toml {path}: neither a manoeuvre spec ([[phase]] tables) nor a "
                   f"campaign spec ([dive], [guidance], [monte_carlo] tables)")


def manoeuvre_spec(args: argparse.Namespace, data: bytes):
    """The manoeuvre spec SPEC.toml (read once: ``data``), checked for what the loop flies:
    one phase, the fins' rate formulation without thrust control or a contact integral, a
    level trim start; each refusal one line (exit 2)."""
    from pathlib import Path

    from supercav.guidance.horizon import horizon_spec
    from supercav.guidance.loop import flight_spec
    from supercav.manoeuvres.spec import load_spec

    if args.depth is not None:
        raise CliError(f"--depth belongs to the dive; {args.spec} sets the manoeuvre")
    try:
        spec = load_spec(args.spec, data)
    except ValueError as exc:
        raise CliError(f"SPEC.toml {args.spec}: {exc}") from None
    name = Path(args.spec).name
    n = len(spec.phases)
    if n != 1:
        raise CliError(f"guide: single-phase specs only ({name} has {n} phases)")
    try:
        horizon_spec(spec)
        flight_spec(spec)
    except ValueError as exc:
        raise CliError(str(exc).replace(f"({spec.name} ", f"({name} ")) from None
    return spec


def _work(args, target, g, out, inputs) -> int:
    set_phase("flying")
    from supercav import plots, progress
    from supercav.io import write_csv_atomic
    from supercav.manoeuvres import guidance as gd
    from supercav.manoeuvres.report import config_record

    with progress.activity("flying the closed loop", quiet=output.progress_quiet(args)) as line:
        result = gd.run_guidance(
            target, g, progress=lambda text: line.set_postfix_str(text, refresh=True))
    record = json_safe(result.summary())
    record["guidance_config"] = json_safe(_config_record(g))
    record["dive_config"] = json_safe(config_record(result.dive))
    if result.spec is not None:
        record["spec_file"] = str(args.spec)
    record = output.with_provenance(record, RUN.get("argv", []), inputs)
    if not args.json:
        keys = ("final_time_s", "nominal_time_s", "plant_time_s", "depth_error_m",
                "pitch_error_deg", "deflection_error_deg", "x_error_m", "path_violation_m",
                "max_immersion_m", "steps", "failed_steps")
        print_table(f"guide: {record['status']}" + (f" ({record['spec']})" if "spec" in record
                                                     else ""),
                    {k: record[k] for k in keys if record.get(k) is not None})
        print_table("open loop (nominal plan in the same plant)", record["open_loop"])
        print_table("per-step solve time [s]", record["step_solve_s"])
        print(record["message"])
    from supercav import report_html

    pngs = {}
    for name, make in (("guidance.png", plots.guidance_figure),
                       ("solve_times.png", plots.guidance_solve_time_figure)):
        try:
            pngs[name] = plots.figure_png(make(result), 110)
        except (ValueError, FloatingPointError, OverflowError):
            continue  # named in file_problems by its absence from the set
    files = {"trajectory.csv": lambda path: write_csv_atomic(path, *result.trajectory_table())}
    files.update({n: (lambda path, b=b: path.write_bytes(b)) for n, b in pngs.items()})
    config_text = inputs["config"].decode("utf-8") if "config" in inputs else None
    if "spec" in inputs:
        config_text = inputs["spec"].decode("utf-8") + ("\n" + config_text if config_text
                                                         else "")
    files["report.html"] = lambda path: path.write_text(report_html.guidance_report(
        record, pngs, config=config_text or record["guidance_config"]), encoding="utf-8")
    record["out"] = str(out)
    record = output.write(out, files, record, args.force)
    if args.json:
        print(json.dumps(record))
    else:
        print(f"  files  {out}/: {', '.join(record['files'])}")
    return 0 if record["status"] == "reached" else 1


def _config_record(g) -> dict[str, Any]:
    """The GuidanceConfig in full: every field, the pulses as tables, degrees labelled."""
    rec = {}
    for f in dataclasses.fields(g):
        v = getattr(g, f.name)
        if f.name == "disturbances":
            v = [dataclasses.asdict(p) for p in v]
        elif isinstance(v, tuple):
            v = list(v)
        elif isinstance(v, float) and not math.isfinite(v):
            v = None
        rec[f.name] = v
    return rec


# ----------------------------------------------------------------------------- the campaign
def run_campaign(args: argparse.Namespace, manoeuvre: bytes | None = None) -> int:
    """``supercav guide [SPEC.toml] --monte-carlo N``: a Monte Carlo campaign on the sweep
    engine (supercav.guidance.campaign: Dask, one atomic Parquet part per run, resume without
    loss or duplicates, summary.json with the Clopper-Pearson bound, figures, report.html).
    ``manoeuvre``: the bytes of a manoeuvre SPEC.toml (already checked): its flights with the
    issue's distributions, as ``--depth D --monte-carlo N`` for the dive."""
    from supercav.guidance import campaign as cp

    from .sweep import probe_scheduler

    if args.scheduler is not None and args.workers is not None:
        raise CliError("--workers starts a local cluster; it cannot be used with --scheduler")
    for name in ("mismatch", "offset", "period", "nodes", "cavity", "config"):
        if getattr(args, name) is not None:
            raise CliError(f"--{name} does not apply to a campaign: its [guidance] and "
                           "[monte_carlo] tables set the flights")
    inputs: dict[str, bytes] = {}
    try:
        if manoeuvre is not None:
            inputs["spec"] = manoeuvre
            spec = cp.spec_campaign(manoeuvre.decode("utf-8"), runs=args.monte_carlo,
                                    seed=1 if args.seed is None else args.seed)
        elif args.spec is not None:
            table, inputs["spec"] = read_toml(args.spec, "SPEC.toml")
            spec = cp.campaign_spec_from_dict(table)
        else:
            spec = cp.dive_campaign(depth=20.0 if args.depth is None else args.depth,
                                    runs=args.monte_carlo or 300,
                                    seed=1 if args.seed is None else args.seed)
    except ValueError as exc:
        raise CliError(f"{args.spec or '--depth'}: {exc}") from None
    if args.scheduler is not None:
        probe_scheduler(args.scheduler)
    out, lock = _claim_campaign(args.out if args.out != "out/guide" else "out/campaign",
                                args.force)
    runs = args.monte_carlo or spec.runs
    with lock:
        if args.check:
            print(f"{PROG}: inputs OK (campaign of {runs} flights, --out {out})")
            return 0
        limit = (GUIDE_MAX_WALL_S * runs, "supercav.cli.guide.GUIDE_MAX_WALL_S x runs")
        return supervised(lambda: _campaign_work(args, spec, runs, out, inputs),
                          limits={"flying": limit}, grace=15.0)


def _foreign_in_campaign(out) -> list[str]:
    """Entries of a campaign folder that a campaign did not write (sorted)."""
    return sorted(p.name for p in out.iterdir()
                  if p.name not in CAMPAIGN_FILES and p.name != "results"
                  and not (p.name.startswith(".") and p.name.endswith(".tmp")))


def _claim_campaign(text: str, force: bool):
    """A campaign folder holds results/, its JSON files and figures; anything else is a user's
    file (exit 2 unless --force); one campaign writes there at a time (the lock)."""
    return output.claim_folder(text, force, _foreign_in_campaign, "a campaign's output")


def _campaign_work(args, spec, runs: int, out, inputs) -> int:
    set_phase("flying")
    from supercav import report_html
    from supercav.guidance import campaign as cp
    from supercav.io import write_json_atomic

    from .common import provenance

    res = cp.run_campaign(spec, runs=runs, seed=args.seed, out=out, resume=args.resume,
                          workers=2 if args.workers is None else args.workers,
                          scheduler=args.scheduler, progress=not output.progress_quiet(args))
    set_phase("writing")
    rows = res.pop("rows")
    write_json_atomic(out / "run.json", json_safe({
        "provenance": provenance(RUN.get("argv", []), inputs)}))
    pngs = {p.name: p.read_bytes() for p in out.glob("*.png")}
    config = inputs["spec"].decode("utf-8") if "spec" in inputs else None
    report_html.write_report(out / "report.html", report_html.campaign_report(
        res, pngs, rows=rows, config=config))
    set_phase("done")
    counts = res.get("counts", {})
    if args.json:
        print(json.dumps(json_safe(res)))
    else:
        print(f"Campaign of {res.get('runs')} flights: "
              + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())))
        rate = res.get("success_rate")
        if rate is not None:
            print(f"  success rate           {rate:.3f} (95 % Clopper-Pearson "
                  f"{res.get('success_rate_ci95')})")
        print(f"  files  {out}/: results/, summary.json, campaign.json, run.json, "
              f"{', '.join(sorted(pngs))}, report.html")
    return 0 if counts.get("reached", 0) == res.get("runs") else 1
