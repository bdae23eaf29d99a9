"""The sweep file: :class:`SweepSpec` (base, axes, explicit cases), its :class:`Case` records and
the readers :func:`spec_from_dict` / :func:`load_spec` (docs/sweep.md).

Two kinds of base (``sweep.keys``): the dive (flat ``supercav dive --config`` keys) or any
manoeuvre spec file, ``[base] spec = "examples/manoeuvres/climb.toml"``, whose keys the axes
address by path (``start.depth``, ``phase[0].end.depth``, ...). Every case is built (its
DiveConfig or ManoeuvreSpec) when the SweepSpec is made, so a bad key or value raises one
ValueError naming it before any work.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import _validate as V
from .. import fields as F
from .keys import DiveKeys, SpecKeys, _flatten, _kind, flatten_any

__all__ = ["Case", "SweepSpec", "SweepOptions", "SweepFile", "spec_from_dict", "load_spec"]

_TOP_KEYS = ("sweep", "base", "axes", "cases")
_SWEEP_KEYS = ("verify", "name")


@dataclass(frozen=True)
class SweepOptions:
    """The ``[sweep]`` table of a sweep file."""

    verify: bool = F.setting(True, doc="replay every case forward (status 'optimal' needs it; "
                                       "false: converged cases are 'unverified')")
    name: str = F.setting("sweep", doc="name of the sweep (its figures' titles and its record)")

    def __post_init__(self):
        F.check(self, "sweep.")


def _table(value: Any, name: str, current: Any) -> dict:
    if not isinstance(value, dict):
        raise ValueError(f"{name}: must be a table (got {V.show(value)})")
    return value


def _cases(value: Any, name: str, current: Any) -> list:
    if not isinstance(value, list):
        raise ValueError(f"{name}: must be an array of tables ([[cases]]) (got {V.show(value)})")
    for i, c in enumerate(value):
        if not isinstance(c, dict):
            raise ValueError(f"{name}[{i}]: must be a table (got {V.show(c)})")
    return value


@dataclass(frozen=True)
class SweepFile:
    """A sweep file's tables (docs/sweep.md): ``[sweep]`` options, ``[base]`` (dive-config
    keys, or ``spec = FILE`` and that spec's keys), ``[axes]`` (KEY = [values]) and
    ``[[cases]]`` (explicit cases); the keys of the last three are checked by the base's own
    reader when the cases are built."""

    sweep: SweepOptions = F.setting(default_factory=SweepOptions, cls=SweepOptions,
                                    doc="[sweep]")
    base: dict = F.setting(default_factory=dict, kind="raw", parse=_table, allowed="a table",
                           doc="dive-config keys (`depth`, `bounds.delta_N_max_deg`, "
                               "`params.NAME`, `ipopt.NAME`), or `spec = FILE` and the spec's "
                               "keys by path")
    axes: dict = F.setting(default_factory=dict, kind="raw", parse=_table, allowed="a table",
                           doc="KEY = [values]: the cases are their product")
    cases: list = F.setting(default_factory=list, kind="raw", parse=_cases,
                            allowed="an array of tables",
                            doc="[[cases]] tables of keys: explicit cases after the product")


@dataclass(frozen=True)
class Case:
    """One case: a plain record (what crosses the process boundary)."""

    case_id: str
    index: int
    values: dict[str, Any]  # axis column -> value (as given, degrees where the key says _deg)
    config: dict[str, Any]  # the flat configuration (base with the case's values)
    spec: dict[str, Any] | None = None  # spec sweep: {"data": the spec file's table, "name"}

    def record(self, verify: bool) -> dict[str, Any]:
        out = {"case_id": self.case_id, "index": self.index, "values": dict(self.values),
               "config": dict(self.config), "verify": bool(verify)}
        if self.spec is not None:
            out["spec"] = self.spec
        return out


def _read_spec_file(path: Any, root: str) -> tuple[dict, str, str]:
    """(parsed table, file stem, SHA-256 of the bytes) of ``[base] spec``: the path as given,
    else relative to the sweep file's folder ``root``."""
    if not isinstance(path, str) or not path:
        raise ValueError(f"base.spec: must be the path of a manoeuvre spec file (got {path!r})")
    p = Path(path)
    if not p.is_absolute() and not p.exists() and root:
        p = Path(root) / p
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"base.spec: cannot read spec file {path}: {exc.strerror}") from None
    data = V.toml_file(p, "base.spec", raw)
    return data, p.stem, hashlib.sha256(raw).hexdigest()


def _check_axes(keys, base: dict, axes: tuple) -> list[str]:
    names = [n for n, _ in axes]
    if len(set(names)) != len(names):
        raise ValueError(f"axes: an axis is given twice in {names}")
    for n, vals in axes:
        where = f"axes.{n}"
        keys.check_key(n, where)
        if not vals:
            raise ValueError(f"{where}: must be a non-empty list of values")
        kinds = {_kind(v) for v in vals}
        if len(kinds) > 1:
            raise ValueError(f"{where}: values must all be of one type (got {sorted(kinds)})")
        for i, v in enumerate(vals):
            keys.check(n, v, f"{where}[{i}]")
            try:
                keys.build(keys.merge(base, {n: v}))
            except ValueError as exc:
                raise ValueError(f"{where}[{i}]: {exc}") from None
    for n, _ in axes:
        for t in keys.twins(n):
            if t in names:
                raise ValueError(f"axes.{n}: the same bound is also swept as axes.{t}")
    return names


def _overrides(keys, axes: tuple, names: list[str], cases: tuple) -> list[tuple[str, dict]]:
    out: list[tuple[str, dict]] = []
    if axes:
        for combo in itertools.product(*(vals for _, vals in axes)):
            out.append(("axes", dict(zip(names, combo, strict=True))))
    for i, c in enumerate(cases):
        where = f"cases[{i}]"
        if not isinstance(c, dict) or not c:
            raise ValueError(f"{where}: must be a non-empty table of keys")
        for k, v in c.items():
            keys.check(k, v, where)
        out.append((where, dict(c)))
    if not out:
        raise ValueError("axes: the sweep has no cases (give [axes] and/or [[cases]])")
    return out


def _build_cases(keys, base: dict, overrides, columns: list[str]) -> list[Case]:
    built = []
    seen: dict[str, int] = {}
    width = max(4, len(str(len(overrides) - 1)))
    for index, (where, ov) in enumerate(overrides):
        flat = keys.merge(base, ov)
        try:
            obj = keys.build(flat)
        except ValueError as exc:
            label = where if where != "axes" else "axes product " + ", ".join(
                f"{k}={v!r}" for k, v in ov.items())
            raise ValueError(f"{label}: {exc}") from None
        values = {c: (flat[c] if c in flat else keys.effective(obj, c)) for c in columns}
        key = json.dumps(flat, sort_keys=True)
        if key in seen:
            raise ValueError(f"{where}: repeats case {seen[key]} (same inputs)")
        seen[key] = index
        built.append(Case(f"c{index:0{width}d}", index, values, flat, keys.payload(obj)))
    return built


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: ``base`` (flat dive-config keys, or ``spec`` = a manoeuvre spec file and
    spec keys), ``axes`` (name, values) whose product gives cases, plus explicit ``cases``
    (each a flat dict of overrides). Validated on construction: every case's DiveConfig or
    ManoeuvreSpec is built, so a bad value raises ValueError naming it before any work.
    ``root``: the folder a relative ``base.spec`` path is also looked up in (the sweep file's).
    """

    base: dict[str, Any] = field(default_factory=dict)
    axes: tuple[tuple[str, tuple], ...] = ()
    cases: tuple[dict[str, Any], ...] = ()
    verify: bool = True
    name: str = "sweep"
    root: str = field(default="", compare=False)
    _cases: tuple[Case, ...] = field(default=(), init=False, repr=False, compare=False)
    _columns: tuple[tuple[str, str], ...] = field(default=(), init=False, repr=False,
                                                  compare=False)
    _spec_sha: str = field(default="", init=False, repr=False, compare=False)

    def __post_init__(self):
        SweepOptions(verify=self.verify, name=self.name)  # the [sweep] table's checks
        base = dict(self.base)
        keys: Any = DiveKeys()
        if "spec" in base:
            data, stem, sha = _read_spec_file(base["spec"], self.root)
            keys = SpecKeys(data, stem)
            object.__setattr__(self, "_spec_sha", sha)
        for k, v in base.items():
            if k != "spec":
                keys.check(k, v, "base")
        try:
            keys.build(base)
        except ValueError as exc:
            raise ValueError(f"base: {exc}") from None
        axes = tuple((str(n), tuple(vals)) for n, vals in self.axes)
        names = _check_axes(keys, base, axes)
        overrides = _overrides(keys, axes, names, self.cases)
        columns = list(names)
        for _, ov in overrides:
            columns += [k for k in ov if k not in columns]
        built = _build_cases(keys, base, overrides, columns)
        kinds = []
        for c in columns:
            ks = {_kind(case.values[c]) for case in built if case.values[c] is not None}
            if len(ks) > 1:
                raise ValueError(f"axes.{c}: values must all be of one type (got {sorted(ks)})")
            kinds.append((c, ks.pop() if ks else "number"))
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "axes", axes)
        object.__setattr__(self, "cases", tuple(dict(c) for c in self.cases))
        object.__setattr__(self, "_cases", tuple(built))
        object.__setattr__(self, "_columns", tuple(kinds))

    @property
    def is_spec_sweep(self) -> bool:
        """A sweep over a manoeuvre spec file ([base] spec = ...), not the dive."""
        return "spec" in self.base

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
        """SHA-256 of the sweep (and of the spec file's bytes in a spec sweep)."""
        d = self.as_dict()
        if self._spec_sha:
            d["spec_sha256"] = self._spec_sha
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


def _flat_table(table: dict, where: str, spec: bool) -> dict[str, Any]:
    return flatten_any(table) if spec else _flatten(table, where)


def spec_from_dict(data: dict, root: str | Path = "") -> SweepSpec:
    """A SweepSpec from the parsed sweep file (tables ``[sweep]``, ``[base]``, ``[axes]``,
    ``[[cases]]``, read by the one settings reader: SweepFile); ValueError naming the field for
    anything unknown, empty or mistyped. ``root``: the sweep file's folder (a relative
    ``base.spec`` is also looked up there)."""
    f = F.read(SweepFile, data, "")
    spec = "spec" in f.base
    axes = []
    for name, vals in _flat_table(f.axes, "axes", spec).items() if f.axes else ():
        if not isinstance(vals, list):
            raise ValueError(f"axes.{name}: must be a list of values (got {V.show(vals)})")
        axes.append((name, tuple(vals)))
    flat_cases = [_flat_table(c, f"cases[{i}]", spec) for i, c in enumerate(f.cases)]
    return SweepSpec(base=_flat_table(f.base, "base", spec), axes=tuple(axes),
                     cases=tuple(flat_cases), verify=f.sweep.verify, name=f.sweep.name,
                     root=str(root))


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep TOML file (see docs/sweep.md)."""
    return F.load(path, lambda t: spec_from_dict(t, root=Path(path).parent), "sweep file")

