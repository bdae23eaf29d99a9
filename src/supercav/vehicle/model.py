"""The vehicle-model interface: what the manoeuvre layer needs from a vehicle model.

``supercav.manoeuvres`` (the dive, the manoeuvre library, the replay) reaches the vehicle only
through these names, so a second vehicle model is one new module that provides a
:class:`VehicleModel` with its own state names (``supercav.vehicle.states`` for this one):

- ``states`` / ``controls``: the IntEnums of the state and control indices;
- ``n_vehicle``: the rigid-body states the cavity memory reads (``past(s)[:n_vehicle]``);
- ``trim(params, speed)``: the level trim (thrust, deflections) at a speed;
- ``level_history(speed, y0)``: the past before t0 of a level trim start;
- ``derivative(X, control, track, ages, params, thrust, contact)``: the right-hand side of the
  rigid-body states from the sampled delayed track (paper eq. 11 and section 3.2);
- ``sample_ages(V, params, m)`` / ``quasi_steady_past(X, ages, params)``: the delay window's
  sample ages and its memoryless replacement.

:data:`SUPERCAVITATING` is the paper's model (Lin et al.); the manoeuvre modules use it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

from .dynamics import level_flight_history, quasi_steady_past, sample_ages, state_derivative
from .states import VEHICLE_STATES, Control, State
from .trim import trim

__all__ = ["VehicleModel", "SUPERCAVITATING"]


@dataclass(frozen=True)
class VehicleModel:
    """One vehicle model as the manoeuvre layer sees it (see the module docstring)."""

    name: str
    states: type[IntEnum]
    controls: type[IntEnum]
    n_vehicle: int
    trim: Callable
    level_history: Callable
    derivative: Callable
    sample_ages: Callable
    quasi_steady_past: Callable


SUPERCAVITATING = VehicleModel(
    name="supercavitating (Lin, Xiang, Zhang & Yang; docs/model.md)",
    states=State, controls=Control, n_vehicle=VEHICLE_STATES, trim=trim,
    level_history=level_flight_history, derivative=state_derivative,
    sample_ages=sample_ages, quasi_steady_past=quasi_steady_past)
