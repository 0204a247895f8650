"""Typed, validated settings for the DQN learners.

``DQNConfig`` is a frozen dataclass: each field is documented below, every value is checked in
``__post_init__`` and a bad one raises ``ValueError`` naming the field. Unknown keys fail at
construction (``TypeError: unexpected keyword argument``), like pydantic's ``extra="forbid"``.
:meth:`DQNConfig.problems` lists every bad or unknown key at once (``fleet scenarios validate``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Literal, get_args

#: the learners, named once: ``fleet train --learner``, ``fleet compare --learners`` and the
#: settings' ``learner`` all take their choices from here
LearnerKind = Literal["shared", "independent", "vdn", "qmix"]
#: the value-decomposition learners (``fleet.algorithms.mixing.MixerLearner``)
MIXER_LEARNERS: tuple[str, ...] = ("vdn", "qmix")
TargetUpdateKind = Literal["soft", "hard"]
LossKind = Literal["huber", "l2"]
#: the most hidden layers and the widest one (a 16384-wide square layer alone is 1 GiB)
MAX_LAYERS, MAX_WIDTH = 16, 16_384
#: QMIX's widest mixing layer: its first hyper-network has ``state x (N * width)`` weights
MAX_MIXING_EMBED = 1_024


@dataclass(frozen=True)
class DQNConfig:
    """Settings of one DQN learner; units are given per field."""

    learner: LearnerKind = "shared"
    """``shared``: one Q-network for all UAVs; ``independent``: one network per UAV (vmapped);
    ``vdn`` / ``qmix``: value decomposition, each UAV's Q-network (shared, see
    ``mixer_shared``) trained through a mix of the team's values on the team reward, the sum of
    the UAVs' rewards (VDN: their sum; QMIX: a monotonic mix conditioned on the env's global
    state). Acting is the same for all four: each UAV greedy on its own Q-values."""

    agent_id: bool = True
    """Append a one-hot UAV id to each observation of the shared network (ignored for
    ``independent`` and when there is a single UAV)."""

    mixer_shared: bool = True
    """``vdn`` / ``qmix``: one agent network for all UAVs (true) or one per UAV (false, as
    ``independent``). Ignored by ``shared`` and ``independent``."""

    mixing_embed_dim: int = 32
    """``qmix``: width of the mixing network (its hyper-networks' outputs), in
    [1, ``MAX_MIXING_EMBED``]. Only QMIX reads it."""

    hidden: tuple[int, ...] = (256, 256)
    """Widths of the hidden layers of each Q-network (ReLU between layers); ``()`` = linear.
    At most ``MAX_LAYERS`` layers of at most ``MAX_WIDTH`` units."""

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

    mask_teammates: float = 0.0
    """Radius in cells (0 = off): never choose a move that ends within it of a teammate the
    observation lists (``sensing.neighbors``), at the teammate's position or where its last
    move takes it next. Masked where ``mask_blocked`` masks; hovering is never masked."""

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
        for field, problem in _problems(self):
            raise ValueError(f"DQNConfig.{field} {problem}")

    @classmethod
    def problems(cls, values: Mapping[str, Any]) -> list[tuple[str, str]]:
        """Every ``(field, problem)`` of the settings ``values`` (unset fields take their
        defaults), where constructing ``DQNConfig(**values)`` reports only the first."""
        fields = {f.name: f.default for f in dataclasses.fields(cls)}
        unknown = [(k, "unknown key") for k in values if k not in fields]
        merged = {**fields, **{k: v for k, v in values.items() if k in fields}}
        if isinstance(merged["hidden"], list):
            merged["hidden"] = tuple(merged["hidden"])
        return unknown + list(_problems(SimpleNamespace(**merged)))

    def to_dict(self) -> dict[str, Any]:
        """Plain-type snapshot (``hidden`` as a list), e.g. for a run's config file."""
        out = dataclasses.asdict(self)
        out["hidden"] = list(self.hidden)
        return out


def _problems(c: Any) -> Iterator[tuple[str, str]]:
    """Every ``(field, problem)`` of the settings ``c`` (a DQNConfig or a namespace of its
    fields), in the order of the fields."""
    yield from _choice("learner", c.learner, LearnerKind)
    yield from _choice("target_update", c.target_update, TargetUpdateKind)
    yield from _choice("loss", c.loss, LossKind)
    for name in ("agent_id", "mixer_shared", "double_dqn", "dueling", "mask_blocked"):
        if not isinstance(getattr(c, name), bool):
            yield name, "must be true or false"
    yield from _hidden(c.hidden)
    yield from _range("gamma", c.gamma, low=0.0, high=1.0, low_open=True)
    yield from _range("lr", c.lr, low=0.0, low_open=True)
    yield from _range("tau", c.tau, low=0.0, high=1.0, low_open=True)
    yield from _range("reward_scale", c.reward_scale, low=0.0, low_open=True)
    yield from _range("mask_teammates", c.mask_teammates, low=0.0, high=10.0)
    yield from _range("eps_start", c.eps_start, low=0.0, high=1.0)
    eps_high = c.eps_start if _is_real(c.eps_start) else 1.0
    yield from _range("eps_end", c.eps_end, low=0.0, high=eps_high)
    positive = ("batch_size", "buffer_size", "train_every", "updates_per_step")
    for name in (*positive, "target_every", "n_step"):
        yield from _integer(name, getattr(c, name), minimum=1)
    for name in ("learning_starts", "eps_anneal_steps"):
        yield from _integer(name, getattr(c, name), minimum=0)
    yield from _integer("mixing_embed_dim", c.mixing_embed_dim, minimum=1,
                        maximum=MAX_MIXING_EMBED)
    if _is_int(c.buffer_size) and _is_int(c.batch_size) and c.buffer_size < c.batch_size:
        yield "buffer_size", f"must be >= batch_size ({c.batch_size}), got {c.buffer_size}"
    if c.grad_clip is not None:
        yield from _range("grad_clip", c.grad_clip, low=0.0, low_open=True)


def _choice(field: str, value: object, kind: Any) -> list[tuple[str, str]]:
    choices = get_args(kind)
    return [] if value in choices else [(field, f"must be one of {list(choices)}, got {value!r}")]


def _is_real(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _range(
    field: str,
    value: object,
    *,
    low: float,
    high: float = math.inf,
    low_open: bool = False,
) -> list[tuple[str, str]]:
    bracket = "(" if low_open else "["
    ok = _is_real(value) and (value > low if low_open else value >= low) and value <= high
    upper = "inf)" if high == math.inf else f"{high}]"
    return [] if ok else [(field, f"must be a number in {bracket}{low}, {upper}, got {value!r}")]


def _integer(field: str, value: object, *, minimum: int,
             maximum: int | None = None) -> list[tuple[str, str]]:
    if not (_is_int(value) and value >= minimum):
        return [(field, f"must be an integer >= {minimum}, got {value!r}")]
    if maximum is not None and value > maximum:
        return [(field, f"must be an integer <= {maximum}, got {value!r}")]
    return []


def _hidden(hidden: object) -> list[tuple[str, str]]:
    ok = isinstance(hidden, tuple) and len(hidden) <= MAX_LAYERS and all(
        _is_int(h) and 1 <= h <= MAX_WIDTH for h in hidden
    )
    problem = (f"must be at most {MAX_LAYERS} layer widths, each an integer in [1, {MAX_WIDTH}] "
               f"(none: a linear Q-network), got {hidden!r}")
    return [] if ok else [("hidden", problem)]
