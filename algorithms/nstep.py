"""Collector-side n-step returns for E parallel env copies of N UAVs each.

Each env step opens one window per env copy; a window collects, for each UAV alive at its first
step, up to n rewards ``R = r_t + γ r_{t+1} + … + γ^{k-1} r_{t+k-1}`` and closes when it is n
steps old or when its env's episode ends (every UAV terminated, truncated or gone). For each UAV:

- ``terminated`` inside the window: return stops there, ``discount = 0`` (no bootstrapping);
- ``truncated`` inside the window: return stops there, ``discount = γ^k`` and ``next_obs`` is the
  final observation, so the learner bootstraps from it;
- otherwise ``k = n``, ``discount = γ^n``, ``next_obs`` = observation n steps later;
- a UAV not alive at the window's first step has ``mask = False`` (and ``discount = 0``).

With ``n_step = 1`` every step yields exactly its one-step transitions.

An env step may fly several cells (``flight.macro_cells``, a macro-move): ``step(cells=...)``
gives each copy's cells, and ``k`` above counts cells, not steps. A window of n macro-moves of
``c_1 … c_n`` cells sums ``R = r_1 + γ^{c_1} r_2 + …`` and is discounted ``γ^{c_1 + … + c_n}``,
so a k-cell move is discounted γ^k (its own reward is the env's sum over its cells).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch
from torch import Tensor

ArrayLike = Tensor | np.ndarray

#: the most cells one env step may fly (``flight.macro_cells``'s bound in the scenario schema)
MAX_MACRO_CELLS = 32


@dataclass(frozen=True)
class Transitions:
    """K joint transitions of N UAVs (one per env copy and start step), all on one device.

    Attributes:
        obs: ``(K, N, D)`` float32, observation at the window's first step.
        action: ``(K, N)`` int64, action taken at that step.
        reward: ``(K, N)`` float32, discounted reward sum ``R`` over the first ``steps`` rewards.
        next_obs: ``(K, N, D)`` float32, observation after the last summed reward.
        discount: ``(K, N)`` float32, ``γ^steps``, or 0 if terminated or masked.
        steps: ``(K, N)`` int64, number of rewards summed (0 where masked).
        terminated: ``(K, N)`` bool, the UAV's episode terminated inside the window.
        truncated: ``(K, N)`` bool, it was truncated inside the window (and not terminated).
        mask: ``(K, N)`` bool, the UAV was alive and acted at the window's first step.

    Where ``mask`` is False, ``obs`` and ``action`` are passed through as given and the other
    fields are zero / False.
    """

    obs: Tensor
    action: Tensor
    reward: Tensor
    next_obs: Tensor
    discount: Tensor
    steps: Tensor
    terminated: Tensor
    truncated: Tensor
    mask: Tensor

    def __len__(self) -> int:
        return self.action.shape[0]

    def to(self, device: torch.device | str) -> Transitions:
        """A copy with every tensor on ``device``."""
        return Transitions(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})


class NStepAccumulator:
    """Turns per-step batched transitions into n-step transitions.

    Args:
        n_envs: E, parallel env copies stepped together.
        n_agents: N, UAVs per env copy.
        obs_dim: D, length of one UAV's observation.
        n_step: n >= 1, most rewards summed per transition.
        gamma: discount per env step, in (0, 1].
        device: where the pending windows and the emitted tensors live.
    """

    def __init__(
        self,
        n_envs: int,
        n_agents: int,
        obs_dim: int,
        n_step: int,
        gamma: float,
        device: torch.device | str = "cpu",
    ) -> None:
        for name, value in (("n_envs", n_envs), ("n_agents", n_agents), ("obs_dim", obs_dim)):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"NStepAccumulator: {name} must be a positive int, got {value!r}")
        if not isinstance(n_step, int) or n_step < 1:
            raise ValueError(f"NStepAccumulator: n_step must be an integer >= 1, got {n_step!r}")
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"NStepAccumulator: gamma must be in (0, 1], got {gamma!r}")
        self.n_envs, self.n_agents, self.obs_dim = n_envs, n_agents, obs_dim
        self.n_step, self.gamma = n_step, gamma
        self.device = torch.device(device)
        shape = (n_step, n_envs, n_agents)  # one slot per window start step still open
        self._obs = torch.zeros(*shape, obs_dim, device=self.device)
        self._next_obs = torch.zeros(*shape, obs_dim, device=self.device)
        self._action = torch.zeros(shape, dtype=torch.int64, device=self.device)
        self._reward = torch.zeros(shape, device=self.device)
        self._steps = torch.zeros(shape, dtype=torch.int64, device=self.device)
        self._terminated = torch.zeros(shape, dtype=torch.bool, device=self.device)
        self._truncated = torch.zeros(shape, dtype=torch.bool, device=self.device)
        self._mask = torch.zeros(shape, dtype=torch.bool, device=self.device)
        self._active = torch.zeros(shape, dtype=torch.bool, device=self.device)
        self._age = torch.zeros(n_step, n_envs, dtype=torch.int64, device=self.device)
        self._open = torch.zeros(n_step, n_envs, dtype=torch.bool, device=self.device)
        # γ^0 … γ^(n · MAX_MACRO_CELLS): a window of n macro-moves counts up to that many cells
        powers = torch.arange(n_step * MAX_MACRO_CELLS + 1, dtype=torch.float64)
        self._gamma_pow = (gamma**powers).float().to(self.device)
        self._t = 0

    @property
    def pending(self) -> int:
        """Windows opened and not yet emitted."""
        return int(self._open.sum())

    def step(
        self,
        obs: ArrayLike,
        action: ArrayLike,
        reward: ArrayLike,
        next_obs: ArrayLike,
        terminated: ArrayLike,
        truncated: ArrayLike,
        mask: ArrayLike,
        cells: ArrayLike | None = None,
    ) -> Transitions:
        """Add one env step of all E copies; return the transitions that are complete.

        Args:
            obs: ``(E, N, D)`` observations the actions were chosen from.
            action: ``(E, N)`` actions in ``[0, A)``.
            reward: ``(E, N)`` rewards of this step.
            next_obs: ``(E, N, D)`` observations after the step (for an env copy whose episode
                ended: its final observations, before any reset).
            terminated: ``(E, N)`` the UAV's episode ended for good at this step.
            truncated: ``(E, N)`` it was cut off at this step (time limit).
            mask: ``(E, N)`` the UAV was alive and acted at this step.
            cells: ``(E,)`` cells each copy's step flew (macro-moves; default: 1 each).

        Returns:
            Between 0 and ``E * n_step`` transitions, oldest window first.
        """
        obs, next_obs = self._obs_tensor(obs, "obs"), self._obs_tensor(next_obs, "next_obs")
        action = self._agent_tensor(action, "action", torch.int64)
        reward = self._agent_tensor(reward, "reward", torch.float32)
        terminated = self._agent_tensor(terminated, "terminated", torch.bool)
        truncated = self._agent_tensor(truncated, "truncated", torch.bool)
        mask = self._agent_tensor(mask, "mask", torch.bool)
        self._open_windows(obs, action, mask)
        flown = None
        if cells is not None:
            flown = torch.as_tensor(cells, dtype=torch.int64, device=self.device)
            if flown.shape != (self.n_envs,) or bool((flown < 1).any()):
                raise ValueError(
                    f"NStepAccumulator.step: cells must be ({self.n_envs},) ints >= 1, got "
                    f"{tuple(flown.shape)}"
                )
            if bool((flown > MAX_MACRO_CELLS).any()):
                raise ValueError(f"NStepAccumulator.step: cells above {MAX_MACRO_CELLS}")
        self._accumulate(reward, next_obs, terminated, truncated, mask, flown)
        episode_over = ~(mask & ~(terminated | truncated)).any(dim=-1)  # (E,)
        due = self._open & ((self._age >= self.n_step) | episode_over)
        out = self._emit(due)
        self._t += 1
        return out

    def flush(self) -> Transitions:
        """Emit every open window now (bootstrapped from where it got to), e.g. before the
        env copies are reset from outside."""
        return self._emit(self._open.clone())

    def _open_windows(self, obs: Tensor, action: Tensor, mask: Tensor) -> None:
        s = self._t % self.n_step  # this slot's previous window closed at age n_step
        self._obs[s] = obs
        self._action[s] = action
        self._reward[s] = 0.0
        self._next_obs[s] = 0.0
        self._steps[s] = 0
        self._terminated[s] = False
        self._truncated[s] = False
        self._mask[s] = mask
        self._active[s] = mask
        self._age[s] = 0
        self._open[s] = True

    def _accumulate(
        self,
        reward: Tensor,
        next_obs: Tensor,
        terminated: Tensor,
        truncated: Tensor,
        mask: Tensor,
        cells: Tensor | None = None,
    ) -> None:
        live = self._active & mask  # (S, E, N): windows this reward belongs to
        discounted = self._gamma_pow[self._steps] * reward
        self._reward += torch.where(live, discounted, torch.zeros_like(discounted))
        self._steps += live if cells is None else live * cells.view(1, -1, 1)
        self._next_obs = torch.where(live.unsqueeze(-1), next_obs, self._next_obs)
        self._terminated |= live & terminated
        self._truncated |= live & truncated & ~terminated
        self._active &= mask & ~(terminated | truncated)
        self._age += self._open

    def _emit(self, due: Tensor) -> Transitions:
        # Slots from oldest to newest window, so the output is in start-step order per env.
        order = (self._t + 1 + torch.arange(self.n_step, device=self.device)) % self.n_step
        slot_rank, env = due[order].nonzero(as_tuple=True)
        slot = order[slot_rank]
        steps, terminated = self._steps[slot, env], self._terminated[slot, env]
        mask = self._mask[slot, env]
        discount = self._gamma_pow[steps].masked_fill(terminated | ~mask, 0.0)
        out = Transitions(
            obs=self._obs[slot, env],
            action=self._action[slot, env],
            reward=self._reward[slot, env],
            next_obs=self._next_obs[slot, env],
            discount=discount,
            steps=steps,
            terminated=terminated,
            truncated=self._truncated[slot, env],
            mask=mask,
        )
        self._open[slot, env] = False
        self._active[slot, env] = False
        return out

    # ------------------------------------------------------------------ checkpointing
    _STATE = (
        "_obs",
        "_next_obs",
        "_action",
        "_reward",
        "_steps",
        "_terminated",
        "_truncated",
        "_mask",
        "_active",
        "_age",
        "_open",
    )

    def state_dict(self) -> dict[str, Tensor | int]:
        """The open windows exactly (CPU tensors and the step counter), for a checkpoint."""
        state: dict[str, Tensor | int] = {
            k[1:]: getattr(self, k).cpu().clone() for k in self._STATE
        }
        state["t"] = self._t
        return state

    def load_state_dict(self, state: dict[str, Tensor | int]) -> None:
        """Restore ``state_dict()`` output of an accumulator of the same shape.

        Raises:
            ValueError: a tensor's shape or dtype differs (another n_step, E, N or D).
        """
        for key in self._STATE:
            mine, saved = getattr(self, key), state[key[1:]]
            if saved.shape != mine.shape or saved.dtype != mine.dtype:
                raise ValueError(
                    f"n-step state {key[1:]}: {tuple(saved.shape)} {saved.dtype}, "
                    f"this accumulator: {tuple(mine.shape)} {mine.dtype}"
                )
        for key in self._STATE:
            setattr(self, key, state[key[1:]].to(self.device).clone())
        self._t = int(state["t"])

    def _obs_tensor(self, value: ArrayLike, name: str) -> Tensor:
        out = torch.as_tensor(value, dtype=torch.float32, device=self.device)
        expected = (self.n_envs, self.n_agents, self.obs_dim)
        if out.shape != expected:
            raise ValueError(
                f"NStepAccumulator.step: {name} must have shape {expected}, got {tuple(out.shape)}"
            )
        return out

    def _agent_tensor(self, value: ArrayLike, name: str, dtype: torch.dtype) -> Tensor:
        out = torch.as_tensor(value, dtype=dtype, device=self.device)
        expected = (self.n_envs, self.n_agents)
        if out.shape != expected:
            raise ValueError(
                f"NStepAccumulator.step: {name} must have shape {expected}, got {tuple(out.shape)}"
            )
        return out


class MacroAccumulator(NStepAccumulator):
    """Each UAV's own macro transitions, for ``flight.asynchronous`` (every env step one cell,
    each UAV deciding on its own events; Xiao, Hoffman & Amato, CoRL 2019).

    A UAV's transition opens at the step where it decides (its observation and its move),
    sums its rewards over the cells of its move, ``R = r_1 + γ r_2 + … + γ^{τ-1} r_τ``, and
    closes where its next decision is due (``decides``), or where its flight ends: ``steps``
    is its duration τ, ``discount`` γ^τ (0 when terminated), ``next_obs`` its observation at
    its next decision (or its final one). Teammates decide in between, in transitions of their
    own. The transitions that close at one step of one env copy are one joint entry whose
    ``mask`` marks the UAVs that closed (the others' fields are zero).

    One open move per UAV: the storage is :class:`NStepAccumulator`'s with one slot, and the
    same ``state_dict`` restores it exactly.
    """

    def __init__(
        self,
        n_envs: int,
        n_agents: int,
        obs_dim: int,
        gamma: float,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__(n_envs, n_agents, obs_dim, 1, gamma, device)

    @property
    def pending(self) -> int:
        """Moves opened and not yet emitted."""
        return int(self._mask.sum())

    def step(  # type: ignore[override]
        self,
        obs: ArrayLike,
        action: ArrayLike,
        reward: ArrayLike,
        next_obs: ArrayLike,
        terminated: ArrayLike,
        truncated: ArrayLike,
        mask: ArrayLike,
        decides: ArrayLike,
        cells: ArrayLike | None = None,
    ) -> Transitions:
        """Add one env step (one cell) of all E copies; return the moves that closed.

        Args: as :meth:`NStepAccumulator.step` (``action``: the moves flown; only those of the
        UAVs that decided at this step are read), and ``decides`` ``(E, N)``: the UAV decides
        at its next step (``infos[agent]["decides"]`` after this one). ``cells`` must be 1.
        """
        if cells is not None and bool((torch.as_tensor(cells) != 1).any()):
            raise ValueError("MacroAccumulator.step: an asynchronous env step flies one cell")
        obs, next_obs = self._obs_tensor(obs, "obs"), self._obs_tensor(next_obs, "next_obs")
        action = self._agent_tensor(action, "action", torch.int64)
        reward = self._agent_tensor(reward, "reward", torch.float32)
        terminated = self._agent_tensor(terminated, "terminated", torch.bool)
        truncated = self._agent_tensor(truncated, "truncated", torch.bool)
        mask = self._agent_tensor(mask, "mask", torch.bool)
        decides = self._agent_tensor(decides, "decides", torch.bool)
        self._open_moves(obs, action, mask & ~self._mask[0])
        self._accumulate(reward, next_obs, terminated, truncated, mask)
        due = self._mask[0] & (decides | terminated | truncated | ~mask)
        self._t += 1
        return self._emit_moves(due)

    def flush(self) -> Transitions:
        """Emit every open move now (bootstrapped from where it got to)."""
        return self._emit_moves(self._mask[0].clone())

    def _open_moves(self, obs: Tensor, action: Tensor, start: Tensor) -> None:
        """Open a move for the UAVs ``start`` ``(E, N)`` (they decided at this step)."""
        at = start.unsqueeze(-1)
        self._obs[0] = torch.where(at, obs, self._obs[0])
        self._action[0] = torch.where(start, action, self._action[0])
        for buffer in (self._reward, self._steps, self._next_obs):
            buffer[0] = torch.where(at if buffer.ndim == 4 else start, 0, buffer[0])
        self._terminated[0] &= ~start
        self._truncated[0] &= ~start
        self._mask[0] |= start
        self._active[0] |= start

    def _emit_moves(self, due: Tensor) -> Transitions:
        """The moves ``due`` ``(E, N)`` as transitions, one row per env copy with one."""
        env = due.any(dim=-1).nonzero().squeeze(-1)
        closing = due[env]
        steps = self._steps[0, env] * closing
        terminated = self._terminated[0, env] & closing
        out = Transitions(
            obs=self._obs[0, env],
            action=self._action[0, env],
            reward=torch.where(closing, self._reward[0, env], 0.0),
            next_obs=torch.where(closing.unsqueeze(-1), self._next_obs[0, env], 0.0),
            discount=self._gamma_pow[steps].masked_fill(terminated | ~closing, 0.0),
            steps=steps,
            terminated=terminated,
            truncated=self._truncated[0, env] & closing,
            mask=closing,
        )
        self._mask[0] &= ~due
        self._active[0] &= ~due
        return out
