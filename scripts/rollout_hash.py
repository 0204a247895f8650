"""The random-rollout hash: a digest of every shipped scenario's episodes under random actions.

Each scenario's env is reset with seeds 0, 1, ... and flown with uniformly random moves drawn
from one seeded generator; the digest covers every observation (bytes), reward, termination,
truncation, every info value but ``action_mask`` (a view of the observation) and the global
state. Two commits whose digests agree fly the same episodes, bit for bit.

    python scripts/rollout_hash.py            # one line per shipped scenario
    python scripts/rollout_hash.py --episodes 5 single_uav
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Sequence

import numpy as np

from fleet.envs import N_ACTIONS, InspectionEnv
from fleet.envs.scenario import load_scenario, shipped_scenarios

#: info keys left out of the digest (derived from the observation, added without changing it)
UNHASHED_INFOS = frozenset({"action_mask"})
#: info keys added since the digests were pinned, left out while they hold the values that mean
#: "as before" (one cell per step, no landing, every UAV decides), so the pins keep checking the
#: episodes
ADDED_INFOS: dict[str, tuple] = {"cells": (0, 1), "landed": (False,), "decides": (True,)}


def _kept(info: dict) -> dict:
    return {
        k: v
        for k, v in info.items()
        if k not in UNHASHED_INFOS and not (k in ADDED_INFOS and v in ADDED_INFOS[k])
    }


def _update(h: hashlib._Hash, obs: dict, infos: dict, *rest: dict) -> None:
    for agent in sorted(obs):
        h.update(agent.encode())
        h.update(np.ascontiguousarray(obs[agent], dtype=np.float32).tobytes())
    for part in rest:
        h.update(repr(sorted(part.items())).encode())
    for agent in sorted(infos):
        kept = _kept(infos[agent])
        h.update(repr(sorted(kept.items())).encode())


def rollout_digest(name: str, episodes: int = 3, seed: int = 0) -> str:
    """sha256 (hex) of ``episodes`` random-action episodes of the shipped scenario ``name``."""
    env = InspectionEnv(load_scenario(name))
    rng = np.random.default_rng(seed)
    h = hashlib.sha256()
    for episode in range(episodes):
        obs, infos = env.reset(seed=seed + episode)
        _update(h, obs, infos)
        h.update(np.asarray(env.state(), dtype=np.float32).tobytes())
        while env.agents:
            actions = {a: int(rng.integers(N_ACTIONS)) for a in env.agents}
            obs, rewards, terminated, truncated, infos = env.step(actions)
            _update(h, obs, infos, rewards, terminated, truncated)
            h.update(np.asarray(env.state(), dtype=np.float32).tobytes())
    return h.hexdigest()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", help="shipped scenario names (default: all)")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    for name in args.scenarios or shipped_scenarios():
        print(f"{name:18s} {rollout_digest(name, args.episodes, args.seed)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
