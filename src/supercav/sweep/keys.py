"""Sweep keys: how an axis or a case addresses what it changes.

A dive sweep addresses the keys of ``supercav dive --config`` (flat: ``depth``,
``bounds.delta_N_max_deg``, ``params.NAME``, ``ipopt.NAME``), built by :func:`build_config`;
a spec sweep (``[base] spec = "FILE.toml"``) addresses the keys of the manoeuvre spec file by
their path (``start.depth``, ``phase[0].end.depth``, ``phase[0].bounds.delta_N_max_deg``,
``solver.nodes``, ``mesh``, ...), set into the parsed file by :func:`set_key` and read by
``manoeuvres.spec.spec_from_dict`` (which names any unknown key).
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import fields, replace
from typing import Any

from .. import fields as F
from ..manoeuvres.config import DiveBounds, DiveConfig, config_from_dict
from ..vehicle.params import VehicleParams, params_from_dict

_DEG = math.pi / 180.0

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
# the top-level keys of a dive-config file (supercav.fields: its tables are flat prefixes here)
_CONFIG_KEYS = frozenset(F.file_keys(DiveConfig)) - {"bounds", "acceptance", "ipopt"}
_BOUND_KEYS = frozenset(f.name for f in fields(DiveBounds))
_PARAM_TYPES = {f.name: type(getattr(VehicleParams(), f.name)) for f in fields(VehicleParams)}
_SUBTABLES = ("bounds", "params", "ipopt")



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
            raise ValueError(f"{key}: unknown key (allowed: "
                             f"{', '.join(sorted(_CONFIG_KEYS))}, bounds.NAME[_deg|_degps], "
                             f"params.NAME, ipopt.NAME)")
    elif head == "bounds":
        name = _bound_name(tail)
        if name not in _BOUND_KEYS:
            raise ValueError(f"{key}: unknown key (bounds: "
                             f"{', '.join(sorted(_BOUND_KEYS))}; angles as NAME_deg, rates as "
                             f"NAME_degps)")
    elif head == "params":
        if tail not in _PARAM_TYPES:
            raise ValueError(f"{key}: unknown key (params: any VehicleParams field: "
                             f"{', '.join(sorted(_PARAM_TYPES))})")
    elif head != "ipopt" or not tail:
        raise ValueError(f"{key}: unknown key (allowed: DiveConfig keys, "
                         f"bounds.NAME[_deg|_degps], params.NAME, ipopt.NAME)")


def _check_value(key: str, value, where: str) -> None:
    """Types the dive readers would not name: numbers for bounds/params, a list for nodes."""
    head, _, tail = key.partition(".")
    if head == "bounds" and not _is_number(value):
        raise ValueError(f"{where}: {key}: must be a number (got {value!r})")
    if head == "params":
        want = _PARAM_TYPES[tail]
        if want is float and not _is_number(value):
            raise ValueError(f"{where}: {key}: must be a number (got {value!r})")
        if want is str and not isinstance(value, str):
            raise ValueError(f"{where}: {key}: must be a string (got {value!r})")
    if key == "nodes" and not isinstance(value, list):
        raise ValueError(f"{where}: nodes: must be a list of integers >= 2 (got {value!r})")
    if head == "ipopt" and not isinstance(value, (int, float, str)):
        raise ValueError(f"{where}: {key}: must be a number or a string (got {value!r})")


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




# ------------------------------------------------------------------------------------------
# Spec keys ([base] spec = "FILE.toml")
# ------------------------------------------------------------------------------------------
_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


def flatten_any(table: dict, prefix: str = "") -> dict[str, Any]:
    """Nested tables -> dotted keys (``{"start": {"depth": [..]}}`` -> ``start.depth``); quoted
    dotted keys (``"phase[0].end.depth"``) stay as they are."""
    flat: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, dict):
            flat.update(flatten_any(v, f"{prefix}{k}."))
        else:
            flat[prefix + k] = v
    return flat


def parse_key(key: str) -> list[tuple[str, int | None]]:
    """``phase[0].end.depth`` -> [("phase", 0), ("end", None), ("depth", None)]."""
    out = []
    for part in str(key).split("."):
        m = _PART.match(part)
        if not m:
            raise ValueError(f"{key!r} is not a spec key (NAME.NAME or NAME[k].NAME, e.g. "
                             f"start.depth, phase[0].end.depth)")
        out.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return out


def set_key(data: dict, key: str, value: Any) -> None:
    """Set the spec key ``key`` in the parsed spec file ``data`` (tables on the way are made);
    ValueError naming the key for a phase index the file does not have or a value in the way
    of a table."""
    node: Any = data
    parts = parse_key(key)
    for i, (name, idx) in enumerate(parts):
        last = i == len(parts) - 1
        if idx is None:
            if last:
                node[name] = value
                return
            nxt = node.setdefault(name, {})
            if not isinstance(nxt, dict):
                raise ValueError(f"{key}: unknown key ({name} is a value, not a "
                                 f"table)")
            node = nxt
            continue
        items = node.get(name)
        if not isinstance(items, list):
            raise ValueError(f"{key}: unknown key (the spec has no [[{name}]] "
                             f"tables)")
        if idx >= len(items):
            raise ValueError(f"{key}: unknown key (the spec has {len(items)} "
                             f"[[{name}]] table(s): index 0 to {len(items) - 1})")
        if last:
            items[idx] = value
            return
        if not isinstance(items[idx], dict):
            raise ValueError(f"{key}: unknown key ({name}[{idx}] is not a table)")
        node = items[idx]


def get_key(data: dict, key: str) -> Any:
    """The value of spec key ``key`` in ``data`` (None when the file does not set it)."""
    node: Any = data
    for name, idx in parse_key(key):
        if not isinstance(node, dict) or name not in node:
            return None
        node = node[name]
        if idx is not None:
            if not isinstance(node, list) or idx >= len(node):
                return None
            node = node[idx]
    return node


def build_spec(data: dict, flat: dict[str, Any], name: str):
    """(ManoeuvreSpec, the spec file's data with the keys of ``flat`` set); ValueError naming
    the key for anything the spec reader refuses (an unknown key, a value out of range)."""
    from ..manoeuvres.spec import spec_from_dict

    merged = copy.deepcopy(data)
    for k, v in flat.items():
        set_key(merged, k, copy.deepcopy(v))
    return spec_from_dict(merged, name=name), merged


class DiveKeys:
    """The keys of a dive sweep (``supercav dive --config`` keys, flat)."""

    spec_data = None

    def check_key(self, key: str, where: str) -> None:
        _check_key(key, where)

    def check(self, key: str, value: Any, where: str) -> None:
        _check_key(key, where)
        _check_value(key, value, where)

    def build(self, flat: dict[str, Any]):
        return build_config(flat)

    def merge(self, base: dict, over: dict) -> dict:
        return _merge(base, over)

    def twins(self, key: str) -> list[str]:
        return _twins(key)

    def effective(self, built, key: str):
        return _effective(built, key)

    def payload(self, built) -> dict | None:
        return None


class SpecKeys:
    """The keys of a spec sweep: paths into the manoeuvre spec file ``data`` (``spec`` itself
    is the file)."""

    def __init__(self, data: dict, name: str):
        self.spec_data = data
        self.name = name

    def check(self, key: str, value: Any, where: str) -> None:
        self.check_key(key, where)

    def check_key(self, key: str, where: str) -> None:
        if key == "spec":
            raise ValueError(f"{where}: spec is the base file ([base] spec = ...), not a key to "
                             f"sweep")
        try:
            parse_key(key)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None

    def build(self, flat: dict[str, Any]):
        return build_spec(self.spec_data, {k: v for k, v in flat.items() if k != "spec"},
                          self.name)

    def merge(self, base: dict, over: dict) -> dict:
        return dict(base) | dict(over)

    def twins(self, key: str) -> list[str]:
        return []

    def effective(self, built, key: str):
        return get_key(built[1], key)

    def payload(self, built) -> dict:
        return {"data": built[1], "name": self.name}
