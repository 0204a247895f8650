"""The one greedy policy of a Q-network: masks, the plain argmax and the optional tie-breaks.

It is stacked after the Q module the way TorchRL stacks ``QValueModule`` and ``EGreedyModule``:
:class:`GreedyModule` reads the observation and the Q-values by key and writes the action, and
:func:`greedy_actor` composes it with the Q-network in a ``TensorDictSequential``::

    TensorDictSequential(
        TensorDictModule(qnet, ["observation"], ["action_value"]),  # (B, N, D) -> (B, N, A)
        GreedyModule(rule, decoder, mask),  # ("observation", "action_value") -> "action"
    )

:class:`GreedyPolicy` is the same policy as a plain ``(E, N, D)`` numpy -> ``(E, N)`` callable,
the face :class:`fleet.collect.Collector` plays (through the fast ``QNet.q_values``): what
training validates and evaluates, and what ``fleet eval`` / ``fleet render`` fly.

- **Masks** (:func:`action_mask`): the moves a UAV's observation rules out, the same moves as
  the env's ``infos[agent]["action_mask"]`` (:mod:`fleet.envs.masks`). A learner keeps the
  parts its ``mask_blocked`` / ``mask_teammates`` ask for; they also mask its TD target's
  bootstrap action and ε's random actions. Masked actions get ``MASKED_Q``.
- **Tie-breaks** (:class:`GreedyRule`, settings ``training.greedy:``): ``direct_q`` flies the
  near-best move that ends nearest the target, ``hold_q`` keeps the last move while it stays
  near the best and the ``hold_*`` gates let it through (:func:`tie_broken_moves`).

The observation is read by name (``env.obs_slices.slices``), never by column position, through
:class:`ObsDecoder`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey

from fleet.algorithms import ActionMask, QNet, TeammateMask
from fleet.algorithms.qnet import MASKED_Q
from fleet.envs import ACTION_OFFSETS, HOVER, N_ACTIONS, ObsSlices, action_of
from fleet.envs.scenario import Scenario
from fleet.envs.sensing import LOCAL_SCALE, NEIGHBOR_FIELDS, NEIGHBOR_SIZE, WIND_SCALE_KMH
from fleet.settings import PLAIN_ARGMAX, GreedyRule

__all__ = [
    "PLAIN_ARGMAX",
    "GreedyModule",
    "GreedyPolicy",
    "GreedyRule",
    "ObsDecoder",
    "PlantScale",
    "Policy",
    "action_mask",
    "ahead_moves",
    "direct_moves",
    "greedy_actor",
    "greedy_policy",
    "held_moves",
    "tie_broken_moves",
]

Policy = Callable[[np.ndarray], np.ndarray]  # (E, N, D) observations -> (E, N) actions
#: the plain argmax: no tie-breaks
PLAIN = GreedyRule()


def action_mask(scenario: Scenario, slices: ObsSlices) -> ActionMask:
    """What a UAV's observation can rule out, as an action mask (a learner keeps the parts its
    ``mask_blocked`` / ``mask_teammates`` ask for):

    - the ``occupancy`` slice: column j is the neighbouring cell of move j (the 26 moves in
      action order, hover left out), see :mod:`fleet.envs.sensing`;
    - the ``neighbors`` slice (when it lists any): the k teammates' offsets and last moves.
    """
    occupancy = slices.slices["occupancy"]
    moves = tuple(a for a in range(N_ACTIONS) if a != HOVER)
    teammates = None
    if slices.k:
        ends = ACTION_OFFSETS[list(moves)] * scenario.uavs.step
        teammates = TeammateMask(
            start=slices.slices["neighbors"].start,
            k=slices.k,
            size=NEIGHBOR_SIZE,
            offset=NEIGHBOR_FIELDS["offset"].start,
            move=NEIGHBOR_FIELDS["move"].start,
            present=NEIGHBOR_FIELDS["present"],
            scale=scenario.sensing.neighbor_range,
            step=scenario.uavs.step,
            actions=moves,
            ends=tuple(tuple(float(c) for c in e) for e in ends),
        )
    return ActionMask(occupancy.start, occupancy.stop, moves, teammates)


@dataclass(frozen=True)
class PlantScale:
    """What turns observation values back into cells on one scenario: the world's bounds
    (``target_vector``), the step, the drift per unit of the ``wind`` slice and the rays'
    range."""

    bounds: tuple[float, float, float]
    step: float
    drift_per_wind: float
    ray_range: int

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> PlantScale:
        scn = scenario.final
        return cls(
            tuple(float(b) for b in scn.world.bounds),
            float(scn.uavs.step),
            WIND_SCALE_KMH * float(scn.wind.drift_gain),
            int(scn.sensing.ray_range),
        )


#: cells a step of drift across a move from which ``hold_side_cells`` looks at that side
SIDE_DRIFT = 0.1


class ObsDecoder:
    """Decodes observations ``(..., D)`` into what the tie-breaks compare, in cells: the target's
    offset, each move's flight over ground, the free cells along each move's ray. It reads the
    observation's named ``slices`` (``env.obs_slices.slices``) with the plant's ``scale``; the
    27 commanded moves and their side diagonals are tensors on ``device``."""

    def __init__(
        self, slices: Mapping[str, slice], scale: PlantScale, device: torch.device | str = "cpu"
    ) -> None:
        self.slices, self.scale = dict(slices), scale
        self.moves = torch.tensor(ACTION_OFFSETS * scale.step, dtype=torch.float32, device=device)
        self.bounds = torch.tensor(scale.bounds, dtype=torch.float32, device=device)
        self.sides = torch.tensor(_side_actions(), device=device)

    @classmethod
    def for_plant(
        cls, scenario: Scenario, slices: ObsSlices, device: torch.device | str = "cpu"
    ) -> ObsDecoder:
        """The decoder of ``scenario``'s observations laid out as ``slices``."""
        return cls(slices.slices, PlantScale.from_scenario(scenario), device)

    def last_move(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., 3)`` each UAV's last commanded move (offsets in {-1, 0, 1})."""
        return x[..., self.slices["last_move"]]

    def target_offsets(self, x: torch.Tensor) -> torch.Tensor:
        """Each UAV's target less its position ``(..., 3)`` cells: from ``target_local`` where
        it is not clipped (fine near the target), else from ``target_vector``."""
        local = x[..., self.slices["target_local"]]
        far = x[..., self.slices["target_vector"]] * self.bounds
        return torch.where(local.abs() < 1.0 - 1e-4, local * LOCAL_SCALE, far)

    def drift(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., 3)`` cells a step the wind the UAV reads drifts it."""
        return x[..., self.slices["wind"]] * self.scale.drift_per_wind

    def ground_moves(self, x: torch.Tensor) -> torch.Tensor:
        """Each action's flight over ground ``(..., 27, 3)``: commanded move plus the drift of
        the wind the UAV reads."""
        return self.moves + self.drift(x).unsqueeze(-2)

    def free(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., 27)`` free cells along each action's ray (hover: the rays' range)."""
        rays = x[..., self.slices["rays"]] * self.scale.ray_range
        hover = torch.full_like(rays[..., :1], float(self.scale.ray_range))
        return torch.cat([rays[..., :HOVER], hover, rays[..., HOVER:]], dim=-1)

    def clear(self, x: torch.Tensor, cells: float, side: float = 0.0) -> torch.Tensor:
        """``(..., 27)`` True where the action's ray reads at least ``cells`` free and, with
        ``side``, so does its diagonal towards each side that the wind drifts the UAV across
        the move by at least :data:`SIDE_DRIFT` cells a step (hover: True)."""
        free = self.free(x)
        ok = free >= cells - 1e-4
        if side <= 0:
            return ok
        drift = self.drift(x)
        for axis in range(3):
            d = drift[..., axis]
            towards = torch.where(
                (d > 0).unsqueeze(-1), self.sides[:, axis, 1], self.sides[:, axis, 0]
            )
            across = (d.abs() >= SIDE_DRIFT).unsqueeze(-1) & (towards != HOVER)
            ok &= ~across | (free.gather(-1, towards) >= side - 1e-4)
        return ok


def _side_actions() -> list[list[list[int]]]:
    """``[a][axis][0 | 1]``: the action of move ``a`` plus one cell down / up ``axis`` (its
    diagonal towards that side), or hover where ``a`` already moves along ``axis`` or is
    hover (no side to look at)."""
    table = []
    for move in ACTION_OFFSETS.astype(int).tolist():
        row = []
        for axis in range(3):
            pair = []
            for sign in (-1, 1):
                side = list(move)
                side[axis] = sign
                looked = any(move) and not move[axis]
                pair.append(int(action_of(tuple(side))) if looked else HOVER)
            row.append(pair)
        table.append(row)
    return table


# ---------------------------------------------------------------------- the tie-breaks
def tie_broken_moves(
    q: torch.Tensor, x: torch.Tensor, rule: GreedyRule, decoder: ObsDecoder
) -> torch.Tensor:
    """The greedy actions of ``q`` ``(..., A)`` for observations ``x`` under ``rule``:

    1. ``direct_q``: among the moves (not hover) within ``direct_q`` of the best (and clear:
       ``hold_clear_cells`` along the move, ``hold_side_cells`` along its diagonal towards the
       drift's side, :meth:`ObsDecoder.clear`), the one whose end (move plus drift) lies
       nearest the target; else the argmax;
    2. ``hold_q``: the last move instead, where :func:`held_moves` keeps it (within ``hold_q``,
       clear as above, with ``hold_angle_deg`` still pointing within that angle of the target
       over ground, and with ``hold_ahead_cells`` the target still that many cells ahead on
       each of its axes).
    """
    clear = None
    if rule.hold_clear_cells > 0 or rule.hold_side_cells > 0:
        clear = decoder.clear(x, rule.hold_clear_cells, rule.hold_side_cells)
    if rule.direct_q > 0 or rule.hold_angle_deg > 0 or rule.hold_ahead_cells > 0:
        offset = decoder.target_offsets(x)
        ground = decoder.ground_moves(x)
    best = q.argmax(dim=-1)
    if rule.direct_q > 0:
        miss = (offset.unsqueeze(-2) - ground).norm(dim=-1)  # distance left after each action
        best = direct_moves(q, miss, rule.direct_q, clear)
    if rule.hold_q <= 0:
        return best
    toward = None
    if rule.hold_angle_deg > 0:
        toward = _cosines(ground, offset) >= math.cos(math.radians(rule.hold_angle_deg))
    if rule.hold_ahead_cells > 0:
        ahead = ahead_moves(decoder.moves, offset, rule.hold_ahead_cells)
        toward = ahead if toward is None else toward & ahead
    return held_moves(q, decoder.last_move(x), rule.hold_q, clear, toward, best)


def ahead_moves(moves: torch.Tensor, offset: torch.Tensor, cells: float) -> torch.Tensor:
    """``(..., A)`` True where the target ``offset`` ``(..., 3)`` lies at least ``cells`` ahead
    on every axis that the commanded move (``moves``, ``(A, 3)``) flies along: the move
    carries no coordinate past the target (hover: True)."""
    along = moves.sign() * offset.unsqueeze(-2)  # how far ahead on each axis, per move
    return ((along >= cells) | (moves == 0)).all(dim=-1)


def _cosines(ground: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
    """``(..., 27)`` cosine of the angle between each action's flight and the target offset."""
    dot = (ground * offset.unsqueeze(-2)).sum(-1)
    return dot / (ground.norm(dim=-1) * offset.norm(dim=-1, keepdim=True)).clamp_min(1e-9)


def direct_moves(
    q: torch.Tensor, miss: torch.Tensor, margin: float, clear: torch.Tensor | None = None
) -> torch.Tensor:
    """Among the moves within ``margin`` of the best of ``q`` ``(..., A)`` (and ``clear``,
    ``(..., A)`` bool, where given), the one with the least ``miss`` ``(..., A)`` (distance to
    the target after it); the argmax where none qualifies. Hover is no move (it never
    advances, and a UAV drifting towards its target would hover there on every step), and a
    masked action (``MASKED_Q``) never comes within the margin."""
    ok = q >= q.max(dim=-1, keepdim=True).values - margin
    ok[..., HOVER] = False
    if clear is not None:
        ok &= clear
    pick = torch.where(ok, miss, torch.full_like(miss, math.inf)).argmin(dim=-1)
    return torch.where(ok.any(dim=-1), pick, q.argmax(dim=-1))


def held_moves(
    q: torch.Tensor,
    last_move: torch.Tensor,
    margin: float,
    clear: torch.Tensor | None = None,
    toward: torch.Tensor | None = None,
    otherwise: torch.Tensor | None = None,
) -> torch.Tensor:
    """The actions ``otherwise`` (default: the greedy actions of ``q`` ``(..., A)``), except
    where the last commanded move ``last_move`` ``(..., 3)`` (offsets in {-1, 0, 1}) is worth
    at least the best less ``margin`` (Q units): there the move is kept. Hover (also what the
    first step's zero ``last_move`` reads as) is never held, and a masked move (``MASKED_Q``)
    never comes within ``margin``. With ``clear`` / ``toward`` (``(..., A)`` bool: the
    action's ray is clear enough / it points near the target) the move must also be marked
    there."""
    last = action_of(last_move.round().long().unbind(-1))
    best = q.max(dim=-1)
    at_last = last.unsqueeze(-1)
    keep = (last != HOVER) & (q.gather(-1, at_last).squeeze(-1) >= best.values - margin)
    for mark in (clear, toward):
        if mark is not None:
            keep &= mark.gather(-1, at_last).squeeze(-1)
    return torch.where(keep, last, best.indices if otherwise is None else otherwise)


# ---------------------------------------------------------------------- the policy
class GreedyModule(TensorDictModuleBase):
    """The greedy step after a Q module (as TorchRL's ``QValueModule``): reads the observation
    ``(..., D)`` and the action values ``(..., A)`` at ``in_keys``, writes the greedy action
    ``(...)`` int64 at ``out_keys``. The actions ``mask`` rules out get ``MASKED_Q`` (the
    values a masking Q-network already gives them: no change there), then the plain argmax,
    or ``rule``'s tie-breaks read through ``decoder`` (needed unless the rule is plain)."""

    def __init__(
        self,
        rule: GreedyRule = PLAIN,
        decoder: ObsDecoder | None = None,
        mask: ActionMask | None = None,
        *,
        observation_key: NestedKey = "observation",
        action_value_key: NestedKey = "action_value",
        action_key: NestedKey = "action",
    ) -> None:
        super().__init__()
        if not rule.is_plain and decoder is None:
            raise ValueError(
                "GreedyModule: tie-breaks need an ObsDecoder (the observation's slices and scales)"
            )
        self.rule, self.decoder, self.mask = rule, decoder, mask
        self.in_keys = [observation_key, action_value_key]
        self.out_keys = [action_key]

    def blocked(self, x: torch.Tensor) -> torch.Tensor | None:
        """``(..., A)`` bool: the actions the observations ``x`` rule out (None: no mask)."""
        return None if self.mask is None else self.mask.blocked(x, N_ACTIONS)

    def actions(
        self, q: torch.Tensor, x: torch.Tensor, blocked: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The greedy actions ``(...)`` of the values ``q`` ``(..., A)`` for the observations
        ``x`` ``(..., D)``; ``blocked``: the mask of ``x`` where already computed."""
        if self.mask is not None:
            q = q.masked_fill(self.blocked(x) if blocked is None else blocked, MASKED_Q)
        return self.pick(q, x)

    def pick(self, q: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """The greedy actions of the already masked values ``q``: the plain argmax, or the
        rule's tie-breaks."""
        if self.rule.is_plain:
            return q.argmax(dim=-1)
        return tie_broken_moves(q, x, self.rule, self.decoder)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        x, q = (tensordict.get(k) for k in self.in_keys)
        tensordict.set(self.out_keys[0], self.actions(q, x))
        return tensordict


def greedy_actor(
    qnet: QNet,
    greedy: GreedyModule,
) -> TensorDictSequential:
    """``qnet`` (its TorchRL ``forward``) and ``greedy`` stacked: observation -> action_value ->
    action, at ``greedy``'s keys."""
    observation_key, action_value_key = greedy.in_keys
    q_module = TensorDictModule(qnet, in_keys=[observation_key], out_keys=[action_value_key])
    return TensorDictSequential(q_module, greedy)


class GreedyPolicy:
    """The greedy policy as a plain callable: ``(E, N, D)`` float32 observations -> ``(E, N)``
    actions, through ``qnet.q_values`` on ``device`` and :class:`GreedyModule` ``module``
    (whose mask is the one the Q-values get)."""

    def __init__(
        self, qnet: QNet, module: GreedyModule, device: torch.device | str = "cpu"
    ) -> None:
        if module.mask is not qnet.action_mask:
            raise ValueError("GreedyPolicy: the module's mask must be the Q-network's own")
        self.qnet, self.module, self.device = qnet, module, device

    @property
    def rule(self) -> GreedyRule:
        return self.module.rule

    def allowed(self, obs: np.ndarray) -> np.ndarray:
        """``(E, N, A)`` int8: 1 where the policy may fly the action (the env's convention of
        ``infos[agent]["action_mask"]``), 0 where its mask rules it out."""
        blocked = self.module.blocked(torch.from_numpy(obs).to(self.device))
        if blocked is None:
            return np.ones((*obs.shape[:-1], N_ACTIONS), dtype=np.int8)
        return (~blocked).to(torch.int8).cpu().numpy()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(obs).to(self.device)
        q = self.qnet.q_values(x, self.module.blocked(x))  # masked (MASKED_Q) as the module would
        return self.module.pick(q, x).cpu().numpy()


def greedy_policy(
    qnet: QNet,
    scenario: Scenario | None = None,
    slices: ObsSlices | None = None,
    rule: GreedyRule = PLAIN,
    device: torch.device | str = "cpu",
) -> GreedyPolicy:
    """The greedy policy of ``qnet`` (on ``device``): its own mask (``qnet.action_mask``), then
    ``rule``'s tie-breaks read from observations of ``scenario`` laid out as ``slices``
    (``env.obs_slices``; both needed unless the rule is the plain argmax)."""
    decoder = None
    if not rule.is_plain:
        if scenario is None or slices is None:
            raise ValueError("greedy_policy: tie-breaks need the scenario and its obs slices")
        decoder = ObsDecoder.for_plant(scenario, slices, device)
    return GreedyPolicy(qnet, GreedyModule(rule, decoder, qnet.action_mask), device)
