"""Observations: a fixed-size, normalised vector per UAV with named slices.

Every entry lies in [-1, 1]. The layout (in order, see :class:`ObsLayout`):

===================  ====  ==========================================================
slice                size  meaning
===================  ====  ==========================================================
position             3     own position, ``2 p / bounds - 1``
last_move            3     last commanded move, offsets in {-1, 0, 1}
target_vector        3     ``(target - p) / bounds``, clipped
target_local         3     ``(target - p) / LOCAL_SCALE``, clipped (fine resolution near it)
target_distance      1     ``|target - p| / world diagonal``
battery              1     remaining charge / capacity
wind                 3     wind at the UAV / ``WIND_SCALE_KMH``, clipped
clearance            1     distance to the nearest obstacle / sensor range (1 = nothing near)
clearance_direction  3     unit vector towards that obstacle (0 when out of range)
rays                 26    along each of the 26 directions (unit steps), the free cells before
                           the first blocked one / ``ray_range``: 1 = clear that far
occupancy            26    1 where the neighbouring cell ``p + step * offset`` is blocked
                           (within ``radius + 0.5`` of an obstacle, or outside the world)
neighbors            4 k   for the k nearest other UAVs: offset / neighbor_range (3) and
                           1 when present (0 padding); k = min(sensing.neighbors, N - 1)
targets_left         1     fraction of the targets not yet inspected
time                 1     fraction of the step limit used
===================  ====  ==========================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .geometry import ClearanceGrid
from .kinematics import ACTION_OFFSETS, HOVER

LOCAL_SCALE = 8.0
WIND_SCALE_KMH = 60.0
NEIGHBOR_OFFSETS = np.delete(ACTION_OFFSETS, HOVER, axis=0)  # (26, 3)


@dataclass(frozen=True)
class ObsLayout:
    """Names and sizes of the observation's slices for a fleet that lists ``k`` neighbours."""

    k: int

    @cached_property
    def sizes(self) -> dict[str, int]:
        return {
            "position": 3, "last_move": 3, "target_vector": 3, "target_local": 3,
            "target_distance": 1, "battery": 1, "wind": 3, "clearance": 1,
            "clearance_direction": 3, "rays": 26, "occupancy": 26, "neighbors": 4 * self.k,
            "targets_left": 1, "time": 1,
        }  # fmt: skip

    @cached_property
    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, size in self.sizes.items():
            out[name] = slice(start, start + size)
            start += size
        return out

    @property
    def dim(self) -> int:
        return sum(self.sizes.values())


@dataclass
class Sensed:
    """Everything the observation is made from, all agents at once."""

    positions: np.ndarray  # (N, 3)
    last_offsets: np.ndarray  # (N, 3)
    targets: np.ndarray  # (N, 3) each UAV's current target
    battery_frac: np.ndarray  # (N,)
    wind_kmh: np.ndarray  # (N, 3)
    clearance: np.ndarray  # (N,) cells, capped at range
    clearance_dir: np.ndarray  # (N, 3)
    alive: np.ndarray  # (N,) bool
    targets_left: float
    time_frac: float


class OccupancySensor:
    """Occupancy of the 26 neighbouring cells, from the clearance grid rasterised at reset.

    A cell is blocked when its centre is within ``radius + 0.5`` of an obstacle; the grid is
    padded with blocked cells so that anything outside the world reads as blocked too.
    """

    def __init__(self, grid: ClearanceGrid, radius: float, step: float,
                 ray_range: int = 8) -> None:
        pad = int(np.ceil(step)) + 2
        blocked = np.pad(grid.dist < radius + 0.5, pad, constant_values=True)
        self._flat = blocked.ravel()
        self._pad = pad
        # float strides: the flat index is one BLAS matmul (exact: indices stay far below 2**53)
        self._strides = np.array([blocked.shape[1] * blocked.shape[2], blocked.shape[2], 1.0])
        self._offsets = NEIGHBOR_OFFSETS * step  # (26, 3)
        self._limit = np.asarray(blocked.shape, dtype=float) - 1.0
        unit = NEIGHBOR_OFFSETS / np.linalg.norm(NEIGHBOR_OFFSETS, axis=1, keepdims=True)
        reach = np.arange(1, ray_range + 1, dtype=float)
        self._ray_points = unit[:, None, :] * reach[None, :, None]  # (26, R, 3)
        self._ray_range = ray_range

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        """(N, 26) float32: 1 where the neighbouring cell in each direction is blocked."""
        return self._blocked(positions[:, None, :] + self._offsets[None])

    def rays(self, positions: np.ndarray) -> np.ndarray:
        """(N, 26): free samples (one per cell of distance) along each unit direction before
        the first blocked one, up to ``ray_range``, divided by it (1.0: clear that far)."""
        n = len(positions)
        hit = np.ones((n, 26, self._ray_range + 1), dtype=bool)  # last column: "nothing hit"
        hit[..., :-1] = self._blocked(positions[:, None, None, :] + self._ray_points[None])
        return hit.argmax(axis=2) * (1.0 / self._ray_range)

    def _blocked(self, pts: np.ndarray) -> np.ndarray:
        cells = np.floor(pts)
        cells += self._pad
        np.maximum(cells, 0.0, out=cells)  # far outside the world: still a padded (blocked) cell
        np.minimum(cells, self._limit, out=cells)
        return self._flat[(cells @ self._strides).astype(np.intp)]


def neighbor_features(positions: np.ndarray, alive: np.ndarray, k: int,
                      scale: float) -> np.ndarray:
    """(N, 4k): offsets to the k nearest other alive UAVs (scaled, clipped) and presence."""
    n = len(positions)
    out = np.zeros((n, k, 4), dtype=np.float32)
    if k == 0:
        return out.reshape(n, 0)
    diff = positions[None, :, :] - positions[:, None, :]  # [i, j] = p_j - p_i
    dist = np.linalg.norm(diff, axis=2)
    dist[:, ~alive] = np.inf
    np.fill_diagonal(dist, np.inf)
    order = np.argsort(dist, axis=1, kind="stable")[:, :k]
    near_d = np.take_along_axis(dist, order, axis=1)
    present = np.isfinite(near_d)
    offs = np.take_along_axis(diff, order[..., None], axis=1)
    out[..., :3] = np.where(present[..., None], np.clip(offs / scale, -1, 1), 0.0)
    out[..., 3] = present
    return out.reshape(n, 4 * k)


def _clip1(x: np.ndarray) -> np.ndarray:
    return np.minimum(np.maximum(x, -1.0), 1.0)


def observe(s: Sensed, layout: ObsLayout, occupancy: OccupancySensor, bounds: np.ndarray,
            clearance_range: float, neighbor_range: float) -> np.ndarray:
    """Observation matrix (N, layout.dim) float32.

    Adjacent slices are written together (one clip, one copy) to keep the per-step cost low.
    """
    n = len(s.positions)
    obs = np.empty((n, layout.dim), dtype=np.float32)
    sl = layout.slices
    delta = s.targets - s.positions
    dist = np.sqrt(np.einsum("nc,nc->n", delta, delta))
    head = np.concatenate(  # position, last_move, target_vector, target_local
        (2.0 * s.positions / bounds - 1.0, s.last_offsets, delta / bounds,
         delta * (1.0 / LOCAL_SCALE)), axis=1)
    obs[:, : sl["target_local"].stop] = _clip1(head)
    obs[:, sl["target_distance"].start] = dist * (1.0 / np.sqrt(bounds @ bounds))
    obs[:, sl["battery"].start] = s.battery_frac
    obs[:, sl["wind"]] = _clip1(s.wind_kmh * (1.0 / WIND_SCALE_KMH))
    obs[:, sl["clearance"].start] = s.clearance * (1.0 / clearance_range)
    obs[:, sl["clearance_direction"]] = s.clearance_dir
    obs[:, sl["rays"]] = occupancy.rays(s.positions)
    obs[:, sl["occupancy"]] = occupancy(s.positions)
    if layout.k:
        obs[:, sl["neighbors"]] = neighbor_features(s.positions, s.alive, layout.k,
                                                    neighbor_range)
    obs[:, sl["targets_left"].start] = s.targets_left
    obs[:, sl["time"].start] = s.time_frac
    return obs
