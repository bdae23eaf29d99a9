"""Vehicle parameters (paper Table 1 + /work/shared/model-notes.md), SI units, radians.

`VehicleParams` is one flat frozen dataclass so that a TOML file can override any field by name.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

__all__ = [
    "CAVITY_LENGTH_FORMULAS",
    "FIN_DRAG_MODELS",
    "FIN_LIFT_MODELS",
    "PLANING_MODELS",
    "VehicleParams",
    "DEFAULT",
    "load_params",
    "params_from_dict",
]

#: names accepted by `VehicleParams.cavity_length` (half-length formulas, model-notes §3)
CAVITY_LENGTH_FORMULAS = ("logvinovich", "garabedian", "reichardt")
#: names accepted by `VehicleParams.planing` (model-notes §5)
PLANING_MODELS = ("paper", "paryshev")
#: names accepted by `VehicleParams.fin_lift` (docs/model.md §5 and §11)
FIN_LIFT_MODELS = ("kirchhoff", "linear-dk")
#: names accepted by `VehicleParams.fin_drag_model` (docs/model.md §12)
FIN_DRAG_MODELS = ("friction", "friction+wedge")


@dataclass(frozen=True)
class VehicleParams:
    """All model constants. Defaults: paper Table 1, model-notes §1/§3/§5, docs/model.md."""

    R: float = 0.0508  # m, hull radius (paper Table 1)
    R_N: float = 0.0191  # m, disk cavitator radius (paper Table 1)
    L: float = 1.8  # m, vehicle length (paper Table 1)
    l_MC: float = 1.09  # m, cavitator -> mass centre (paper Table 1)
    l_F: float = 1.44  # m, cavitator -> fins (paper Table 1)
    d_F: float = 0.07  # m, fin span (paper Table 1, "length of fins")
    m: float = 22.7  # kg, mass (paper Table 1)
    I_z: float = 3.956  # kg m^2, pitch inertia about the mass centre (Dzielski-Kurdila, notes §1)
    rho: float = 1000.0  # kg/m^3, water density (notes §5)
    g: float = 9.81  # m/s^2, gravity (Dzielski-Kurdila benchmark, notes §1)
    sigma: float = 0.03  # -, cavitation number, held fixed (paper §4)
    kappa: float = 0.85  # -, exponent constant of eq. 2 (paper §2.2)
    C_x0: float = 0.82  # -, disk drag coefficient at sigma=0, C_d = C_x0 (1+sigma) (paper §2.2)
    cavity_length: str = "logvinovich"  # half-length formula giving t_m = L_h / V (notes §3)
    # Fin chord: the ONE calibrated constant (docs/model.md §5): chosen so that the trim at
    # 85 m/s gives the paper's delta_F = 0.770 deg with the Kirchhoff-Rayleigh fin.
    fin_chord: float = 0.0621  # m
    fin_cd0: float = 0.0  # -, extra fin base-drag coefficient on the wetted area (NOT calibrated)
    C_w: float = 0.0028  # -, skin-friction coefficient (ITTC-57 at 85 m/s, 0.1-0.3 m; notes §5)
    planing: str = "paper"  # "paper" (eq. 9) or "paryshev" (benchmark form), notes §5
    # --- optional model fields (defaults keep the paper vehicle identical), docs/model.md §11-12
    # fin lift: "kirchhoff" (supercavitating plate on the wetted span, §5) or "linear-dk"
    # (Dzielski & Kurdila 2003: the fin pair gives fin_n times the cavitator's linear lift,
    # independent of the immersion; no fin drag)
    fin_lift: str = "kirchhoff"
    fin_n: float = 0.5  # -, fin-pair effectiveness n of Dzielski & Kurdila 2003 ("linear-dk" only)
    # fin drag (kirchhoff fins only): "friction" = C_w + fin_cd0 on the wetted area (today's);
    # "friction+wedge" adds the pressure drag of a base-vented thin wedge of half-angle
    # fin_wedge_half_angle (linearised cavity-flow theory, docs/model.md §12)
    fin_drag_model: str = "friction"
    fin_wedge_half_angle: float = 0.0  # rad, wedge half-angle of the fin section (not published)

    def __post_init__(self) -> None:
        for name in ("R", "R_N", "L", "l_MC", "l_F", "d_F", "m", "I_z", "rho", "sigma", "kappa",
                     "C_x0", "fin_chord", "g", "fin_cd0", "C_w", "fin_n", "fin_wedge_half_angle"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
        for name in ("R", "R_N", "L", "l_MC", "l_F", "d_F", "m", "I_z", "rho", "sigma", "kappa",
                     "C_x0", "fin_chord"):
            v = getattr(self, name)
            if v <= 0:
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        for name in ("fin_cd0", "C_w"):
            v = getattr(self, name)
            if v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        # the physical envelope (issue 18: g = 0, I_z = 1e-12, L = 1e6, m = 1e-300 or
        # kappa = 1e6 were accepted and failed after minutes, or "solved" a weightless vehicle):
        # generous ranges around every supercavitating vehicle in the literature
        # (model-notes: 0.1-10 m long, 1 kg - 10 t) and Earth's gravity; rho only capped (a
        # vanishing rho is the analytic gravity-and-thrust test of the dynamics)
        for name, lo, hi, unit in (("L", 0.1, 20.0, "m"), ("R", 0.001, 2.0, "m"),
                                   ("m", 0.1, 1.0e5, "kg"), ("rho", 0.0, 1100.0, "kg/m^3"),
                                   ("g", 9.7, 9.9, "m/s^2"), ("kappa", 0.1, 2.0, "-"),
                                   ("C_x0", 0.1, 2.0, "-"), ("d_F", 0.0, 2.0, "m"),
                                   ("fin_chord", 0.0, 2.0, "m"), ("C_w", 0.0, 0.1, "-"),
                                   ("fin_cd0", 0.0, 2.0, "-")):
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise ValueError(f"{name} must be in [{lo:g}, {hi:g}] {unit}, got {v!r}")
        # pitch inertia between a point mass at L/100 and all the mass at the ends (m L^2 / 4)
        lo, hi = self.m * (self.L / 100.0) ** 2, self.m * self.L**2 / 4.0
        if not lo <= self.I_z <= hi:
            raise ValueError(f"I_z must be in [m (L/100)^2, m L^2 / 4] = [{lo:.3g}, {hi:.3g}] "
                             f"kg m^2 for m = {self.m:g} kg, L = {self.L:g} m, got {self.I_z!r}")
        if self.R_N >= self.R:
            raise ValueError(f"R_N must be in (0, R={self.R}) m, got {self.R_N}")
        if self.l_MC >= self.L:
            raise ValueError(f"l_MC must be in (0, L={self.L}) m, got {self.l_MC}")
        if self.l_F > self.L:
            raise ValueError(f"l_F must be in (0, L={self.L}] m (fins on the body), got {self.l_F}")
        if self.sigma >= 1.0:
            raise ValueError(f"sigma must be in (0, 1), got {self.sigma}")
        if self.cavity_length not in CAVITY_LENGTH_FORMULAS:
            raise ValueError(
                f"cavity_length must be one of {CAVITY_LENGTH_FORMULAS}, "
                f"got {self.cavity_length!r}")
        if self.planing not in PLANING_MODELS:
            raise ValueError(f"planing must be one of {PLANING_MODELS}, got {self.planing!r}")
        if self.fin_lift not in FIN_LIFT_MODELS:
            raise ValueError(f"fin_lift must be one of {FIN_LIFT_MODELS}, got {self.fin_lift!r}")
        if self.fin_drag_model not in FIN_DRAG_MODELS:
            raise ValueError(f"fin_drag_model must be one of {FIN_DRAG_MODELS}, "
                             f"got {self.fin_drag_model!r}")
        if not (isinstance(self.fin_n, (int, float)) and math.isfinite(self.fin_n)
                and self.fin_n > 0):
            raise ValueError(f"fin_n must be a finite number > 0, got {self.fin_n!r}")
        eps = self.fin_wedge_half_angle
        if not (isinstance(eps, (int, float)) and math.isfinite(eps) and 0 <= eps < 0.5):
            raise ValueError(f"fin_wedge_half_angle must be in [0, 0.5) rad, got {eps!r}")
        # the steady cavity must be wider than the hull (else not supercavitating)
        C_d = self.C_x0 * (1.0 + self.sigma)
        k = (1.0 + 50.0 * self.sigma) / (1.0 + 56.2 * self.sigma)
        R_m = self.R_N * math.sqrt(C_d / (k * self.sigma))
        if R_m <= self.R:
            raise ValueError(
                f"sigma must give a cavity wider than the hull (R_m={R_m:.4f} m <= R={self.R} m)")

    @property
    def C_d(self) -> float:
        """Disk drag coefficient C_d = C_x0 (1 + sigma) (paper §2.2)."""
        return self.C_x0 * (1.0 + self.sigma)

    @property
    def S_N(self) -> float:
        """Cavitator disk area pi R_N^2 [m^2]."""
        return math.pi * self.R_N**2

    @property
    def wetted_length_max(self) -> float:
        """Longest hull wetted length [m]: the cylinder, 2L/3 (Dzielski-Kurdila body, notes §1)."""
        return 2.0 * self.L / 3.0


DEFAULT = VehicleParams()


# Allowed ranges of the numeric fields as checked by VehicleParams.__post_init__ (lo, lo_open);
# used by params_from_dict (which also refuses booleans and strings for numbers) and by the
# generated table of docs/config.md. A field missing here is checked by its annotation only.
_POSITIVE = ("R", "R_N", "L", "l_MC", "l_F", "d_F", "m", "I_z", "rho", "sigma", "kappa", "C_x0",
             "fin_chord", "fin_n")
_NON_NEGATIVE = ("g", "fin_cd0", "C_w")
_CHOICES = {"cavity_length": CAVITY_LENGTH_FORMULAS, "planing": PLANING_MODELS,
            "fin_lift": FIN_LIFT_MODELS, "fin_drag_model": FIN_DRAG_MODELS}
# angle fields (rad inside): a file gives them in degrees as NAME_deg (issue 8: units unmistakable)
_ANGLES = ("fin_wedge_half_angle",)
_EXTRA_RULE = {"R_N": "< R", "l_MC": "< L", "l_F": "<= L", "sigma": "< 1, cavity wider than R"}


def _rule(name: str) -> tuple[float | None, bool]:
    if name in _POSITIVE:
        return 0.0, True
    if name in _NON_NEGATIVE:
        return 0.0, False
    return None, False


def params_from_dict(d: dict[str, Any]) -> VehicleParams:
    """VehicleParams with the defaults overridden by `d`.

    Unknown key, a boolean or string where a number belongs (``m = true`` is not 1 kg), a number
    where a name belongs, or a value outside its range -> ValueError naming the key.
    """
    from .._validate import choice, real

    if not isinstance(d, dict):
        raise ValueError("vehicle parameters must be a table of keys")
    by_name = {f.name: f for f in fields(VehicleParams)}
    kw: dict[str, Any] = {}
    for key, value in d.items():
        if key in _ANGLES:
            raise ValueError(f"{key} is an angle: give it in degrees as {key}_deg")
        if key.endswith("_deg") and key[:-4] in _ANGLES:
            kw[key[:-4]] = math.radians(real(value, key, 0.0, None))
            continue
        f = by_name.get(key)
        if f is None:
            raise ValueError(f"unknown vehicle parameter {key!r}; allowed: {sorted(by_name)}")
        if key in _CHOICES:
            kw[key] = choice(value, key, _CHOICES[key])
        elif isinstance(f.default, str):
            if not isinstance(value, str):
                raise ValueError(f"{key} must be a string, got {value!r}")
            kw[key] = value
        elif isinstance(f.default, (int, float)) and not isinstance(f.default, bool):
            lo, lo_open = _rule(key)
            kw[key] = real(value, key, lo, None, lo_open=lo_open)
        else:
            kw[key] = value
    return VehicleParams(**kw)


def load_params(path: str | Path, data: bytes | None = None) -> VehicleParams:
    """Read a flat TOML file of parameter overrides (keys = VehicleParams field names);
    ``data``: its bytes as already read (the CLI reads an input once and records it)."""
    try:
        if data is None:
            with open(path, "rb") as fh:
                data = fh.read()
        data = tomllib.loads(data.decode("utf-8"))
    except OSError as exc:
        raise ValueError(f"path: cannot read vehicle parameter file {path!s}: "
                         f"{exc.strerror}") from None
    except UnicodeDecodeError:
        raise ValueError(f"path: cannot read vehicle parameter file {path!s}: not UTF-8 "
                         f"text (a TOML file)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"path: cannot read vehicle parameter file {path!s}: not valid "
                         f"TOML: {exc}") from None
    return params_from_dict(data)


def _field_comments() -> dict[str, str]:
    """The inline comment of each field line of VehicleParams (its unit and source)."""
    import inspect
    import re

    out = {}
    for line in inspect.getsource(VehicleParams).splitlines():
        m = re.match(r"\s+(\w+):\s*[^=]+=\s*[^#]+#\s*(.*)$", line)
        if m:
            out[m.group(1)] = m.group(2).strip()
    return out


def parameter_rows() -> list[str]:
    """Markdown rows ``| key | unit | default | allowed | meaning |`` of every VehicleParams
    field (unit and meaning from the field's comment, range from the checks above)."""
    comments = _field_comments()
    rows = []
    for f in fields(VehicleParams):
        text = comments.get(f.name, "")
        unit, _, meaning = text.partition(",")
        if not meaning and " " in unit.strip():
            unit, meaning = "", text
        if f.name in _CHOICES:
            allowed = "one of " + ", ".join(f"'{c}'" for c in _CHOICES[f.name])
            default = repr(f.default)
            unit, meaning = "-", text
        else:
            lo, lo_open = _rule(f.name)
            allowed = ("finite" if lo is None else f"{'>' if lo_open else '>='} {lo:g}")
            if f.name in _EXTRA_RULE:
                allowed += f", {_EXTRA_RULE[f.name]}"
            default = f"{f.default:g}" if isinstance(f.default, float) else str(f.default)
        meaning = meaning.strip().replace("|", "\\|")
        key = f.name
        if f.name in _ANGLES:  # given in degrees in files
            key, unit, allowed = f"{f.name}_deg", "deg", ">= 0"
            default = f"{math.degrees(f.default):g}"
        rows.append(f"| `{key}` | {unit.strip() or '-'} | {default} | {allowed} | {meaning} |")
    return rows
