"""Closed-loop receding-horizon guidance (docs/guidance.md).

The package, in the order of one control period: :mod:`.config` (the settings), :mod:`.plant`
(the perturbed vehicle and its actuators), :mod:`.estimation` (state filter, model correction),
:mod:`.horizon` (the remaining manoeuvre as one parametric solver), :mod:`.policy` (what is flown
when a step fails: the previous plan with feedback), :mod:`.loop` (the loop itself) and
:mod:`.campaign` (Monte Carlo campaigns on Dask with Parquet rows).
"""

from .config import (
    MISMATCH_KEYS,
    OFFSET_KEYS,
    ForcePulse,
    GuidanceConfig,
    guidance_config_from_dict,
    load_guidance_config,
    parse_assignments,
    plant_params,
)
from .horizon import ALPHA_RELAX_S, PRELAUNCH_RETRIES, RecedingHorizon
from .loop import GuidanceResult, StepRecord, run_guidance

__all__ = [
    "ForcePulse",
    "GuidanceConfig",
    "guidance_config_from_dict",
    "load_guidance_config",
    "parse_assignments",
    "RecedingHorizon",
    "StepRecord",
    "GuidanceResult",
    "plant_params",
    "run_guidance",
    "MISMATCH_KEYS",
    "OFFSET_KEYS",
    "ALPHA_RELAX_S",
    "PRELAUNCH_RETRIES",
]
