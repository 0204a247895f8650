"""Greedy evaluation on seeds never used in training.

Training env copy ``e`` of a run with seed ``s`` draws its layouts from one generator seeded
``train_seed(s, e)``; evaluation episode ``k`` is reset with ``eval_seed(s, k)``, a range that
training never uses, so every evaluation episode is a plant the policy has not seen, and each
can be replayed alone from its seed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fleet.collect import EpisodeRecord
from fleet.envs import InspectionEnv, crash_name, outcome_name
from fleet.scenario import Scenario

EVAL_SEED_BASE = 1_000_000_007
Policy = Callable[[np.ndarray], np.ndarray]  # (E, N, D) observations -> (E, N) actions


def train_seed(seed: int, copy: int) -> int:
    return seed * 1000 + copy


def eval_seed(seed: int, episode: int) -> int:
    return EVAL_SEED_BASE + seed * 100_000 + episode


@dataclass
class EvalEpisode:
    seed: int
    record: EpisodeRecord
    paths: list[np.ndarray]
    scene: dict[str, Any]


@dataclass
class EvalResult:
    episodes: list[EvalEpisode] = field(default_factory=list)

    def rates(self) -> dict[str, float]:
        """Per-UAV outcome rates and episode means."""
        outcomes = [o for ep in self.episodes for o in ep.record.outcomes]
        n = max(len(outcomes), 1)
        out = {f"{k}_rate": sum(o == k for o in outcomes) / n
               for k in ("reached", "crashed", "battery", "timeout")}
        crashes = [c for ep in self.episodes for c in ep.record.crashes if c]
        for kind in ("obstacle", "uav", "ground", "out_of_bounds"):
            out[f"crash_{kind}_rate"] = sum(c == kind for c in crashes) / n
        recs = [ep.record for ep in self.episodes]
        out["success_rate"] = float(np.mean([r.success for r in recs])) if recs else 0.0
        out["mean_return"] = float(np.mean([np.mean(r.returns) for r in recs])) if recs else 0.0
        out["mean_return_sum"] = float(np.mean([sum(r.returns) for r in recs])) if recs else 0.0
        out["mean_steps"] = float(np.mean([r.steps for r in recs])) if recs else 0.0
        out["mean_energy"] = float(np.mean([np.mean(r.energy) for r in recs])) if recs else 0.0
        out["targets_inspected"] = float(np.mean([r.inspected for r in recs])) if recs else 0.0
        out["episodes"] = len(recs)
        return out


def evaluate(policy: Policy, scenario: Scenario, episodes: int, seed: int,
             n_envs: int = 8, keep: int = 0) -> EvalResult:
    """Run ``episodes`` greedy episodes of ``scenario`` (batched over ``n_envs`` copies).

    ``keep``: how many of the first episodes keep their paths and scene (for plots/export).
    """
    n_envs = max(1, min(n_envs, episodes))
    envs = [InspectionEnv(scenario) for _ in range(n_envs)]
    agents = envs[0].possible_agents
    n, dim = len(agents), envs[0].obs_layout.dim
    obs = np.zeros((n_envs, n, dim), dtype=np.float32)
    result: dict[int, EvalEpisode] = {}
    current: list[int | None] = [None] * n_envs
    returns = np.zeros((n_envs, n))
    steps = np.zeros(n_envs, dtype=int)
    next_episode = 0

    def start(e: int) -> None:
        nonlocal next_episode
        if next_episode >= episodes:
            current[e] = None
            return
        k, next_episode = next_episode, next_episode + 1
        o, _ = envs[e].reset(seed=eval_seed(seed, k))
        obs[e] = 0.0
        for i, a in enumerate(agents):
            obs[e, i] = o[a]
        current[e], returns[e], steps[e] = k, 0.0, 0

    for e in range(n_envs):
        start(e)
    while any(c is not None for c in current):
        actions = policy(obs)
        for e, env in enumerate(envs):
            k = current[e]
            if k is None:
                continue
            live = list(env.agents)
            o, r, _, _, _ = env.step({a: int(actions[e, agents.index(a)]) for a in live})
            for a in live:
                i = agents.index(a)
                obs[e, i] = o[a]
                returns[e, i] += r[a]
            steps[e] += 1
            if not env.agents:
                result[k] = _finish(env, k, eval_seed(seed, k), returns[e], int(steps[e]),
                                    keep_paths=k < keep)
                start(e)
    return EvalResult([result[k] for k in sorted(result)])


def _finish(env: InspectionEnv, k: int, seed: int, returns: np.ndarray, steps: int,
            keep_paths: bool) -> EvalEpisode:
    infos = [env.agent_info(a) for a in env.possible_agents]
    rec = EpisodeRecord(
        returns=returns.tolist(),
        outcomes=[outcome_name(i["outcome"]) or "timeout" for i in infos],
        crashes=[crash_name(i["crash"]) for i in infos], energy=[i["energy"] for i in infos],
        inspected=int(env.inspected.sum()), targets=len(env.targets), steps=steps,
        stage=env.stage or 0,
    )
    return EvalEpisode(seed=seed, record=rec, paths=env.paths() if keep_paths else [],
                       scene=env.scene() if keep_paths else {})
