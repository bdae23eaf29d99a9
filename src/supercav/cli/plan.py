"""``supercav plan SPEC.toml``: any manoeuvre spec (docs/manoeuvres.md), the dive's outputs and
exit codes; the status also needs every bound and path constraint held to 1 % between the
nodes (library.assess_manoeuvre)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

from . import output
from .common import PROG, CliError, read_input, safe_name
from .dive import verify_and_assess
from .supervisor import RUN, set_phase, supervised

HELP = "any manoeuvre from a spec TOML (docs/manoeuvres.md)"


def setup(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SPEC.toml",
                   help="manoeuvre spec: [start], [[phase]] with [phase.end], [phase.bounds], "
                        "[phase.path]; e.g. examples/manoeuvres/climb.toml")
    output.add_options(p, None, "result.json, trajectory.csv and the PNG figures (default "
                                "out/plan/<spec name>)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the table (default: table)")


def load(path: str):
    """(spec, its bytes as read once, trim) with every check made before any solve."""
    from supercav.manoeuvres.config import check_ipopt_options, check_trim
    from supercav.manoeuvres.library import check_start
    from supercav.manoeuvres.spec import load_spec
    from supercav.vehicle.trim import trim

    text = read_input(path, "SPEC.toml")
    spec = load_spec(path, text)
    cfg = spec.base
    try:
        check_ipopt_options(cfg.ipopt_options)
    except ValueError as exc:
        raise CliError(f"{path} [solver.ipopt]: {exc}") from None
    tr = trim(cfg.params, speed=cfg.speed)
    for k, ph in enumerate(spec.phases):
        try:
            check_trim(replace(cfg, bounds=ph.bounds), tr)
        except ValueError as exc:
            raise CliError(f"phase[{k}].bounds: {exc}") from None
    try:
        check_start(spec, tr)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return spec, text, tr


def run(args: argparse.Namespace) -> int:
    spec, text, tr = load(args.spec)
    out, lock = output.claim(args.out if args.out else f"out/plan/{safe_name(spec.name)}",
                             args.force)
    with lock:
        if args.check:
            print(f"{PROG}: inputs OK (manoeuvre {spec.name!r}, {len(spec.phases)} phase(s), "
                  f"--out {out})")
            return 0
        limit = (spec.base.acceptance.max_wall_s + 60.0, "acceptance.max_wall_s + 60 s")
        return supervised(lambda: _work(args, spec, text, tr, out),
                          limits={"verifying": limit})


def files_of(result) -> dict:
    from supercav import plots
    from supercav.io import write_csv_atomic
    from supercav.manoeuvres.library import trajectory_table

    files = {"trajectory.csv": lambda path: write_csv_atomic(path, *trajectory_table(result))}
    figs = [("trajectory.png", plots.trajectory_figure), ("pitch.png", plots.pitch_figure)]
    if result.thrust_controlled and result.success:
        figs.append(("thrust.png", plots.thrust_figure))
    for name, make in figs:
        files[name] = output.figure_writer(lambda make=make: make(result))
    return files


def _work(args, spec, text: bytes, tr, out) -> int:
    set_phase("solving")
    import hashlib

    from supercav.export import is_good_set
    from supercav.manoeuvres.library import assess_manoeuvre, plan
    from supercav.manoeuvres.report import dive_record, summary_lines

    result = plan(spec, tr)
    verification, assessment = verify_and_assess(result, assess_manoeuvre)
    record = dive_record(result, verification, assessment)
    record["constraint_violations"] = result.constraint_violations()
    # the spec as given and planned (read once, before solving): its text and SHA-256
    record["spec"] = {"path": str(args.spec), "sha256": hashlib.sha256(text).hexdigest(),
                      "toml": text.decode("utf-8")}
    record = output.with_provenance(record, RUN.get("argv", []), {"spec": text})
    dest = out
    if not assessment.optimal and is_good_set(out):
        dest = out.with_name(f"{out.name}.{assessment.status}")  # keep a good result
    record["out"] = str(dest)
    record = output.write(dest, files_of(result), record, args.force)
    if args.json:
        print(json.dumps(record))
    else:
        cfg = spec.base
        lines = summary_lines(record)
        lines[0] = (f"Manoeuvre {spec.name!r}: {len(spec.phases)} phase(s) from "
                    f"{-cfg.y0:g} m depth at {cfg.speed:g} m/s ({spec.objective})")
        for k, ph in enumerate(record["phases"]):
            e = ph["end_state"]
            lines.append(f"  phase {k + 1} ends at     t = {ph['final_time_s']:.4f} s, "
                         f"x = {e['x_m']:.2f} m, depth {e['depth_m']:+.3f} m, "
                         f"V = {e['speed_mps']:.3f} m/s")
        lines.append(f"  constraints (fine grid) largest violation "
                     f"{100 * record['constraint_violation_max']:.2f} % of the limit")
        print("\n".join(lines))
        print(f"  files                  {dest}/: {', '.join(record['files'])}")
    if not assessment.optimal:
        print(f"{PROG}: {assessment.status}: {assessment.reason}; results in {dest}",
              file=sys.stderr)
    return assessment.exit_code
