"""Compatibility name: the scenario schema lives in :mod:`fleet.envs.scenario` (the plant's layer).

Code written before the move (``from fleet.scenario import load_scenario``) keeps working.
"""

from fleet.envs.scenario import *  # noqa: F403
