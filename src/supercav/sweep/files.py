"""The sweep's table and files: the Arrow schema, the Parquet parts under ``DIR/results/``
(each written atomically), ``summary.csv`` and ``sweep.json`` (docs/sweep.md)."""

from __future__ import annotations

import csv
import io
import json
import os
import time
import uuid
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .keys import _is_number
from .spec import SweepSpec

__all__ = ["schema", "read_results"]

_RESULT_FIELDS = [
    ("status", pa.string()), ("message", pa.string()),
    ("final_time_s", pa.float64()), ("horizontal_distance_m", pa.float64()),
    ("max_pitch_deg", pa.float64()), ("max_immersion_m", pa.float64()),
    ("transom_clearance_m", pa.float64()), ("planed", pa.bool_()),
    ("iterations", pa.int64()), ("build_s", pa.float64()), ("solve_s", pa.float64()),
    ("verify_s", pa.float64()), ("depth_error_m", pa.float64()),
    ("pitch_error_deg", pa.float64()), ("speed_error_rel", pa.float64()),
    ("max_immersion_replay_m", pa.float64()), ("trim_delta_N_deg", pa.float64()),
    ("trim_delta_F_deg", pa.float64()), ("constraint_violation_max", pa.float64()),
    ("stage_status", pa.string()), ("worker", pa.string()),
    ("attempts", pa.int64()), ("config", pa.string()),
]
_ARROW = {"number": pa.float64(), "bool": pa.bool_(), "string": pa.string(),
          "list": pa.string()}


def schema(spec: SweepSpec) -> pa.Schema:
    """Arrow schema of the results: case_id, index, one column per axis, then the results."""
    cols = [("case_id", pa.string()), ("index", pa.int64())]
    cols += [(c, _ARROW.get(k, pa.string())) for c, k in spec._columns]
    return pa.schema(cols + _RESULT_FIELDS)


def _to_table(rows: list[dict], sch: pa.Schema) -> pa.Table:
    fixed = []
    for r in rows:
        r = dict(r)
        for f in sch:
            v = r.get(f.name)
            if isinstance(v, list):
                r[f.name] = json.dumps(v)
            elif f.type == pa.float64() and v is not None and _is_number(v):
                r[f.name] = float(v)
        fixed.append(r)
    return pa.Table.from_pylist(fixed, schema=sch)


def _part_files(results: Path) -> list[Path]:
    return sorted(results.glob("part-*.parquet")) if results.is_dir() else []


def read_results(out: str | Path) -> pa.Table:
    """Every row saved under ``out/results/`` (one per case, sorted by index)."""
    results = Path(out) / "results"
    files = _part_files(results)
    if not files:
        raise ValueError(f"out: no results under {results}")
    tables = [pq.read_table(f) for f in files]
    table = pa.concat_tables(tables, promote_options="default")
    return _dedupe(table)


def _dedupe(table: pa.Table) -> pa.Table:
    """One row per case_id (the last written), sorted by index."""
    ids = table.column("case_id").to_pylist()
    last = {cid: i for i, cid in enumerate(ids)}
    if len(last) != len(ids):
        table = table.take(sorted(last.values()))
    return table.sort_by("index")


def _write_part(results: Path, table: pa.Table, tag: str = "") -> Path:
    """``table`` as one new Parquet part under ``results``, written atomically (temporary file,
    fsync, rename): ``part-<tag><ns>-<random>.parquet`` (the sweep and the campaign)."""
    name = f"part-{tag}{time.time_ns():020d}-{uuid.uuid4().hex[:8]}.parquet"
    tmp = results / f".{name}.tmp"
    try:
        pq.write_table(table, tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, results / name)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return results / name


def _csv_text(table: pa.Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(table.column_names)
    for r in table.to_pylist():
        w.writerow(["" if v is None else (repr(v) if isinstance(v, float) else v)
                    for v in r.values()])
    return buf.getvalue()


def _write_summary(out: Path, table: pa.Table) -> None:
    from ..io import write_text_atomic

    write_text_atomic(out / "summary.csv", _csv_text(table))


def _prepare_out(out: Path, spec: SweepSpec, resume: bool) -> pa.Table | None:
    """Create/check ``out``; return the rows already saved (resume) or None."""
    from ..io import write_json_atomic

    if out.exists() and not out.is_dir():
        raise ValueError(f"out must be a directory, {str(out)!r} is a file")
    results = out / "results"
    meta = out / "sweep.json"
    have = _part_files(results)
    if have and not resume:
        raise ValueError(f"out: {str(out)!r} already holds sweep results; resume it "
                         f"(--resume) or choose another --out")
    if resume and meta.exists():
        try:
            saved = json.loads(meta.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"out: cannot read {meta}: {exc}") from None
        if saved.get("fingerprint") != spec.fingerprint():
            raise ValueError(f"out: {str(out)!r} holds a different sweep (its sweep.json does "
                             f"not match this sweep file); use another --out")
    results.mkdir(parents=True, exist_ok=True)
    for tmp in results.glob(".part-*.tmp"):  # left by a run killed mid-write
        tmp.unlink(missing_ok=True)
    write_json_atomic(meta, {"fingerprint": spec.fingerprint(), "spec": spec.as_dict(),
                             "axes": [n for n, _ in spec.axes], "columns": spec.columns,
                             "cases": len(spec.case_list())})
    if not have:
        return None
    return read_results(out)

