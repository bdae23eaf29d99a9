"""Run a guidance Monte Carlo campaign from a spec and print its summary (docs/guidance.md).

The library calls the ``supercav guide SPEC.toml --monte-carlo N`` command is meant to map to:
``run_campaign(load_campaign(SPEC), runs=N, seed=S, out=DIR, resume=..., workers=K,
scheduler=ADDR, progress=True)``.

Run: ``PYTHONPATH=src OMP_NUM_THREADS=1 python examples/guidance/campaign.py SPEC.toml
[--runs N] [--seed S] [--out DIR] [--workers K] [--scheduler ADDR] [--resume]``.
"""

from __future__ import annotations

import argparse
import json
import sys

from supercav.guidance.campaign import load_campaign, run_campaign


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("spec")
    ap.add_argument("--runs", type=int, default=None)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--out", default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args()
    try:
        spec = load_campaign(args.spec)
        res = run_campaign(spec, runs=args.runs, seed=args.seed, out=args.out,
                           resume=args.resume, workers=args.workers, scheduler=args.scheduler,
                           progress=True)
    except ValueError as exc:
        print(exc, file=sys.stderr)
        return 2
    res.pop("rows")
    print(json.dumps(res, indent=1))
    return 0 if res["counts"]["reached"] == res["runs"] else 1


if __name__ == "__main__":
    sys.exit(main())
