"""``supercav dive``: the paper's minimum-time dive (or any depth and speed) by TDGPM."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from typing import Any

from . import output
from .common import PROG, CliError, ascii_int, number, read_toml
from .supervisor import RUN, set_phase, supervised
from .trim import SPEED_MAX

HELP = "minimum-time diving manoeuvre (paper sec. 4) by TDGPM"
DIVE_OUT = "out/dive"  # default output directory of `supercav dive`
_FIGURES = (("trajectory.png", "trajectory_figure"), ("pitch.png", "pitch_figure"),
            ("cavitator.png", "cavitator_figure"), ("fins.png", "fin_figure"),
            ("cavity.png", "cavity_figure"))


def node_list(text: str) -> tuple[int, ...]:
    """argparse type: comma-separated node counts, each an integer in [2, MAX_NODES]."""
    from supercav.manoeuvres.config import MAX_NODES

    try:
        nodes = tuple(ascii_int(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be comma-separated integers in [2, {MAX_NODES}] (e.g. 5,20), got {text!r}"
        ) from None
    if any(n < 2 for n in nodes):
        raise argparse.ArgumentTypeError(
            f"each node count must be an integer in [2, {MAX_NODES}] (>= 2), got {text}")
    return nodes


def sample_count(text: str) -> int:
    """argparse type: an integer in [3, MAX_SAMPLES] (samples of the delay window)."""
    from supercav.manoeuvres.config import MAX_SAMPLES

    try:
        value = ascii_int(text)
    except ValueError:
        value = 0
    if not 3 <= value <= MAX_SAMPLES:
        raise argparse.ArgumentTypeError(
            f"must be an integer in [3, {MAX_SAMPLES}] (>= 3), got {text!r}")
    return value


def setup(p: argparse.ArgumentParser) -> None:
    from supercav.manoeuvres.config import MAX_DEPTH_M, MIN_DEPTH_M, DiveConfig

    d = DiveConfig()
    p.add_argument("--depth", metavar="M", default=None,
                   type=number(MIN_DEPTH_M, MAX_DEPTH_M, "m"),
                   help=f"depth change [m] (default {d.depth:g}, paper sec. 4)")
    p.add_argument("--speed", metavar="M/S", default=None,
                   type=number(0.0, SPEED_MAX, "m/s", lo_open=True),
                   help=f"start (trim) speed [m/s] (default {d.speed:g}, paper sec. 4)")
    p.add_argument("--nodes", metavar="N1,N2,...", default=None, type=node_list,
                   help="LG nodes of each solve stage, each warm-started from the previous "
                        f"(default {','.join(map(str, d.nodes))}, paper sec. 4)")
    p.add_argument("--samples", metavar="M", default=None,
                   type=sample_count,
                   help="samples of the delay window [t - 2L/V, t] (default "
                        f"{d.samples}, integer >= 3)")
    p.add_argument("--formulation", choices=["rate", "box"], default=None,
                   help="'rate': deflections are states and their rates the controls; 'box': "
                        f"deflections are the controls (default {d.formulation})")
    p.add_argument("--cavity", choices=["delayed", "quasi-steady"], default=None,
                   help="'delayed' (time-delay cavity, paper sec. 2.2) or 'quasi-steady' (no "
                        f"memory) (default {d.cavity})")
    p.add_argument("--vehicle", metavar="NAME|FILE.toml",
                   help="vehicle preset (paper, dk2003) or TOML file overriding vehicle "
                        "parameters (keys of VehicleParams; default: paper Table 1)")
    p.add_argument("--mesh", choices=["paper", "segments", "auto"], default=None,
                   help="'segments': N = nodes[0] on one segment, then 8 segments of 5 nodes "
                        "with every bound held between the nodes; 'paper': the --nodes stages "
                        "on one global segment each (paper sec. 4; bounds at the nodes only: "
                        "'acceptable' at best); 'auto': the first stage, then the hp-adaptive "
                        f"mesh (default {d.mesh}; docs/reproduction.md)")
    p.add_argument("--tolerance", metavar="TOL", default=None,
                   type=number(0.0, 0.1, "", lo_open=True),
                   help=f"--mesh auto only: relative error per segment (default {d.tolerance:g})")
    p.add_argument("--jit", action="store_true", default=None,
                   help="compiled kernels: C by the system compiler, cached under "
                        "~/.cache/supercav/kernels (the first use compiles for ~20 s; later "
                        "solves are about 2x faster; same optimum; default off, or the "
                        "environment variable SUPERCAV_JIT=1)")
    add_backend_option(p)
    p.add_argument("--config", metavar="FILE.toml",
                   help="dive configuration TOML (DiveConfig keys, [bounds] with NAME_deg for "
                        "angles, [ipopt] numerical options); explicit options above override it "
                        "(default: none)")
    output.add_options(p, DIVE_OUT, "result.json, trajectory.csv and the PNG figures")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the table (default: table)")
    p.add_argument("--no-verify", action="store_true",
                   help="skip the forward-simulation check of the solution; the status is then "
                        "'unverified' and the exit code 1 (default: verify)")
    p.add_argument("--animate", action="store_true",
                   help="also write animation.gif: the vehicle, its delayed cavity, the "
                        "cavitator's past track and any transom contact (~10 s)")
    p.add_argument("--sensitivities", action="store_true",
                   help="d t_f / d parameter at the optimum from the KKT system (depth, speed "
                        "with the trim held, deflection and rate bounds; with --json under "
                        "'sensitivities'; also in result.json); solves to IPOPT tol 1e-12 "
                        "unless [ipopt] tol is given")
    p.add_argument("--overwrite-failed", action="store_true",
                   help="let a non-optimal result replace an optimal set in --out (default: it "
                        "is written beside it, in DIR.<status>)")


def add_backend_option(p: argparse.ArgumentParser) -> None:
    """``--backend ipopt|fatrop`` (``dive`` and ``plan``; the config's ``backend`` key)."""
    p.add_argument("--backend", choices=["ipopt", "fatrop"], default=None,
                   help="NLP solver of every stage: 'ipopt' (the reference) or 'fatrop' (the "
                        "stage-structured layout; where it cannot take a stage or does not "
                        "converge, IPOPT solves it and result.json says so per stage; default "
                        "ipopt, or the config's backend key)")


def dive_config(args: argparse.Namespace, inputs: dict[str, bytes]) -> Any:
    """DiveConfig: defaults, then --config FILE, then --vehicle, then explicit options."""
    from supercav.manoeuvres.config import DiveConfig, config_from_dict

    cfg = DiveConfig()
    if args.config is not None:
        table, inputs["config"] = read_toml(args.config, "--config")
        try:
            cfg = config_from_dict(table)
        except ValueError as exc:
            raise CliError(f"--config {args.config}: {exc}") from None
    if args.vehicle is not None:
        from .common import load_vehicle

        try:
            cfg = dataclasses.replace(cfg, params=load_vehicle(args.vehicle, inputs))
        except ValueError as exc:
            raise CliError(f"--vehicle: {exc}") from None
    for key in ("depth", "speed", "nodes", "samples", "formulation", "cavity", "mesh",
                "tolerance", "jit", "backend"):
        value = getattr(args, key, None)
        if value is not None:
            try:
                cfg = dataclasses.replace(cfg, **{key: value})
            except ValueError as exc:
                raise CliError(f"--{key}: {exc}") from None
    if getattr(args, "sensitivities", False) and "ipopt.tol" not in dict(cfg.ipopt_options):
        # the KKT derivatives need a tight optimum: at IPOPT's default tol 1e-8 the dive's
        # dt_f/d depth was 0.7 % off the finite differences (active set and multipliers),
        # at 1e-12 within 1e-6
        cfg = dataclasses.replace(cfg, ipopt_options=(*cfg.ipopt_options, ("ipopt.tol", 1e-12)))
    if args.tolerance is not None and cfg.mesh != "auto":
        raise CliError("--tolerance applies to the adaptive mesh only: add --mesh auto (or "
                       "mesh = \"auto\" in --config), or leave --tolerance out")
    return cfg


def check_dive(cfg: Any) -> Any:
    """Every check that needs the trim or IPOPT, before any solve. Returns the trim."""
    from supercav.manoeuvres.checks import check_dive_physics
    from supercav.manoeuvres.config import check_ipopt_options, check_trim
    from supercav.vehicle.trim import trim

    try:
        check_ipopt_options(cfg.ipopt_options)
    except ValueError as exc:
        raise CliError(f"--config [ipopt]: {exc}") from None
    try:
        check_dive_physics(cfg)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    tr = trim(cfg.params, speed=cfg.speed)
    try:
        check_trim(cfg, tr)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return tr


def run(args: argparse.Namespace) -> int:
    inputs: dict[str, bytes] = {}
    cfg = dive_config(args, inputs)
    tr = check_dive(cfg)
    out, lock = output.claim(args.out, args.force)
    with lock:
        if args.check:
            print(f"{PROG}: inputs OK (dive of {cfg.depth:g} m at {cfg.speed:g} m/s, --out "
                  f"{out})")
            return 0
        limit = (cfg.acceptance.max_wall_s + 60.0, "acceptance.max_wall_s + 60 s")
        return supervised(lambda: _work(args, cfg, tr, out, inputs),
                          limits={"verifying": limit})


def _work(args: argparse.Namespace, cfg: Any, tr: Any, out: Any, inputs) -> int:
    """Solve, verify, assess and write one dive (runs in the supervised child)."""
    set_phase("solving")
    outcome = run_pipeline(args, cfg, tr, verify=not args.no_verify)
    if args.sensitivities:
        outcome.record["sensitivities"] = sensitivities(outcome.result)
    return finish(args, outcome, out, inputs, keep_good=not args.overwrite_failed)


#: parameter -> (unit of the parameter at the edge, factor SI -> edge unit)
SENSITIVITY_PARAMETERS = {"depth": ("m", 1.0), "speed": ("m/s", 1.0),
                          "delta_N_max": ("deg", math.pi / 180.0),
                          "delta_F_max": ("deg", math.pi / 180.0),
                          "rate_N_max": ("deg/s", math.pi / 180.0),
                          "rate_F_max": ("deg/s", math.pi / 180.0)}


def sensitivities(result) -> dict[str, Any]:
    """d t_f / d p of a converged dive (supercav.tdgpm Solution.sensitivity: the KKT system at
    the optimum), keyed by parameter name, per edge unit (``_deg`` keys for the angle bounds);
    {"error": why} when they cannot be had (a failed solve, a singular KKT matrix)."""
    if not result.success:
        return {"error": "the solve did not converge"}
    try:
        sens = result.solution.sensitivity(list(SENSITIVITY_PARAMETERS))
    except ValueError as exc:
        return {"error": " ".join(str(exc).split())}
    out: dict[str, Any] = {"speed_note": "the trim's thrust and deflections held"}
    for name, (unit, factor) in SENSITIVITY_PARAMETERS.items():
        key = name + {"deg": "_deg", "deg/s": "_degps"}.get(unit, "")
        out[f"dtf_d{key}"] = {"value": float(sens.tf[name]) * factor, "unit": f"s/{unit}"}
    return out


def run_pipeline(args, target, tr, **kw):
    """``pipeline.run`` with the supervisor's phases and, on a terminal, one progress line on
    stderr (the phase, the elapsed time and the planner's last stage note: "stage 2/2: 40
    nodes", ...); nothing with --json / --quiet or when stderr is not a terminal."""
    from supercav import pipeline, progress

    with progress.activity("solving", quiet=output.progress_quiet(args)) as line:
        def phase(name: str) -> None:
            set_phase(name)
            line.set_description(name)

        def stage(text: str) -> None:
            line.set_postfix_str(text)

        return pipeline.run(target, tr, phase=phase, progress=stage, **kw)


def finish(args, outcome, out, inputs: dict[str, bytes], keep_good: bool = True) -> int:
    """Write the outcome's set (beside a good set in DIR.<status> when it is not optimal and
    ``keep_good``), print its summary, return its exit status. Shared by dive and plan."""
    from supercav.export import is_good_set

    assessment = outcome.assessment
    record = output.with_provenance(outcome.record, RUN.get("argv", []), inputs)
    dest = out
    if not assessment.optimal and is_good_set(out) and keep_good:
        dest = out.with_name(f"{out.name}.{assessment.status}")  # never replace a good result
    record["out"] = str(dest)
    import uuid

    from supercav import pipeline

    set_phase("writing")
    record["run_id"] = uuid.uuid4().hex  # before the report, which shows it
    files = pipeline.set_files(outcome.result, record, animate=getattr(args, "animate", False))
    record = output.write(dest, files, record, args.force)
    if args.json:
        print(json.dumps(record))
    else:
        print("\n".join(outcome.summary_lines()))
        sens = record.get("sensitivities")
        if sens is not None:
            if "error" in sens:
                print(f"  sensitivities          not available: {sens['error']}")
            for key, v in sens.items():
                if isinstance(v, dict):
                    print(f"  {key:<22} {v['value']:+.6g} {v['unit']}")
        print(f"  files                  {dest}/: {', '.join(record['files'])}")
    if not assessment.optimal:
        kept = (f" (the optimal set in {out} is kept"
                + ("; --overwrite-failed replaces it)" if hasattr(args, "overwrite_failed")
                   else ")") if dest != out else "")
        print(f"{PROG}: {assessment.status}: {assessment.reason}; results in {dest}{kept}",
              file=sys.stderr)
    return assessment.exit_code
