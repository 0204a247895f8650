"""fleet's learners: DQN over batched multi-agent arrays, built from TorchRL modules.

Public names:

- ``DQNConfig``: the learner settings, each field defined once with its default, bounds and
  help (``config.py``; ``fleet.settings`` validates them and the CLI offers them).
- ``make_qnet`` / ``QNet``: ``(B, N, D) -> (B, N, A)`` Q-networks over TorchRL's
  ``MultiAgentMLP``, shared or one per UAV (``qnet.py``).
- ``NStepAccumulator`` / ``Transitions``: collector-side n-step returns for E env copies of N UAVs
  (``nstep.py``); ``MacroAccumulator``: each UAV's own macro transitions where every UAV flies
  its own macro-moves (``flight.asynchronous``).
- ``SeededEGreedy``: TorchRL ``EGreedyModule`` drawing from a dedicated generator
  (``exploration.py``).
- ``DQNLearner``: replay, ε-greedy acting, DQN updates, checkpoints (``dqn.py``).
- ``MixerLearner``: VDN and QMIX (TorchRL's mixers and ``QMixerLoss``) over the same agent
  networks, with ``TeamNStepAccumulator`` / ``TeamTransitions``: n-step team windows that carry
  the env's global state (``mixing.py``).

Shapes: observations ``(B, N, D)`` float32, actions ``(B, N)`` int64 in ``[0, A)``, rewards and
flags ``(B, N)``, ``mask (B, N)`` = the UAV was alive and acted at that step.

The names load on first use, so ``fleet.algorithms.config`` (the learner names the command
line offers) imports without torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: public name -> the module of this package that defines it
_WHERE = {
    "ActionMask": "qnet",
    "DQNConfig": "config",
    "DQNLearner": "dqn",
    "MacroAccumulator": "nstep",
    "MixerLearner": "mixing",
    "NStepAccumulator": "nstep",
    "QNet": "qnet",
    "SeededEGreedy": "exploration",
    "TeamNStepAccumulator": "mixing",
    "TeamTransitions": "mixing",
    "TeammateMask": "qnet",
    "Transitions": "nstep",
    "make_qnet": "qnet",
}

__all__ = [
    "ActionMask",
    "DQNConfig",
    "DQNLearner",
    "MacroAccumulator",
    "MixerLearner",
    "NStepAccumulator",
    "QNet",
    "SeededEGreedy",
    "TeamNStepAccumulator",
    "TeamTransitions",
    "TeammateMask",
    "Transitions",
    "make_qnet",
]

if TYPE_CHECKING:
    from .config import DQNConfig
    from .dqn import DQNLearner
    from .exploration import SeededEGreedy
    from .mixing import MixerLearner, TeamNStepAccumulator, TeamTransitions
    from .nstep import MacroAccumulator, NStepAccumulator, Transitions
    from .qnet import ActionMask, QNet, TeammateMask, make_qnet


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # once: later lookups do not come here
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])
