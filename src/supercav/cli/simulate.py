"""``supercav simulate``: forward simulation of the delay system from trim."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from .common import PROG, CliError, load_vehicle, number, print_table, to_degrees, trim_record
from .supervisor import set_phase, supervised
from .trim import flight_options, vehicle_option

HELP = "forward simulation from trim (delay system)"
MAX_DURATION_S = 60.0  # s; our cap on a CLI simulation (3 s of flight takes ~5 s to compute)
MAX_STEP_DEG = 10.0  # deg; our cap on a control step, well inside the small-angle model
# s of wall clock the simulation may take (60 s of flight, the longest accepted, takes ~100 s)
SIMULATE_MAX_WALL_S = 900.0


def setup(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controls", choices=["trim"], default="trim",
                   help="control law: 'trim' = trim controls held, plus the optional step below")
    p.add_argument("--duration", metavar="S", default=3.0,
                   type=number(0.0, MAX_DURATION_S, "s", lo_open=True),
                   help="simulated time [s] (default 3)")
    p.add_argument("--fin-step", metavar="DEG", default=0.0,
                   type=number(-MAX_STEP_DEG, MAX_STEP_DEG, "deg"),
                   help="increment of the fin angle delta_F [deg] from --step-time (default 0)")
    p.add_argument("--cavitator-step", metavar="DEG", default=0.0,
                   type=number(-MAX_STEP_DEG, MAX_STEP_DEG, "deg"),
                   help="increment of the cavitator angle delta_N [deg] from --step-time")
    p.add_argument("--step-time", metavar="S", default=0.1,
                   type=number(0.0, MAX_DURATION_S, "s"),
                   help="start of the step [s] (default 0.1)")
    p.add_argument("--step-duration", metavar="S", default=None,
                   type=number(0.0, MAX_DURATION_S, "s", lo_open=True),
                   help="length of the step [s]: a pulse; default: held to the end")
    flight_options(p)
    vehicle_option(p)
    p.add_argument("--out", metavar="FILE.csv",
                   help="write the trajectory (t, states, controls, contact loads) as CSV, and "
                        "its figure beside it as FILE.png (the deflections against their "
                        "bounds)")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.add_argument("--check", action="store_true",
                   help="check every input and --out, print 'inputs OK', exit 0 without "
                        "simulating or writing")


def check_out_file(text: str) -> Path:
    """--out FILE: a file name (not a folder) in an existing, writable folder."""
    if not text or not text.strip():
        raise CliError("--out must name a file, got an empty path")
    path = Path(text)
    if path.name in ("", ".", "..") or text.endswith(os.sep):
        raise CliError(f"--out must name a file, got {text!r}")
    if len(os.fsencode(path.name)) > 255:
        raise CliError(f"--out: the file name {path.name[:20]!r}... is longer than 255 bytes")
    try:
        if path.is_dir():
            raise CliError(f"--out must name a file, {text!r} is a directory")
        folder = path.parent
        if not folder.is_dir():
            raise CliError(f"--out: the folder {str(folder)!r} does not exist")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise CliError(f"--out: the folder {str(folder)!r} is not writable")
        if path.exists() and not os.access(path, os.W_OK):
            raise CliError(f"--out: {text!r} is not writable")
    except OSError as exc:
        raise CliError(f"--out {text!r}: {exc.strerror or exc}") from None
    return path


def figure_path(out: Path) -> Path:
    """The figure written beside --out FILE.csv: FILE.png (FILE.figure.png for a .png --out)."""
    return out.with_name(out.stem + (".figure.png" if out.suffix == ".png" else ".png"))


def run(args: argparse.Namespace) -> int:
    stepped = args.fin_step != 0.0 or args.cavitator_step != 0.0
    if stepped and args.step_time >= args.duration:
        raise CliError(f"--step-time must be in [0, {args.duration:g}) s (before the end of "
                       f"--duration), got {args.step_time:g}")
    out = None if args.out is None else check_out_file(args.out)
    try:
        params = load_vehicle(args.vehicle)
    except ValueError as exc:
        raise CliError(f"--vehicle: {exc}") from None
    if args.check:
        print(f"{PROG}: inputs OK (simulation of {args.duration:g} s at {args.speed:g} m/s)")
        return 0
    return supervised(lambda: _work(args, params, out),
                      limits={"simulating": (SIMULATE_MAX_WALL_S,
                                             "supercav.cli.simulate.SIMULATE_MAX_WALL_S")})


def _work(args, params, out) -> int:
    from supercav.io import write_csv_atomic
    from supercav.simulate import simulate_from_trim, summarize, trajectory_table

    set_phase("simulating")
    tr, result = simulate_from_trim(
        params, speed=args.speed, pitch=math.radians(args.pitch), duration=args.duration,
        d_delta_N=math.radians(args.cavitator_step), d_delta_F=math.radians(args.fin_step),
        step_time=args.step_time,
        step_duration=math.inf if args.step_duration is None else args.step_duration)
    if not tr.success:
        raise RuntimeError(f"trim did not converge (residual_max {tr.residual_max:.3g})")
    if out is not None:
        header, rows = trajectory_table(result)
        converted = [to_degrees(h, 0.0)[0] for h in header]
        is_angle = [c != h for c, h in zip(converted, header, strict=True)]
        rows = [[math.degrees(v) if a else v for v, a in zip(row, is_angle, strict=True)]
                for row in rows]
        set_phase("writing")
        from supercav import plots
        from supercav.manoeuvres.config import DiveBounds

        figure = figure_path(out)
        try:
            write_csv_atomic(out, converted, rows)
            plots.save_figure(plots.simulation_figure(result, bounds=DiveBounds()), figure)
        except OSError as exc:
            raise RuntimeError(f"cannot write --out {str(out)!r}: "
                               f"{exc.strerror or exc}") from None
        set_phase("done")
    summary = dict(to_degrees(k, v) for k, v in summarize(result).items())
    summary.update({f"trim_{k}": v for k, v in trim_record(tr).items()})
    summary["controls"] = args.controls
    summary["fin_step_deg"] = args.fin_step
    summary["cavitator_step_deg"] = args.cavitator_step
    summary["out"] = None if out is None else str(out)
    summary["figure"] = None if out is None else str(figure_path(out))
    if args.json:
        print(json.dumps(summary))
    else:
        print_table("Simulation from level trim", summary)
    if not result.success:
        print(f"{PROG}: error: simulation failed: {result.message}", file=sys.stderr)
        return 1
    return 0
