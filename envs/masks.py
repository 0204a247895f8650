"""The action mask a UAV's observation implies, in PettingZoo's convention.

:class:`InspectionEnv` hands it out as ``infos[agent]["action_mask"]`` at every reset and step:
an ``int8`` array over the 27 actions, 1 = allowed, 0 = ruled out (what gymnasium's
``Discrete.sample(mask)``, sb3-contrib's ``MaskablePPO`` and TorchRL's ``ActionMask``
transform read). Hover is always allowed. A move is ruled out when

- the ``occupancy`` slice marks the cell it goes to blocked (within ``uavs.radius + 0.5 +
  sensing.occupancy_margin`` of an obstacle, or outside the world), or
- it ends within :data:`TEAMMATE_MASK_CELLS` of a teammate the ``neighbors`` slice lists, at
  the teammate's position or where its last move takes it next.

Both are read from the observation's named slices only (what the UAV senses), so any learner
that sees the observation sees the same safety layer; fleet's own learners rule out the same
moves (``fleet.policy.action_mask``, by their ``mask_blocked`` / ``mask_teammates``), in
float32 as here.
"""

from __future__ import annotations

import numpy as np

from .kinematics import ACTION_OFFSETS, HOVER, N_ACTIONS
from .sensing import NEIGHBOR_FIELDS, NEIGHBOR_SIZE, ObsSlices

#: teammate radius of the env's mask, in cells: the value fleet's fleets train with
#: (``training.dqn.mask_teammates`` of fleet_inspection)
TEAMMATE_MASK_CELLS = 1.5
#: the 26 moves, in action order (hover left out): the columns of ``occupancy``
MOVES = np.array([a for a in range(N_ACTIONS) if a != HOVER])


class ActionMasker:
    """Turns observations ``(M, D)`` float32 laid out as ``slices`` into action masks
    ``(M, 27)`` int8 (1 = allowed). ``step``: cells of one move (``uavs.step``);
    ``neighbor_range``: the scale of the neighbours' offsets (``sensing.neighbor_range``);
    ``teammate_cells``: the teammate radius (0: no teammate part)."""

    def __init__(
        self,
        slices: ObsSlices,
        step: float,
        neighbor_range: float,
        teammate_cells: float = TEAMMATE_MASK_CELLS,
    ) -> None:
        self.slices = slices
        self._occupancy = slices.slices["occupancy"]
        self._k = slices.k if teammate_cells > 0 else 0
        start = slices.slices["neighbors"].start
        self._neighbors = slice(start, start + NEIGHBOR_SIZE * slices.k)
        self._offset, self._move = NEIGHBOR_FIELDS["offset"], NEIGHBOR_FIELDS["move"]
        self._present = NEIGHBOR_FIELDS["present"]
        self._scale = np.float32(neighbor_range)
        self._step = np.float32(step)
        # each move's end (26, 1, 3) cells, float32 as the learners' mask computes it
        self._ends = (ACTION_OFFSETS[MOVES] * step).astype(np.float32)[:, None, :]
        self._r2 = float(teammate_cells) * float(teammate_cells)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        allowed = np.ones((len(obs), N_ACTIONS), dtype=np.int8)
        blocked = obs[:, self._occupancy] > 0.5  # (M, 26)
        if self._k:
            blocked |= self._near_teammates(obs)
        allowed[:, MOVES] = ~blocked
        return allowed

    def _near_teammates(self, obs: np.ndarray) -> np.ndarray:
        """``(M, 26)`` bool: the moves that end within the radius of a listed teammate, at its
        position or that position plus its last move."""
        nb = obs[:, self._neighbors].reshape(len(obs), self._k, NEIGHBOR_SIZE)
        here = nb[:, :, self._offset] * self._scale  # (M, k, 3) cells
        points = np.concatenate((here, here + nb[:, :, self._move] * self._step), axis=1)
        present = nb[:, :, self._present] > 0.5  # (M, k)
        d = self._ends - points[:, None, :, :]  # (M, 26, 2k, 3)
        d2 = d * d
        near = d2[..., 0] + d2[..., 1] + d2[..., 2] < self._r2  # (M, 26, 2k)
        return (near & np.concatenate((present, present), axis=1)[:, None, :]).any(axis=-1)
