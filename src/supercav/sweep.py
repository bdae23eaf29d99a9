"""Envelope sweeps: many dives over a grid of inputs, run on ``dask.distributed``, streamed to
Parquet (docs/sweep.md).

A sweep is a :class:`SweepSpec`: a base dive configuration (any key ``supercav dive --config``
reads, plus ``params.NAME`` for vehicle parameters) and axes whose product, together with an
optional explicit list of cases, gives the cases. :func:`run` ships every case as a small plain
record (a dict of numbers and strings) to the workers of a Dask cluster, where
:func:`_solve_case` solves and replays it; nothing CasADi crosses a process boundary. Rows stream
into ``DIR/results/part-*.parquet`` (one file per batch, each written atomically), and
``DIR/summary.csv`` is rewritten (atomically) after every batch; ``resume=True`` recomputes only
the cases that have no row yet.

Status of a row (:func:`_case_status`, the one place the thresholds live): ``"optimal"`` only when
IPOPT returned Solve_Succeeded in every stage AND the forward replay (``verify_dive``) ends within
0.1 m in depth, 0.2 deg in pitch and 0.5 % in speed of the collocated end state; ``"acceptable"``
when a stage stopped at IPOPT's acceptable level and the replay passes; ``"unverified"`` when the
solver converged but the replay misses (or was not run); ``"failed"`` otherwise (no convergence,
trim failure, a worker that died twice), with the reason in ``message``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import sys
import time
import tomllib
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from .manoeuvres.config import DiveBounds, DiveConfig, config_from_dict
from .vehicle.params import VehicleParams, params_from_dict

__all__ = [
    "SweepSpec",
    "Case",
    "load_spec",
    "spec_from_dict",
    "run",
    "read_results",
    "local_cluster",
]

_DEG = math.pi / 180.0

# The acceptance thresholds of the forward replay (issue 4 / 10): one place only.

# Keys that the reusable planner of issue 7 takes as runtime parameters; every other key of a
# case's configuration is "structure" (a new planner/NLP).  Used only for the worker cache key.
_RUNTIME_KEYS = frozenset({
    "depth", "speed",
    "bounds.delta_N_max", "bounds.delta_F_max", "bounds.rate_N_max", "bounds.rate_F_max",
    "bounds.delta_N_max_deg", "bounds.delta_F_max_deg", "bounds.rate_N_max_degps",
    "bounds.rate_F_max_degps",
})

_TOP_KEYS = ("sweep", "base", "axes", "cases")
_SWEEP_KEYS = ("verify", "name")
_CONFIG_KEYS = frozenset(f.name for f in fields(DiveConfig)) - {"bounds", "params",
                                                                 "ipopt_options"}
_BOUND_KEYS = frozenset(f.name for f in fields(DiveBounds))
_PARAM_TYPES = {f.name: type(getattr(VehicleParams(), f.name)) for f in fields(VehicleParams)}
_SUBTABLES = ("bounds", "params", "ipopt")


# ------------------------------------------------------------------------------------------
# Spec
# ------------------------------------------------------------------------------------------
def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _flatten(table: dict, where: str) -> dict[str, Any]:
    """``{"bounds": {"x": 1}}`` -> ``{"bounds.x": 1}`` (quoted dotted keys stay as they are)."""
    flat: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, dict):
            if k not in _SUBTABLES:
                raise ValueError(f"{where}.{k}: unknown table (allowed tables: "
                                 f"{', '.join(_SUBTABLES)})")
            for k2, v2 in v.items():
                if isinstance(v2, dict):
                    raise ValueError(f"{where}.{k}.{k2}: nested tables are not allowed")
                flat[f"{k}.{k2}"] = v2
        else:
            flat[k] = v
    return flat


def _check_key(key: str, where: str) -> None:
    head, dot, tail = key.partition(".")
    if not dot:
        if key not in _CONFIG_KEYS:
            raise ValueError(f"{where}: unknown key {key!r} (allowed: "
                             f"{', '.join(sorted(_CONFIG_KEYS))}, bounds.NAME[_deg|_degps], "
                             f"params.NAME, ipopt.NAME)")
    elif head == "bounds":
        name = _bound_name(tail)
        if name not in _BOUND_KEYS:
            raise ValueError(f"{where}: unknown key {key!r} (bounds: "
                             f"{', '.join(sorted(_BOUND_KEYS))}; angles as NAME_deg, rates as "
                             f"NAME_degps)")
    elif head == "params":
        if tail not in _PARAM_TYPES:
            raise ValueError(f"{where}: unknown key {key!r} (params: any VehicleParams field: "
                             f"{', '.join(sorted(_PARAM_TYPES))})")
    elif head != "ipopt" or not tail:
        raise ValueError(f"{where}: unknown key {key!r} (allowed: DiveConfig keys, "
                         f"bounds.NAME[_deg|_degps], params.NAME, ipopt.NAME)")


def _check_value(key: str, value, where: str) -> None:
    """Types the dive readers would not name: numbers for bounds/params, a list for nodes."""
    head, _, tail = key.partition(".")
    if head == "bounds" and not _is_number(value):
        raise ValueError(f"{where}: {key} must be a number, got {value!r}")
    if head == "params":
        want = _PARAM_TYPES[tail]
        if want is float and not _is_number(value):
            raise ValueError(f"{where}: {key} must be a number, got {value!r}")
        if want is str and not isinstance(value, str):
            raise ValueError(f"{where}: {key} must be a string, got {value!r}")
    if key == "nodes" and not isinstance(value, list):
        raise ValueError(f"{where}: nodes must be a list of integers >= 2, got {value!r}")
    if head == "ipopt" and not isinstance(value, (int, float, str)):
        raise ValueError(f"{where}: {key} must be a number or a string, got {value!r}")


def _bound_name(tail: str) -> str:
    """The DiveBounds field of a bounds key (``delta_N_max_deg`` -> ``delta_N_max``)."""
    for suffix in ("_degps", "_deg"):
        if tail.endswith(suffix):
            return tail[:-len(suffix)]
    return tail


def _twins(key: str) -> list[str]:
    """The other spellings of the same bound (unit suffixes); the dive reader refuses the wrong
    ones with the suggested key."""
    if not key.startswith("bounds."):
        return []
    base = "bounds." + _bound_name(key[len("bounds."):])
    return [k for k in (base, base + "_deg", base + "_degps") if k != key]


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        for t in _twins(k):
            out.pop(t, None)
        out[k] = v
    return out


def build_config(flat: dict[str, Any]) -> DiveConfig:
    """The DiveConfig of one case from its flat plain dict (ValueError naming the field)."""
    data: dict[str, Any] = {}
    sub: dict[str, dict[str, Any]] = {"bounds": {}, "params": {}, "ipopt": {}}
    for k, v in flat.items():
        head, dot, tail = k.partition(".")
        if dot:
            sub[head][tail] = v
        else:
            data[k] = v
    for name in ("bounds", "ipopt"):
        if sub[name]:
            data[name] = sub[name]
    try:
        cfg = config_from_dict(data)
        if sub["params"]:
            cfg = replace(cfg, params=params_from_dict(sub["params"]))
    except TypeError as exc:
        raise ValueError(str(exc)) from None
    return cfg


def _effective(cfg: DiveConfig, key: str):
    """The value of ``key`` in a built configuration (for the axis columns of cases that do not
    set it)."""
    head, dot, tail = key.partition(".")
    if not dot:
        v = getattr(cfg, key)
        return list(v) if isinstance(v, tuple) else v
    if head == "bounds":
        name = _bound_name(tail)
        v = getattr(cfg.bounds, name)
        return v / _DEG if name != tail else v
    if head == "params":
        return getattr(cfg.params, tail)
    return dict(cfg.ipopt_options).get(tail if "." in tail else f"ipopt.{tail}")


def _kind(v) -> str:
    if isinstance(v, bool):
        return "bool"
    if _is_number(v):
        return "number"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "list"
    return type(v).__name__


@dataclass(frozen=True)
class Case:
    """One case: a plain record (what crosses the process boundary)."""

    case_id: str
    index: int
    values: dict[str, Any]  # axis column -> value (as given, degrees where the key says _deg)
    config: dict[str, Any]  # the flat configuration (base with the case's values)

    def record(self, verify: bool) -> dict[str, Any]:
        return {"case_id": self.case_id, "index": self.index, "values": dict(self.values),
                "config": dict(self.config), "verify": bool(verify)}


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: ``base`` (flat dive-config keys), ``axes`` (name, values) whose product gives
    cases, plus explicit ``cases`` (each a flat dict of overrides). Validated on construction:
    every case's DiveConfig is built, so a bad value raises ValueError naming it before any work.
    """

    base: dict[str, Any] = field(default_factory=dict)
    axes: tuple[tuple[str, tuple], ...] = ()
    cases: tuple[dict[str, Any], ...] = ()
    verify: bool = True
    name: str = "sweep"
    _cases: tuple[Case, ...] = field(default=(), init=False, repr=False, compare=False)
    _columns: tuple[tuple[str, str], ...] = field(default=(), init=False, repr=False,
                                                  compare=False)

    def __post_init__(self):
        if not isinstance(self.verify, bool):
            raise ValueError(f"sweep.verify must be true or false, got {self.verify!r}")
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"sweep.name must be a non-empty string, got {self.name!r}")
        base = dict(self.base)
        for k, v in base.items():
            _check_key(k, "base")
            _check_value(k, v, "base")
        try:
            build_config(base)
        except ValueError as exc:
            raise ValueError(f"base: {exc}") from None
        axes = tuple((str(n), tuple(vals)) for n, vals in self.axes)
        names = [n for n, _ in axes]
        if len(set(names)) != len(names):
            raise ValueError(f"axes: an axis is given twice in {names}")
        for n, vals in axes:
            where = f"axes.{n}"
            _check_key(n, where)
            if not vals:
                raise ValueError(f"{where} must be a non-empty list of values")
            kinds = {_kind(v) for v in vals}
            if len(kinds) > 1:
                raise ValueError(f"{where}: values must all be of one type, got "
                                 f"{sorted(kinds)}")
            for i, v in enumerate(vals):
                _check_value(n, v, f"{where}[{i}]")
                try:
                    build_config(_merge(base, {n: v}))
                except ValueError as exc:
                    raise ValueError(f"{where}[{i}]: {exc}") from None
        for n, _ in axes:
            for t in _twins(n):
                if t in names:
                    raise ValueError(f"axes.{n}: the same bound is also swept as axes.{t}")
        overrides: list[tuple[str, dict]] = []
        if axes:
            for combo in itertools.product(*(vals for _, vals in axes)):
                overrides.append(("axes", dict(zip(names, combo, strict=True))))
        for i, c in enumerate(self.cases):
            where = f"cases[{i}]"
            if not isinstance(c, dict) or not c:
                raise ValueError(f"{where} must be a non-empty table of dive keys")
            for k, v in c.items():
                _check_key(k, where)
                _check_value(k, v, where)
            overrides.append((where, dict(c)))
        if not overrides:
            raise ValueError("axes: the sweep has no cases (give [axes] and/or [[cases]])")
        columns = list(names)
        for _, ov in overrides:
            columns += [k for k in ov if k not in columns]
        built = []
        seen: dict[str, int] = {}
        width = max(4, len(str(len(overrides) - 1)))
        for index, (where, ov) in enumerate(overrides):
            flat = _merge(base, ov)
            try:
                cfg = build_config(flat)
            except ValueError as exc:
                label = where if where != "axes" else "axes product " + ", ".join(
                    f"{k}={v!r}" for k, v in ov.items())
                raise ValueError(f"{label}: {exc}") from None
            values = {c: (flat[c] if c in flat else _effective(cfg, c)) for c in columns}
            key = json.dumps(flat, sort_keys=True)
            if key in seen:
                raise ValueError(f"{where}: repeats case {seen[key]} (same inputs)")
            seen[key] = index
            built.append(Case(f"c{index:0{width}d}", index, values, flat))
        kinds = []
        for c in columns:
            ks = {_kind(case.values[c]) for case in built if case.values[c] is not None}
            if len(ks) > 1:
                raise ValueError(f"axes.{c}: values must all be of one type, got {sorted(ks)}")
            kinds.append((c, ks.pop() if ks else "number"))
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "axes", axes)
        object.__setattr__(self, "cases", tuple(dict(c) for c in self.cases))
        object.__setattr__(self, "_cases", tuple(built))
        object.__setattr__(self, "_columns", tuple(kinds))

    def case_list(self) -> list[Case]:
        return list(self._cases)

    @property
    def columns(self) -> list[str]:
        """The input columns of the table (every axis, then keys of explicit cases)."""
        return [c for c, _ in self._columns]

    def as_dict(self) -> dict:
        """Plain form (JSON-able; ``spec_from_dict`` reads it back)."""
        out: dict[str, Any] = {"sweep": {"verify": self.verify, "name": self.name},
                               "base": dict(self.base),
                               "axes": {n: list(v) for n, v in self.axes}}
        if self.cases:
            out["cases"] = [dict(c) for c in self.cases]
        return out

    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True).encode()).hexdigest()


def spec_from_dict(data: dict) -> SweepSpec:
    """A SweepSpec from the parsed sweep file (tables ``[sweep]``, ``[base]``, ``[axes]``,
    ``[[cases]]``); ValueError naming the field for anything unknown, empty or mistyped."""
    if not isinstance(data, dict):
        raise ValueError("the sweep file must be a TOML table")
    for k in data:
        if k not in _TOP_KEYS:
            raise ValueError(f"unknown top-level key {k!r} (allowed: {', '.join(_TOP_KEYS)})")
    opts = data.get("sweep", {})
    if not isinstance(opts, dict):
        raise ValueError("sweep must be a table")
    for k in opts:
        if k not in _SWEEP_KEYS:
            raise ValueError(f"sweep.{k}: unknown key (allowed: {', '.join(_SWEEP_KEYS)})")
    base = data.get("base", {})
    if not isinstance(base, dict):
        raise ValueError("base must be a table of dive configuration keys")
    axes_t = data.get("axes", {})
    if not isinstance(axes_t, dict):
        raise ValueError("axes must be a table of NAME = [values]")
    axes = []
    for name, vals in _flatten(axes_t, "axes").items() if axes_t else ():
        if not isinstance(vals, list):
            raise ValueError(f"axes.{name} must be a list of values, got {vals!r}")
        axes.append((name, tuple(vals)))
    cases = data.get("cases", [])
    if not isinstance(cases, list):
        raise ValueError("cases must be an array of tables ([[cases]])")
    flat_cases = []
    for i, c in enumerate(cases):
        if not isinstance(c, dict):
            raise ValueError(f"cases[{i}] must be a table")
        flat_cases.append(_flatten(c, f"cases[{i}]"))
    return SweepSpec(base=_flatten(base, "base"), axes=tuple(axes), cases=tuple(flat_cases),
                     verify=opts.get("verify", True), name=opts.get("name", "sweep"))


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep TOML file (see docs/sweep.md)."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ValueError(f"cannot read sweep file {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"sweep file {path} is not valid TOML: {exc}") from None
    return spec_from_dict(data)


# ------------------------------------------------------------------------------------------
# Worker side: one case -> one row
# ------------------------------------------------------------------------------------------
_CACHE: dict[str, dict] = {}  # per worker process: structure key -> reusable objects


def _structure_key(flat: dict[str, Any]) -> str:
    """Everything of a case that is not a runtime parameter of the planner (issue 7)."""
    return json.dumps({k: v for k, v in flat.items() if k not in _RUNTIME_KEYS},
                      sort_keys=True)


def _case_status(result, verification) -> tuple[str, str]:
    """(status, message) of a solved case: the earned status of
    :func:`supercav.manoeuvres.report.assess` (the same rules as ``supercav dive``)."""
    from .manoeuvres.report import assess

    a = assess(result, verification)
    return a.status, a.reason


def _empty_row(case: dict) -> dict[str, Any]:
    nan = float("nan")
    row = {"case_id": case["case_id"], "index": case["index"]}
    row.update(case["values"])
    row.update({
        "status": "failed", "message": "", "final_time_s": nan, "horizontal_distance_m": nan,
        "max_pitch_deg": nan, "max_immersion_m": nan, "transom_clearance_m": nan,
        "planed": None, "iterations": 0, "build_s": nan, "solve_s": nan, "verify_s": nan,
        "depth_error_m": nan, "pitch_error_deg": nan, "speed_error_rel": nan,
        "max_immersion_replay_m": nan, "trim_delta_N_deg": nan, "trim_delta_F_deg": nan,
        "stage_status": "", "worker": "", "attempts": 1,
        "config": json.dumps(case["config"], sort_keys=True),
    })
    return row


def _solve_case(cache: dict[str, dict], case: dict) -> dict[str, Any]:
    """Solve, replay and assess one case; return its row (never raises for non-convergence).

    ``cache`` (one per worker process) is keyed by the problem structure: a
    :class:`~supercav.manoeuvres.dive.DivePlanner` built once per structure re-solves every case
    of that structure for its depth, speed and deflection/rate bounds (no rebuild).
    """
    import numpy as np

    from .dde import TimeLimitExceeded, time_limit
    from .manoeuvres.checks import check_dive_physics
    from .manoeuvres.config import check_trim
    from .manoeuvres.dive import DivePlanner
    from .manoeuvres.snapshot import transom_immersion
    from .manoeuvres.verify import verify_dive
    from .vehicle.trim import trim

    row = _empty_row(case)
    cfg = build_config(case["config"])
    try:  # what `supercav dive` refuses up front is a row that says why, not a solve
        check_dive_physics(cfg)
        check_trim(cfg, trim(cfg.params, speed=cfg.speed))
    except ValueError as exc:
        row["message"] = f"refused before solving: {' '.join(str(exc).split())}"
        return row
    entry = cache.setdefault(_structure_key(case["config"]), {})
    build_s = 0.0
    if "planner" not in entry:
        entry["planner"] = DivePlanner(cfg)
        build_s = entry["planner"].build_time
    planner = entry["planner"]
    try:
        tr = planner.trim(cfg.speed)
    except ValueError:
        row["message"] = f"trim at speed {cfg.speed:g} m/s did not converge"
        return row
    row["trim_delta_N_deg"] = tr.delta_N / _DEG
    row["trim_delta_F_deg"] = tr.delta_F / _DEG
    result = planner.solve(depth=cfg.depth, speed=cfg.speed, bounds=cfg.bounds)
    stages = list(result.stages)
    row["iterations"] = int(sum(s.iterations for s in stages))
    row["build_s"] = float(build_s + sum(s.timings.get("build", 0.0) for s in stages))
    row["solve_s"] = float(sum(s.timings.get("solve", 0.0) for s in stages))
    row["stage_status"] = ",".join(str(s.status) for s in stages)
    verification = None
    if result.success:
        s = result.summary()
        row["final_time_s"] = s["final_time_s"]
        row["horizontal_distance_m"] = s["horizontal_distance_m"]
        row["max_pitch_deg"] = s["max_pitch_deg"]
        sol = result.solution
        h = transom_immersion(result, np.linspace(sol.t0, sol.tf, 201), raw=True)
        row["max_immersion_m"] = float(max(0.0, np.max(h)))
        row["transom_clearance_m"] = float(-np.max(h))
        row["planed"] = bool(np.max(h) > 0.0)
        if case["verify"]:
            tic = time.perf_counter()
            try:
                with time_limit(cfg.acceptance.max_wall_s, "the replay check",
                                "acceptance.max_wall_s"):
                    verification = verify_dive(result, local=False)
            except TimeLimitExceeded as exc:
                row["status"], row["message"] = "unverified", str(exc)
                return row
            row["verify_s"] = time.perf_counter() - tic
            row["depth_error_m"] = verification.depth_error_m
            row["pitch_error_deg"] = verification.pitch_error_deg
            row["speed_error_rel"] = verification.speed_error_rel
            row["max_immersion_replay_m"] = verification.max_h0_simulated_m
    row["status"], row["message"] = _case_status(result, verification)
    return row


def _run_case(case: dict) -> dict[str, Any]:
    """The task shipped to a worker: a plain dict in, a plain dict out (never raises)."""
    try:
        from distributed import get_worker

        worker = str(get_worker().address)
    except (ImportError, ValueError):
        worker = f"local pid {os.getpid()}"
    try:
        row = _solve_case(_CACHE, case)
    except Exception as exc:  # a bad case is a row, never a crash of the sweep
        row = _empty_row(case)
        row["message"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    row["worker"] = worker
    return row


# ------------------------------------------------------------------------------------------
# Table and files
# ------------------------------------------------------------------------------------------
_RESULT_FIELDS = [
    ("status", pa.string()), ("message", pa.string()),
    ("final_time_s", pa.float64()), ("horizontal_distance_m", pa.float64()),
    ("max_pitch_deg", pa.float64()), ("max_immersion_m", pa.float64()),
    ("transom_clearance_m", pa.float64()), ("planed", pa.bool_()),
    ("iterations", pa.int64()), ("build_s", pa.float64()), ("solve_s", pa.float64()),
    ("verify_s", pa.float64()), ("depth_error_m", pa.float64()),
    ("pitch_error_deg", pa.float64()), ("speed_error_rel", pa.float64()),
    ("max_immersion_replay_m", pa.float64()), ("trim_delta_N_deg", pa.float64()),
    ("trim_delta_F_deg", pa.float64()), ("stage_status", pa.string()), ("worker", pa.string()),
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


def _write_part(results: Path, table: pa.Table) -> Path:
    name = f"part-{time.time_ns():020d}-{uuid.uuid4().hex[:8]}.parquet"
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
    from .io import write_text_atomic

    write_text_atomic(out / "summary.csv", _csv_text(table))


def _prepare_out(out: Path, spec: SweepSpec, resume: bool) -> pa.Table | None:
    """Create/check ``out``; return the rows already saved (resume) or None."""
    from .io import write_json_atomic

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


# ------------------------------------------------------------------------------------------
# Driver
# ------------------------------------------------------------------------------------------
def local_cluster(n_workers: int = 2, quiet: bool = False):
    """A LocalCluster of ``n_workers`` single-threaded worker processes, with the scheduler set
    to give up on a task after the first worker death (the sweep retries it once itself).
    ``quiet``: the cluster logs nothing below CRITICAL and its worker processes ignore SIGINT
    (a terminal's Ctrl-C reaches the driver, which closes the cluster; the CLI's choice)."""
    import logging
    import signal

    import dask
    from distributed import LocalCluster

    kw = {"silence_logs": logging.CRITICAL} if quiet else {}
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if quiet else None
    try:  # processes spawned while SIGINT is ignored keep ignoring it
        with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
            return LocalCluster(n_workers=n_workers, processes=True, threads_per_worker=1,
                                dashboard_address=None, **kw)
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
