"""The sweep's driver: cases shipped to a Dask cluster as plain records, rows streamed to
Parquet as they finish, a case whose worker died retried once (docs/sweep.md)."""

from __future__ import annotations

import sys
import time
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path

import pyarrow as pa

from .files import _dedupe, _prepare_out, _to_table, _write_part, _write_summary, schema
from .spec import Case, SweepSpec, load_spec
from .worker import empty_row as _empty_row
from .worker import run_case as _run_case
from .worker import structure_key as _structure_key

__all__ = ["run", "local_cluster"]

def local_cluster(n_workers: int = 2, quiet: bool = False):
    """A LocalCluster of ``n_workers`` single-threaded worker processes, with the scheduler set
    to give up on a task after the first worker death (the sweep retries it once itself).
    Its HTTP endpoints take a free port (":0": the default 8787 warns when another cluster
    holds it). ``quiet``: the cluster logs nothing below CRITICAL and its worker processes
    ignore SIGINT (a terminal's Ctrl-C reaches the driver, which closes the cluster; the CLI's
    choice)."""
    import logging
    import signal

    import dask
    from distributed import LocalCluster

    kw = {"silence_logs": logging.CRITICAL} if quiet else {}
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if quiet else None
    try:  # processes spawned while SIGINT is ignored keep ignoring it
        with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
            return LocalCluster(n_workers=n_workers, processes=True, threads_per_worker=1,
                                dashboard_address=":0", **kw)
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)


class _Progress:
    def __init__(self, progress, total: int, initial: int, failed: int):
        self.callback = progress if callable(progress) else None
        self.done, self.failed, self.total = initial, failed, total
        self.bar = None
        if progress is True:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="case", file=sys.stderr,
                            dynamic_ncols=True, desc="sweep")
            self.bar.set_postfix(done=self.done, failed=self.failed)

    def update(self, row: dict) -> None:
        self.done += 1
        self.failed += row["status"] == "failed"
        if self.bar is not None:
            self.bar.set_postfix(done=self.done, failed=self.failed, refresh=False)
            self.bar.update(1)
        if self.callback is not None:
            self.callback(row, self.done, self.total)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _structure_order(cases: Iterable[Case]) -> list[Case]:
    """Cases grouped by structure (so a worker meets one structure at a time)."""
    return sorted(cases, key=lambda c: (_structure_key(c.config), c.index))


def run(spec: SweepSpec | str | Path, client=None, out: str | Path | None = None,
        resume: bool = False, progress: bool | Callable[[dict, int, int], None] = False,
        workers: int = 2, batch_size: int = 4, flush_seconds: float = 10.0) -> pa.Table:
    """Run a sweep; return one row per case (a ``pyarrow.Table`` sorted by case index).

    ``spec``: a SweepSpec or the path of a sweep TOML file. ``client``: a
    ``distributed.Client`` (an existing cluster); None starts a :func:`local_cluster` of
    ``workers`` processes for this call. ``out``: directory for ``results/`` (Parquet parts, one
    per batch of ``batch_size`` rows or ``flush_seconds``), ``summary.csv`` and ``sweep.json``;
    None keeps the rows in memory only. ``resume``: keep the rows already in ``out`` and compute
    only the missing cases. ``progress``: True for a tqdm bar on stderr, or a callable
    ``(row, done, total)`` called as each case finishes.

    A case that does not converge is a row with its status; a case whose worker died is retried
    once, then recorded as ``"failed"``. ValueError for a bad spec or ``out``, before any work.
    """
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    if not (isinstance(flush_seconds, (int, float)) and flush_seconds >= 0):
        raise ValueError(f"flush_seconds must be a number >= 0, got {flush_seconds!r}")
    sch = schema(spec)
    cases = spec.case_list()
    out_dir = None if out is None else Path(out)
    saved = _prepare_out(out_dir, spec, resume) if out_dir is not None else None
    kept: list[dict] = []
    if saved is not None:
        known = {c.case_id for c in cases}
        kept = [r for r in saved.to_pylist() if r["case_id"] in known]
    done_ids = {r["case_id"] for r in kept}
    todo = [c for c in cases if c.case_id not in done_ids]
    rows: list[dict] = []
    pending: list[dict] = []
    last_flush = time.monotonic()

    def flush() -> None:
        nonlocal pending, last_flush
        if out_dir is not None and pending:
            _write_part(out_dir / "results", _to_table(pending, sch))
            _write_summary(out_dir, _dedupe(_to_table(kept + rows, sch)))
        pending = []
        last_flush = time.monotonic()

    bar = _Progress(progress, len(cases), len(kept),
                    sum(r["status"] == "failed" for r in kept))
    own = None
    try:
        if todo:
            from distributed import Client, as_completed

            if client is None:
                own = local_cluster(workers)
                client = Client(own)
            verify = spec.verify
            futures = {}
            for c in _structure_order(todo):
                f = client.submit(_run_case, c.record(verify), pure=False,
                                  key=f"sweep-{c.case_id}-1-{uuid.uuid4().hex[:8]}")
                futures[f] = (c, 1)
            queue = as_completed(list(futures))
            for fut in queue:
                c, attempt = futures.pop(fut)
                try:
                    row = fut.result()
                except Exception as exc:  # the worker died (KilledWorker) or was lost
                    if attempt < 2:
                        g = client.submit(_run_case, c.record(verify), pure=False,
                                          key=f"sweep-{c.case_id}-2-{uuid.uuid4().hex[:8]}")
                        futures[g] = (c, 2)
                        queue.add(g)
                        continue
                    row = _empty_row(c.record(verify))
                    row["message"] = (f"worker died twice ({type(exc).__name__}: "
                                      f"{' '.join(str(exc).split())})"[:500])
                row["attempts"] = attempt
                rows.append(row)
                pending.append(row)
                bar.update(row)
                if (len(pending) >= batch_size
                        or time.monotonic() - last_flush >= flush_seconds):
                    flush()
    finally:
        flush()
        bar.close()
        if own is not None:
            client.close()
            own.close()
    table = _dedupe(_to_table(kept + rows, sch))
    if out_dir is not None:
        _write_summary(out_dir, table)
    return table
