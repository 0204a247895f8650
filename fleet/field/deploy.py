"""A trained fleet as a plain policy: ``fleet.load_policy(RUN_DIR | "pretrained:NAME")``.

The object it returns flies the run's greedy policy, the same one ``fleet eval`` flies (the
run's Q-network, its action masks and its greedy rule: :meth:`fleet.runs.LoadedRun.policy`),
behind a face with no torch in it: numpy observations in, Python ints out::

    import fleet
    from fleet.envs import make

    policy = fleet.load_policy("pretrained:fleet_inspection")
    env = make("fleet_inspection")
    obs, infos = env.reset(seed=1)
    while env.agents:
        obs, rewards, terminated, truncated, infos = env.step(policy.act(obs))

**Masks.** ``act`` reads the action masks from the observations themselves, as training and
``fleet eval`` do: the moves into blocked cells (the observation's ``occupancy`` slice) and
those ending near a listed teammate, as far as the run's ``mask_blocked`` /
``mask_teammates`` ask. Where those settings match the scenario's, these are exactly the
env's ``infos[agent]["action_mask"]``; :meth:`FleetPolicy.allowed` gives the policy's own, so a
caller can check. No ``infos`` are needed.

Every UAV's action depends on its own observation only (the Q-network is decentralised), so a
dict that lists some of the agents gets their actions alone.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from fleet.envs.scenario import Scenario
from fleet.pretrained import resolve_run_arg
from fleet.runs import load_run

__all__ = ["FleetPolicy", "load_policy"]


class FleetPolicy:
    """A run's greedy policy over per-agent numpy observations (see the module)."""

    def __init__(self, run_dir: Path, scenario: Scenario, greedy, label: str) -> None:
        self.run_dir, self.scenario, self.label = run_dir, scenario, label
        self._greedy = greedy  # fleet.policy.GreedyPolicy: torch lives behind it
        self.agents: tuple[str, ...] = tuple(f"uav_{i}" for i in range(scenario.n_agents))
        self._row = {a: i for i, a in enumerate(self.agents)}
        self.obs_dim: int = int(greedy.qnet.obs_dim)

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    def _batch(self, observations: Mapping[str, np.ndarray]) -> tuple[np.ndarray, list[str]]:
        names = list(observations)
        unknown = [a for a in names if a not in self._row]
        if unknown:
            raise KeyError(f"not an agent of this policy: {unknown[0]} (agents: {self.agents})")
        x = np.zeros((1, self.n_agents, self.obs_dim), dtype=np.float32)
        for a in names:
            obs = np.asarray(observations[a], dtype=np.float32)
            if obs.shape != (self.obs_dim,):
                raise ValueError(f"{a}: an observation of shape {obs.shape}, not ({self.obs_dim},)")
            x[0, self._row[a]] = obs
        return x, names

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, int]:
        """The greedy action (an int in ``[0, 27)``) of every agent in ``observations``
        (agent name -> its ``(D,)`` float32 observation, as the env's ``reset`` and ``step``
        return them)."""
        x, names = self._batch(observations)
        actions = self._greedy(x)[0]
        return {a: int(actions[self._row[a]]) for a in names}

    def allowed(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Each agent's mask as the policy applies it: ``(27,)`` int8, 1 = allowed (the
        convention of ``infos[agent]["action_mask"]``)."""
        x, names = self._batch(observations)
        masks = self._greedy.allowed(x)[0]
        return {a: masks[self._row[a]].copy() for a in names}

    def __repr__(self) -> str:
        return (
            f"FleetPolicy({self.label!r}, {self.n_agents} UAVs, policy {self._greedy.rule.label()})"
        )


def load_policy(run: str | Path) -> FleetPolicy:
    """The greedy policy of a finished run folder or of ``"pretrained:NAME"``, on the run's own
    scenario at its last curriculum stage (what ``fleet eval`` flies); a
    :class:`fleet.errors.RunError` when the folder holds no usable run."""
    run_dir, _name = resolve_run_arg(run)
    loaded = load_run(run_dir)
    scenario = loaded.scenario.final
    return FleetPolicy(run_dir, scenario, loaded.policy(None, scenario), str(run))
