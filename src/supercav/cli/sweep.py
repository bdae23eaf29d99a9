"""``supercav sweep FILE``: an envelope sweep on a Dask cluster; ``--plot DIR`` redraws its
maps. The output folder is claimed like a set's (ownership, lock) and every file in it is
written atomically; the rows are Parquet parts, so a killed sweep resumes without loss."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from . import output
from .common import PROG, CliError, integer, json_safe, read_toml, warn
from .supervisor import RUN, set_phase, supervised

HELP = "envelope sweep of dives on a Dask cluster (docs/sweep.md)"
MAX_WORKERS = 64
MAX_CASES_DEFAULT = 2000  # a larger sweep needs --max-cases (10,000 cases: hours of CPU)
WARN_CASES = 200
SECONDS_PER_CASE = 3.0  # s of one worker per default dive case, measured (docs/sweep.md)
# what a sweep folder may hold besides results/ (anything else is a user's file)
SWEEP_FILES = ("summary.csv", "sweep.json", "run.json", "report.html")


def setup(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", nargs="?", metavar="FILE.toml", default=None,
                   help="sweep file: [base] dive keys, [axes] NAME = [values], [[cases]]")
    p.add_argument("--workers", metavar="K", default=None,
                   type=integer(1, MAX_WORKERS, " (worker processes)"),
                   help="worker processes of the local Dask cluster (default 2)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="address of an existing Dask scheduler (default: a local cluster); it "
                        "is trusted completely (Dask runs what it sends)")
    p.add_argument("--out", metavar="DIR", default="out/sweep",
                   help="directory for results/ (Parquet), summary.csv and the maps "
                        "(default out/sweep)")
    p.add_argument("--resume", action="store_true",
                   help="keep the rows already in --out and compute only the missing cases")
    p.add_argument("--plot", metavar="DIR", default=None,
                   help="redraw the maps of the sweep saved in DIR, without solving")
    p.add_argument("--max-cases", metavar="N", default=MAX_CASES_DEFAULT,
                   type=integer(1, 10**6), help="refuse a sweep of more cases than this "
                                                f"(default {MAX_CASES_DEFAULT})")
    p.add_argument("--force", action="store_true",
                   help="use --out even if it holds files that are not part of a sweep")
    p.add_argument("--check", action="store_true",
                   help="check the sweep file, every case and --out; exit 0 without solving")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object, no progress bar (default: table and bar)")


def foreign_in_sweep_out(out: Path) -> list[str]:
    """Entries of an existing sweep folder that a sweep did not write."""
    allowed = set(SWEEP_FILES) | {"results"}
    names = sorted(p.name for p in out.iterdir())
    if names and "sweep.json" not in names:
        return names
    foreign = []
    for n in names:
        if n.startswith(".") and n.endswith(".tmp"):
            continue
        if n not in allowed and not (n.startswith("sweep_") and n.endswith(".png")):
            foreign.append(n)
    results = out / "results"
    if results.is_dir():
        foreign += [f"results/{p.name}" for p in results.iterdir()
                    if not (p.name.startswith("part-") and p.name.endswith(".parquet"))
                    and not (p.name.startswith(".part-") and p.name.endswith(".tmp"))]
    elif results.exists():
        foreign.append("results")
    return foreign


def claim(text: str, force: bool):
    return output.claim_folder(text, force, foreign_in_sweep_out, "a sweep's output")


def load(path: str):
    """The sweep spec and its bytes; the IPOPT options checked as `dive` checks them (a case
    that `dive` would refuse for its physics or trim is a row that says why, sweep.py)."""
    from supercav import sweep
    from supercav.manoeuvres.config import check_ipopt_options

    table, data = read_toml(path, "FILE.toml")
    try:
        spec = sweep.spec_from_dict(table)
    except ValueError as exc:
        raise CliError(f"{path}: {exc}") from None
    seen: set = set()
    for c in spec.case_list():  # the IPOPT options: checked once per distinct set
        cfg = sweep.build_config(c.config)
        key = json.dumps(cfg.ipopt_options, sort_keys=True, default=str)
        if key not in seen:
            seen.add(key)
            try:
                check_ipopt_options(cfg.ipopt_options)
            except ValueError as exc:
                raise CliError(f"{path} [base.ipopt]: {exc}") from None
    return spec, data


def run(args: argparse.Namespace) -> int:
    if args.plot is not None:
        if args.file is not None:
            raise CliError("give either a sweep FILE or --plot DIR, not both")
        out = Path(args.plot)
        if not (out / "sweep.json").is_file():
            raise CliError(f"--plot {args.plot!r}: no results of a sweep there (no sweep.json)")
        out, lock = claim(args.plot, True)
        with lock:
            return supervised(lambda: _replot(args, out))
    if args.file is None:
        raise CliError("the sweep FILE is required (or --plot DIR)")
    if args.scheduler is not None and args.workers is not None:
        raise CliError("--workers starts a local cluster; it cannot be used with --scheduler")
    spec, data = load(args.file)
    if args.scheduler is not None:
        probe_scheduler(args.scheduler)
    n = len(spec.case_list())
    if n > args.max_cases:
        raise CliError(f"the sweep has {n} cases, more than --max-cases {args.max_cases} "
                       f"(about {n * SECONDS_PER_CASE / 3600 / (args.workers or 2):.1f} h on "
                       f"{args.workers or 2} workers): raise --max-cases to run it")
    workers = args.workers or 2
    if args.scheduler is None and workers > (os.cpu_count() or 1):
        warn(f"--workers {workers} is more than this machine's {os.cpu_count()} cores: the "
             "cases will share them")
    if n >= WARN_CASES:
        warn(f"{n} cases: about {n * SECONDS_PER_CASE / 60 / workers:.0f} min on {workers} "
             "workers")
    out, lock = claim(args.out, args.force)
    with lock:
        if args.check:
            print(f"{PROG}: inputs OK (sweep of {n} cases, --out {out})")
            return 0
        return supervised(lambda: _work(args, spec, data, out, workers), grace=15.0)


def probe_scheduler(address: str) -> None:
    """--scheduler answers on its TCP port (before any work; the client connects later, in the
    supervised process)."""
    import socket
    from urllib.parse import urlsplit

    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or not port:
        raise CliError(f"--scheduler must be an address tcp://HOST:PORT, got {address!r}")
    try:
        with socket.create_connection((host, port), timeout=10):
            pass
    except OSError as exc:
        raise CliError(f"--scheduler: cannot connect to {address!r}: "
                       f"{exc.strerror or exc}") from None


def _save_maps(table, out: Path, axes: list[str]) -> list[str]:
    from supercav import plots

    x = "depth" if "depth" in axes else (axes[0] if axes else "depth")
    rest = [a for a in axes if a != x]
    y = "speed" if "speed" in rest else (rest[0] if rest else None)
    names = []
    for name, fig in plots.sweep_figures(table, x, y).items():
        plots.save_figure(fig, out / name)
        names.append(name)
    return names


def _replot(args, out: Path) -> int:
    from supercav import sweep

    try:
        axes = list(json.loads((out / "sweep.json").read_text()).get("axes", []))
    except (OSError, ValueError):
        axes = []
    table = sweep.read_results(out)
    set_phase("writing")
    names = _save_maps(table, out, axes)
    set_phase("done")
    if args.json:
        print(json.dumps({"out": str(out), "files": names, "cases": table.num_rows}))
    else:
        print(f"{table.num_rows} cases from {out}/results: wrote {', '.join(names)}")
    return 0


def _quiet_dask() -> None:
    import logging

    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _work(args, spec, data: bytes, out: Path, workers: int) -> int:
    from distributed import Client

    from supercav import sweep
    from supercav.io import write_json_atomic

    from .common import provenance

    _quiet_dask()
    set_phase("solving")
    own = None
    if args.scheduler is not None:
        try:
            client = Client(args.scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise RuntimeError(f"--scheduler: cannot connect to {args.scheduler!r}: "
                               f"{exc}") from None
    else:
        own = sweep.local_cluster(workers, quiet=True)
        client = Client(own)
    try:
        table = sweep.run(spec, client=client, out=out, resume=args.resume,
                          progress=not args.json, workers=workers)
    finally:
        client.close()
        if own is not None:
            own.close()
    set_phase("writing")
    axes = [n for n, _ in spec.axes]
    names = _save_maps(table, out, axes)
    from supercav import report_html

    report_html.write_report(out / "report.html", report_html.sweep_report(
        table, {n: (out / n).read_bytes() for n in names}, axes=axes,
        spec=data.decode("utf-8"), title=f"Sweep {spec.name}"))
    names.append("report.html")
    rows = table.to_pylist()
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    write_json_atomic(out / "run.json", json_safe({
        "cases": len(rows), "counts": counts,
        "provenance": provenance(RUN.get("argv", []), {"sweep": data})}))
    set_phase("done")
    others = [r for r in rows if r["status"] != "optimal"]
    if args.json:
        print(json.dumps(json_safe({
            "out": str(out), "cases": len(rows), "counts": counts,
            "files": ["results/", "summary.csv", "sweep.json", "run.json", *names],
            "not_optimal": [{"case_id": r["case_id"], "status": r["status"],
                             "message": r["message"],
                             **{c: r[c] for c in spec.columns}} for r in others]})))
    else:
        print(f"Sweep {spec.name}: {len(rows)} cases, "
              + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())))
        for r in others:
            inputs = ", ".join(f"{c}={r[c]}" for c in spec.columns)
            print(f"  {r['case_id']} ({inputs}): {r['status']}: {r['message']}")
        print(f"  files  {out}/: results/, summary.csv, sweep.json, run.json, "
              f"{', '.join(names)}")
    if others:
        print(f"{PROG}: error: {len(others)} of {len(rows)} cases not optimal; see "
              f"{out}/summary.csv", file=sys.stderr)
        return 1
    return 0
