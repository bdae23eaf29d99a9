"""Vehicle parameters (paper Table 1 + /work/shared/model-notes.md), SI units, radians.

`VehicleParams` is one flat frozen dataclass so that a TOML file can override any field by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import fields as F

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
#: the settings metadata helper (unit, range, doc: supercav.fields)
_p = F.setting


@dataclass(frozen=True)
class VehicleParams:
    """All model constants. Defaults: paper Table 1, model-notes §1/§3/§5, docs/model.md.

    Each field's unit, allowed range and source is in its metadata (supercav.fields.setting):
    the physical envelope of issue 18 (g = 0, I_z = 1e-12, L = 1e6, m = 1e-300 or kappa = 1e6
    were accepted and failed after minutes, or "solved" a weightless vehicle): generous ranges
    around every supercavitating vehicle in the literature (model-notes: 0.1-10 m long, 1 kg -
    10 t) and Earth's gravity; rho only capped (a vanishing rho is the analytic
    gravity-and-thrust test of the dynamics)."""

    R: float = _p(0.0508, "m", 0.001, 2.0, doc="hull radius (paper Table 1)")
    R_N: float = _p(0.0191, "m", 0.0, None, lo_open=True, allowed="< R",
                    doc="disk cavitator radius (paper Table 1)")
    L: float = _p(1.8, "m", 0.1, 20.0, doc="vehicle length (paper Table 1)")
    l_MC: float = _p(1.09, "m", 0.0, None, lo_open=True, allowed="< L",
                     doc="cavitator -> mass centre (paper Table 1)")
    l_F: float = _p(1.44, "m", 0.0, None, lo_open=True, allowed="<= L",
                    doc="cavitator -> fins (paper Table 1)")
    d_F: float = _p(0.07, "m", 0.0, 2.0, lo_open=True,
                    doc='fin span (paper Table 1, "length of fins")')
    m: float = _p(22.7, "kg", 0.1, 1.0e5, doc="mass (paper Table 1)")
    I_z: float = _p(3.956, "kg m^2", 0.0, None, lo_open=True,
                    allowed="in [m (L/100)^2, m L^2 / 4]",
                    doc="pitch inertia about the mass centre (Dzielski-Kurdila, notes §1)")
    rho: float = _p(1000.0, "kg/m^3", 0.0, 1100.0, lo_open=True, doc="water density (notes §5)")
    g: float = _p(9.81, "m/s^2", 9.7, 9.9, doc="gravity (Dzielski-Kurdila benchmark, notes §1)")
    sigma: float = _p(0.03, "-", 0.0, 1.0, lo_open=True, hi_open=True,
                      allowed="cavity wider than R",
                      doc="cavitation number, held fixed (paper §4)")
    kappa: float = _p(0.85, "-", 0.1, 2.0, doc="exponent constant of eq. 2 (paper §2.2)")
    C_x0: float = _p(0.82, "-", 0.1, 2.0,
                     doc="disk drag coefficient at sigma=0, C_d = C_x0 (1+sigma) (paper §2.2)")
    cavity_length: str = _p("logvinovich", "", choices=CAVITY_LENGTH_FORMULAS,
                            doc="half-length formula giving t_m = L_h / V (notes §3)")
    # Fin chord: the ONE calibrated constant (docs/model.md §5): chosen so that the trim at
    # 85 m/s gives the paper's delta_F = 0.770 deg with the Kirchhoff-Rayleigh fin.
    fin_chord: float = _p(0.0621, "m", 0.0, 2.0, lo_open=True,
                          doc="fin chord, the one calibrated constant: the trim at 85 m/s gives "
                              "the paper's delta_F = 0.770 deg (docs/model.md §5)")
    fin_cd0: float = _p(0.0, "-", 0.0, 2.0,
                        doc="extra fin base-drag coefficient on the wetted area (NOT calibrated)")
    C_w: float = _p(0.0028, "-", 0.0, 0.1,
                    doc="skin-friction coefficient (ITTC-57 at 85 m/s, 0.1-0.3 m; notes §5)")
    planing: str = _p("paper", "", choices=PLANING_MODELS,
                      doc='"paper" (eq. 9) or "paryshev" (benchmark form), notes §5')
    # --- optional model fields (defaults keep the paper vehicle identical), docs/model.md §11-12
    fin_lift: str = _p("kirchhoff", "", choices=FIN_LIFT_MODELS,
                       doc='"kirchhoff" (supercavitating plate on the wetted span, §5) or '
                           '"linear-dk" (Dzielski & Kurdila 2003: the fin pair gives fin_n '
                           "times the cavitator's linear lift, independent of the immersion; "
                           "no fin drag), docs/model.md §11")
    fin_n: float = _p(0.5, "-", 0.0, None, lo_open=True,
                      doc='fin-pair effectiveness n of Dzielski & Kurdila 2003 ("linear-dk" '
                          "only)")
    fin_drag_model: str = _p("friction", "", choices=FIN_DRAG_MODELS,
                             doc='kirchhoff fins only: "friction" = C_w + fin_cd0 on the wetted '
                                 'area; "friction+wedge" adds the pressure drag of a base-vented '
                                 "thin wedge of half-angle fin_wedge_half_angle (linearised "
                                 "cavity-flow theory, docs/model.md §12)")
    fin_wedge_half_angle: float = _p(0.0, "rad", 0.0, 0.5, hi_open=True,
                                     doc="wedge half-angle of the fin section (not published)")

    def __post_init__(self) -> None:
        F.check(self)
        # pitch inertia between a point mass at L/100 and all the mass at the ends (m L^2 / 4)
        lo, hi = self.m * (self.L / 100.0) ** 2, self.m * self.L**2 / 4.0
        if not lo <= self.I_z <= hi:
            raise ValueError(f"I_z: must be in [m (L/100)^2, m L^2 / 4] = [{lo:.3g}, {hi:.3g}] "
                             f"kg m^2 for m = {self.m:g} kg, L = {self.L:g} m (got {self.I_z!r})")
        if self.R_N >= self.R:
            raise ValueError(f"R_N: must be in (0, R={self.R}) m (got {self.R_N})")
        if self.l_MC >= self.L:
            raise ValueError(f"l_MC: must be in (0, L={self.L}) m (got {self.l_MC})")
        if self.l_F > self.L:
            raise ValueError(f"l_F: must be in (0, L={self.L}] m (fins on the body) "
                             f"(got {self.l_F})")
        # the steady cavity must be wider than the hull (else not supercavitating)
        C_d = self.C_x0 * (1.0 + self.sigma)
        k = (1.0 + 50.0 * self.sigma) / (1.0 + 56.2 * self.sigma)
        R_m = self.R_N * math.sqrt(C_d / (k * self.sigma))
        if R_m <= self.R:
            raise ValueError(f"sigma: must give a cavity wider than the hull (R_m = {R_m:.4f} m "
                             f"<= R = {self.R} m)")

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


def params_from_dict(d: dict[str, Any]) -> VehicleParams:
    """VehicleParams with the defaults overridden by `d`, by the one settings reader
    (supercav.fields.read): an angle in degrees as NAME_deg; an unknown key, a boolean or string
    where a number belongs (``m = true`` is not 1 kg), a number where a name belongs, or a value
    outside its range -> one ValueError ``key: ...`` naming the key."""
    return F.read(VehicleParams, d, "")


def load_params(path: str | Path, data: bytes | None = None) -> VehicleParams:
    """Read a flat TOML file of parameter overrides (keys = VehicleParams field names);
    ``data``: its bytes as already read (the CLI reads an input once and records it). Errors
    as ``FILE: key: ...``."""
    return F.load(path, params_from_dict, "vehicle parameter file", data)


def parameter_rows() -> list[str]:
    """Markdown rows ``| key | unit | default | allowed | meaning |`` of every VehicleParams
    field (from the fields' metadata)."""
    return F.markdown_table(VehicleParams)[2:]
