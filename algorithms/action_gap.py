"""Action-gap learning: advantage learning and persistent advantage learning (Bellemare et al.,
*Increasing the Action Gap: New Operators for Reinforcement Learning*, AAAI 2016).

Both operators subtract a multiple of the action's *gap* from the Bellman target:

- **advantage learning** (``al``): ``T_AL Q(s, a) = T Q(s, a) - α (V(s) - Q(s, a))``;
- **persistent advantage learning** (``pal``): ``T_PAL Q(s, a) = T Q(s, a) - α min(V(s) -
  Q(s, a), V(s') - Q(s', a))``: the smaller of the gap here and the gap of the same action at the
  next decision, so an action that stays the best one next time (a move flown on) is not pushed
  down;

with ``V(s) = max_b Q(s, b)`` and every ``Q`` the *target* network's, as in the paper. Both keep
the greedy action of the optimal Q and widen the gap between it and the others: on a one-step
problem the fixed point's gap is the true one times ``1 / (1 - α)``. A gap of a few hundredths
of a Q unit (a turn's cost at ``reward_scale`` 0.01) is then raised above the TD noise.

Here the correction is one term added to the stored reward of the sampled batch before
TorchRL's loss computes its TD target (``r + γ^k (1 - terminated) Q'(s', a*)``), so the target
stays TorchRL's (``DQNLoss`` / ``QMixerLoss``) and the n-step discount, the action masks and
macro-moves stay what they are:

- with n-step returns and macro-moves, ``s`` is the window's first decision and ``s'`` the
  decision it bootstraps from (``k`` env steps later, discounted by ``γ^k`` in the target): the
  operator on the n-step (or macro) transition;
- the masks: ``V`` is the best *allowed* action (masked actions sit at ``MASKED_Q``), so an
  action blocked at ``s'`` has a huge gap there and PAL falls back on the gap at ``s``; at a
  terminal ``s'`` PAL is AL;
- VDN and QMIX: the gap of the team value, ``Q_tot(s, a*) - Q_tot(s, a)`` with every UAV's own
  greedy ``a*_i`` (the mixers are monotonic, so that is the team's greedy value), on the target
  agent network and target mixer; VDN's is the sum of the UAVs' gaps.

``none`` (the default) adds nothing and computes nothing: learning is bit for bit as without it.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor

ActionGapKind = Literal["none", "al", "pal"]
ACTION_GAP_KINDS: tuple[str, ...] = ("none", "al", "pal")


def chosen(q: Tensor, action: Tensor) -> Tensor:
    """``q (..., A)`` at ``action (...)`` -> ``(...)``."""
    return q.gather(-1, action.unsqueeze(-1)).squeeze(-1)


def gap(q: Tensor, action: Tensor) -> Tensor:
    """``V(s) - Q(s, a)`` of ``q (..., A)`` at ``action (...)``: 0 for the greedy action."""
    return q.max(dim=-1).values - chosen(q, action)


def correction(gap_here: Tensor, gap_next: Tensor | None, alpha: float, kind: str) -> Tensor:
    """The term added to the reward: ``-α gap`` (``al``), ``-α min(gap, gap at s')`` (``pal``;
    ``gap_next`` is None or ``+inf`` where ``s'`` is terminal: there it is AL)."""
    if kind == "al" or gap_next is None:
        return -alpha * gap_here
    if kind != "pal":
        raise ValueError(f"action_gap must be one of {ACTION_GAP_KINDS}, got {kind!r}")
    return -alpha * torch.minimum(gap_here, gap_next)


def agent_correction(
    q_here: Tensor,
    q_next: Tensor,
    action: Tensor,
    terminated: Tensor,
    alpha: float,
    kind: str,
) -> Tensor:
    """Per-UAV correction ``(B, N)`` from the target network's masked Q-values ``q_here`` and
    ``q_next`` ``(B, N, A)`` at the taken ``action (B, N)``; ``terminated (B, N)``: no ``s'``."""
    gap_next = None
    if kind == "pal":
        gap_next = torch.where(terminated, torch.inf, gap(q_next, action))
    return correction(gap(q_here, action), gap_next, alpha, kind)
