"""supercav.vehicle: the supercavitating-vehicle model of Lin et al. (paper §2), see docs/model.md.

Does not import supercav.tdgpm.
"""

from .cavity import (
    cavitator_track,
    cavitator_velocity,
    cavity_at_station,
    cavity_radius,
    cavity_section_at_station,
    half_length,
    max_radius,
    time_to_max,
)
from .dynamics import level_flight_history, quasi_steady_past, sample_ages, state_derivative
from .forces import EXACT, ContactModel, Loads, loads, transom_immersion
from .params import DEFAULT, VehicleParams, load_params, params_from_dict
from .presets import PRESETS, resolve_vehicle, trim_comparison
from .states import VEHICLE_STATES, BoxControl, Control, State
from .trim import Trim, trim

__all__ = [
    "DEFAULT", "VehicleParams", "load_params", "params_from_dict",
    "max_radius", "half_length", "time_to_max", "cavity_radius", "cavitator_track",
    "cavitator_velocity", "cavity_at_station", "cavity_section_at_station",
    "ContactModel", "EXACT", "Loads", "loads", "transom_immersion",
    "state_derivative", "sample_ages", "quasi_steady_past", "level_flight_history",
    "Trim", "trim",
    "PRESETS", "resolve_vehicle", "trim_comparison",
    "State", "Control", "BoxControl", "VEHICLE_STATES",
]
