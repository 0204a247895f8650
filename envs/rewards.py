"""The reward of one step (the paper's Algorithm 2, constants from ``rewards:``), on plain arrays.

Per UAV, in this order::

      climb_weight · |z − z_goal|
    + target_weight · (d_prev − γ_p d)  (× min(d0 / max(d, targets.radius), proximity_cap)
                                         with proximity_scaling; γ_p: progress_discount)
    + step + idle (when hovering) + energy · battery used
    + turn (when the commanded move differs from the last one; the first move is free)
    + length · cells of the commanded move (1, √2 or √3 times ``uavs.step``; 0 hovering)
    + separation · Σ_j max(0, 1 − d_j / separation_radius)   over the flying teammates j
    (all of it 0 for a UAV whose flight had ended before the step)
    + reach for each target it reached
    + crash, battery_empty or timeout when its flight ends (see :mod:`fleet.envs.outcomes`)

``d`` is the distance to the UAV's goal after the step, ``d_prev`` before it and ``d0`` from
its start, each as ``rewards.distance`` measures it (the env computes them). ``team: true``
then gives every acting UAV the mean of these over the acting UAVs.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .kinematics import ACTION_OFFSETS, HOVER, N_ACTIONS
from .outcomes import CRASHED, EMPTY, OUTCOMES, TIMEOUT
from .scenario import Rewards


class StepReward:
    """The per-step reward of the scenario's ``rewards:`` settings (see the module docstring);
    ``target_radius``: ``targets.radius`` (the floor of ``d`` in the proximity scaling);
    ``step_length``: ``uavs.step``, the cells of an axis move."""

    def __init__(self, settings: Rewards, target_radius: float, step_length: float = 1.0) -> None:
        rw = self.settings = settings
        self.target_radius = target_radius
        # 0-d constants: faster than Python floats in ufuncs on small arrays
        self._climb, self._progress = np.array(rw.climb_weight), np.array(rw.target_weight)
        self._step = np.array(rw.step)
        self._potential_discount = np.array(rw.progress_discount)
        self._idle = np.where(np.arange(N_ACTIONS) == HOVER, rw.idle, 0.0)  # by action
        cells = np.linalg.norm(ACTION_OFFSETS, axis=1) * step_length
        self._by_action = self._idle + rw.length * cells  # idle and length: by action
        self._end_bonus = np.zeros(len(OUTCOMES) + 1)  # by outcome code; reach is paid apart
        self._end_bonus[[CRASHED, EMPTY, TIMEOUT]] = rw.crash, rw.battery_empty, rw.timeout
        self._sep_r2 = rw.separation_radius**2
        self._sep_inv = 1.0 / rw.separation_radius

    def __call__(
        self,
        *,
        d_old: np.ndarray,
        d_new: np.ndarray,
        z: np.ndarray,
        z_goal: np.ndarray,
        actions: np.ndarray,
        used: np.ndarray,
        acting: np.ndarray,
        d_start: np.ndarray | None = None,
        crowding: np.ndarray | None = None,
        live_factor: np.ndarray | None = None,
        paid: Sequence[int] = (),
        ends: np.ndarray | None = None,
        turned: np.ndarray | None = None,
    ) -> np.ndarray:
        """(N,) rewards of one step. ``d_old``, ``d_new``, ``d_start`` (N,): distances to the
        goal before and after the step and from the start (``d_start``: needed with
        ``proximity_scaling``); ``z``, ``z_goal`` (N,): heights after the step and of the goal;
        ``actions`` (N,) int; ``used`` (N,): battery used; ``acting`` (N,) bool: flying at
        the step's start; ``crowding``: :meth:`crowding` (None: no such term); ``live_factor``
        (N,): 1.0 where acting, else 0.0 (None: every UAV acts); ``paid``: the UAV paid for each
        target reached (see :func:`fleet.envs.outcomes.arrivals`); ``ends`` (N,) int: the
        outcome code of each flight that ended in the step, 0 elsewhere (None: none ended);
        ``turned`` (N,) bool: the commanded move differs from the last one (None: no turn)."""
        rw = self.settings
        progress = self._progress * (d_old - self._potential_discount * d_new)
        if rw.proximity_scaling:
            scale = d_start / np.maximum(d_new, self.target_radius)
            progress *= np.minimum(scale, rw.proximity_cap)
        climb = self._climb * np.abs(z - z_goal)
        reward = climb + progress + self._step + self._by_action[actions]
        if rw.energy:
            reward += rw.energy * used
        if turned is not None and rw.turn:
            reward += np.where(turned, rw.turn, 0.0)
        if crowding is not None:
            reward += rw.separation * crowding
        if live_factor is not None:
            reward = reward * live_factor  # 0 for finished UAVs
        for i in paid:
            reward[i] += rw.reach
        if ends is not None:
            reward += self._end_bonus[ends]
        if rw.team:
            reward = np.where(acting, reward[acting].mean(), 0.0)
        return reward

    def crowding(self, pos: np.ndarray, rows: np.ndarray) -> np.ndarray | None:
        """(N,) ``Σ_j max(0, 1 − d_ij / separation_radius)`` over the other flying UAVs j of
        each flying UAV ``rows`` (0 for the others), ``pos`` (N, 3); None when the term is off
        (``separation: 0``) or fewer than two fly. Few numpy calls when no two are that close."""
        if not self.settings.separation or len(rows) < 2:
            return None
        out = np.zeros(len(pos))
        p = pos.take(rows, axis=0)
        diff = p[:, None, :] - p[None, :, :]
        d2 = np.einsum("ijc,ijc->ij", diff, diff)
        i, j = (d2 < self._sep_r2).nonzero()
        if len(i) == len(rows):  # each UAV is only close to itself
            return out
        near = 1.0 - np.sqrt(d2[i, j]) * self._sep_inv  # itself: d = 0, near = 1
        out[rows] = np.bincount(i, weights=near, minlength=len(rows)) - 1.0
        return out
