"""fleet.envs: the plant simulation (pure array functions) and its PettingZoo face.

Installed from the repository folder ``envs/`` as ``fleet.envs``.
"""

from .inspection_env import (
    CRASH_CODE,
    CRASH_KINDS,
    OUTCOME_CODE,
    OUTCOMES,
    InspectionEnv,
    crash_name,
    outcome_name,
)
from .kinematics import ACTION_OFFSETS, HOVER, N_ACTIONS, action_of
from .sensing import ObsLayout

__all__ = ["ACTION_OFFSETS", "CRASH_CODE", "CRASH_KINDS", "HOVER", "N_ACTIONS", "OUTCOMES",
           "OUTCOME_CODE", "InspectionEnv", "ObsLayout", "action_of", "crash_name",
           "outcome_name"]
