"""Kinematics: 27 discrete actions, a move of (-1, 0, +1)^3 times the step length, plus drift.

Action ``a`` in ``[0, 27)`` encodes the offset ``(a // 9 - 1, a // 3 % 3 - 1, a % 3 - 1)``;
action :data:`HOVER` (13) is ``(0, 0, 0)``.
"""

from __future__ import annotations

import math

import numpy as np

N_ACTIONS = 27
ACTION_OFFSETS: np.ndarray = np.array(
    [(a // 9 - 1, a // 3 % 3 - 1, a % 3 - 1) for a in range(N_ACTIONS)], dtype=np.float64
)
ACTION_OFFSETS.setflags(write=False)
HOVER = 13


def action_of(offset: tuple[int, int, int]) -> int:
    """The action index of an offset in {-1, 0, 1}^3 (elementwise for integer arrays or
    tensors ``(dx, dy, dz)``)."""
    dx, dy, dz = offset
    return (dx + 1) * 9 + (dy + 1) * 3 + (dz + 1)


def commanded_moves(actions: np.ndarray, step: float) -> np.ndarray:
    """Commanded displacement (N, 3) for integer actions (N,)."""
    return ACTION_OFFSETS[actions] * step


def move(positions: np.ndarray, commanded: np.ndarray, drift: np.ndarray) -> np.ndarray:
    """New positions (N, 3): commanded displacement plus wind drift (both (N, 3), cells)."""
    return positions + (commanded + drift)


def octile(d: np.ndarray) -> np.ndarray:
    """Octile-3D length of displacements ``d`` (..., 3): the shortest 26-move path in free
    space, ``(√3 − √2)·min + (√2 − 1)·mid + max`` of the absolute components."""
    a = np.abs(d)
    hi = a.max(axis=-1)
    lo = a.min(axis=-1)
    mid = a.sum(axis=-1) - hi - lo
    return (math.sqrt(3) - math.sqrt(2)) * lo + (math.sqrt(2) - 1) * mid + hi
