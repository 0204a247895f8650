"""Observations: a fixed-size, normalised vector per UAV with named slices.

Every entry lies in [-1, 1]. The layout (in order, see :class:`ObsSlices`):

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
                           (centre within ``radius + 0.5 + sensing.occupancy_margin`` of
                           an obstacle, or outside the world)
neighbors            8 k   for the k nearest other UAVs (nearest first), 8 values each
                           (:data:`NEIGHBOR_FIELDS`): offset / neighbor_range (3), its last
                           commanded move (3, in {-1, 0, 1}), 1 when it flies to the same
                           point as this UAV (never for a spare, which has no point), 1
                           when present (0 padding);
                           k = min(sensing.neighbors, N - 1)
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
_ONE, _MINUS_ONE = np.array(1.0), np.array(-1.0)  # 0-d: faster than Python floats in ufuncs
_FAR = 1.0e9  # a coordinate far outside any plant (see OccupancySensor)
# the values of one neighbour in the ``neighbors`` slice, in order
NEIGHBOR_FIELDS = {"offset": slice(0, 3), "move": slice(3, 6), "same_target": 6, "present": 7}
NEIGHBOR_SIZE = 8


@dataclass(frozen=True)
class ObsSlices:
    """Names and sizes of the observation's slices for a fleet that lists ``k`` neighbours."""

    k: int

    @cached_property
    def sizes(self) -> dict[str, int]:
        return {
            "position": 3, "last_move": 3, "target_vector": 3, "target_local": 3,
            "target_distance": 1, "battery": 1, "wind": 3, "clearance": 1,
            "clearance_direction": 3, "rays": 26, "occupancy": 26,
            "neighbors": NEIGHBOR_SIZE * self.k,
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
    """Everything the observation is made from, for the M observing UAVs at once."""

    head: np.ndarray  # (M, 21) raw: p, last move, delta, delta, |delta|, battery, wind,
    #                   clearance, clearance direction (delta = target - p)
    positions: np.ndarray  # (M, 3)
    inside: bool  # every one of positions lies in the world
    targets_left: float
    time_frac: float
    fleet: np.ndarray  # (N, 3) every UAV's position
    fleet_alive: np.ndarray  # (N,) bool: who still flies (and can be a neighbour)
    fleet_moves: np.ndarray  # (N, 3) every UAV's last commanded move (offsets in {-1, 0, 1})
    fleet_goals: np.ndarray  # (N,) int: the target each UAV flies to (a spare: a code < 0 of
    #                           its own, so that no two spares share a target)
    rows: np.ndarray  # (M,) int: the observers' indices in the fleet


class OccupancySensor:
    """Occupancy of the 26 neighbouring cells and the 26 range rays, from the clearance grid
    rasterised at reset.

    A cell is blocked when its centre is within ``radius + 0.5 + margin`` of an obstacle; the
    grid is padded with blocked cells so that anything outside the world reads as blocked too.

    Every sample point is ``p + o`` for a fixed offset ``o``, and a cell index is separable
    per axis: ``floor(p_c + o_c)``. The offsets' coordinates take few distinct values (57 for
    8-cell rays), so each step floors ``3 × 57`` numbers per UAV instead of ``3 × 235`` and
    gathers the flat cell indices from them.
    """

    def __init__(
        self,
        grid: ClearanceGrid,
        radius: float,
        step: float,
        ray_range: int = 8,
        margin: float = 0.0,
    ) -> None:
        # wide enough that every sample of a UAV inside the world falls in the array
        pad = int(np.ceil(step)) + ray_range + 2
        blocked = np.pad(grid.dist < radius + 0.5 + margin, pad, constant_values=True)
        self._flat = blocked.ravel()
        self._ray_range = ray_range
        self._inv_range = np.array(1.0 / ray_range)
        unit = NEIGHBOR_OFFSETS / np.linalg.norm(NEIGHBOR_OFFSETS, axis=1, keepdims=True)
        reach = np.arange(1, ray_range + 1, dtype=float)
        rays = (unit[:, None, :] * reach[None, :, None]).reshape(-1, 3)  # (26 R, 3)
        points = np.concatenate((rays, NEIGHBOR_OFFSETS * step))  # (26 R + 26, 3)
        values = np.unique(points)  # (M,) distinct coordinates
        m = len(values)
        # padded cell index = floor(p + value); column M is far below the array: a sample
        # there has a negative flat index, which the clipped read turns into the blocked
        # padded corner (one such "always blocked" sample ends each ray)
        self._values = np.append(values + pad, -_FAR)
        col = np.searchsorted(values, points)  # (P, 3) columns into the per-axis table
        ray_cols = np.concatenate(
            (col[: 26 * ray_range].reshape(26, ray_range, 3), np.full((26, 1, 3), m)), axis=1
        ).reshape(-1, 3)
        cols = np.concatenate((ray_cols, col[26 * ray_range :]))  # (P, 3), P = 26 (R + 2)
        # columns into a UAV's table (3, M + 1) raveled: x columns, then y, then z
        self._cols = (cols + np.arange(3) * (m + 1)).T.ravel()  # (3 P,)
        self._n_samples = len(cols)
        self._strides = np.array([[blocked.shape[1] * blocked.shape[2]], [blocked.shape[2]], [1.0]])
        # clamping (UAVs outside the world) keeps column M far below
        self._low = np.append(np.zeros(m), -np.inf)
        self._high = (np.asarray(blocked.shape, dtype=float) - 1)[:, None] + np.append(
            np.zeros(m), np.inf
        )  # (3, M + 1)

    def sense(self, positions: np.ndarray, inside: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Rays (N, 26) and occupancy (N, 26) at ``positions`` (N, 3), see :meth:`rays` and
        :meth:`__call__`; ``inside``: every position lies in the world."""
        n, r = len(positions), self._ray_range
        blocked = self._blocked(positions, inside)
        first = blocked[:, : 26 * (r + 1)].reshape(n, 26, r + 1).argmax(axis=2)
        return first * self._inv_range, blocked[:, 26 * (r + 1) :]

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        """(N, 26) bool: where the neighbouring cell in each direction is blocked."""
        return self.sense(positions)[1]

    def rays(self, positions: np.ndarray) -> np.ndarray:
        """(N, 26): free samples (one per cell of distance) along each unit direction before
        the first blocked one, up to ``ray_range``, divided by it (1.0: clear that far)."""
        return self.sense(positions)[0]

    def _blocked(self, positions: np.ndarray, inside: bool = False) -> np.ndarray:
        """(N, P) bool: whether the cell holding each sample point is blocked."""
        n = len(positions)
        cells = np.floor(positions[:, :, None] + self._values)  # (N, 3, M + 1)
        if not inside:  # far outside: still a padded (blocked) cell
            cells = np.minimum(np.maximum(cells, self._low), self._high)
        table = (cells * self._strides).reshape(n, -1)  # exact: integers below 2**53
        per_axis = table.take(self._cols, axis=1).reshape(n, 3, self._n_samples)
        flat = (per_axis[:, 0] + per_axis[:, 1] + per_axis[:, 2]).astype(np.intp)
        return self._flat.take(flat, mode="clip")


def neighbor_features(
    positions: np.ndarray,
    alive: np.ndarray,
    k: int,
    scale: float,
    rows: np.ndarray | None = None,
    moves: np.ndarray | None = None,
    goals: np.ndarray | None = None,
) -> np.ndarray:
    """(M, 8k): for the UAVs ``rows`` (M,) (default: all N), the k nearest other alive UAVs of
    ``positions`` (N, 3) (ties: lower index first), each as :data:`NEIGHBOR_FIELDS`: offset
    (scaled, clipped), last move (``moves`` (N, 3), zeros when None), same target (``goals``
    (N,) int codes: equal codes share a target, so give each spare a code of its own; none when
    None) and presence."""
    rows = np.arange(len(positions)) if rows is None else np.asarray(rows)
    n = len(rows)
    out = np.zeros((n, k, NEIGHBOR_SIZE), dtype=np.float32)
    others = alive.nonzero()[0]  # candidates, in index order
    if k == 0 or len(others) == 0:
        return out.reshape(n, NEIGHBOR_SIZE * k)
    candidates, observers = positions.take(others, axis=0), positions.take(rows, axis=0)
    diff = candidates[None, :, :] - observers[:, None, :]  # [i, j] = p_others[j] - p_rows[i]
    dist2 = np.einsum("ijc,ijc->ij", diff, diff)
    dist2[rows[:, None] == others[None, :]] = np.inf  # itself
    order = np.argsort(dist2, axis=1, kind="stable")[:, :k]  # nearest first, ties by index
    m = order.shape[1]  # fewer than k candidates: the rest stays absent (zeros)
    picked = others.take(order)  # (M, m) fleet indices of the neighbours
    near = out[:, :m]
    offs = candidates.take(order, axis=0) - observers[:, None, :]
    near[:, :, :3] = np.minimum(np.maximum(offs * (1.0 / scale), _MINUS_ONE), _ONE)
    if moves is not None:
        near[:, :, 3:6] = moves.take(picked, axis=0)
    if goals is not None:
        near[:, :, 6] = goals.take(picked) == goals.take(rows)[:, None]
    near[:, :, 7] = 1.0
    if len(others) <= k:  # an observer may have fewer than k others: itself is no neighbour
        itself = picked == rows[:, None]
        near[itself] = 0.0
    return out.reshape(n, NEIGHBOR_SIZE * k)


def head_affine(
    bounds: np.ndarray, capacity: float, clearance_range: float
) -> tuple[np.ndarray, np.ndarray]:
    """Scale and offset (21,) that turn the raw head of :class:`Sensed` into the slices
    position … clearance_direction (before clipping to [-1, 1])."""
    b = np.asarray(bounds, dtype=float)
    scale = np.concatenate(
        (
            2.0 / b,
            np.ones(3),
            1.0 / b,
            np.full(3, 1.0 / LOCAL_SCALE),
            [1.0 / np.sqrt(b @ b), 1.0 / capacity],
            np.full(3, 1.0 / WIND_SCALE_KMH),
            [1.0 / clearance_range],
            np.ones(3),
        )
    )
    offset = np.zeros(21)
    offset[:3] = -1.0
    return scale, offset


def observe(
    s: Sensed,
    layout: ObsSlices,
    occupancy: OccupancySensor,
    affine: tuple[np.ndarray, np.ndarray],
    neighbor_range: float,
) -> np.ndarray:
    """Observation matrix (M, layout.dim) float32; ``affine``: :func:`head_affine`.

    Adjacent slices are written together (one affine map, one clip) to keep the per-step cost
    low.
    """
    obs = np.empty((len(s.head), layout.dim), dtype=np.float32)
    sl = layout.slices
    scale, offset = affine
    obs[:, : sl["clearance_direction"].stop] = np.minimum(
        np.maximum(s.head * scale + offset, _MINUS_ONE), _ONE
    )
    obs[:, sl["rays"]], obs[:, sl["occupancy"]] = occupancy.sense(s.positions, s.inside)
    if layout.k:
        obs[:, sl["neighbors"]] = neighbor_features(
            s.fleet, s.fleet_alive, layout.k, neighbor_range, s.rows, s.fleet_moves, s.fleet_goals
        )
    obs[:, sl["targets_left"].start :] = (s.targets_left, s.time_frac)  # the last two slices
    return obs
