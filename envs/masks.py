"""The action mask a UAV's observation implies, in PettingZoo's convention.

:class:`InspectionEnv` hands it out as ``infos[agent]["action_mask"]`` at every reset and step:
an ``int8`` array over the 27 actions, 1 = allowed, 0 = ruled out (what gymnasium's
``Discrete.sample(mask)``, sb3-contrib's ``MaskablePPO`` and TorchRL's ``ActionMask``
transform read). Hover is always allowed. A move is ruled out when

- the ``occupancy`` slice marks the cell it goes to blocked (within ``uavs.radius + 0.5 +
  sensing.occupancy_margin`` of an obstacle, or outside the world), or
- it ends within ``sensing.teammate_mask_cells`` of a teammate the ``neighbors`` slice lists,
  at the teammate's position or where its last move takes it next.

Both are read from the observation's named slices only (what the UAV senses), so any learner
that sees the observation sees the same safety layer; fleet's own learners rule out the same
moves (``fleet.policy.action_mask``, by their ``mask_blocked`` / ``mask_teammates``), in
float32 as here.
"""

from __future__ import annotations

import numpy as np

from .kinematics import ACTION_OFFSETS, HOVER, N_ACTIONS
from .sensing import NEIGHBOR_FIELDS, NEIGHBOR_SIZE, ObsSlices

#: the 26 moves, in action order (hover left out): the columns of ``occupancy``
MOVES = np.array([a for a in range(N_ACTIONS) if a != HOVER])
_ONES = np.ones(3, dtype=np.float32)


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
        teammate_cells: float,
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
        # each move's end in cells, float32 as the learners' mask computes it: 3 x (26, 1)
        self._ends_by_axis = tuple((ACTION_OFFSETS[MOVES] * step).astype(np.float32).T[:, :, None])
        self._r2 = float(teammate_cells) * float(teammate_cells)
        # a teammate farther than this on some axis can block no move: a move ends at most
        # sqrt(3) step away, and the teammate's own move takes it at most as far (in units of
        # the observed offsets, neighbor_range cells)
        reach = float(teammate_cells) + 2.0 * np.sqrt(3.0) * float(step) + 0.01
        self._reach2 = (reach / float(neighbor_range)) ** 2
        # the columns of the teammates' offsets (k x 3), then of their present flags (k)
        first = self._neighbors.start
        blocks = first + NEIGHBOR_SIZE * np.arange(slices.k)
        offset = [b + c for b in blocks for c in range(self._offset.start, self._offset.stop)]
        self._listed = np.array(offset + list(blocks + self._present))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        m = len(obs)
        allowed = np.empty((m, N_ACTIONS), dtype=bool)
        occupancy = obs[:, self._occupancy]  # column j: move MOVES[j]
        np.less_equal(occupancy[:, :HOVER], 0.5, out=allowed[:, :HOVER])
        allowed[:, HOVER] = True
        np.less_equal(occupancy[:, HOVER:], 0.5, out=allowed[:, HOVER + 1 :])
        near = self._near_teammates(obs) if self._k else None
        if near is not None:
            allowed[:, :HOVER] &= ~near[:, :HOVER]
            allowed[:, HOVER + 1 :] &= ~near[:, HOVER:]
        return allowed.view(np.int8)

    def _near_teammates(self, obs: np.ndarray) -> np.ndarray | None:
        """``(M, 26)`` bool: the moves that end within the radius of a listed teammate, at its
        position or that position plus its last move; None where no listed teammate is near
        enough to rule out any."""
        m = len(obs)
        listed = obs.take(self._listed, axis=1)  # (M, 4k): offsets (3k), present (k); one copy
        offsets = listed[:, : 3 * self._k].reshape(m, self._k, 3)  # / neighbor_range
        present = listed[:, 3 * self._k :] > 0.5  # (M, k)
        square = (offsets * offsets).reshape(-1, 3) @ _ONES  # (M k,) squared offsets
        if not ((square < self._reach2) & present.ravel()).any():
            return None
        nb = obs[:, self._neighbors].reshape(m, self._k, NEIGHBOR_SIZE)
        here = offsets * self._scale  # (M, k, 3) cells
        points = np.concatenate((here, here + nb[:, :, self._move] * self._step), axis=1)
        px, py, pz = points.reshape(-1, 3).T  # each (M 2k,): coordinate-major, long loops
        ex, ey, ez = self._ends_by_axis  # each (26, 1)
        dx, dy, dz = ex - px, ey - py, ez - pz  # (26, M 2k)
        near = (dx * dx + dy * dy + dz * dz < self._r2).reshape(len(MOVES), m, 2 * self._k)
        return (near & np.concatenate((present, present), axis=1)).any(axis=-1).T
