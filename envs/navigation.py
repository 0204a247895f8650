"""Geodesic distance to a target: steps through the plant's free space, found by grid search.

:func:`geodesic_steps` runs a breadth-first search over the unit grid from a target's cell with
the 26 unit moves between neighbouring cells: ``steps[c]`` is the fewest such moves (a
distance in cells, whatever ``uavs.step`` is) from cell ``c`` to the target through
*certified free* cells (:func:`fleet.envs.layout.certified_free`). A blocked cell next to the
search gets its free neighbour's count + 1 (it does not pass the search on), so a UAV that
grazes an obstacle still reads a sensible value; cells the search never reaches read
``unreached`` (the largest count + 1).

Used by ``rewards.distance: geodesic``: the progress term of the reward counts cells gained
along the way around (or over) the buildings instead of straight through them, so a building
between the start and the target is no local optimum of the reward. The reward stays a
difference of one potential per step, so the best policy is the same (Ng, Harada and Russell,
1999); only the signal that leads to it changes.
"""

from __future__ import annotations

import numpy as np

UNSET = np.iinfo(np.int16).max


def _dilate(mask: np.ndarray) -> np.ndarray:
    """``mask`` grown by one cell in all 26 directions (separably, one axis at a time)."""
    for axis in range(3):
        grown = mask.copy()
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis], hi[axis] = slice(1, None), slice(None, -1)
        grown[tuple(lo)] |= mask[tuple(hi)]
        grown[tuple(hi)] |= mask[tuple(lo)]
        mask = grown
    return mask


def geodesic_steps(free: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(X, Y, Z) int16: 26-connected moves from each cell to the cell holding ``target`` (3,)
    through ``free`` cells (see the module docstring).

    Each round of the search works inside the box the search can have reached so far (the
    target's cell grown by one cell per round), which halves the work on a 100 x 100 x 22 plant.
    """
    shape = np.asarray(free.shape)
    steps = np.full(free.shape, UNSET, dtype=np.int16)
    cell = np.clip(np.floor(target).astype(int), 0, shape - 1)
    frontier = np.zeros(free.shape, dtype=bool)
    frontier[tuple(cell)] = True
    seen = frontier.copy()
    steps[tuple(cell)] = 0
    lo, hi = cell, cell + 1
    k = 0
    while True:
        k += 1
        lo, hi = np.maximum(lo - 1, 0), np.minimum(hi + 1, shape)
        box = tuple(slice(a, b) for a, b in zip(lo.tolist(), hi.tolist(), strict=True))
        new = _dilate(frontier[box])
        seen_box = seen[box]
        new &= ~seen_box
        if not new.any():
            break
        seen_box |= new
        np.copyto(steps[box], k, where=new)
        grown = new & free[box]
        frontier[box] = grown
        if not grown.any():
            k += 1
            break
    steps[steps == UNSET] = k  # unreached: one more than the largest count
    return steps


class GeodesicField:
    """Geodesic steps to each target of an episode, computed when first asked for."""

    def __init__(self, free: np.ndarray, targets: np.ndarray) -> None:
        self._free = free
        self._targets = targets
        self._fields: dict[int, np.ndarray] = {}
        self._limit = np.asarray(free.shape) - 1

    def field(self, k: int) -> np.ndarray:
        if k not in self._fields:
            self._fields[k] = geodesic_steps(self._free, self._targets[k])
        return self._fields[k]

    def __call__(self, positions: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """(N,) steps from each position (N, 3) to its goal target index (N,)."""
        cells = np.clip(np.floor(positions).astype(np.intp), 0, self._limit)
        out = np.empty(len(positions))
        for k in np.unique(goals).tolist():
            rows = goals == k
            c = cells[rows]
            out[rows] = self.field(k)[c[:, 0], c[:, 1], c[:, 2]]
        return out
