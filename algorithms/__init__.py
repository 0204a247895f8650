"""fleet's learners: DQN over batched multi-agent arrays, built from TorchRL modules.

Public names:

- ``DQNConfig``: typed, validated learner settings (``config.py``).
- ``make_qnet`` / ``QNet``: ``(B, N, D) -> (B, N, A)`` Q-networks over TorchRL's
  ``MultiAgentMLP``, shared or one per UAV (``qnet.py``).
- ``NStepAccumulator`` / ``Transitions``: collector-side n-step returns for E env copies of N UAVs
  (``nstep.py``).
- ``SeededEGreedy``: TorchRL ``EGreedyModule`` drawing from a dedicated generator
  (``exploration.py``).
- ``DQNLearner``: replay, ε-greedy acting, DQN updates, checkpoints (``dqn.py``).

Shapes: observations ``(B, N, D)`` float32, actions ``(B, N)`` int64 in ``[0, A)``, rewards and
flags ``(B, N)``, ``mask (B, N)`` = the UAV was alive and acted at that step.
"""

from .config import DQNConfig
from .dqn import DQNLearner
from .exploration import SeededEGreedy
from .nstep import NStepAccumulator, Transitions
from .qnet import ActionMask, QNet, TeammateMask, make_qnet

__all__ = [
    "ActionMask",
    "DQNConfig",
    "DQNLearner",
    "NStepAccumulator",
    "QNet",
    "SeededEGreedy",
    "TeammateMask",
    "Transitions",
    "make_qnet",
]
