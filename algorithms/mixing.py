"""Value-decomposition learners for N UAVs: VDN and QMIX, from TorchRL's mixers and loss.

One team value ``Q_tot(s, a_1..a_N) = mix(Q_1(o_1, a_1), …, Q_N(o_N, a_N); s)`` is learned from
the team reward (the sum of the UAVs' rewards); each UAV still acts greedily on its own
``Q_i``, so acting is decentralised and the same as for ``DQNLearner``.

Which parts are TorchRL, and why:

- **Agent network**: the ``MultiAgentMLP`` ``QNet`` of ``qnet.py`` (shared by default, with the
  one-hot UAV id of ``cfg.agent_id``; ``shared=False`` gives one network per UAV), action mask
  included, in a ``TensorDictModule`` reading ``("agents", "observation")``.
- **Mixers**: ``torchrl.modules.VDNMixer`` (sum) and ``torchrl.modules.QMixer`` (monotonic
  hyper-network on the global state ``state``, hidden width ``mixing_embed_dim``), each behind
  ``MaskedMixer``, which feeds it 0 for the UAVs whose flight has ended.
- **Loss and TD target**: ``torchrl.objectives.multiagent.QMixerLoss`` with its TD(0) value
  estimator: ``Q_tot`` of the taken actions against ``R + γ^k (1 - terminated) Q_tot'`` of the
  target networks (agent net and mixer both delayed), ``γ^k`` through the estimator's
  ``steps_to_next_obs`` entry. ``QMixerLoss`` has no double-DQN switch; double DQN is one
  entry of the batch: the online net's greedy next actions go in
  ``("next", "agents", "bootstrap_action")`` and the agent network's output module
  (``ChosenActionValue``) takes the target values there instead of their max. The TD target
  itself stays TorchRL's.
- **Target updates, replay, exploration**: as ``DQNLearner`` (``SoftUpdate`` / ``HardUpdate``,
  ``TensorDictReplayBuffer`` on ``LazyTensorStorage``, ``SeededEGreedy``), inherited from it.

**Team transitions.** One replay entry is one joint n-step window (batch ``[K]``, agent entries
``(K, N, ...)``), built by ``to_tensordict`` from per-UAV ``Transitions`` plus the global state
at both ends of the window (``TeamTransitions``; ``TeamNStepAccumulator`` makes them; QMIX's
only: VDN's windows carry no state):

- team reward ``R = Σ_i R_i`` (each ``R_i`` is already the UAV's discounted n-step sum, 0 after
  its flight ended, so ``R = Σ_j γ^j Σ_i r_{i, t+j}``), times ``cfg.reward_scale``. The sum,
  not the mean, so that Q_tot is the sum of the UAVs' returns (VDN: Q_tot = Σ_i Q_i, each Q_i
  on the scale of one UAV's return). A scenario's ``rewards.team: true`` changes nothing
  here: it pays each flying UAV the mean of the flying UAVs' rewards, whose sum over them is
  the same team sum (to float rounding);
- ``k = max_i steps_i``, the window's length;
- team ``terminated``: every UAV alive at the window's start ended its flight by termination
  inside it (crash, battery, reached; every point inspected ends every flight as *reached*):
  no bootstrapping. A window ending on truncation (the step limit) bootstraps from
  ``next_state`` and the UAVs still flying;
- ``mask``: the UAV was alive at the window's start; ``("next", "agents", "mask")``: it still
  flies after it (``mask & ~terminated``; a truncated UAV is bootstrapped).

**Masking.** A UAV whose flight has ended contributes nothing to the mix: its chosen value is
replaced by 0 before the mixer (online and target alike) and its observations are stored as
zeros. For VDN that removes it from the sum exactly. For QMIX ``Q_tot = w_2ᵀ elu(W_1ᵀ q + b_1(s))
+ V(s)`` with ``W_1, w_2 >= 0`` from the hyper-networks: a 0 input removes the agent's column of
``W_1`` from the mix, so ``Q_tot`` does not depend on that UAV's Q-values or observation at all;
the state-dependent bias ``b_1(s)`` and ``V(s)`` stay (they do not belong to any agent, and the
state says who is still flying). Windows in which no UAV was alive are dropped.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import Tensor, nn
from torchrl.modules import QMixer, VDNMixer
from torchrl.objectives import ValueEstimators
from torchrl.objectives.multiagent import QMixerLoss

from . import action_gap
from .config import DQNConfig
from .dqn import DQNLearner, copy_into, flat_tensors
from .nstep import ArrayLike, NStepAccumulator, Transitions
from .qnet import ActionMask, QNet, make_qnet

MixerKind = Literal["vdn", "qmix"]
MIXER_KINDS: tuple[str, ...] = ("vdn", "qmix")


def mixer_needs_state(mixer: str) -> bool:
    """Whether the ``mixer`` reads the env's global state (QMIX does, VDN does not): a
    collector computes ``state()`` for it only then (``MixerLearner.needs_state``)."""
    return mixer == "qmix"


STATE_FORMAT = "fleet.mixer/1"
# Config fields that fix the agent network's parameter shapes.
_STRUCTURAL_FIELDS = ("agent_id", "hidden", "dueling")

# TensorDict keys (QMixerLoss's defaults, plus the mask and the double-DQN action).
OBS = ("agents", "observation")
ACTION = ("agents", "action")
MASK = ("agents", "mask")
ACTION_VALUE = ("agents", "action_value")
CHOSEN = ("agents", "chosen_action_value")
BOOTSTRAP_ACTION = ("agents", "bootstrap_action")


# ----------------------------------------------------------------------------- modules
class MaskedMixer(nn.Module):
    """A TorchRL ``Mixer`` that sees only the live agents: each masked agent's chosen value is
    replaced by exactly 0 before mixing (VDN: left out of the sum; QMIX: its column of the
    first mixing layer multiplies 0).

    Args:
        mixer: a ``torchrl.modules.VDNMixer`` or ``QMixer``.
    """

    def __init__(self, mixer: VDNMixer | QMixer) -> None:
        super().__init__()
        self.mixer = mixer

    def forward(
        self, chosen_action_value: Tensor, mask: Tensor, state: Tensor | None = None
    ) -> Tensor:
        """``(..., N, 1)`` chosen values, ``(..., N)`` bool mask, ``(..., S)`` state (QMIX)
        -> ``(..., 1)`` team value."""
        live = torch.where(mask.unsqueeze(-1), chosen_action_value, 0.0)
        return self.mixer(live) if state is None else self.mixer(live, state)


class ChosenActionValue(TensorDictModuleBase):
    """Each agent's value to mix at a next state: ``action_value`` at the batch's
    ``bootstrap_action`` when it holds one (double DQN: the online net's greedy action), its
    max over actions otherwise (blocked actions sit at ``MASKED_Q``, so never win)."""

    def __init__(self) -> None:
        super().__init__()
        self.in_keys = [ACTION_VALUE]
        self.out_keys = [CHOSEN]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        q = tensordict.get(ACTION_VALUE)
        action = tensordict.get(BOOTSTRAP_ACTION, None)
        if action is None:
            chosen = q.max(dim=-1, keepdim=True).values
        else:
            chosen = q.gather(-1, action.unsqueeze(-1))
        tensordict.set(CHOSEN, chosen)
        return tensordict


def make_mixer(
    kind: str, n_agents: int, state_dim: int, embed_dim: int, device: torch.device | str
) -> MaskedMixer:
    """``MaskedMixer`` around TorchRL's ``VDNMixer`` (``"vdn"``) or ``QMixer`` (``"qmix"``).
    Initialisation draws from torch's global RNG."""
    if kind == "vdn":
        return MaskedMixer(VDNMixer(n_agents=n_agents, device=device))
    return MaskedMixer(
        QMixer(
            state_shape=(state_dim,), mixing_embed_dim=embed_dim, n_agents=n_agents, device=device
        )
    )


# ------------------------------------------------------------------------- transitions
@dataclass(frozen=True)
class TeamTransitions:
    """K joint n-step windows: the per-UAV ``Transitions`` and the global state at both ends.

    Attributes:
        agents: the per-UAV fields (``obs (K, N, D)``, ``reward (K, N)``, ``mask (K, N)``, …).
        state: ``(K, S)`` float32, global state at the window's first step.
        next_state: ``(K, S)`` float32, global state after the window's last summed reward
            (for a window that ends its episode: the final state, before any reset).
    """

    agents: Transitions
    state: Tensor
    next_state: Tensor

    def __len__(self) -> int:
        return len(self.agents)

    def to(self, device: torch.device | str) -> TeamTransitions:
        """A copy with every tensor on ``device``."""
        return TeamTransitions(
            self.agents.to(device), self.state.to(device), self.next_state.to(device)
        )


class TeamNStepAccumulator:
    """``NStepAccumulator`` that also carries the global state of each window's two ends.

    The state rides along as extra observation columns of every UAV (through the public
    ``NStepAccumulator`` only): the window's first state is any UAV's, its next state that of
    the UAV that stayed longest in the window (the team's last step).

    Args:
        n_envs, n_agents, obs_dim, n_step, gamma, device: as ``NStepAccumulator``.
        state_dim: S, length of the global state; 0 carries none (VDN's: ``step`` does not
            read ``state`` / ``next_state``, which may be None, and the windows' states are
            ``(K, 0)``).
    """

    def __init__(
        self,
        n_envs: int,
        n_agents: int,
        obs_dim: int,
        state_dim: int,
        n_step: int,
        gamma: float,
        device: torch.device | str = "cpu",
    ) -> None:
        if not isinstance(state_dim, int) or isinstance(state_dim, bool) or state_dim < 0:
            raise ValueError(
                f"TeamNStepAccumulator: state_dim must be a non-negative integer, got {state_dim!r}"
            )
        self.obs_dim, self.state_dim = obs_dim, state_dim
        self.inner = NStepAccumulator(n_envs, n_agents, obs_dim + state_dim, n_step, gamma, device)
        self.n_envs, self.n_agents = n_envs, n_agents
        self.n_step, self.gamma, self.device = n_step, gamma, self.inner.device

    @property
    def pending(self) -> int:
        """Windows opened and not yet emitted."""
        return self.inner.pending

    def step(
        self,
        obs: ArrayLike,
        action: ArrayLike,
        reward: ArrayLike,
        next_obs: ArrayLike,
        terminated: ArrayLike,
        truncated: ArrayLike,
        mask: ArrayLike,
        state: ArrayLike | None = None,
        next_state: ArrayLike | None = None,
        cells: ArrayLike | None = None,
    ) -> TeamTransitions:
        """``NStepAccumulator.step`` plus ``state`` ``(E, S)`` (the env's ``state()`` when the
        actions were chosen) and ``next_state`` ``(E, S)`` (after the step; for a copy whose
        episode ended, its final state before any reset). With ``state_dim`` 0 the two are
        not read. ``cells`` ``(E,)``: as ``NStepAccumulator.step``'s."""
        out = self.inner.step(
            self._with_state(obs, state, "state"),
            action,
            reward,
            self._with_state(next_obs, next_state, "next_state"),
            terminated,
            truncated,
            mask,
            cells,
        )
        return self._split(out)

    def flush(self) -> TeamTransitions:
        """Emit every open window now (``NStepAccumulator.flush``)."""
        return self._split(self.inner.flush())

    def state_dict(self) -> dict[str, Any]:
        """The open windows exactly (``NStepAccumulator.state_dict``)."""
        return self.inner.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore ``state_dict()`` output (``NStepAccumulator.load_state_dict``)."""
        self.inner.load_state_dict(state)

    def _with_state(self, obs: ArrayLike, state: ArrayLike | None, name: str) -> Tensor:
        """``obs (E, N, D)`` with ``state (E, S)`` appended to every UAV's row."""
        obs = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        if self.state_dim == 0:
            return obs  # NStepAccumulator checks its shape
        if state is None:
            raise ValueError(
                f"TeamNStepAccumulator.step: {name} must have shape "
                f"{(self.n_envs, self.state_dim)}, got None"
            )
        state = torch.as_tensor(state, dtype=torch.float32, device=self.device)
        for what, value, shape in (
            (
                "obs" if name == "state" else "next_obs",
                obs,
                (self.n_envs, self.n_agents, self.obs_dim),
            ),
            (name, state, (self.n_envs, self.state_dim)),
        ):
            if value.shape != shape:
                raise ValueError(
                    f"TeamNStepAccumulator.step: {what} must have shape {shape}, "
                    f"got {tuple(value.shape)}"
                )
        return torch.cat([obs, state.unsqueeze(1).expand(-1, self.n_agents, -1)], dim=-1)

    def _split(self, out: Transitions) -> TeamTransitions:
        d = self.obs_dim
        if self.state_dim == 0:
            none = out.obs.new_zeros(len(out), 0)
            return TeamTransitions(out, none, none)
        last = out.steps.argmax(dim=-1)  # (K,): a UAV that stayed to the window's end
        rows = torch.arange(len(out), device=self.device)
        agents = dataclasses.replace(out, obs=out.obs[..., :d], next_obs=out.next_obs[..., :d])
        return TeamTransitions(agents, out.obs[:, 0, d:], out.next_obs[rows, last, d:])


# ----------------------------------------------------------------------------- learner
class MixerLearner(DQNLearner):
    """A VDN or QMIX learner for N UAVs with A discrete actions; ``DQNLearner``'s interface.

    Args:
        obs_dim: D, length of one UAV's observation.
        n_actions: A.
        n_agents: N.
        state_dim: S, length of the env's global state (``InspectionEnv.state_space``); VDN
            neither carries it (its accumulator has ``state_dim`` 0), stores nor reads it.
        cfg: the settings (``cfg.learner`` is not read: ``shared`` picks the agent network).
        mixer: ``"vdn"`` (sum of the live UAVs' values) or ``"qmix"`` (monotonic mix on the
            global state).
        mixing_embed_dim: QMIX's mixing width (hyper-network outputs); ignored by VDN. None:
            ``cfg.mixing_embed_dim``.
        shared: one agent network for all UAVs or one per UAV. None: ``cfg.mixer_shared``.
        device, seed, action_mask: as ``DQNLearner`` (the mixer is seeded from ``seed + 3``).

    The training loop is ``DQNLearner``'s, with ``make_accumulator``'s ``TeamNStepAccumulator``
    (QMIX's needs the env's ``state()`` before and after each step, VDN's does not:
    ``needs_state``): ``act`` -> env step -> accumulator ``step`` -> ``add`` ->
    ``record_env_steps(E)`` -> that many ``update()``.
    """

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        n_agents: int,
        state_dim: int,
        cfg: DQNConfig,
        *,
        mixer: MixerKind = "vdn",
        mixing_embed_dim: int | None = None,
        shared: bool | None = None,
        device: torch.device | str = "cpu",
        seed: int = 0,
        action_mask: ActionMask | None = None,
    ) -> None:
        mixing_embed_dim = cfg.mixing_embed_dim if mixing_embed_dim is None else mixing_embed_dim
        shared = cfg.mixer_shared if shared is None else shared
        if mixer not in MIXER_KINDS:
            raise ValueError(
                f"MixerLearner: mixer must be one of {list(MIXER_KINDS)}, got {mixer!r}"
            )
        _check_positive_int("MixerLearner", "state_dim", state_dim)
        _check_positive_int("MixerLearner", "mixing_embed_dim", mixing_embed_dim)
        if not isinstance(shared, bool):
            raise ValueError(f"MixerLearner: shared must be true or false, got {shared!r}")
        self.state_dim = state_dim
        self.mixer_kind, self.mixing_embed_dim, self.shared = mixer, mixing_embed_dim, shared
        super().__init__(
            obs_dim, n_actions, n_agents, cfg, device=device, seed=seed, action_mask=action_mask
        )

    @property
    def needs_state(self) -> bool:
        """The mixer reads the global state (QMIX), so the replay stores it."""
        return mixer_needs_state(self.mixer_kind)

    # ----------------------------------------------------------------- setup
    def _make_qnet(self) -> QNet:
        agent_cfg = dataclasses.replace(
            self.cfg, learner="shared" if self.shared else "independent"
        )
        with _seeded(self.device, self.seed):
            return make_qnet(
                self.obs_dim,
                self.n_actions,
                self.n_agents,
                agent_cfg,
                self.device,
                action_mask=self.action_mask,
            )

    def _make_loss(self) -> QMixerLoss:
        with _seeded(self.device, self.seed + 3):
            self.mixer = make_mixer(
                self.mixer_kind, self.n_agents, self.state_dim, self.mixing_embed_dim, self.device
            )
        local = TensorDictSequential(
            TensorDictModule(self.qnet, in_keys=[OBS], out_keys=[ACTION_VALUE]),
            ChosenActionValue(),
        )
        in_keys = [CHOSEN, MASK, *(["state"] if self.needs_state else [])]
        mixer = TensorDictModule(self.mixer, in_keys=in_keys, out_keys=["chosen_action_value"])
        loss = QMixerLoss(
            local,
            mixer,
            loss_function="smooth_l1" if self.cfg.loss == "huber" else "l2",
            delay_value=True,
            action_space="categorical",
        )
        loss.make_value_estimator(ValueEstimators.TD0, gamma=self.cfg.gamma)
        return loss

    def make_accumulator(self, n_envs: int) -> TeamNStepAccumulator:
        """A team n-step accumulator for ``n_envs`` env copies, with this learner's n and γ;
        it carries the global state only where the mixer reads it (``needs_state``)."""
        return TeamNStepAccumulator(
            n_envs,
            self.n_agents,
            self.obs_dim,
            self.state_dim if self.needs_state else 0,
            self.cfg.n_step,
            self.cfg.gamma,
        )

    # ---------------------------------------------------------------- replay
    def add(self, batch: TeamTransitions) -> None:
        """Store K joint windows as team transitions (see the module docstring); observations
        of masked UAVs are stored as zeros, so they may hold anything, NaN included."""
        if len(batch) == 0:
            return
        td = self.to_tensordict(batch)
        if td.batch_size[0]:
            self.buffer.extend(td)

    def to_tensordict(self, batch: TeamTransitions) -> TensorDict:
        """The replay entries ``add`` stores for ``batch`` (windows with a live UAV only)."""
        t, state, next_state = _split_team(batch)
        if t.obs.shape[1:] != (self.n_agents, self.obs_dim):
            raise ValueError(
                f"MixerLearner.add: obs must have shape (K, {self.n_agents}, {self.obs_dim}), "
                f"got {tuple(t.obs.shape)}"
            )
        keep = t.mask.any(dim=-1).to(self.device)
        t = _rows(t.to(self.device), keep)
        alive, flying = t.mask, t.mask & ~t.terminated
        terminated = (t.terminated | ~t.mask).all(dim=-1, keepdim=True)
        k = len(t)
        td = TensorDict(
            {
                "agents": {
                    "observation": _zero_where_not(alive, t.obs),
                    "action": t.action,
                    "mask": alive,
                },
                "steps_to_next_obs": t.steps.max(dim=-1, keepdim=True).values,
                "next": {
                    "agents": {"observation": _zero_where_not(flying, t.next_obs), "mask": flying},
                    "reward": (t.reward * alive).sum(dim=-1, keepdim=True) * self.cfg.reward_scale,
                    "done": terminated | (t.truncated & alive).any(dim=-1, keepdim=True),
                    "terminated": terminated,
                },
            },
            batch_size=[k],
            device=self.device,
        )
        if self.needs_state:
            td["state"] = self._state_tensor(state, keep, k, "state")
            td["next", "state"] = self._state_tensor(next_state, keep, k, "next_state")
        return td

    def _state_tensor(self, state: Tensor | None, keep: Tensor, k: int, name: str) -> Tensor:
        if state is None or state.shape[1:] != (self.state_dim,):
            shape = None if state is None else tuple(state.shape)
            raise ValueError(
                f"MixerLearner.add: {name} must have shape (K, {self.state_dim}), got {shape}"
            )
        return state.to(device=self.device, dtype=torch.float32)[keep].reshape(k, -1)

    # -------------------------------------------------------------- learning
    def loss(self, batch: TensorDictBase) -> Tensor:
        """The TD loss of replay entries (``to_tensordict`` output), with the graph; writes
        ``td_error`` (squared team TD error, ``(K, 1)``) into ``batch``."""
        if self.cfg.double_dqn:
            greedy = self.qnet.q_values(batch.get(("next", *OBS))).argmax(dim=-1)
            batch.set(("next", *BOOTSTRAP_ACTION), greedy)
        if self.cfg.action_gap != "none":
            self._widen_action_gap(batch)
        return self.loss_module(batch)["loss"]

    @torch.no_grad()
    def _widen_action_gap(self, batch: TensorDictBase) -> None:
        """Add the action-gap operator's correction of the team value (``cfg.action_gap``:
        ``Q_tot(s, a*) - Q_tot(s, a)`` of the target networks, each UAV's ``a*`` its own greedy
        move; :mod:`fleet.algorithms.action_gap`) to the batch's team rewards."""
        state = batch.get("state") if self.needs_state else None
        here = self._team_gap(batch.get(OBS), batch.get(ACTION), batch.get(MASK), state)
        there = None
        if self._persistent:
            nxt = batch.get("next")
            state = nxt.get("state") if self.needs_state else None
            there = self._team_gap(nxt.get(OBS), batch.get(ACTION), nxt.get(MASK), state)
            there = torch.where(nxt.get("terminated").squeeze(-1), torch.inf, there)
        kind, alpha = self.cfg.action_gap, self.cfg.action_gap_alpha
        term = action_gap.correction(here, there, alpha, kind)
        batch.set(("next", "reward"), batch.get(("next", "reward")) + term.unsqueeze(-1))

    def _team_gap(self, obs: Tensor, action: Tensor, mask: Tensor, state: Tensor | None) -> Tensor:
        """``(K,)`` gap of the target team value at the joint ``action``: its value at every
        UAV's own greedy move (masked Q-values) less its value at ``action``."""
        q = self.target_q_values(obs)
        both = torch.stack([q.max(dim=-1).values, action_gap.chosen(q, action)])  # (2, K, N)
        mixed = self._target_mix(both.unsqueeze(-1), mask.expand(2, *mask.shape), state)
        return mixed[0] - mixed[1]

    def _target_mix(self, chosen: Tensor, mask: Tensor, state: Tensor | None) -> Tensor:
        """The target mixer on chosen values ``(..., N, 1)`` -> ``(...)``."""
        if state is not None:  # QMixer views its state: make the expanded copy contiguous
            state = state.expand(*chosen.shape[:-2], state.shape[-1]).contiguous()
        params = self.loss_module.target_mixer_network_params
        with params.to_module(self.loss_module.mixer_network):
            return self.mixer(chosen, mask, state).squeeze(-1)

    def update(self) -> dict[str, float]:
        """One gradient step on a uniform replay sample, then the target update.

        Returns:
            ``loss`` (mean TD loss of ``Q_tot``), ``q_mean`` (mean Q of the taken actions over
            alive UAVs), ``q_tot`` (mean ``Q_tot``), ``td_error`` (mean |team TD error|) and
            ``grad_norm`` (global L2 norm before clipping).
        """
        if len(self.buffer) == 0:
            raise RuntimeError("MixerLearner.update: the replay buffer is empty; add transitions")
        batch = self.buffer.sample()
        with _first_output(self.qnet) as q, _first_output(self.mixer) as q_tot:
            loss = self.loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = self._clip_gradients()
        self.optimizer.step()
        self.target_updater.step()
        self.grad_steps += 1
        return self._team_metrics(batch, loss, q[0], q_tot[0], grad_norm)

    @staticmethod
    def _team_metrics(
        batch: TensorDict, loss: Tensor, q: Tensor, q_tot: Tensor, grad_norm: Tensor
    ) -> dict[str, float]:
        mask = batch[MASK]
        q_taken = q.gather(-1, batch[ACTION].unsqueeze(-1)).squeeze(-1)
        values = torch.stack(
            [
                loss.detach(),
                torch.where(mask, q_taken, 0.0).sum() / mask.sum().clamp_min(1),
                q_tot.mean(),
                batch["td_error"].sqrt().mean(),
                grad_norm.to(loss.device),
            ]
        ).tolist()  # one device sync for all five
        keys = ("loss", "q_mean", "q_tot", "td_error", "grad_norm")
        return dict(zip(keys, values, strict=True))

    def target_weights(self) -> contextlib.AbstractContextManager[Any]:
        """A context in which the agent network ``qnet`` computes with its target weights."""
        params = self.loss_module.target_local_value_network_params
        return params.to_module(self.loss_module.local_value_network)

    @torch.no_grad()
    def team_q(
        self,
        obs: Tensor,
        action: Tensor,
        mask: Tensor,
        state: Tensor | None = None,
        *,
        target: bool = False,
    ) -> Tensor:
        """``Q_tot`` of joint actions: ``obs (B, N, D)``, ``action (B, N)``, ``mask (B, N)``,
        ``state (B, S)`` (QMIX) -> ``(B,)``; online networks, or the target ones."""
        obs, action, mask = (x.to(self.device) for x in (obs, action, mask))
        q = self.target_q_values(obs) if target else self.qnet(obs)
        chosen = q.gather(-1, action.unsqueeze(-1))
        state = state.to(self.device) if self.needs_state and state is not None else None
        if not target:
            return self.mixer(chosen, mask, state).squeeze(-1)
        return self._target_mix(chosen, mask, state)

    # --------------------------------------------------------- checkpointing
    _state_format = STATE_FORMAT

    def _network_state(self) -> dict[str, Any]:
        """The weights in ``state_dict()`` (which loads with ``torch.load(...,
        weights_only=True)``): agent net, mixer, their targets, and the mixer's shape."""
        return {
            "mixer_spec": self._mixer_spec(),
            "qnet": self.qnet.state_dict(),
            "mixer": self.mixer.state_dict(),
            "target_qnet": flat_tensors(self.loss_module.target_local_value_network_params),
            "target_mixer": flat_tensors(self.loss_module.target_mixer_network_params),
        }

    def _load_network_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`_network_state` saved (the rest: ``DQNLearner.load_state_dict``;
        :meth:`_check_compatible` also refuses another mixer)."""
        self.qnet.load_state_dict(state["qnet"])
        self.mixer.load_state_dict(state["mixer"])
        copy_into(self.loss_module.target_local_value_network_params, state["target_qnet"])
        copy_into(self.loss_module.target_mixer_network_params, state["target_mixer"])

    def load_buffer_state(self, state: dict[str, Any]) -> None:
        """Replace the replay contents with ``buffer_state()`` output."""
        self.buffer.empty()
        n = state["len"]
        if n:
            td = TensorDict(state["data"], batch_size=[n]).unflatten_keys(".")
            self.buffer.extend(td.to(self.device))
        self.buffer.writer.load_state_dict(state["writer"])

    def _mixer_spec(self) -> dict[str, Any]:
        return {
            "mixer": self.mixer_kind,
            "mixing_embed_dim": self.mixing_embed_dim,
            "shared": self.shared,
            "state_dim": self.state_dim,
        }

    def _check_compatible(self, state: dict[str, Any]) -> None:
        if state.get("format") != STATE_FORMAT:
            raise ValueError(f"not a {STATE_FORMAT} checkpoint (format={state.get('format')!r})")
        saved = {**state["dims"], **state["mixer_spec"]}
        mine = {**self._dims(), **self._mixer_spec()}
        if mine["mixer"] == "vdn":  # VDN has no mixing width and stores no state
            for key in ("mixing_embed_dim", "state_dim"):
                saved.pop(key, None)
                mine.pop(key)
        wrong = [
            f"{key}={saved.get(key)!r} (this learner: {value!r})"
            for key, value in mine.items()
            if saved.get(key) != value
        ]
        config = self.cfg.to_dict()
        wrong += [
            f"{key}={state['config'][key]!r} (this learner: {config[key]!r})"
            for key in _STRUCTURAL_FIELDS
            if state["config"][key] != config[key]
        ]
        if wrong:
            raise ValueError("checkpoint does not fit this learner: " + ", ".join(wrong))


# ----------------------------------------------------------------------------- helpers
def _check_positive_int(owner: str, name: str, value: object) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{owner}: {name} must be a positive integer, got {value!r}")


@contextlib.contextmanager
def _seeded(device: torch.device, seed: int) -> Iterator[None]:
    """Torch's global RNG (and the CUDA device's) seeded with ``seed`` inside, restored after."""
    cuda = []
    if device.type == "cuda":
        cuda = [torch.cuda.current_device() if device.index is None else device.index]
    with torch.random.fork_rng(devices=cuda):
        torch.manual_seed(seed)
        yield


@contextlib.contextmanager
def _first_output(module: nn.Module) -> Iterator[list[Tensor]]:
    """A list that receives ``module``'s first output (detached) while inside."""
    out: list[Tensor] = []

    def keep_first(_module: nn.Module, _args: Any, value: Tensor) -> None:
        if not out:
            out.append(value.detach())

    hook = module.register_forward_hook(keep_first)
    try:
        yield out
    finally:
        hook.remove()


def _split_team(batch: Any) -> tuple[Transitions, Tensor | None, Tensor | None]:
    """Per-UAV transitions and states from ``TeamTransitions`` (or a ``Transitions`` that
    carries ``state`` / ``next_state`` fields itself)."""
    if isinstance(batch, TeamTransitions):
        return batch.agents, batch.state, batch.next_state
    return batch, getattr(batch, "state", None), getattr(batch, "next_state", None)


def _rows(t: Transitions, keep: Tensor) -> Transitions:
    """The rows ``keep`` (K,) bool of every per-UAV field."""
    return Transitions(
        **{f.name: getattr(t, f.name)[keep] for f in dataclasses.fields(Transitions)}
    )


def _zero_where_not(alive: Tensor, obs: Tensor) -> Tensor:
    """``obs (K, N, D)`` with the rows of UAVs not ``alive (K, N)`` at 0 (NaN included)."""
    return torch.where(alive.unsqueeze(-1), obs, 0.0)
