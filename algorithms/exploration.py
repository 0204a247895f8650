"""ε-greedy exploration as a TorchRL ``EGreedyModule`` that draws from its own generator.

TorchRL's ``EGreedyModule`` fits the action layout (categorical ``(B, N)`` actions), but its
``forward`` draws from torch's global RNG (``torch.rand`` and ``spec.rand`` take no generator) and
its ``step(frames)`` loops once per frame. ``SeededEGreedy`` keeps the TorchRL module (its ``eps``
buffer, its ``spec``, its TensorDict ``forward`` under ``ExplorationType.RANDOM``, usable inside a
TorchRL policy) and changes two things: every draw comes from a dedicated ``torch.Generator``, and
ε is a closed-form linear function of the frame count. ``explore`` is the tensor-level entry point
the learner calls on every env step, so action selection builds no TensorDict.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.data import Categorical
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import EGreedyModule


class SeededEGreedy(EGreedyModule):
    """ε-greedy over ``n_actions`` with ε annealed linearly over ``anneal_steps`` frames.

    Args:
        n_actions: A; random actions are uniform over ``[0, A)``.
        eps_start: ε at frame 0.
        eps_end: ε from frame ``anneal_steps`` on.
        anneal_steps: frames (env steps) of the linear decay; 0 = ``eps_end`` throughout.
        generator: source of every random draw (its device is where draws happen).
        action_key: TensorDict key of the greedy action, for ``forward``.
    """

    def __init__(
        self,
        n_actions: int,
        eps_start: float,
        eps_end: float,
        anneal_steps: int,
        generator: torch.Generator,
        *,
        action_key: str | tuple[str, ...] = "action",
    ) -> None:
        super().__init__(
            Categorical(n_actions),
            eps_init=float(eps_start),
            eps_end=float(eps_end),
            annealing_num_steps=max(anneal_steps, 1),
            action_key=action_key,
        )
        self.n_actions = n_actions
        self.anneal_steps = anneal_steps
        self.generator = generator
        self.frames = 0
        self.set_frames(0)

    def epsilon_at(self, frames: int) -> float:
        """ε after ``frames`` env steps."""
        start, end = float(self.eps_init), float(self.eps_end)
        if self.anneal_steps == 0:
            return end
        return start + (end - start) * min(1.0, frames / self.anneal_steps)

    def set_frames(self, frames: int) -> None:
        """Jump the schedule to ``frames`` env steps."""
        self.frames = frames
        self.eps.fill_(self.epsilon_at(frames))

    def step(self, frames: int = 1) -> None:
        """Advance the schedule by ``frames`` env steps (TorchRL's ``EGreedyModule.step``)."""
        self.set_frames(self.frames + frames)

    def explore(self, greedy: Tensor, blocked: Tensor | None = None) -> Tensor:
        """Replace each action by a uniform random one with probability ε.

        Always draws one uniform and one random action per entry, so the generator advances
        the same way whatever ε is.

        Args:
            greedy: int64 actions of any shape, e.g. ``(B, N)``.
            blocked: ``(*greedy.shape, A)`` bool, actions a random draw must not take (at least
                one allowed per entry); None: all allowed.

        Returns:
            int64 actions, same shape and device as ``greedy``.
        """
        g = self.generator
        coin = torch.rand(greedy.shape, generator=g, device=g.device)
        if blocked is None:
            random = torch.randint(0, self.n_actions, greedy.shape, generator=g, device=g.device)
        else:
            weights = (~blocked.to(g.device)).reshape(-1, self.n_actions).float()
            random = torch.multinomial(weights, 1, generator=g).reshape(greedy.shape)
        chosen = torch.where(coin < float(self.eps), random, greedy.to(g.device))
        return chosen.to(greedy.device)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """TensorDict form of ``explore`` (active under ``ExplorationType.RANDOM`` or unset)."""
        if exploration_type() in (ExplorationType.RANDOM, None):
            tensordict.set(self.action_key, self.explore(tensordict.get(self.action_key)))
        return tensordict
