"""``supercav trim``: level trim flight (alone: both presets against their published trims)."""

from __future__ import annotations

import argparse
import json
import math
import sys

from .common import PROG, CliError, load_vehicle, number, print_table, trim_record
from .supervisor import supervised

HELP = ("level trim flight: thrust and control angles (alone: both vehicle presets against their "
        "published trims)")
# Pitch limit of supercav.vehicle.trim.trim (|pitch| < 0.5 rad), shown in degrees at this edge.
PITCH_LIMIT_DEG = math.degrees(0.5)
# m/s, the speeds a command accepts: the model's envelope (DiveConfig.speed, bounds.speed_max)
SPEED_MAX = 300.0


def vehicle_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", metavar="NAME|FILE.toml",
                   help="vehicle preset (paper, dk2003) or TOML file overriding vehicle "
                        "parameters (keys of VehicleParams); default: paper")


def flight_options(p: argparse.ArgumentParser, speed_default=85.0, note="") -> None:
    p.add_argument("--speed", type=number(0.0, SPEED_MAX, "m/s", lo_open=True),
                   default=speed_default,
                   help=f"flight speed [m/s] (default {note or '85, paper sec. 4'})")
    p.add_argument("--pitch", metavar="DEG", default=0.0,
                   type=number(-PITCH_LIMIT_DEG, PITCH_LIMIT_DEG, "deg",
                               lo_open=True, hi_open=True),
                   help="trim pitch angle [deg] (default 0)")


def setup(p: argparse.ArgumentParser) -> None:
    flight_options(p, None, "the preset's design speed; with neither --speed nor --vehicle "
                            "both presets are compared with their published trims")
    vehicle_option(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    if args.vehicle is None and args.speed is None:
        return supervised(lambda: _presets(args))
    try:
        params = load_vehicle(args.vehicle)
    except ValueError as exc:
        raise CliError(f"--vehicle: {exc}") from None
    speed = 85.0 if args.speed is None else args.speed
    if args.speed is None and args.vehicle is not None:
        from supercav.vehicle.presets import PRESETS

        speed = PRESETS[args.vehicle].speed if args.vehicle in PRESETS else speed
    return supervised(lambda: _one(args, params, speed))


def _one(args, params, speed) -> int:
    from supercav.vehicle.trim import trim

    tr = trim(params, speed=speed, pitch=math.radians(args.pitch))
    record = trim_record(tr)
    if args.json:
        print(json.dumps(record))
    else:
        print_table("Level trim (paper sec. 4: F_T = 3.89 kN, delta_N = -0.903 deg, "
                    "delta_F = 0.770 deg at 85 m/s)", record)
    if not tr.success:
        print(f"{PROG}: error: trim did not converge (residual_max {tr.residual_max:.3g})",
              file=sys.stderr)
        return 1
    return 0


def _presets(args: argparse.Namespace) -> int:
    """Both presets' level trims at their design speeds against their published values."""
    from supercav.vehicle.presets import trim_comparison

    rows = trim_comparison()
    if args.json:
        print(json.dumps(rows))
    else:
        def show(v, fmt):
            return "-" if v is None else format(v, fmt)

        print("Level trim of the vehicle presets at their design speeds, against the published "
              "values ('-': none published)")
        for r in rows:
            gap = r.get("thrust_gap_rel")
            print(f"  {r['vehicle']:<7} {r['speed_m_s']:g} m/s: thrust {r['thrust_N']:.1f} N "
                  f"(published {show(r.get('published_thrust_N'), '.0f')}"
                  f"{'' if gap is None else f', {100 * gap:+.1f} %'}), "
                  f"delta_N {r['delta_N_deg']:.3f} deg (published "
                  f"{show(r.get('published_delta_N_deg'), '.3f')}), delta_F "
                  f"{r['delta_F_deg']:.3f} deg (published "
                  f"{show(r.get('published_delta_F_deg'), '.3f')})")
            if r.get("linear_delta_N_deg") is not None:
                print(f"          the benchmark's linear force model: delta_N "
                      f"{r['linear_delta_N_deg']:.3f} deg, delta_F "
                      f"{r['linear_delta_F_deg']:.3f} deg")
    bad = [r["vehicle"] for r in rows if not r["success"]]
    if bad:
        print(f"{PROG}: error: trim did not converge for {', '.join(bad)}", file=sys.stderr)
        return 1
    return 0
