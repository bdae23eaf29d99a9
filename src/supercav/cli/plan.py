"""``supercav plan SPEC.toml``: any manoeuvre spec (docs/manoeuvres.md), the dive's outputs and
exit codes; the status also needs every bound and path constraint held to 1 % between the
nodes (library.assess_manoeuvre)."""

from __future__ import annotations

import argparse
from dataclasses import replace

from . import output
from .common import PROG, CliError, read_input, safe_name
from .dive import add_backend_option, finish, run_pipeline
from .supervisor import set_phase, supervised

HELP = "any manoeuvre from a spec TOML (docs/manoeuvres.md)"


def setup(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SPEC.toml",
                   help="manoeuvre spec: [start], [[phase]] with [phase.end], [phase.bounds], "
                        "[phase.path]; e.g. examples/manoeuvres/climb.toml")
    output.add_options(p, None, "result.json, trajectory.csv and the PNG figures (default "
                                "out/plan/<spec name>)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the table (default: table)")
    p.add_argument("--animate", action="store_true",
                   help="also write animation.gif (the vehicle in its delayed cavity)")
    add_backend_option(p)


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
    if getattr(args, "backend", None) is not None:  # --backend overrides [solver] backend
        spec = replace(spec, base=replace(spec.base, backend=args.backend))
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


def _work(args, spec, text: bytes, tr, out) -> int:
    set_phase("solving")
    outcome = run_pipeline(args, spec, tr, spec_source=(str(args.spec), text))
    return finish(args, outcome, out, {"spec": text})
