"""Compatibility name: the plugin protocol lives in :mod:`fleet.envs.plugins` (the plant's layer).

Plugins written before the move (``from fleet.plugins import LayoutResult``) keep working.
"""

from fleet.envs.plugins import *  # noqa: F403
