"""Compatibility shim: the guidance moved to :mod:`supercav.guidance` (docs/guidance.md).

Every name importable from here before the move still is (public and the private helpers the
tests and examples use)."""

from ..guidance import *  # noqa: F401,F403
from ..guidance import __all__  # noqa: F401
from ..guidance.config import _DEG, _finite  # noqa: F401
from ..guidance.estimation import _ModelCorrection, _StateFilter  # noqa: F401
from ..guidance.horizon import (  # noqa: F401
    ALPHA_RELAX_S,
    PRELAUNCH_RETRIES,
    _clenshaw,
    _correction_key,
    _predicted_parameters,
    _prelaunch_retry,
    _state_key,
)
from ..guidance.loop import _end_errors, _quantiles  # noqa: F401
from ..guidance.plant import (  # noqa: F401
    _Command,
    _ForceProfile,
    _initial_state,
    _plant_controls,
)
