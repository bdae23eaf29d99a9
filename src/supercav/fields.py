"""One settings mechanism: every settings object of the package declares its fields with
:func:`setting` (unit, allowed range or choices, doc), is checked by :func:`check`, read from a
TOML table by :func:`read` and documented by :func:`markdown_table` (docs/config.md is generated
from these by :mod:`supercav.settings_reference`).

SI units and radians inside. In a file, a field whose unit is ``rad`` is given in degrees as
``NAME_deg`` and one in ``rad/s`` in degrees per second as ``NAME_degps``; the bare radian name
is refused with the suggested key (``delta_N_max = 1.34`` would mean 76.8 degrees). Booleans are
never numbers. Every error is one line of one form::

    section.key: must be in [a, b] unit (got c)

naming the key as the file spells it, its allowed range and the value given; :func:`load` and
:func:`in_file` put the file's path in front (``FILE: section.key: ...``); the CLI exits 2 on it.

Kinds of field (``kind``, inferred from the default when not given):

``real``  a finite number (int or float, never bool) in [lo, hi] (either side open or absent)
``int``   an integer in [lo, hi]
``bool``  true or false
``choice`` one of ``choices``
``str``   a non-empty string
``reals`` / ``ints``  a non-empty list of them, each in [lo, hi] (``scalar=True``: a single
          value is also taken)
``spread`` a number w >= 0 (uniform in [-w, w]) or a table ``{low, high}``, each in [lo, hi]
``condition`` an end condition: a number (fixed), a ``[lo, hi]`` pair (a range), each in
          [lo, hi] of the field, or one of ``choices`` (named values such as ``"trim"``);
          read as ``(lo, hi)`` in SI or the name
``table`` a nested settings class ``cls``, read from the sub-table of its key
``tables`` a table or an array of tables, each a settings class ``cls``
``raw``   checked by the class itself (``parse``: a function ``(value, name, current)`` giving
          the field's value from the file's)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import MISSING, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from . import _validate as V

__all__ = ["setting", "like", "check", "read", "load", "in_file", "file_keys", "edge_key",
           "markdown_table", "default_text", "range_text", "numeric_fields", "KINDS"]

_DEG = math.pi / 180.0
#: unit inside -> (suffix of the key in a file, unit in a file)
EDGE_UNITS = {"rad": ("_deg", "deg"), "rad/s": ("_degps", "deg/s")}
KINDS = ("real", "int", "bool", "choice", "str", "reals", "ints", "spread", "condition",
         "table", "tables", "raw")
#: kinds whose values are numbers in the field's unit (``_deg`` / ``_degps`` keys for angles)
_NUMBER_KINDS = ("real", "reals", "spread", "condition")


def setting(default: Any = MISSING, unit: str = "", lo: float | None = None,
            hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False,
            doc: str = "", optional: bool = False, choices: tuple = (), kind: str | None = None,
            default_factory: Any = MISSING, key: str | None = None, cls: Any = None,
            scalar: bool = False, parse: Callable | None = None, in_file: bool = True,
            allowed: str = "", compare: bool = True, required: bool = False):
    """A dataclass field with its settings metadata.

    ``unit``: SI unit inside (``rad``/``rad/s`` are degrees at the edge); ``lo``/``hi``: the
    allowed range in that unit (``lo_open``/``hi_open``: open ends); ``optional``: None (unset)
    allowed; ``choices``: the allowed names; ``key``: the key in a file when it is not the
    field's name (or its ``_deg`` form); ``cls``: the settings class of a ``table`` or
    ``tables`` field; ``in_file``: False for a field no file sets; ``allowed``: the text of the
    allowed column when the class checks more than the range (e.g. ``< R``); ``required``: a
    file table must give it (also for a field with a placeholder default)."""
    if kind is None:
        kind = _infer_kind(default if default is not MISSING else
                           (default_factory() if default_factory is not MISSING else None),
                           choices, cls)
    if kind not in KINDS:
        raise ValueError(f"setting: kind must be one of {', '.join(KINDS)}, got {kind!r}")
    meta = {"unit": unit, "lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open,
            "doc": doc, "optional": optional, "choices": tuple(choices), "kind": kind,
            "key": key, "cls": cls, "scalar": scalar, "parse": parse, "in_file": in_file,
            "allowed": allowed, "required": required, "setting": True}
    kw: dict[str, Any] = {"metadata": meta, "compare": compare}
    if default_factory is not MISSING:
        kw["default_factory"] = default_factory
    elif default is not MISSING:
        kw["default"] = default
    return field(**kw)


def like(cls, name: str, **override):
    """A field with the settings (metadata and default) of ``cls``'s field ``name``, for a
    file table that takes a value of that object as it is (``override``: ``setting``
    arguments to change, e.g. ``default=None, optional=True``)."""
    f = next(x for x in fields(cls) if x.name == name)
    kw = {k: v for k, v in _meta(f).items() if k != "setting"}
    kw["choices"] = tuple(kw.get("choices", ()))
    if f.default is not MISSING:
        kw["default"] = f.default
    elif f.default_factory is not MISSING:  # type: ignore[misc]
        kw["default_factory"] = f.default_factory  # type: ignore[misc]
    kw.update(override)
    if "default" in override:
        kw.pop("default_factory", None)
    return setting(**kw)


def _infer_kind(default: Any, choices: tuple, cls: Any) -> str:
    if cls is not None:
        return "tables" if isinstance(default, tuple) else "table"
    if choices:
        return "bool" if set(choices) == {False, True} else "choice"
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float):
        return "real"
    if isinstance(default, str):
        return "str"
    if isinstance(default, tuple) and default:
        return "ints" if all(isinstance(v, int) and not isinstance(v, bool)
                             for v in default) else "reals"
    if is_dataclass(default):
        return "table"
    return "raw"


def _meta(f) -> dict:
    """The settings metadata of a dataclass field ({} for a field declared without it)."""
    return f.metadata if f.metadata.get("setting") else {}


def edge_key(f) -> tuple[str, str, float]:
    """(key in a file, unit in a file, factor file -> SI) of a field."""
    m = _meta(f)
    unit = m.get("unit", "")
    if m.get("key"):
        return m["key"], EDGE_UNITS.get(unit, (None, unit))[1], _DEG if unit in EDGE_UNITS \
            else 1.0
    if unit in EDGE_UNITS and m.get("kind") in _NUMBER_KINDS:
        suffix, edge_unit = EDGE_UNITS[unit]
        return f.name + suffix, edge_unit, _DEG
    return f.name, unit, 1.0


def file_keys(cls) -> dict[str, Any]:
    """{key in a file: field} of a settings class (every init field a file may set)."""
    out = {}
    for f in fields(cls):
        if not f.init or not _meta(f).get("in_file", True):
            continue
        out[edge_key(f)[0]] = f
    return out


# ------------------------------------------------------------------------------------------
# one value
# ------------------------------------------------------------------------------------------
def _range(m: dict, factor: float) -> tuple[float | None, float | None]:
    lo = None if m.get("lo") is None else m["lo"] / factor
    hi = None if m.get("hi") is None else m["hi"] / factor
    return lo, hi


def _one(kind: str, value: Any, name: str, m: dict, factor: float, unit: str) -> Any:
    lo, hi = _range(m, factor)
    if kind == "real":
        return V.real(value, name, lo, hi, unit, lo_open=m.get("lo_open", False),
                      hi_open=m.get("hi_open", False)) * factor
    if kind == "int":
        return V.integer(value, name, None if lo is None else int(lo),
                         None if hi is None else int(hi))
    if kind == "bool":
        return V.boolean(value, name)
    if kind == "choice":
        return V.choice(value, name, m["choices"])
    if kind == "str":
        if not isinstance(value, str) or not value:
            raise ValueError(f"{name}: must be a non-empty string (got {V.show(value)})")
        return value
    raise AssertionError(kind)


def check_value(f, value: Any, name: str | None = None, edge: bool = False) -> Any:
    """The field's value checked and normalised (SI, floats, tuples); ``edge``: ``value`` is as
    a file gives it (degrees for an angle). ValueError ``name: must be ... (got ...)``."""
    m = _meta(f)
    kind = m.get("kind", "raw")
    key, edge_unit, factor = edge_key(f)
    if not edge:
        factor, edge_unit = 1.0, m.get("unit", "")
        key = f.name
    edge_unit = "" if edge_unit == "-" else edge_unit
    name = key if name is None else name
    if value is None and m.get("optional"):
        return None
    if kind in ("real", "int", "bool", "choice", "str"):
        return _one(kind, value, name, m, factor, edge_unit)
    if kind in ("reals", "ints"):
        one = kind[:-1]
        if isinstance(value, (list, tuple)):
            if not value:
                raise ValueError(f"{name}: must be a non-empty list of "
                                 f"{_plural(one)} {_allowed(m, factor, edge_unit)} (got [])")
            return tuple(_one(one, v, f"{name}[{i}]", m, factor, edge_unit)
                         for i, v in enumerate(value))
        if m.get("scalar"):
            return _one(one, value, name, m, factor, edge_unit)
        raise ValueError(f"{name}: must be a list of {_plural(one)} "
                         f"{_allowed(m, factor, edge_unit)} (got {V.show(value)})")
    if kind == "spread":
        return _spread(value, name, m, factor, edge_unit)
    if kind == "condition":
        return _condition(value, name, m, factor, edge_unit)
    if kind == "table":
        if is_dataclass(value) and not isinstance(value, type):
            if m.get("cls") is not None and not isinstance(value, m["cls"]):
                raise ValueError(f"{name}: must be a {m['cls'].__name__} "
                                 f"(got {type(value).__name__})")
            return value
        return read(m["cls"], value, name + ".")
    if kind == "tables":
        if isinstance(value, dict):
            value = [value]
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{name}: must be a table or an array of tables "
                             f"(got {V.show(value)})")
        out = []
        for i, v in enumerate(value):
            if is_dataclass(v) and isinstance(v, m["cls"]):
                out.append(v)
            elif isinstance(v, dict):
                out.append(read(m["cls"], v, f"{name}[{i}]." if len(value) > 1 else name + "."))
            else:
                raise ValueError(f"{name}: must be a table or an array of tables "
                                 f"(got {V.show(v)})")
        return tuple(out)
    return value


def _spread(value: Any, name: str, m: dict, factor: float, unit: str) -> tuple[float, float]:
    """A number w (uniform in [-w, w]) or a table {low, high}, each inside [lo, hi]."""
    lo, hi = _range(m, factor)
    if isinstance(value, tuple) and len(value) == 2:  # already (low, high), in SI (a dataclass)
        value = {"low": value[0] / factor, "high": value[1] / factor}
    if isinstance(value, dict):
        bad = sorted(set(value) - {"low", "high"})
        if bad:
            raise ValueError(f"{name}.{bad[0]}: unknown key (allowed: low, high)")
        for k in ("low", "high"):
            if k not in value:
                raise ValueError(f"{name}.{k}: must be given (a table {{low, high}})")
        a = V.real(value["low"], f"{name}.low", lo, hi, unit)
        b = V.real(value["high"], f"{name}.high", a, hi, unit)
        return a * factor, b * factor
    bound = None if hi is None else min(hi, -lo) if lo is not None else hi
    w = V.real(value, name, 0.0, bound, unit)
    return -w * factor, w * factor


def _condition(value: Any, name: str, m: dict, factor: float,
               unit: str) -> tuple[float, float] | str:
    """A number (fixed: ``(v, v)``), a ``[lo, hi]`` pair with lo <= hi, each inside the field's
    range, or one of its ``choices``."""
    choices = m.get("choices", ())
    if isinstance(value, str) and value in choices:
        return value
    if isinstance(value, (list, tuple)):
        if len(value) != 2:
            raise ValueError(f"{name}: must be a number or a [lo, hi] pair "
                             f"(got {V.show(value)})")
        a = _one("real", value[0], f"{name}[0]", m, factor, unit)
        b = _one("real", value[1], f"{name}[1]", m, factor, unit)
        if a > b:
            raise ValueError(f"{name}: must be [lo, hi] with lo <= hi (got {V.show(value)})")
        return a, b
    if isinstance(value, str):
        named = ", ".join(repr(c) for c in choices)
        either = f"a number, a [lo, hi] pair or one of {named}" if named else \
            "a number or a [lo, hi] pair"
        raise ValueError(f"{name}: must be {either} (got {V.show(value)})")
    v = _one("real", value, name, m, factor, unit)
    return v, v


def _plural(kind: str) -> str:
    return {"real": "numbers", "int": "integers"}.get(kind, kind + "s")


def _allowed(m: dict, factor: float, unit: str) -> str:
    lo, hi = _range(m, factor)
    if lo is None and hi is None:
        return ""
    return "in " + V.range_text(lo, hi, unit, lo_open=m.get("lo_open", False),
                                hi_open=m.get("hi_open", False))


# ------------------------------------------------------------------------------------------
# an object
# ------------------------------------------------------------------------------------------
def check(obj: Any, prefix: str = "", names: Iterable[str] | None = None) -> None:
    """Check and normalise (floats, tuples) every settings field of ``obj`` (or those in
    ``names``) in place; for ``__post_init__`` of a frozen dataclass. ValueError naming the
    field (``prefix`` + its name) otherwise."""
    wanted = None if names is None else set(names)
    for f in fields(obj):
        m = _meta(f)
        if not m or m["kind"] == "raw" or (wanted is not None and f.name not in wanted):
            continue
        v = check_value(f, getattr(obj, f.name), prefix + f.name)
        if v is not getattr(obj, f.name):
            object.__setattr__(obj, f.name, v)


def read(cls, table: Any, where: str = "", base: Any = None,
         aliases: dict[str, dict[str, str]] | None = None, drop: Iterable[str] = ()) -> Any:
    """The settings object ``cls`` (``base`` with the table's keys set, else ``cls``'s
    defaults) from a file's table: keys as the file spells them (``NAME_deg`` for an angle),
    values checked against the fields' metadata, nested tables read the same way.

    ``where``: the table's key prefix in the file (``"bounds."``); ``aliases``: sub-tables whose
    keys set fields (``{"offset": {"depth": "offset_depth_m"}}``); ``drop``: keys refused here
    with the reason given by the caller (not listed as allowed). One ValueError
    ``where.key: ...`` for an unknown key (listing the allowed ones, and the class's
    ``__file_hints__[key]`` where it has one), a bare radian key (naming
    the ``_deg`` key), a value of the wrong type or out of its range, or a check of the class."""
    if not isinstance(table, dict):
        raise ValueError(f"{where.rstrip('.') or 'the file'}: must be a table of keys "
                         f"(got {V.show(table)})")
    kw = read_kw(cls, table, where, base, aliases, drop)
    missing = [edge_key(f)[0] for f in fields(cls) if f.init and f.name not in kw and (
        _meta(f).get("required") or (f.default is MISSING
                                     and f.default_factory is MISSING))]  # type: ignore[misc]
    if base is None and missing:
        raise ValueError(f"{where}{missing[0]}: must be given")
    try:
        return replace(base, **kw) if base is not None else cls(**kw)
    except TypeError as exc:  # pragma: no cover - every key is a field
        raise ValueError(f"{where.rstrip('.') or cls.__name__}: {exc}") from None


def read_kw(cls, table: Any, where: str = "", base: Any = None,
            aliases: dict | None = None, drop: Iterable[str] = ()) -> dict[str, Any]:
    """The keyword arguments of ``cls`` from a file's table, each value checked and in SI (see
    :func:`read`; the class's own cross-field checks are not run)."""
    if not isinstance(table, dict):
        raise ValueError(f"{where.rstrip('.') or 'the file'}: must be a table of keys "
                         f"(got {V.show(table)})")
    keys = {k: f for k, f in file_keys(cls).items() if k not in set(drop)}
    aliases = aliases or getattr(cls, "__file_aliases__", {})
    by_name = {f.name: f for f in fields(cls)}
    kw: dict[str, Any] = {}
    for key, value in table.items():
        if key in aliases:
            kw.update(_read_alias(cls, key, aliases[key], value, where, by_name))
            continue
        f = keys.get(key)
        if f is None:
            raise _unknown(cls, key, where, list(keys) + list(aliases))
        m = _meta(f)
        name = where + key
        if m.get("parse") is not None:
            current = getattr(base, f.name) if base is not None else _default(f)
            kw[f.name] = m["parse"](value, name, current)
        elif m.get("kind") == "table" and isinstance(value, dict):
            sub_base = getattr(base, f.name) if base is not None else None
            kw[f.name] = read(m["cls"], value, name + ".", base=sub_base)
        elif m:
            kw[f.name] = check_value(f, value, name, edge=True)
        else:  # a field declared without metadata: the class checks it
            kw[f.name] = tuple(value) if isinstance(value, list) else value
    return kw


def _read_alias(cls, table_key: str, spec: Any, value: Any, where: str, by_name: dict) -> dict:
    mapping = spec if isinstance(spec, dict) else spec[0]
    convert = None if isinstance(spec, dict) else spec[1]
    name = where + table_key
    if not isinstance(value, dict):
        raise ValueError(f"{name}: must be a table (keys: {', '.join(mapping)})")
    out = {}
    for k, v in value.items():
        if k not in mapping:
            raise ValueError(f"{name}.{k}: unknown key (allowed: {', '.join(mapping)})")
        if convert is not None:
            v = convert(v, f"{name}.{k}")
        f = by_name[mapping[k]]
        out[f.name] = check_value(f, v, f"{name}.{k}") if _meta(f) else v
    return out


def _unknown(cls, key: str, where: str, allowed: list[str]) -> ValueError:
    for f in fields(cls):
        unit = _meta(f).get("unit", "")
        if unit in EDGE_UNITS and key in (f.name, f.name + "_deg", f.name + "_degps") and \
                edge_key(f)[0] in allowed:
            suffix = EDGE_UNITS[unit][0]
            if key == f.name:
                return V.angle_key_error(where, key, suffix)
            return ValueError(f"{where}{key}: wrong unit suffix: use {where}{f.name}{suffix}")
    hint = getattr(cls, "__file_hints__", {}).get(key)
    return ValueError(f"{where}{key}: unknown key (allowed: {', '.join(sorted(allowed))})"
                      + (f" ({hint})" if hint else ""))


def _default(f) -> Any:
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return None


def in_file(path: Any, fn: Callable, *args, **kwargs) -> Any:
    """``fn(*args, **kwargs)`` with the file's path put in front of its ValueError
    (``FILE: key: ...``)."""
    try:
        return fn(*args, **kwargs)
    except ValueError as exc:
        text = str(exc)
        prefix = f"{path}: "
        raise ValueError(text if text.startswith(prefix) else prefix + text) from None


def load(path: str | Path, reader: Callable[[dict], Any], what: str,
         data: bytes | None = None) -> Any:
    """The one file reader: the TOML table of ``path`` (``data``: its bytes as already read,
    `_validate.toml_file`) given to ``reader``; any ValueError as ``FILE: key: ...``."""
    table = V.toml_file(path, what, data)
    return in_file(path, reader, table)


# ------------------------------------------------------------------------------------------
# the docs
# ------------------------------------------------------------------------------------------
def _fmt(x: Any, factor: float) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        return f"{x / factor:.6g}"
    if isinstance(x, str):
        return repr(x)
    return str(x)


def default_text(f) -> str:
    """The default of a field as a file would give it."""
    _, _, factor = edge_key(f)
    m = _meta(f)
    d = _default(f)
    if m.get("required") or (f.default is MISSING
                             and f.default_factory is MISSING):  # type: ignore[misc]
        return "required"
    if d is None:
        return "unset"
    if m.get("kind") in ("table", "tables") or (is_dataclass(d) and not isinstance(d, type)):
        return "(table)" if d != () else "none"
    if isinstance(d, tuple):
        if m.get("kind") == "spread":
            return f"[{_fmt(d[0], factor)}, {_fmt(d[1], factor)}]"
        return "[" + ", ".join(_fmt(x, factor) for x in d) + "]"
    return _fmt(d, factor)


def range_text(f) -> str:
    """The allowed column of a field."""
    m = _meta(f)
    if not m:
        return ""
    _, unit, factor = edge_key(f)
    kind = m["kind"]
    extra = m.get("allowed", "")
    if kind == "bool":
        text = "true or false"
    elif kind == "choice":
        text = "one of " + ", ".join(f"'{c}'" for c in m["choices"])
    elif kind == "str":
        text = "a string"
    elif kind in ("table", "tables"):
        text = "a table" if kind == "table" else "tables"
    elif kind == "raw":
        text = ""
    else:
        lo, hi = _range(m, factor)
        rng = V.range_text(lo, hi, lo_open=m["lo_open"], hi_open=m["hi_open"]) \
            if (lo is not None or hi is not None) else "finite"
        text = {"real": rng, "int": f"integer {_in(rng)}",
                "reals": f"list, each {_in(rng)}" + (" (or one number)" if m["scalar"] else ""),
                "ints": f"list of integers, each {_in(rng)}" + (" (or one)" if m["scalar"]
                                                                 else ""),
                "spread": f"w in [0, {hi:g}] (uniform +-w) or {{low, high}} in {rng}"
                if hi is not None else "w >= 0 (uniform +-w) or {low, high}",
                "condition": f"a number or [lo, hi], each {_in(rng)}"
                + "".join(f" or '{c}'" for c in m["choices"])}[kind]
    if extra:
        text = f"{text}, {extra}" if text else extra
    if m.get("optional"):
        text += " or unset"
    return text


def _in(rng: str) -> str:
    return f"in {rng}" if rng[:1] in "[(" else rng


def markdown_table(cls, prefix: str = "", skip: Iterable[str] = ()) -> list[str]:
    """The rows ``| key | unit | default | allowed | meaning |`` of every key a file may set
    (nested ``table`` fields are listed by their own tables, not here)."""
    rows = ["| key | unit | default | allowed | meaning |", "|---|---|---|---|---|"]
    skip = set(skip)
    for key, f in file_keys(cls).items():
        m = _meta(f)
        if key in skip or m.get("kind") == "table":
            continue
        _, unit, _ = edge_key(f)
        doc = m.get("doc", "").replace("|", "\\|")
        rows.append(f"| `{prefix}{key}` | {unit or '-'} | {default_text(f)} | "
                    f"{range_text(f)} | {doc} |")
    return rows


def numeric_fields(cls) -> list[tuple[str, Any]]:
    """(key in a file, field) of every real, integer or end-condition field with a range (for
    the property test and the docs)."""
    out = []
    for key, f in file_keys(cls).items():
        m = _meta(f)
        if m.get("kind") in ("real", "int", "condition") and (m.get("lo") is not None
                                                              or m.get("hi") is not None):
            out.append((key, f))
    return out
