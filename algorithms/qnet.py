"""Multi-agent Q-networks: ``(B, N, D)`` observations to ``(B, N, A)`` action values.

The parameters live in a TorchRL ``MultiAgentMLP`` (one parameter set for ``shared``, a stacked
set of N for ``independent``, evaluated with ``torch.vmap``). ``QNet.forward`` is that module's
forward, so TorchRL's ``DQNLoss`` can swap in online/target parameters. ``QNet.q_values`` computes
the same function from the same parameter tensors with plain ``linear``/``baddbmm`` calls: for the
tiny batches of action selection, ``MultiAgentMLP``'s ``to_module``/``vmap`` machinery costs
50-250 µs per call, several times the arithmetic.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchrl.modules import MultiAgentMLP

from .config import MIXER_LEARNERS, DQNConfig

#: what a masked action's Q-value becomes: below any real value, finite (no inf - inf NaN)
MASKED_Q = -1.0e6


@dataclass(frozen=True)
class TeammateMask:
    """Moves that end near a teammate the observation lists.

    ``obs[..., start : start + size * k]`` holds k neighbours of ``size`` values each: at
    ``offset`` their offset divided by ``scale`` (3 values), at ``move`` their last commanded
    move in {-1, 0, 1} (3), at ``present`` 1 for a listed one. Action ``actions[j]`` moves
    ``ends[j]`` cells. It is ruled out when its end lies within ``radius`` of a present
    neighbour's position, or of that position plus the neighbour's last move times ``step``
    (where it goes if it keeps its course). ``radius`` 0 rules out nothing.
    """

    start: int
    k: int
    size: int
    offset: int
    move: int
    present: int
    scale: float
    step: float
    actions: tuple[int, ...]
    ends: tuple[tuple[float, float, float], ...]
    radius: float = 0.0

    def __post_init__(self) -> None:
        if len(self.ends) != len(self.actions) or self.k < 1 or self.start < 0:
            raise ValueError(
                f"TeammateMask: {len(self.ends)} ends for {len(self.actions)} "
                f"actions, k={self.k}, start={self.start}"
            )

    @cached_property
    def _index(self) -> Tensor:
        return torch.tensor(self.actions)

    @cached_property
    def _ends(self) -> Tensor:
        return torch.tensor(self.ends, dtype=torch.float32)  # (M, 3)

    @cached_property
    def _reach(self) -> float:
        """A neighbour farther than this on some axis (in cells) blocks no move: a move's end
        lies within ``max |end|`` of the UAV on every axis, so ``|end - p| < radius`` needs
        ``|p| < max |end| + radius`` on each (a margin of 1e-3 for rounding)."""
        return float(self._ends.abs().max()) + self.radius + 1.0e-3

    def blocked(self, obs: Tensor, n_actions: int) -> Tensor:
        """``(..., A)`` bool: the actions ``obs`` ``(..., D)`` rules out.

        Only the (row, neighbour) pairs within :attr:`_reach` on every axis go through the
        distance test (few do: teammates are rarely that close), with the same arithmetic as on
        all pairs, so the result is the same to the bit at a fraction of the cost on a batch.
        """
        nb = obs[..., self.start : self.start + self.size * self.k].unflatten(
            -1, (self.k, self.size)
        )  # (..., k, size)
        here = nb[..., self.offset : self.offset + 3] * self.scale  # (..., k, 3) cells
        ahead = here + nb[..., self.move : self.move + 3] * self.step
        out = torch.zeros(*obs.shape[:-1], n_actions, dtype=torch.bool, device=obs.device)
        if self.radius <= 0:
            return out
        reach = self._reach
        close = (nb[..., self.present] > 0.5) & (
            (here.abs().amax(-1) < reach) | (ahead.abs().amax(-1) < reach)
        )  # (..., k)
        pairs = close.nonzero(as_tuple=True)  # the row's indices, then the neighbour's
        if pairs[0].numel() == 0:
            return out
        ends = self._ends.to(obs.device)[:, None, :]  # (M, 1, 3)
        r2 = self.radius * self.radius

        def near(points: Tensor) -> Tensor:  # (M, C) for C points (C, 3)
            return (ends - points.unsqueeze(0)).square().sum(-1) < r2

        hit = (near(here[pairs]) | near(ahead[pairs])).T  # (C, M)
        rows = torch.zeros(*obs.shape[:-1], len(self.actions), device=obs.device)
        rows.index_put_(pairs[:-1], hit.to(rows.dtype), accumulate=True)
        out[..., self._index.to(obs.device)] = rows > 0
        return out


@dataclass(frozen=True)
class ActionMask:
    """Which actions an observation rules out: ``obs[..., start:stop] > 0.5`` marks
    ``actions[j]`` as blocked for column ``start + j`` (the env's occupancy slice and the moves it
    describes), when ``occupancy``; and what ``teammates`` rules out, when given. Actions not
    listed (hover) are never blocked.

    The env side builds it with every part it can describe (``fleet.collect.action_mask``);
    :meth:`configured` keeps the parts a learner's settings ask for.
    """

    start: int
    stop: int
    actions: tuple[int, ...]
    teammates: TeammateMask | None = None
    occupancy: bool = True

    def __post_init__(self) -> None:
        if self.stop - self.start != len(self.actions) or self.start < 0:
            raise ValueError(
                f"ActionMask: columns {self.start}..{self.stop} for {len(self.actions)} actions"
            )

    def configured(self, blocked: bool, teammates: float) -> ActionMask | None:
        """This mask with the occupancy part on when ``blocked`` and the teammate part at radius
        ``teammates`` (0: off); None when neither is on.

        Raises:
            ValueError: ``teammates > 0`` but the observation lists no teammates.
        """
        if teammates > 0 and self.teammates is None:
            raise ValueError(
                "mask_teammates: the observation lists no teammates "
                "(a single UAV, or sensing.neighbors 0)"
            )
        if not blocked and teammates <= 0:
            return None
        mates = dataclasses.replace(self.teammates, radius=teammates) if teammates > 0 else None
        return dataclasses.replace(self, teammates=mates, occupancy=blocked)

    @cached_property
    def _index(self) -> Tensor:
        return torch.tensor(self.actions)

    def blocked(self, obs: Tensor, n_actions: int) -> Tensor:
        """``(..., A)`` bool: the actions ``obs`` ``(..., D)`` rules out."""
        if self.teammates is not None:
            out = self.teammates.blocked(obs, n_actions)
        else:
            out = torch.zeros(*obs.shape[:-1], n_actions, dtype=torch.bool, device=obs.device)
        if self.occupancy:
            index = self._index.to(obs.device)
            out[..., index] |= obs[..., self.start : self.stop] > 0.5
        return out


class QNet(nn.Module):
    """Q-values of N UAVs over A discrete actions.

    Args:
        obs_dim: D, length of one UAV's observation.
        n_actions: A, number of discrete actions.
        n_agents: N, number of UAVs.
        hidden: widths of the hidden layers (ReLU between them).
        shared: one network for all UAVs (True) or one per UAV (False).
        agent_id: append a one-hot UAV id to the input of a shared network (only used when
            ``shared`` and ``n_agents > 1``).
        dueling: the last layer gives ``1 + A`` outputs, a state value and A advantages, and
            ``Q = V + A - mean(A)`` (Wang et al., 2016).
        action_mask: actions each observation rules out get ``MASKED_Q`` (both in ``forward``,
            so TorchRL's loss never bootstraps from them, and in ``q_values``).
        device: where the parameters live.
    """

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        n_agents: int,
        hidden: tuple[int, ...],
        *,
        shared: bool,
        agent_id: bool,
        dueling: bool = False,
        action_mask: ActionMask | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__()
        self.action_mask = action_mask
        self.obs_dim, self.n_actions, self.n_agents = obs_dim, n_actions, n_agents
        self.shared = shared
        self.dueling = dueling
        self.uses_agent_id = shared and agent_id and n_agents > 1
        self.mlp = MultiAgentMLP(
            n_agent_inputs=obs_dim + (n_agents if self.uses_agent_id else 0),
            n_agent_outputs=n_actions + (1 if dueling else 0),
            n_agents=n_agents,
            centralized=False,
            share_params=shared,
            depth=len(hidden),
            num_cells=list(hidden),
            activation_class=nn.ReLU,
            device=device,
        )
        # (N, N) one-hot ids; not a parameter and not saved (it is a constant).
        self.register_buffer("agent_ids", torch.eye(n_agents, device=device), persistent=False)
        self._layers = _layer_plan(self.mlp)

    def forward(self, obs: Tensor) -> Tensor:
        """Q-values through TorchRL's ``MultiAgentMLP``: ``(..., N, D) -> (..., N, A)``."""
        return self._masked(obs, self._head(self.mlp(self._with_agent_id(obs))))

    @torch.no_grad()
    def q_values(self, obs: Tensor, blocked: Tensor | None = None) -> Tensor:
        """Same values as ``forward`` without autograd or TensorDict overhead.

        Args:
            obs: ``(B, N, D)`` float32 on the network's device.

        Returns:
            ``(B, N, A)`` float32.
        """
        x = self._with_agent_id(obs)
        if self.shared:
            out = self._run_layers(x, _shared_linear)
        else:  # (B, N, D) -> (N, B, D): one batched matmul per layer over the N stacked nets
            out = self._run_layers(x.transpose(0, 1), _stacked_linear).transpose(0, 1)
        return self._masked(obs, self._head(out), blocked)

    def blocked(self, obs: Tensor) -> Tensor | None:
        """``(..., A)`` bool of the actions ``obs`` rules out, or None without a mask."""
        if self.action_mask is None:
            return None
        return self.action_mask.blocked(obs, self.n_actions)

    def _masked(self, obs: Tensor, q: Tensor, blocked: Tensor | None = None) -> Tensor:
        """``q`` with the actions ``obs`` rules out at ``MASKED_Q`` (``blocked``: already
        computed from ``obs``)."""
        if blocked is None:
            blocked = self.blocked(obs)
        return q if blocked is None else q.masked_fill(blocked, MASKED_Q)

    def _head(self, out: Tensor) -> Tensor:
        """The network's last layer as Q-values (dueling: value + centred advantages)."""
        if not self.dueling:
            return out
        value, advantage = out[..., :1], out[..., 1:]
        return value + advantage - advantage.mean(dim=-1, keepdim=True)

    def _run_layers(self, x: Tensor, linear: Callable[[Tensor, Tensor, Tensor], Tensor]) -> Tensor:
        params = self.mlp.params
        for key in self._layers:
            if key is None:
                x = torch.relu(x)
            else:
                x = linear(x, params[key, "weight"], params[key, "bias"])
        return x

    def _with_agent_id(self, obs: Tensor) -> Tensor:
        if not self.uses_agent_id:
            return obs
        ids = self.agent_ids.expand(*obs.shape[:-1], self.n_agents)
        return torch.cat([obs, ids], dim=-1)


def make_qnet(
    obs_dim: int,
    n_actions: int,
    n_agents: int,
    cfg: DQNConfig,
    device: torch.device | str = "cpu",
    action_mask: ActionMask | None = None,
) -> QNet:
    """Build the Q-network ``cfg`` asks for: ``(B, N, obs_dim) -> (B, N, n_actions)``.

    ``cfg.learner == "shared"`` gives one parameter set (plus a one-hot UAV id when
    ``cfg.agent_id``); ``"independent"`` gives N parameter sets; ``"vdn"`` / ``"qmix"`` give
    their agent network, one set when ``cfg.mixer_shared`` (the default), else N (the mixer is
    not part of it: acting needs only the agent network, so a run's ``model.pt`` rebuilds
    here whatever its learner). Initialisation draws from
    torch's global RNG: seed it (or fork it) around this call for reproducible weights.
    ``cfg.mask_blocked`` and ``cfg.mask_teammates`` need ``action_mask`` (what the observation
    can rule out); the parts they ask for are kept (:meth:`ActionMask.configured`).
    """
    masked = cfg.mask_blocked or cfg.mask_teammates > 0
    if masked and action_mask is None:
        raise ValueError(
            "make_qnet: mask_blocked / mask_teammates need an action_mask (obs columns -> actions)"
        )
    for name, value in (("obs_dim", obs_dim), ("n_actions", n_actions), ("n_agents", n_agents)):
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"make_qnet: {name} must be a positive integer, got {value!r}")
    return QNet(
        obs_dim,
        n_actions,
        n_agents,
        cfg.hidden,
        shared=_shared(cfg),
        agent_id=cfg.agent_id,
        dueling=cfg.dueling,
        action_mask=(
            action_mask.configured(cfg.mask_blocked, cfg.mask_teammates)
            if masked and action_mask is not None
            else None
        ),
        device=device,
    )


def _shared(cfg: DQNConfig) -> bool:
    """Whether ``cfg`` asks for one parameter set for all UAVs."""
    if cfg.learner in MIXER_LEARNERS:
        return cfg.mixer_shared
    return cfg.learner != "independent"


def _layer_plan(mlp: MultiAgentMLP) -> list[str | None]:
    """Parameter key of each ``Linear`` of the template net in order; ``None`` marks a ReLU."""
    plan: list[str | None] = []
    for name, layer in mlp._empty_net.named_children():
        if isinstance(layer, nn.Linear):
            plan.append(name)
        elif isinstance(layer, nn.ReLU):
            plan.append(None)
        else:
            raise NotImplementedError(f"QNet.q_values has no fast path for {type(layer).__name__}")
    return plan


def _shared_linear(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """``x (..., in) @ weight (out, in).T + bias (out,)``."""
    return F.linear(x, weight, bias)


def _stacked_linear(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """Per-network linear: ``x (N, B, in)``, ``weight (N, out, in)``, ``bias (N, out)``."""
    return torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))
