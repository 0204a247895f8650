"""fleet.envs: the plant simulation (pure array functions) and its PettingZoo face.

Installed from the repository folder ``envs/`` as ``fleet.envs``.
"""

from .inspection_env import OUTCOMES, InspectionEnv
from .kinematics import ACTION_OFFSETS, HOVER, N_ACTIONS, action_of
from .sensing import ObsLayout

__all__ = ["ACTION_OFFSETS", "HOVER", "N_ACTIONS", "OUTCOMES", "InspectionEnv", "ObsLayout",
           "action_of"]
