"""One registry of fleet's environments, by shipped scenario name or by scenario file.

- :func:`make`: the PettingZoo parallel :class:`~fleet.envs.InspectionEnv` of a shipped scenario
  (``make("fleet_inspection")``) or of a scenario file (``make("plants/mine.yaml")``);
- :func:`register_gym_envs`: the Gymnasium ids ``fleet/<name>-v0`` of the shipped scenarios that
  fly one UAV, each a :class:`~fleet.envs.gym_env.InspectionGymEnv`. It runs when ``fleet.envs``
  is imported, so that::

      import gymnasium
      import fleet.envs  # noqa: F401 - registers fleet/single_uav-v0, ...

      env = gymnasium.make("fleet/single_uav-v0")

  works (and ``gymnasium.make("fleet.envs:fleet/single_uav-v0")`` imports ``fleet.envs`` itself:
  Gymnasium 1.x loads no plugin entry points).

The names are those of :func:`fleet.envs.scenario.shipped_scenarios`, resolved by
:func:`fleet.envs.scenario.scenario_path` like every scenario argument of the ``fleet`` command.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .inspection_env import InspectionEnv
from .scenario import as_scenario, shipped_scenarios
from .schema import Scenario

#: the Gymnasium namespace of fleet's ids (``fleet/<name>-v0``)
GYM_NAMESPACE = "fleet"
GYM_ENTRY_POINT = "fleet.envs.gym_env:InspectionGymEnv"
#: libyaml's safe loader where PyYAML has it: the ids are registered at import, which must stay
#: cheap (the shipped files are trusted; a scenario itself is read by fleet.envs.yaml_safe)
_FAST_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def make(scenario: Scenario | str | Path, **kwargs: Any) -> InspectionEnv:
    """The PettingZoo parallel env of ``scenario``: a shipped scenario's name
    (``"single_uav"``), a scenario file or a loaded :class:`Scenario`; ``kwargs`` go to
    :class:`InspectionEnv` (``render_mode``, ``stage``)."""
    return InspectionEnv(as_scenario(scenario), **kwargs)


def gym_id(name: str) -> str:
    """The Gymnasium id of the shipped scenario ``name``: ``fleet/<name>-v0``."""
    return f"{GYM_NAMESPACE}/{name}-v0"


def _uav_count(path: Path) -> int | None:
    """``uavs.count`` of a scenario file (1 when left out), read without validating it; None if
    the file is unreadable."""
    try:
        data = yaml.load(path.read_text(encoding="utf-8-sig"), Loader=_FAST_LOADER)
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    uavs = data.get("uavs") if isinstance(data, dict) else None
    count = uavs.get("count", 1) if isinstance(uavs, dict) else 1
    return count if isinstance(count, int) and not isinstance(count, bool) else None


def single_uav_scenarios() -> dict[str, Path]:
    """The shipped scenarios that fly one UAV, by name (those the Gymnasium face takes)."""
    return {name: path for name, path in shipped_scenarios().items() if _uav_count(path) == 1}


def register_gym_envs() -> list[str]:
    """Register ``fleet/<name>-v0`` with Gymnasium for every shipped one-UAV scenario (an id
    already registered is left as it is); returns the ids. ``gymnasium.make(id, render_mode=...,
    stage=...)`` passes those on to :class:`~fleet.envs.gym_env.InspectionGymEnv`."""
    import gymnasium

    ids = []
    for name, path in single_uav_scenarios().items():
        env_id = gym_id(name)
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id, entry_point=GYM_ENTRY_POINT, kwargs={"scenario": str(path)}
            )
        ids.append(env_id)
    return ids
