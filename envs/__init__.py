"""fleet.envs: the plant simulation (pure array functions) and its PettingZoo face.

Installed from the repository folder ``envs/`` as ``fleet.envs``. :func:`make` gives the
PettingZoo env of a shipped scenario by name (or of a scenario file); importing ``fleet.envs``
registers the Gymnasium ids ``fleet/<name>-v0`` of the one-UAV scenarios
(:class:`InspectionGymEnv`, see :mod:`fleet.envs.registry`).
"""

from .gym_env import InspectionGymEnv
from .inspection_env import InspectionEnv
from .kinematics import ACTION_OFFSETS, HOVER, N_ACTIONS, action_of
from .outcomes import CRASH_CODE, CRASH_KINDS, OUTCOME_CODE, OUTCOMES, crash_name, outcome_name
from .registry import make, register_gym_envs
from .sensing import ObsSlices

__all__ = [
    "ACTION_OFFSETS",
    "CRASH_CODE",
    "CRASH_KINDS",
    "HOVER",
    "N_ACTIONS",
    "OUTCOMES",
    "OUTCOME_CODE",
    "InspectionEnv",
    "InspectionGymEnv",
    "ObsSlices",
    "action_of",
    "crash_name",
    "make",
    "outcome_name",
]

register_gym_envs()
