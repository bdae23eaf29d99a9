"""Named state and control indices of the supercavitating-vehicle model (the vertical plane).

Every layer above the model (``supercav.manoeuvres``, the sweep, the guidance) indexes a state
vector by these names, never by a literal number, so that a second vehicle model is one new
module with its own names and its :class:`VehicleModel` (``supercav.vehicle.model``).

State vector of a manoeuvre problem (paper eq. 11, rate formulation; SI, radians):

====  ===========  ==============================================  =====
 idx  name         meaning                                         unit
====  ===========  ==============================================  =====
 0    X            horizontal position                             m
 1    Y            height (negative below the surface reference)   m
 2    V            speed                                           m/s
 3    GAMMA        path angle Theta                                rad
 4    PITCH        pitch angle theta                               rad
 5    OMEGA        pitch rate omega                                rad/s
 6    DELTA_N      cavitator deflection delta_N (rate formulation) rad
 7    DELTA_F      fin deflection delta_F (rate formulation)       rad
 8    THRUST       thrust T (only with thrust as a control)        N
====  ===========  ==============================================  =====

Controls: the deflections ``DELTA_N`` / ``DELTA_F`` in the box formulation (indices 0, 1), or
their rates ``RATE_N`` / ``RATE_F`` and, with thrust as a control, ``THRUST_RATE``.
The angle of attack is ``x[PITCH] - x[GAMMA]`` (:func:`alpha`).
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["State", "Control", "BoxControl", "VEHICLE_STATES", "DEFLECTIONS", "alpha",
           "STATE_NAMES"]


class State(IntEnum):
    """Index of each state in a manoeuvre's state vector (see the module docstring)."""

    X = 0
    Y = 1
    V = 2
    GAMMA = 3
    PITCH = 4
    OMEGA = 5
    DELTA_N = 6
    DELTA_F = 7
    THRUST = 8


class Control(IntEnum):
    """Index of each control of the rate formulation (the manoeuvre library's controls)."""

    RATE_N = 0
    RATE_F = 1
    THRUST_RATE = 2


class BoxControl(IntEnum):
    """Index of each control of the box formulation (the deflections themselves)."""

    DELTA_N = 0
    DELTA_F = 1


#: number of rigid-body states [x, y, V, Theta, theta, omega] (what the cavity memory reads)
VEHICLE_STATES = 6
#: slice of the deflection states in the rate formulation
DEFLECTIONS = slice(State.DELTA_N, State.DELTA_F + 1)
#: file / table names of the states in order (result.json, trajectory.csv use these stems)
STATE_NAMES = ("x", "y", "V", "Theta", "theta", "omega", "delta_N", "delta_F", "thrust")


def alpha(x):
    """Angle of attack theta - Theta of a state vector (CasADi or numpy, last axis states)."""
    if hasattr(x, "ndim") and getattr(x, "ndim", 1) > 1:
        return x[..., State.PITCH] - x[..., State.GAMMA]
    return x[State.PITCH] - x[State.GAMMA]
