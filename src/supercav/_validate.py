"""One set of input checks shared by the config readers, the vehicle parameters and the CLI.

Every check raises ValueError with one line of one form, ``name: must be ... (got value)``,
naming the field, the allowed range or type and the value received (`supercav.fields`).
Booleans are never numbers here: ``True`` is refused where a number or integer is expected
(Python counts ``bool`` as ``int``, TOML does not).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

__all__ = ["real", "integer", "boolean", "choice", "range_text", "angle_key_error", "toml_file",
           "show"]


def range_text(lo: float | None, hi: float | None, unit: str = "", *, lo_open: bool = False,
               hi_open: bool = False) -> str:
    """``(0, 1000] m``-style text of a range; ``> 0``/``<= 5`` when one side is open-ended."""
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}{u}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}{u}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {hi:g}{u}"
    return f"any finite value{u}"


def show(value: Any) -> str:
    """A value as an error line shows it (at most 40 characters)."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


_show = show


def real(value: Any, name: str, lo: float | None = None, hi: float | None = None, unit: str = "",
         *, lo_open: bool = False, hi_open: bool = False) -> float:
    """A finite real number (int or float, never bool) in the range; returned as float."""
    allowed = range_text(lo, hi, unit, lo_open=lo_open, hi_open=hi_open)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: must be a number in {allowed} (got {_show(value)}: "
                         f"{type(value).__name__})")
    v = float(value)
    ok = math.isfinite(v)
    if ok and lo is not None:
        ok = v > lo if lo_open else v >= lo
    if ok and hi is not None:
        ok = v < hi if hi_open else v <= hi
    if not ok:
        raise ValueError(f"{name}: must be in {allowed} (got {_show(value)})")
    return v


def integer(value: Any, name: str, lo: int | None = None, hi: int | None = None) -> int:
    """An int (never bool, never float) in [lo, hi]."""
    allowed = range_text(lo, hi)
    allowed = f"in {allowed}" if lo is not None and hi is not None else allowed
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name}: must be an integer {allowed} (got {_show(value)}: "
                         f"{type(value).__name__})")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ValueError(f"{name}: must be an integer {allowed} (got {value})")
    return int(value)


def boolean(value: Any, name: str) -> bool:
    """A real bool (true/false in TOML); 0/1 and strings are refused."""
    if not isinstance(value, bool):
        raise ValueError(f"{name}: must be true or false (got {_show(value)}: "
                         f"{type(value).__name__})")
    return value


def choice(value: Any, name: str, options: Iterable[str]) -> str:
    options = tuple(options)
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"{name}: must be one of {', '.join(map(repr, options))} "
                         f"(got {_show(value)})")
    return value


def angle_key_error(prefix: str, key: str, suffix: str = "_deg") -> ValueError:
    """The error for an angle (``_deg``) or angular rate (``_degps``) given without its unit
    suffix, e.g. ``delta_N_max`` -> ``delta_N_max_deg``."""
    kind, unit = ("an angular rate", "degrees per second") if suffix == "_degps" else \
        ("an angle", "degrees")
    return ValueError(f"{prefix}{key}: {kind}: give it in {unit} as {prefix}{key}{suffix} "
                      f"(the bare name would be radians and is refused)")


def toml_file(path: Any, what: str, data: bytes | None = None) -> dict:
    """The table of a TOML file (``data``: its bytes as already read), the one reader of every
    settings file: ValueError ``<what> PATH: cannot read: ...`` / ``<what> PATH: not UTF-8
    text`` / ``<what> PATH: not valid TOML: ...``."""
    import tomllib

    try:
        if data is None:
            with open(path, "rb") as fh:
                data = fh.read()
        return tomllib.loads(data.decode("utf-8"))
    except OSError as exc:
        raise ValueError(f"{what} {path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{what} {path}: not UTF-8 text (a TOML file)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{what} {path}: not valid TOML: {exc}") from None
