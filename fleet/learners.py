"""The learners ``fleet train`` can drive, by name: the :class:`Learner` protocol its loop needs,
and :data:`LEARNERS`, a plain registry from each :data:`~fleet.algorithms.config.LearnerKind` to
a factory.

- ``shared`` / ``independent``: :class:`~fleet.algorithms.DQNLearner`, one Q-network for every
  UAV or one per UAV;
- ``vdn`` / ``qmix``: :class:`~fleet.algorithms.MixerLearner`, the same agent networks trained
  through a mixer (QMIX reads the env's global state, so the env copies keep it: ``needs_state``).

A new learner is one factory and one entry here (and its name in ``LearnerKind``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import torch
from torch import Tensor

from fleet.algorithms import DQNConfig, DQNLearner, MixerLearner
from fleet.algorithms.config import LearnerKind
from fleet.algorithms.mixing import mixer_needs_state
from fleet.algorithms.qnet import ActionMask
from fleet.collect import Collector
from fleet.envs import N_ACTIONS
from fleet.envs.scenario import Scenario
from fleet.policy import action_mask
from fleet.settings import TrainSettings


class Learner(Protocol):
    """What fleet's training loop, checkpoints and validation use of a learner.

    Per env step of E copies: ``act`` -> env step -> the accumulator's ``step`` -> ``add`` ->
    ``record_env_steps(E)`` -> that many ``update()``. ``qnet`` (``(B, N, D) -> (B, N, A)``) is
    the network the greedy policy flies; ``cfg`` the learner's settings."""

    cfg: DQNConfig
    device: torch.device
    qnet: torch.nn.Module
    exploration: Any  # ``set_frames(n)``: ε's schedule position (``epsilon_unit: episodes``)
    env_steps: int
    grad_steps: int

    @property
    def epsilon(self) -> float: ...

    def act(self, obs: Tensor, explore: bool = True) -> Tensor: ...

    def make_accumulator(self, n_envs: int) -> Any: ...

    def add(self, batch: Any) -> None: ...

    def record_env_steps(self, n: int = 1) -> int: ...

    def update(self) -> dict[str, float]: ...

    def target_weights(self) -> contextlib.AbstractContextManager[Any]: ...

    def state_dict(self, include_buffer: bool = False) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...

    def to(self, device: torch.device | str) -> Learner: ...


@dataclass(frozen=True)
class EnvInfo:
    """What a learner is sized by: one UAV's observation length D, the UAVs N, the global
    state's length S, and the action mask the observation implies."""

    obs_dim: int
    n_agents: int
    state_dim: int
    action_mask: ActionMask

    @classmethod
    def of(cls, scenario: Scenario, collector: Collector) -> EnvInfo:
        mask = action_mask(scenario, collector.envs[0].obs_slices)
        return cls(collector.obs_dim, collector.n_agents, collector.state_dim, mask)


#: (scenario, settings, env info, device) -> a learner
LearnerFactory = Callable[[Scenario, TrainSettings, EnvInfo, str], Learner]


@dataclass(frozen=True)
class LearnerSpec:
    """A registry entry: how to build the learner, and whether it reads the env's global
    state (then the env copies compute ``state()``; else never)."""

    make: LearnerFactory
    needs_state: bool = False


def _dqn(scenario: Scenario, settings: TrainSettings, info: EnvInfo, device: str) -> Learner:
    cfg = settings.dqn_config()
    return DQNLearner(
        info.obs_dim,
        N_ACTIONS,
        info.n_agents,
        cfg,
        device=device,
        seed=settings.seed,
        action_mask=info.action_mask,
    )


def _mixer(scenario: Scenario, settings: TrainSettings, info: EnvInfo, device: str) -> Learner:
    cfg = settings.dqn_config()
    return MixerLearner(
        info.obs_dim,
        N_ACTIONS,
        info.n_agents,
        info.state_dim,
        cfg,
        mixer=cfg.learner,
        mixing_embed_dim=cfg.mixing_embed_dim,
        shared=cfg.mixer_shared,
        device=device,
        seed=settings.seed,
        action_mask=info.action_mask,
    )


#: every learner ``fleet train --learner`` offers (exactly the names of ``LearnerKind``)
LEARNERS: dict[LearnerKind, LearnerSpec] = {
    "shared": LearnerSpec(_dqn),
    "independent": LearnerSpec(_dqn),
    "vdn": LearnerSpec(_mixer, needs_state=mixer_needs_state("vdn")),
    "qmix": LearnerSpec(_mixer, needs_state=mixer_needs_state("qmix")),
}


def make_learner(
    scenario: Scenario, settings: TrainSettings, info: EnvInfo, device: str | None = None
) -> Learner:
    """The learner ``settings.learner`` names, sized by ``info``, on ``device`` (default:
    ``settings.device``)."""
    spec = LEARNERS[settings.learner]
    learner = spec.make(scenario, settings, info, settings.device if device is None else device)
    if getattr(learner, "needs_state", False) != spec.needs_state:
        raise RuntimeError(
            f"learner {settings.learner}: its registry entry says needs_state "
            f"{spec.needs_state}, the learner {not spec.needs_state}"
        )
    return learner
