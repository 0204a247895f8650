"""DQN for N UAVs over batched multi-agent arrays.

Which parts are TorchRL, and why:

- **Networks**: ``MultiAgentMLP`` (see ``qnet.py``) inside a ``QValueActor`` with a
  ``Categorical(A)`` spec and ``action_space="categorical"``. Replay samples are TensorDicts of
  batch ``(B, N)`` with flat keys, so the default DQN keys work without ``set_keys``.
- **Loss and TD target**: ``DQNLoss(delay_value=True, double_dqn=cfg.double_dqn)`` with its TD(0)
  value estimator. It expresses everything this learner needs: the per-transition discount
  ``γ^k`` of n-step returns through the estimator's ``steps_to_next_obs`` entry, no bootstrapping
  past ``("next", "terminated")``, and the masked mean over alive UAVs through
  ``loss_mask_key="mask"`` (masked entries are selected out, ``sum / n_alive``). No TD target is
  computed by hand.
- **Target network**: the target parameters are ``DQNLoss``'s own; ``SoftUpdate`` (Polyak, every
  gradient step) or ``HardUpdate`` (copy every ``target_every`` gradient steps) moves them.
- **Replay**: ``TensorDictReplayBuffer`` over ``LazyTensorStorage`` with uniform sampling on a
  dedicated ``torch.Generator`` (prioritized buffers do not load against torch 2.13 here). One
  entry is one joint step ``(N, ...)`` with its per-UAV ``mask``.
- **Exploration**: ``SeededEGreedy``, a TorchRL ``EGreedyModule`` that draws from its own
  generator (see ``exploration.py`` for why the stock ``forward`` is not used).

Plain torch: the Adam step and gradient clipping (as in TorchRL's DQN example), and action
selection, which reads the same parameters through ``QNet.q_values`` instead of the TensorDict
path, to keep one call well under 0.3 ms.
"""

from __future__ import annotations

import contextlib
import warnings
from typing import Any

import torch
from tensordict import TensorDict
from torch import Tensor
from torchrl.data import Categorical, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate, ValueEstimators

from . import action_gap
from .config import DQNConfig
from .exploration import SeededEGreedy
from .nstep import NStepAccumulator, Transitions
from .qnet import ActionMask, QNet, make_qnet

STATE_FORMAT = "fleet.dqn/1"
# Config fields that fix the parameter shapes: a checkpoint only loads where they match.
_STRUCTURAL_FIELDS = ("learner", "agent_id", "hidden")


class DQNLearner:
    """A shared or independent DQN learner for N UAVs with A discrete actions.

    Args:
        obs_dim: D, length of one UAV's observation.
        n_actions: A.
        n_agents: N.
        cfg: the settings (``cfg.learner`` picks shared vs independent networks).
        device: where networks, replay storage and updates live (``"cpu"``, ``"cuda"``).
        seed: seeds network initialisation, exploration draws and replay sampling, each from its
            own generator (torch's global RNG is left as it was).
        action_mask: the observation columns that mark actions blocked; needed by
            ``cfg.mask_blocked`` (ignored without it).

    A training loop calls, per env step of E parallel copies: ``act`` -> env step ->
    ``NStepAccumulator.step`` -> ``add`` -> ``record_env_steps(E)`` -> that many ``update()``.
    """

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        n_agents: int,
        cfg: DQNConfig,
        device: torch.device | str = "cpu",
        seed: int = 0,
        action_mask: ActionMask | None = None,
    ) -> None:
        self.obs_dim, self.n_actions, self.n_agents = obs_dim, n_actions, n_agents
        self.action_mask = action_mask
        self.cfg = cfg
        self.seed = seed
        self.env_steps = 0
        self.grad_steps = 0
        self._build(torch.device(device))

    # ----------------------------------------------------------------- setup
    def _build(self, device: torch.device) -> None:
        """(Re)create every module on ``device``, freshly initialised from ``seed``."""
        self.device = device
        self.qnet = self._make_qnet()
        self.loss_module = self._make_loss()
        self.target_updater = self._make_target_updater()
        self._params = list(self.loss_module.parameters())  # the online net's, once each
        self.optimizer = torch.optim.Adam(self._params, lr=self.cfg.lr, foreach=True)
        self._sample_gen = torch.Generator(device=device).manual_seed(self.seed + 1)
        self.buffer = self._make_buffer()
        self.exploration = self._make_exploration()

    def _make_buffer(self) -> TensorDictReplayBuffer:
        return TensorDictReplayBuffer(
            storage=LazyTensorStorage(self.cfg.buffer_size, device=self.device),
            batch_size=self.cfg.batch_size,
            generator=self._sample_gen,  # on the storage's device, as torch.randint needs
        )

    def _make_exploration(self) -> SeededEGreedy:
        generator = torch.Generator().manual_seed(self.seed + 2)  # CPU: same draws on any device
        exploration = SeededEGreedy(
            self.n_actions,
            self.cfg.eps_start,
            self.cfg.eps_end,
            self.cfg.eps_anneal_steps,
            generator,
        )
        exploration.set_frames(self.env_steps)
        return exploration

    def _make_qnet(self) -> QNet:
        cuda = []
        if self.device.type == "cuda":
            index = self.device.index
            cuda = [torch.cuda.current_device() if index is None else index]
        with torch.random.fork_rng(devices=cuda):
            torch.manual_seed(self.seed)
            return make_qnet(
                self.obs_dim,
                self.n_actions,
                self.n_agents,
                self.cfg,
                self.device,
                action_mask=self.action_mask,
            )

    def _make_loss(self) -> DQNLoss:
        actor = QValueActor(
            self.qnet,
            in_keys=["observation"],
            spec=Categorical(self.n_actions, device=self.device),
            action_space="categorical",
        )
        loss = DQNLoss(
            actor,
            loss_function="smooth_l1" if self.cfg.loss == "huber" else "l2",
            delay_value=True,
            double_dqn=self.cfg.double_dqn,
        )
        loss.make_value_estimator(ValueEstimators.TD0, gamma=self.cfg.gamma)
        loss.loss_mask_key = "mask"
        return loss

    def _make_target_updater(self) -> SoftUpdate | HardUpdate:
        if self.cfg.target_update == "soft":
            with warnings.catch_warnings():  # tau > 0.5 is legal here, TorchRL warns about it
                warnings.simplefilter("ignore")
                return SoftUpdate(self.loss_module, tau=self.cfg.tau)
        return HardUpdate(self.loss_module, value_network_update_interval=self.cfg.target_every)

    def make_accumulator(self, n_envs: int) -> NStepAccumulator:
        """An n-step accumulator for ``n_envs`` env copies, with this learner's n and γ."""
        return NStepAccumulator(
            n_envs, self.n_agents, self.obs_dim, self.cfg.n_step, self.cfg.gamma
        )

    # ---------------------------------------------------------------- acting
    @property
    def epsilon(self) -> float:
        """Current exploration rate."""
        return float(self.exploration.eps)

    def act(self, obs: Tensor, explore: bool = True) -> Tensor:
        """Actions for every UAV of every env copy.

        Args:
            obs: ``(B, N, D)`` float32 observations (any device).
            explore: ε-greedy when True (draws from the exploration generator), greedy when False.

        Returns:
            ``(B, N)`` int64 actions in ``[0, A)``, on ``obs``'s device. Entries of finished UAVs
            are valid actions and meant to be ignored.
        """
        obs = torch.as_tensor(obs, dtype=torch.float32)
        if obs.ndim != 3 or obs.shape[1:] != (self.n_agents, self.obs_dim):
            raise ValueError(
                f"DQNLearner.act: obs must have shape (B, {self.n_agents}, {self.obs_dim}), "
                f"got {tuple(obs.shape)}"
            )
        on_device = obs.to(self.device)
        blocked = self.qnet.blocked(on_device)
        greedy = self.qnet.q_values(on_device, blocked).argmax(dim=-1).to(obs.device)
        return self.exploration.explore(greedy, blocked) if explore else greedy

    # ---------------------------------------------------------------- replay
    def __len__(self) -> int:
        """Joint transitions in the replay buffer."""
        return len(self.buffer)

    def add(self, batch: Transitions) -> None:
        """Store K joint transitions (rewards multiplied by ``cfg.reward_scale``; observations
        of masked UAVs replaced by zeros, so they may hold anything, NaN included)."""
        if len(batch) == 0:
            return
        if batch.obs.shape[1:] != (self.n_agents, self.obs_dim):
            raise ValueError(
                f"DQNLearner.add: obs must have shape (K, {self.n_agents}, {self.obs_dim}), "
                f"got {tuple(batch.obs.shape)}"
            )
        b = batch.to(self.device)
        # Masked rows still go through the net; NaN there would reach the weight gradients.
        alive = b.mask.unsqueeze(-1)
        td = TensorDict(
            {
                "observation": torch.where(alive, b.obs, 0.0),
                "action": b.action,
                "mask": b.mask,
                "steps_to_next_obs": b.steps,
                "next": {
                    "observation": torch.where(alive, b.next_obs, 0.0),
                    "reward": (b.reward * self.cfg.reward_scale).unsqueeze(-1),
                    "done": (b.terminated | b.truncated).unsqueeze(-1),
                    "terminated": b.terminated.unsqueeze(-1),
                },
            },
            batch_size=[len(batch), self.n_agents],
            device=self.device,
        )
        self.buffer.extend(td)

    def record_env_steps(self, n: int = 1) -> int:
        """Count ``n`` more env steps (one per env copy stepped); return the gradient steps due.

        ``cfg.updates_per_step`` updates are due each time the count crosses a multiple of
        ``cfg.train_every``, once the buffer holds ``cfg.learning_starts`` joint transitions.
        """
        if n < 0:
            raise ValueError(f"DQNLearner.record_env_steps: n must be >= 0, got {n}")
        before = self.env_steps
        self.env_steps += n
        self.exploration.step(n)
        if len(self.buffer) < max(1, self.cfg.learning_starts):
            return 0
        rounds = self.env_steps // self.cfg.train_every - before // self.cfg.train_every
        return rounds * self.cfg.updates_per_step

    # -------------------------------------------------------------- learning
    def update(self) -> dict[str, float]:
        """One gradient step on a uniform replay sample, then the target update.

        Returns:
            ``loss`` (masked mean TD loss), ``q_mean`` (mean Q of the taken actions),
            ``td_error`` (mean |TD error|), all over alive UAVs, and ``grad_norm`` (global L2
            norm before clipping).
        """
        if len(self.buffer) == 0:
            raise RuntimeError("DQNLearner.update: the replay buffer is empty; add transitions")
        batch = self.buffer.sample()
        if self.cfg.action_gap != "none":
            self._widen_action_gap(batch)
        q_online: list[Tensor] = []

        def keep_first_output(_module: torch.nn.Module, _args: Any, out: Tensor) -> None:
            # DQNLoss evaluates the online net on the batch's observations first.
            if not q_online:
                q_online.append(out.detach())

        hook = self.qnet.register_forward_hook(keep_first_output)
        try:
            loss = self.loss_module(batch)["loss"]
        finally:
            hook.remove()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = self._clip_gradients()
        self.optimizer.step()
        self.target_updater.step()
        self.grad_steps += 1
        return self._metrics(batch, loss, q_online[0], grad_norm)

    @torch.no_grad()
    def _widen_action_gap(self, batch: TensorDict) -> None:
        """Add the action-gap operator's correction (``cfg.action_gap``, from the target
        network: :mod:`fleet.algorithms.action_gap`) to the batch's rewards, so that TorchRL's
        TD target becomes the operator's."""
        obs = batch["observation"]
        q_next = None
        with self.target_weights():
            if self._persistent:  # one forward pass over s and s' (the batch twice as long)
                q_here, q_next = self.qnet(torch.cat([obs, batch["next", "observation"]])).chunk(2)
            else:
                q_here = self.qnet(obs)
        term = action_gap.agent_correction(
            q_here,
            q_here if q_next is None else q_next,
            batch["action"],
            batch["next", "terminated"].squeeze(-1),
            self.cfg.action_gap_alpha,
            self.cfg.action_gap,
        )
        reward = batch["next", "reward"]
        batch["next", "reward"] = reward + torch.where(batch["mask"], term, 0.0).unsqueeze(-1)

    @property
    def _persistent(self) -> bool:
        return self.cfg.action_gap == "pal"

    def _clip_gradients(self) -> Tensor:
        if self.cfg.grad_clip is None:
            return torch.nn.utils.get_total_norm(
                [p.grad for p in self._params if p.grad is not None]
            )
        return torch.nn.utils.clip_grad_norm_(self._params, self.cfg.grad_clip)

    @staticmethod
    def _metrics(batch: TensorDict, loss: Tensor, q: Tensor, grad_norm: Tensor) -> dict[str, float]:
        mask = batch["mask"]
        n_alive = mask.sum().clamp_min(1)
        q_taken = q.gather(-1, batch["action"].unsqueeze(-1)).squeeze(-1)
        td_abs = batch["td_error"].squeeze(-1).sqrt()
        values = torch.stack(
            [
                loss.detach(),
                torch.where(mask, q_taken, 0.0).sum() / n_alive,
                torch.where(mask, td_abs, 0.0).sum() / n_alive,
                grad_norm.to(loss.device),
            ]
        ).tolist()  # one device sync for all four
        return dict(zip(("loss", "q_mean", "td_error", "grad_norm"), values, strict=True))

    @torch.no_grad()
    def target_q_values(self, obs: Tensor) -> Tensor:
        """Target-network Q-values, ``(B, N, D) -> (B, N, A)`` (for checks and diagnostics)."""
        with self.target_weights():
            return self.qnet(obs.to(self.device))

    def target_weights(self) -> contextlib.AbstractContextManager[Any]:
        """A context in which ``qnet`` computes with the target network's weights (with soft
        target updates a Polyak average of the online weights over about 1 / tau gradient
        steps); the online weights are back on leaving it."""
        params = self.loss_module.target_value_network_params
        return params.to_module(self.loss_module.value_network)

    # --------------------------------------------------------- checkpointing
    def state_dict(self, include_buffer: bool = False) -> dict[str, Any]:
        """Everything needed to continue exactly: weights, optimiser, counters, RNG states.

        Holds only tensors, dicts, lists, ints, floats, bools, strings and None, so it loads with
        ``torch.load(..., weights_only=True)``. ``include_buffer`` adds ``buffer_state()``.
        """
        state: dict[str, Any] = {
            "format": self._state_format,
            "dims": self._dims(),
            "config": self.cfg.to_dict(),
            "seed": self.seed,
            **self._network_state(),
            "optimizer": self.optimizer.state_dict(),
            "target_updater": self.target_updater.state_dict(),
            "counters": {"env_steps": self.env_steps, "grad_steps": self.grad_steps},
            "exploration": {"frames": self.exploration.frames, "epsilon": self.epsilon},
            "rng": {
                "exploration": self.exploration.generator.get_state(),
                "sampler": self._sample_gen.get_state(),
                "sampler_device": self.device.type,
            },
        }
        if include_buffer:
            state["buffer"] = self.buffer_state()
        return state

    _state_format = STATE_FORMAT

    def _network_state(self) -> dict[str, Any]:
        """The weights in ``state_dict()``: the Q-network and its target."""
        return {
            "qnet": self.qnet.state_dict(),
            "target_qnet": flat_tensors(self.loss_module.target_value_network_params),
        }

    def _load_network_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`_network_state` saved."""
        self.qnet.load_state_dict(state["qnet"])
        copy_into(self.loss_module.target_value_network_params, state["target_qnet"])

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore ``state_dict()`` output (and the buffer, if it holds one).

        Raises:
            ValueError: the checkpoint's dims or network-shaping config fields differ.
        """
        self._check_compatible(state)
        self._load_network_state(state)
        self.optimizer.load_state_dict(state["optimizer"])
        self.target_updater.load_state_dict(state["target_updater"])
        self.env_steps = state["counters"]["env_steps"]
        self.grad_steps = state["counters"]["grad_steps"]
        self.exploration.set_frames(state["exploration"]["frames"])
        self.exploration.generator.set_state(state["rng"]["exploration"].cpu())
        self._load_sampler_rng(state["rng"])
        if "buffer" in state:
            self.load_buffer_state(state["buffer"])

    def buffer_state(self) -> dict[str, Any]:
        """Replay contents as plain tensors (``"data"``: flat key -> ``(L, N, ...)``) plus the
        writer's cursor, so a loaded buffer samples the same indices."""
        n = len(self.buffer)
        data: dict[str, Tensor] = {}
        if n:
            stored = self.buffer.storage.get(torch.arange(n, device=self.device))
            data = flat_tensors(stored.exclude("index"))
        return {"len": n, "data": data, "writer": self.buffer.writer.state_dict()}

    def load_buffer_state(self, state: dict[str, Any]) -> None:
        """Replace the replay contents with ``buffer_state()`` output."""
        self.buffer.empty()
        n = state["len"]
        if n:
            td = TensorDict(state["data"], batch_size=[n, self.n_agents]).unflatten_keys(".")
            self.buffer.extend(td.to(self.device))
        self.buffer.writer.load_state_dict(state["writer"])

    def to(self, device: torch.device | str) -> DQNLearner:
        """Move everything (buffer included) to ``device``; returns ``self``.

        The replay sampler's generator cannot change device type, so moving between CPU and CUDA
        restarts the sampling stream (deterministically, from ``seed`` and ``grad_steps``).
        """
        device = torch.device(device)
        if device != self.device:
            state = self.state_dict(include_buffer=True)
            self._build(device)
            self.load_state_dict(state)
        return self

    def _dims(self) -> dict[str, int]:
        return {"obs_dim": self.obs_dim, "n_actions": self.n_actions, "n_agents": self.n_agents}

    def _check_compatible(self, state: dict[str, Any]) -> None:
        if state.get("format") != STATE_FORMAT:
            raise ValueError(f"not a {STATE_FORMAT} checkpoint (format={state.get('format')!r})")
        wrong = [
            f"{key}={state['dims'][key]} (this learner: {value})"
            for key, value in self._dims().items()
            if state["dims"][key] != value
        ]
        mine = self.cfg.to_dict()
        wrong += [
            f"{key}={state['config'][key]!r} (this learner: {mine[key]!r})"
            for key in _STRUCTURAL_FIELDS
            if state["config"][key] != mine[key]
        ]
        if wrong:
            raise ValueError("checkpoint does not fit this learner: " + ", ".join(wrong))

    def _load_sampler_rng(self, rng: dict[str, Any]) -> None:
        if rng["sampler_device"] == self.device.type:
            self._sample_gen.set_state(rng["sampler"].cpu())
            return
        warnings.warn(
            f"replay sampler RNG saved on {rng['sampler_device']}, restored on "
            f"{self.device.type}: sampling restarts from a derived seed",
            stacklevel=3,
        )
        self._sample_gen.manual_seed(self.seed + 1 + 1_000_003 * self.grad_steps)


def flat_tensors(td: TensorDict) -> dict[str, Tensor]:
    """``{"a.b.c": tensor}`` view of a (nested) TensorDict's leaves."""
    return {
        ".".join(key) if isinstance(key, tuple) else key: value.data
        for key, value in td.items(include_nested=True, leaves_only=True)
    }


def copy_into(params: TensorDict, flat: dict[str, Tensor]) -> None:
    """Copy ``flat_tensors`` output back into the (nested) parameters ``params``."""
    for key, value in flat.items():
        params.get(tuple(key.split("."))).data.copy_(value)
