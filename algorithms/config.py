"""Typed, validated settings for the DQN learners.

``DQNConfig`` is a frozen dataclass: each field is documented below, every value is checked in
``__post_init__`` and a bad one raises ``ValueError`` naming the field. Unknown keys fail at
construction (``TypeError: unexpected keyword argument``), like pydantic's ``extra="forbid"``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal, get_args

LearnerKind = Literal["shared", "independent"]
TargetUpdateKind = Literal["soft", "hard"]
LossKind = Literal["huber", "l2"]


@dataclass(frozen=True)
class DQNConfig:
    """Settings of one DQN learner; units are given per field."""

    learner: LearnerKind = "shared"
    """``shared``: one Q-network for all UAVs; ``independent``: one network per UAV (vmapped)."""

    agent_id: bool = True
    """Append a one-hot UAV id to each observation of the shared network (ignored for
    ``independent`` and when there is a single UAV)."""

    hidden: tuple[int, ...] = (256, 256)
    """Widths of the hidden layers of each Q-network (ReLU between layers); ``()`` = linear."""

    gamma: float = 0.99
    """Discount per env step, in (0, 1]."""

    lr: float = 5e-4
    """Adam learning rate."""

    batch_size: int = 256
    """Joint transitions per gradient step; each holds one transition per UAV, so a shared net
    sees up to ``batch_size * n_agents`` agent-transitions, each independent net ``batch_size``."""

    buffer_size: int = 100_000
    """Replay capacity in joint transitions (oldest are overwritten)."""

    learning_starts: int = 1_000
    """Joint transitions stored before the first gradient step."""

    train_every: int = 1
    """Env steps between two rounds of gradient steps."""

    updates_per_step: int = 1
    """Gradient steps per round (see ``train_every``)."""

    double_dqn: bool = True
    """Choose the bootstrap action with the online net, evaluate it with the target net."""

    dueling: bool = False
    """Dueling head (Wang et al., 2016): the network's last layer gives a state value V and
    action advantages A, and ``Q = V + A - mean(A)``."""

    target_update: TargetUpdateKind = "soft"
    """``soft``: Polyak averaging after every gradient step; ``hard``: copy every
    ``target_every`` gradient steps."""

    tau: float = 0.005
    """Polyak weight of the online net in a soft update, in (0, 1]."""

    target_every: int = 1_000
    """Gradient steps between two hard target copies."""

    n_step: int = 1
    """Rewards summed before bootstrapping (>= 1); 1 is plain one-step DQN."""

    grad_clip: float | None = 10.0
    """Max global L2 norm of the gradient; ``None`` turns clipping off."""

    loss: LossKind = "huber"
    """TD loss: ``huber`` (smooth L1, beta 1) or ``l2`` (squared error)."""

    mask_blocked: bool = False
    """Never choose a move the observation marks blocked (the env's ``occupancy`` slice: the
    neighbouring cell is within ``radius + 0.5`` of an obstacle or outside the world): masked
    in the greedy choice, in the bootstrap action of the TD target and in ε's random actions.
    A safety layer, not learned; hovering is never masked."""

    eps_start: float = 1.0
    """Exploration rate at env step 0, in [0, 1]."""

    eps_end: float = 0.01
    """Exploration rate after annealing, in [0, eps_start]."""

    eps_anneal_steps: int = 50_000
    """Env steps over which epsilon falls linearly from ``eps_start`` to ``eps_end``
    (0 = ``eps_end`` from the start)."""

    reward_scale: float = 1.0
    """Factor applied to rewards when they enter the replay buffer (> 0)."""

    def __post_init__(self) -> None:
        # YAML and JSON give lists: accept them for `hidden` and keep the field hashable.
        if isinstance(self.hidden, list):
            object.__setattr__(self, "hidden", tuple(self.hidden))
        _check_choice("learner", self.learner, LearnerKind)
        _check_choice("target_update", self.target_update, TargetUpdateKind)
        _check_choice("loss", self.loss, LossKind)
        for name in ("agent_id", "double_dqn", "dueling", "mask_blocked"):
            _check(isinstance(getattr(self, name), bool), name, "must be true or false")
        _check_hidden(self.hidden)
        _check_range("gamma", self.gamma, low=0.0, high=1.0, low_open=True)
        _check_range("lr", self.lr, low=0.0, low_open=True)
        _check_range("tau", self.tau, low=0.0, high=1.0, low_open=True)
        _check_range("reward_scale", self.reward_scale, low=0.0, low_open=True)
        _check_range("eps_start", self.eps_start, low=0.0, high=1.0)
        _check_range("eps_end", self.eps_end, low=0.0, high=self.eps_start)
        positive = ("batch_size", "buffer_size", "train_every", "updates_per_step")
        for name in (*positive, "target_every", "n_step"):
            _check_int(name, getattr(self, name), minimum=1)
        for name in ("learning_starts", "eps_anneal_steps"):
            _check_int(name, getattr(self, name), minimum=0)
        _check(
            self.buffer_size >= self.batch_size,
            "buffer_size",
            f"must be >= batch_size ({self.batch_size}), got {self.buffer_size}",
        )
        if self.grad_clip is not None:
            _check_range("grad_clip", self.grad_clip, low=0.0, low_open=True)

    def to_dict(self) -> dict[str, Any]:
        """Plain-type snapshot (``hidden`` as a list), e.g. for a run's config file."""
        out = dataclasses.asdict(self)
        out["hidden"] = list(self.hidden)
        return out


def _check(ok: bool, field: str, message: str) -> None:
    if not ok:
        raise ValueError(f"DQNConfig.{field} {message}")


def _check_choice(field: str, value: object, kind: Any) -> None:
    choices = get_args(kind)
    _check(value in choices, field, f"must be one of {list(choices)}, got {value!r}")


def _is_real(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_range(
    field: str,
    value: object,
    *,
    low: float,
    high: float = math.inf,
    low_open: bool = False,
) -> None:
    bracket = "(" if low_open else "["
    ok = _is_real(value) and (value > low if low_open else value >= low) and value <= high
    upper = "inf)" if high == math.inf else f"{high}]"
    _check(ok, field, f"must be a number in {bracket}{low}, {upper}, got {value!r}")


def _check_int(field: str, value: object, *, minimum: int) -> None:
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= minimum
    _check(ok, field, f"must be an integer >= {minimum}, got {value!r}")


def _check_hidden(hidden: object) -> None:
    ok = isinstance(hidden, tuple) and all(
        isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden
    )
    _check(ok, "hidden", f"must be a sequence of positive integers, got {hidden!r}")
