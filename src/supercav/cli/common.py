"""What every command shares: the one-line error, argument types that name their range, input
files read once with a size limit, the output folder (ownership, lock, atomic set), provenance.

Angles are entered and printed in degrees, labelled as such; everything else is SI. Bad input
gives one line on stderr, ``supercav: error: <field> ... <allowed range>``, exit status 2, and no
file.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import re
import sys
from pathlib import Path
from typing import Any

PROG = "supercav"
MAX_INPUT_BYTES = 1 << 20  # 1 MiB: the largest config, spec, vehicle or sweep file read
_DECIMAL = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_INTEGER = re.compile(r"[+-]?\d+")


class CliError(Exception):
    """Bad command-line input: reported as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise CliError(message)


def ascii_float(text: str) -> float:
    """A decimal number written in ASCII digits only (Python's float() also takes '1_0' and
    non-ASCII digits); ValueError otherwise. 'inf'/'nan' are refused."""
    text = text.strip()
    if not text.isascii() or not _DECIMAL.fullmatch(text):
        raise ValueError(text)
    return float(text)


def ascii_int(text: str) -> int:
    text = text.strip()
    if not text.isascii() or not _INTEGER.fullmatch(text):
        raise ValueError(text)
    return int(text)


def number(lo: float, hi: float, unit: str, *, lo_open=False, hi_open=False):
    """argparse type: a finite float in the range; argparse prefixes the option's name."""
    left, right = ("(" if lo_open else "["), (")" if hi_open else "]")
    allowed = f"{left}{lo:g}, {hi:g}{right} {unit}".rstrip()

    def convert(text: str) -> float:
        try:
            value = ascii_float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be a number in {allowed}, got {text!r}") from None
        ok = math.isfinite(value) and (value > lo if lo_open else value >= lo)
        ok = ok and (value < hi if hi_open else value <= hi)
        if not ok:
            raise argparse.ArgumentTypeError(f"must be in {allowed}, got {text}")
        return value

    return convert


def integer(lo: int, hi: int, what: str = ""):
    """argparse type: an integer in [lo, hi] written in ASCII digits."""
    def convert(text: str) -> int:
        try:
            value = ascii_int(text)
        except ValueError:
            value = None
        if value is None or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(
                f"must be an integer in [{lo}, {hi}]{what}, got {text!r}")
        return value

    return convert


def read_input(path: str | os.PathLike[str], what: str) -> bytes:
    """The bytes of an input file, read once: a regular file of at most MAX_INPUT_BYTES.
    ValueError naming ``what`` and the path otherwise (a directory, /dev/zero, a FIFO)."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise ValueError(f"{what}: cannot read {str(path)!r}: {exc.strerror}") from None
    import stat

    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{what}: {str(path)!r} is not a regular file")
    if st.st_size > MAX_INPUT_BYTES:
        raise ValueError(f"{what}: {str(path)!r} has {st.st_size} bytes, more than the "
                         f"{MAX_INPUT_BYTES} bytes an input file may have")
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_INPUT_BYTES + 1)
    except OSError as exc:
        raise ValueError(f"{what}: cannot read {str(path)!r}: {exc.strerror}") from None
    if len(data) > MAX_INPUT_BYTES:
        raise ValueError(f"{what}: {str(path)!r} is larger than {MAX_INPUT_BYTES} bytes")
    return data


def read_toml(path: str | os.PathLike[str], what: str) -> tuple[dict, bytes]:
    """(the parsed table, the bytes as read once) of a TOML input file; CliError naming
    ``what`` and the path for a file that is not UTF-8 TOML."""
    from supercav._validate import toml_file

    data = read_input(path, what)
    try:
        return toml_file(path, what, data), data  # the one TOML reader
    except ValueError as exc:
        raise CliError(str(exc)) from None


def load_vehicle(name_or_path: str | None, inputs: dict[str, bytes] | None = None) -> Any:
    """A preset name (paper, dk2003) or a TOML file of overrides; None: the paper's vehicle. A
    file is read once (size-checked); its bytes go to ``inputs["vehicle"]`` for the record."""
    from pathlib import Path

    from supercav.vehicle.params import DEFAULT, load_params
    from supercav.vehicle.presets import PRESETS, resolve_vehicle

    if name_or_path is None:
        return DEFAULT
    path = Path(name_or_path)
    if name_or_path in PRESETS or not (path.suffix.lower() == ".toml" or path.is_file()):
        return resolve_vehicle(name_or_path)  # a preset, or its unknown-preset error
    data = read_input(path, "--vehicle")
    if inputs is not None:
        inputs["vehicle"] = data
    return load_params(path, data)


def to_degrees(key: str, value: Any) -> tuple[str, Any]:
    """Rename and convert a radian-valued key (``*_rad``, ``*_radps``) to degrees."""
    for suffix, new in (("_radps", "_degps"), ("_rad", "_deg")):
        if key.endswith(suffix):
            return key[: -len(suffix)] + new, math.degrees(value)
    return key, value


def print_table(title: str, items: dict[str, Any]) -> None:
    print(title)
    width = max(len(k) for k in items)
    for key, value in items.items():
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"  {key:<{width}}  {text}")


def trim_record(tr: Any) -> dict[str, Any]:
    return {
        "speed_mps": tr.speed,
        "pitch_deg": math.degrees(tr.pitch),
        "thrust_N": tr.thrust,
        "delta_N_deg": math.degrees(tr.delta_N),
        "delta_F_deg": math.degrees(tr.delta_F),
        "residual_F_x_N": tr.residual[0],
        "residual_F_y_N": tr.residual[1],
        "residual_M_Nm": tr.residual[2],
        "residual_max": tr.residual_max,
        "success": tr.success,
    }


def json_safe(value: Any) -> Any:
    from supercav.manoeuvres.report import json_safe as safe

    return safe(value)


def one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def warn(message: str) -> None:
    print(f"{PROG}: warning: {message}", file=sys.stderr)


# --------------------------------------------------------------------------------------------
# Provenance: what result.json needs to reproduce the run
# --------------------------------------------------------------------------------------------
def versions() -> dict[str, str]:
    """Versions of Python, supercav and the numerical libraries the run used."""
    import platform
    from importlib import metadata

    out = {"python": platform.python_version()}
    for dist in ("supercav", "casadi", "numpy", "scipy", "matplotlib", "dask", "distributed",
                 "pyarrow"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    try:
        import casadi

        out["casadi_build"] = casadi.CasadiMeta.version()
    except (ImportError, AttributeError):
        pass
    return out


def provenance(argv: list[str], inputs: dict[str, bytes] | None = None) -> dict[str, Any]:
    """The command line, the working directory, the versions, the thread settings, the time,
    and the SHA-256 of every input file as it was read (once, before any work)."""
    import datetime

    env = {k: os.environ[k] for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                      "MKL_NUM_THREADS", "SUPERCAV_JIT", "SUPERCAV_CACHE")
           if k in os.environ}
    return {
        "argv": [PROG, *argv],
        "cwd": os.getcwd(),
        "started_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "versions": versions(),
        "environment": env,
        "inputs": {name: {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
                   for name, data in (inputs or {}).items()},
    }


def safe_name(name: str) -> str:
    """``name`` as one harmless path component (a spec's name in ``out/plan/<name>``): letters,
    digits, '_' and '-' (every other run of characters, dots and slashes included, becomes one
    '_'), at most 100 characters."""
    cleaned = re.sub(r"[^A-Za-z0-9_-]+", "_", str(name)).strip("_")[:100]
    return cleaned or "manoeuvre"


def out_path(text: str, option: str = "--out") -> Path:
    """A --out value as a Path, refusing what cannot name a new folder."""
    if not text or not text.strip():
        raise ValueError(f"{option} must name a directory, got an empty path")
    path = Path(text)
    if path.name in ("", ".", ".."):
        raise ValueError(f"{option} must name a directory of its own, got {text!r}")
    for part in path.parts:
        if len(os.fsencode(part)) > 255:
            raise ValueError(f"{option}: the name {part[:20]!r}... is longer than 255 bytes")
    return path
