"""The settings of the DQN learners, each defined once.

``DQNConfig`` is a frozen dataclass and its fields are the one definition of every learner
setting: its default, and in its ``metadata`` (:func:`about`) its help text and bounds. The
learners read the values. The checks a user meets are built from these fields by
``fleet.settings`` (the model of a scenario's ``training.dqn:``), so this module needs nothing but
the standard library and constructing a ``DQNConfig`` directly checks nothing but its keys
(unknown ones fail: ``TypeError: unexpected keyword argument``).

Bounds in a field's metadata:

- ``ge``, ``gt``, ``le``: a number, or the name of an earlier field whose value is the bound
  (``buffer_size >= batch_size``, ``eps_end <= eps_start``); where that field is itself bad, its
  own bound on the same side stands in;
- on ``hidden`` (a tuple of integers): ``max_len``, the most items, and ``ge`` / ``le`` on each.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

#: the learners, named once: ``fleet train --learner``, ``fleet compare --learners`` and the
#: settings' ``learner`` all take their choices from here
LearnerKind = Literal["shared", "independent", "vdn", "qmix"]
#: the value-decomposition learners (``fleet.algorithms.mixing.MixerLearner``)
MIXER_LEARNERS: tuple[str, ...] = ("vdn", "qmix")
TargetUpdateKind = Literal["soft", "hard"]
LossKind = Literal["huber", "l2"]
#: the action-gap operators of ``fleet.algorithms.action_gap`` (``none``: plain Bellman)
ActionGapKind = Literal["none", "al", "pal"]
#: the most hidden layers and the widest one (a 16384-wide square layer alone is 1 GiB)
MAX_LAYERS, MAX_WIDTH = 16, 16_384
#: QMIX's widest mixing layer: its first hyper-network has ``state x (N * width)`` weights
MAX_MIXING_EMBED = 1_024


def about(help: str, **bounds: Any) -> dict[str, Any]:
    """The metadata of a ``DQNConfig`` field: its ``help`` (a first paragraph that sums it up,
    then details) and its ``bounds`` (see the module docstring)."""
    return {"help": help, **bounds}


@dataclass(frozen=True)
class DQNConfig:
    """Settings of one DQN learner; units are given per field."""

    learner: LearnerKind = field(
        default="shared",
        metadata=about(
            "``shared``: one Q-network for all UAVs; ``independent``: one per UAV; ``vdn`` / "
            "``qmix``: value decomposition of the team reward, through the sum of the UAVs' values "
            "(VDN) or a monotonic mix of them conditioned on the env's global state (QMIX). Acting "
            "is each UAV's own greedy choice for all four.\n\n"
            "VDN and QMIX are TorchRL's ``VDNMixer`` / ``QMixer`` and ``QMixerLoss``: the UAVs' "
            "Q-network (shared, unless ``mixer_shared`` is false) learns through a team value "
            "(VDN's the sum of the live UAVs' values, QMIX's a mix of width ``mixing_embed_dim``) "
            "from the "
            "team reward, the sum of the UAVs' rewards (the same whether ``rewards.team`` is on or "
            "off, as that pays each flying UAV the mean). Carried into the run name and plots. Set "
            "at the top of ``training:``, not in ``dqn:``."
        ),
    )

    agent_id: bool = field(
        default=True,
        metadata=about(
            "Append a one-hot UAV id to each observation of the shared network (ignored for "
            "``independent`` and when there is a single UAV)."
        ),
    )

    mixer_shared: bool = field(
        default=True,
        metadata=about(
            "``vdn`` / ``qmix``: one agent network for all UAVs (true) or one per UAV (false, as "
            "``independent``). Ignored by ``shared`` and ``independent``."
        ),
    )

    mixing_embed_dim: int = field(
        default=32,
        metadata=about(
            "``qmix``: width of the mixing network (its hyper-networks' outputs). Only QMIX "
            "reads it.",
            ge=1,
            le=MAX_MIXING_EMBED,
        ),
    )

    hidden: tuple[int, ...] = field(
        default=(256, 256),
        metadata=about(
            "Widths of the hidden layers of each Q-network (ReLU between layers); ``[]`` = linear.",
            max_len=MAX_LAYERS,
            ge=1,
            le=MAX_WIDTH,
        ),
    )

    gamma: float = field(default=0.99, metadata=about("Discount per env step.", gt=0.0, le=1.0))

    lr: float = field(default=5e-4, metadata=about("Adam learning rate.", gt=0.0))

    batch_size: int = field(
        default=256,
        metadata=about(
            "Joint transitions per gradient step; each holds one transition per UAV, so a shared "
            "net sees up to ``batch_size * n_agents`` agent-transitions, each independent net "
            "``batch_size``.",
            ge=1,
        ),
    )

    buffer_size: int = field(
        default=100_000,
        metadata=about(
            "Replay capacity in joint transitions (oldest are overwritten).", ge="batch_size"
        ),
    )

    learning_starts: int = field(
        default=1_000,
        metadata=about("Joint transitions stored before the first gradient step.", ge=0),
    )

    train_every: int = field(
        default=1, metadata=about("Env steps between two rounds of gradient steps.", ge=1)
    )

    updates_per_step: int = field(
        default=1, metadata=about("Gradient steps per round (see ``train_every``).", ge=1)
    )

    double_dqn: bool = field(
        default=True,
        metadata=about(
            "Choose the bootstrap action with the online net, evaluate it with the target net."
        ),
    )

    dueling: bool = field(
        default=False,
        metadata=about(
            "Dueling head (Wang et al., 2016): the network's last layer gives a state value V and "
            "action advantages A, and ``Q = V + A - mean(A)``."
        ),
    )

    target_update: TargetUpdateKind = field(
        default="soft",
        metadata=about(
            "``soft``: Polyak averaging after every gradient step; ``hard``: copy every "
            "``target_every`` gradient steps."
        ),
    )

    tau: float = field(
        default=0.005,
        metadata=about("Polyak weight of the online net in a soft update.", gt=0.0, le=1.0),
    )

    target_every: int = field(
        default=1_000, metadata=about("Gradient steps between two hard target copies.", ge=1)
    )

    n_step: int = field(
        default=1,
        metadata=about("Rewards summed before bootstrapping; 1 is plain one-step DQN.", ge=1),
    )

    grad_clip: float | None = field(
        default=10.0,
        metadata=about("Max global L2 norm of the gradient; ``null`` turns clipping off.", gt=0.0),
    )

    loss: LossKind = field(
        default="huber",
        metadata=about("TD loss: ``huber`` (smooth L1, beta 1) or ``l2`` (squared error)."),
    )

    action_gap: ActionGapKind = field(
        default="none",
        metadata=about(
            "Action-gap operator on the TD target: ``none`` (the Bellman target), ``al`` "
            "(advantage learning) or ``pal`` (persistent advantage learning), Bellemare et al., "
            "AAAI 2016. ``al`` subtracts ``action_gap_alpha`` times the taken action's gap "
            "``V(s) - Q(s, a)`` from the target, ``pal`` the smaller of that gap and the same "
            "action's gap at the next decision; both from the target network. They keep the best "
            "action and widen its lead over the others (by ``1 / (1 - alpha)`` on a one-step "
            "problem), so near-ties are decided above the TD noise.\n\n"
            "Works with n-step returns and macro-moves (the operator on the whole transition, "
            "``s'`` the decision it bootstraps from), the action masks (the gap to the best "
            "allowed move) and VDN / QMIX (the team value's gap). See "
            "``fleet.algorithms.action_gap``."
        ),
    )

    action_gap_alpha: float = field(
        default=0.9,
        metadata=about(
            "The weight α of ``action_gap`` (ignored with ``none``); 0 is the Bellman target, "
            "and the gap grows as ``1 / (1 - alpha)``, so 1 is not allowed.",
            ge=0.0,
            le=0.99,
        ),
    )

    mask_blocked: bool = field(
        default=False,
        metadata=about(
            "Never choose a move the observation marks blocked (the env's ``occupancy`` slice: the "
            "neighbouring cell is within ``radius + 0.5`` of an obstacle or outside the world): "
            "masked in the greedy choice, in the bootstrap action of the TD target and in ε's "
            "random actions. A safety layer, not learned; hovering is never masked."
        ),
    )

    mask_teammates: float = field(
        default=0.0,
        metadata=about(
            "Radius in cells (0 = off): never choose a move that ends within it of a teammate the "
            "observation lists (``sensing.neighbors``), at the teammate's position or where its "
            "last move takes it next. Masked where ``mask_blocked`` masks; hovering is never "
            'masked. The env\'s ``infos[agent]["action_mask"]`` rules out the same moves at '
            "the scenario's ``sensing.teammate_mask_cells``.",
            ge=0.0,
            le=10.0,
        ),
    )

    eps_start: float = field(
        default=1.0, metadata=about("Exploration rate at env step 0.", ge=0.0, le=1.0)
    )

    eps_end: float = field(
        default=0.01, metadata=about("Exploration rate after annealing.", ge=0.0, le="eps_start")
    )

    eps_anneal_steps: int = field(
        default=50_000,
        metadata=about(
            "Env steps over which epsilon falls linearly from ``eps_start`` to ``eps_end`` "
            "(0 = ``eps_end`` from the start).",
            ge=0,
        ),
    )

    reward_scale: float = field(
        default=1.0,
        metadata=about("Factor applied to rewards when they enter the replay buffer.", gt=0.0),
    )

    def __post_init__(self) -> None:
        # YAML and JSON give lists: accept them for `hidden` and keep the field hashable.
        if isinstance(self.hidden, list):
            object.__setattr__(self, "hidden", tuple(self.hidden))

    def to_dict(self) -> dict[str, Any]:
        """Plain-type snapshot (``hidden`` as a list), e.g. for a run's config file."""
        out = dataclasses.asdict(self)
        out["hidden"] = list(self.hidden)
        return out
