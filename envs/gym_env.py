"""A Gymnasium face of the plant for one UAV, for single-agent libraries (Stable-Baselines3,
CleanRL, ...) with no adapter::

    import gymnasium
    import fleet.envs  # noqa: F401 - registers fleet/<name>-v0 (fleet.envs.registry)

    env = gymnasium.make("fleet/single_uav-v0")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

or ``InspectionGymEnv("single_uav")`` / ``InspectionGymEnv("plants/mine.yaml")`` directly.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium
import numpy as np

from .inspection_env import InspectionEnv
from .scenario import as_scenario
from .schema import Scenario, ScenarioError

#: the one agent of the parallel env behind the face
AGENT = "uav_0"


class InspectionGymEnv(gymnasium.Env):
    """The UAV of a one-UAV scenario as a ``gymnasium.Env``: the parallel
    :class:`~fleet.envs.InspectionEnv` seen from its only agent ``uav_0``.

    **Spaces** the parallel env's of ``uav_0``: observation ``Box(-1, 1, (D,), float32)``,
    action ``Discrete(27)``.

    **reset(seed=..., options=...)** returns ``(obs, info)`` and **step(action)** returns
    ``(obs, reward, terminated, truncated, info)``, each exactly what the parallel env returns
    for ``uav_0``: terminated when the flight ends reached, crashed or with an empty battery,
    truncated at ``episode.max_steps``. For the same seed and actions an episode is the
    parallel env's, bit for bit. ``render()`` is the parallel env's (``render_mode`` None,
    ``"rgb_array"`` or ``"human"``); :attr:`parallel_env` is the env itself (``scene()``,
    ``positions``, ``layout``, ...).

    The plant draws its layouts and wind from the parallel env's own generator, which
    ``reset(seed=s)`` seeds with ``s`` (as the parallel env's ``reset(seed=s)``); ``np_random``
    is Gymnasium's generator, seeded alike, which the plant does not use.

    **Arguments** ``scenario``: a shipped scenario's name, a scenario file or a loaded
    :class:`~fleet.envs.schema.Scenario`; ``render_mode``; ``stage``: a curriculum stage to
    play. A scenario of more than one UAV is a one-line
    :class:`~fleet.envs.schema.ScenarioError` (``fleet.envs.make`` gives the PettingZoo env of
    a fleet).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": InspectionEnv.metadata["render_modes"],
        "render_fps": InspectionEnv.metadata["render_fps"],
    }

    def __init__(
        self,
        scenario: Scenario | str | Path,
        render_mode: str | None = None,
        stage: int | None = None,
    ) -> None:
        scn = as_scenario(scenario)
        if scn.n_agents != 1:
            raise ScenarioError(
                scn.source,
                "uavs.count",
                (
                    f"{scn.name} flies {scn.n_agents} UAVs and the Gymnasium face one; "
                    "fleet.envs.make gives the PettingZoo env of a fleet"
                ),
            )
        self.parallel_env = InspectionEnv(scn, render_mode=render_mode, stage=stage)
        self.observation_space = self.parallel_env.observation_space(AGENT)
        self.action_space = self.parallel_env.action_space(AGENT)
        self.render_mode = render_mode

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        obs, infos = self.parallel_env.reset(seed=seed, options=options)
        return obs[AGENT], infos[AGENT]

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, rewards, terms, truncs, infos = self.parallel_env.step({AGENT: int(action)})
        return obs[AGENT], rewards[AGENT], terms[AGENT], truncs[AGENT], infos[AGENT]

    def render(self) -> Any:
        return self.parallel_env.render()

    def close(self) -> None:
        self.parallel_env.close()
