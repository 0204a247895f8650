"""Exact collision checks and the clearance sensor, with python-fcl.

Obstacles live in one broadphase manager built at reset. Each UAV is a capsule in a second
manager, updated every step to the volume its sphere *swept* during the step (a capsule from
the old to the new position with the UAV's radius), so a fast UAV cannot tunnel through a thin
power line. UAV–UAV contacts use the same swept capsules (conservative: two UAVs that pass the
same point in the same step crash).

Two exact filters keep FCL's work to the UAVs that can touch something:

- with the episode's clearance grid (exact distances at cell centres, 1-Lipschitz), a move
  ``a -> b`` of length ``L`` whose cells both read more than ``radius + L/2 + sqrt(3)/2``
  cannot touch an obstacle; two moves whose midpoints are more than ``L_i/2 + L_j/2 + 2 radius``
  apart cannot touch each other. Such a UAV's capsule stays parked out of the way, and when
  every capsule is parked FCL is not asked at all (the common step: UAVs fly clear);
- the clearance sensor is an FCL distance query (``fcl.distance``) from each UAV's sphere to
  the obstacles whose bounding boxes are within the sensor range, nearest box first, stopping
  once the next box is farther than the distance found.
"""

from __future__ import annotations

import math

import fcl
import numpy as np

from .geometry import ClearanceGrid, Obstacle

HALF_DIAGONAL = math.sqrt(3.0) / 2.0  # farthest a point lies from its cell's centre
_MARGIN = 1e-4  # the filters err this much on the side of asking FCL (float32 grid rounding)
_ZERO = np.array(0.0)
_HALF = np.array(0.5)  # 0-d constants: faster than Python floats in ufuncs on small arrays
_PARKED = np.array([-1.0e4, -1.0e4, -1.0e4])  # where finished UAVs are kept out of the way
_IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])
_FLIP_Q = np.array([0.0, 1.0, 0.0, 0.0])


def _quat_z_to(dx: float, dy: float, dz: float, length: float) -> np.ndarray:
    """Quaternion (w, x, y, z) turning +z onto the direction (dx, dy, dz) of ``length``."""
    if length < 1e-12:
        return _IDENTITY_Q
    w = 1.0 + dz / length
    if w < 1e-9:
        return _FLIP_Q
    qx, qy = -dy / length, dx / length
    n = math.sqrt(w * w + qx * qx + qy * qy)
    return np.array((w / n, qx / n, qy / n, 0.0))


def _towards_obstacle(p: list[float], nearest) -> tuple[float, float, float]:
    """Unit vector from ``p`` to the obstacle's nearest point: of FCL's two nearest points,
    the obstacle's is the one off the sensing sphere's surface (the farther from ``p``)."""
    best, best_d2 = (0.0, 0.0, 0.0), -1.0
    px, py, pz = p
    for q in nearest:
        qx, qy, qz = q.tolist()  # Python floats: cheaper arithmetic than numpy scalars
        v = (qx - px, qy - py, qz - pz)
        d2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
        if d2 > best_d2:
            best, best_d2 = v, d2
    if best_d2 <= 1e-18:
        return (0.0, 0.0, 0.0)
    inv = 1.0 / math.sqrt(best_d2)
    return (best[0] * inv, best[1] * inv, best[2] * inv)


class _CellLookup:
    """Flat indices of the unit cells holding points, into the clearance grid (``grid.dist``
    raveled, no copy), and what the grid and a sensing mask read there.

    Outside the world the clearance reads ``-inf`` (no bound: ask FCL). A caller that knows
    every point that matters is in the world skips that check (``inside``): the others get an
    arbitrary cell (reads use ``take(mode="clip")``)."""

    def __init__(self, grid: ClearanceGrid) -> None:
        shape = grid.dist.shape
        self.shape = shape
        self.dist = grid.dist.ravel()  # float32, as the grid
        self._strides = np.array([shape[1] * shape[2], shape[2], 1.0])
        self._top = np.asarray(shape, dtype=float) - 1.0

    def cells(self, points: np.ndarray, clamp: bool = True) -> np.ndarray:
        """(M,) flat cell index of each point (M, 3), clamped into the world (``clamp=False``:
        the index of a point outside the world is meaningless)."""
        cells = np.floor(points)
        if clamp:
            cells = np.minimum(np.maximum(cells, _ZERO), self._top)
        return (cells @ self._strides).astype(np.intp)

    def clearance(self, points: np.ndarray, inside: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Flat cells (M,) of ``points`` (M, 3) and the clearance there (``-inf`` outside the
        world); ``inside``: only the points in the world matter (see the class docstring)."""
        if inside:
            cells = self.cells(points, clamp=False)
            return cells, self.dist.take(cells, mode="clip")
        floor = np.floor(points)
        out = ((floor < _ZERO) | (floor > self._top)).any(axis=1)
        cells = self.cells(points)
        return cells, np.where(out, -np.inf, self.dist.take(cells))


def _sensing_mask(
    shape: tuple[int, int, int], lo: np.ndarray, hi: np.ndarray, reach: float
) -> np.ndarray:
    """Flat (X·Y·Z,) bool: cells holding a point within ``reach`` of an obstacle's bounding
    box ``lo``..``hi`` (every such cell is True; some farther ones are too)."""
    mask = np.zeros(shape, dtype=bool)
    top = np.asarray(shape)
    for a, b in zip(lo, hi, strict=True):
        i0 = np.clip(np.floor(a - reach).astype(int), 0, top)
        i1 = np.clip(np.floor(b + reach).astype(int) + 1, 0, top)
        mask[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]] = True
    return mask.ravel()


class CollisionWorld:
    """FCL scene of one episode: obstacles (static) and ``n`` UAV spheres of ``radius``.

    ``grid``: the episode's clearance grid, for the exact filter above (without it every
    active UAV's capsule is placed every step)."""

    def __init__(
        self, obstacles: list[Obstacle], n: int, radius: float, grid: ClearanceGrid | None = None
    ) -> None:
        self.radius = radius
        self._cells = _CellLookup(grid) if grid is not None else None
        self._sensing: tuple[float, np.ndarray] | None = None  # (reach, _sensing_mask)
        self._placed = np.zeros(n, dtype=bool)  # capsules not parked
        self._n_placed = 0
        # the last move's end: (points, their cells, the clearance there), reused by the
        # next move (it starts there) and by the clearance sensor (it senses there)
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._near_uav = np.array(2.0 * radius + _MARGIN)
        self._near_obstacle = np.array(radius + _MARGIN + HALF_DIAGONAL)
        self._obstacle_objs = [o.fcl_object() for o in obstacles]
        self._obstacles = fcl.DynamicAABBTreeCollisionManager()
        if self._obstacle_objs:
            self._obstacles.registerObjects(self._obstacle_objs)
        self._obstacles.setup()
        boxes = [o.aabb() for o in obstacles]
        self._aabb_lo = np.array([b[0] for b in boxes]).reshape(-1, 3)
        self._aabb_hi = np.array([b[1] for b in boxes]).reshape(-1, 3)
        # obstacles whose nearest point is FCL's only world one (BVH models: Obstacle.fcl_bvh)
        self._own_point_only = [o.fcl_bvh for o in obstacles]
        self._capsules = [fcl.Capsule(radius, 0.0) for _ in range(n)]
        self._uav_objs = [
            fcl.CollisionObject(g, fcl.Transform(_PARKED + 10.0 * i))
            for i, g in enumerate(self._capsules)
        ]
        self._uav_index = {id(g): i for i, g in enumerate(self._capsules)}
        self._uavs = fcl.DynamicAABBTreeCollisionManager()
        self._uavs.registerObjects(self._uav_objs)
        self._uavs.setup()
        sphere_geoms = [fcl.Sphere(radius) for _ in range(n)]
        self._spheres = [fcl.CollisionObject(g, fcl.Transform()) for g in sphere_geoms]
        self._geoms = (self._capsules, sphere_geoms)  # keep the geometries alive
        self._request = fcl.CollisionRequest(num_max_contacts=100_000)
        self._dist_request = fcl.DistanceRequest(
            enable_nearest_points=True, enable_signed_distance=True
        )

    # -------------------------------------------------------------- swept volumes
    def sweep(
        self, start: np.ndarray, end: np.ndarray, active: np.ndarray, inside: bool = False
    ) -> bool:
        """Place each active UAV's capsule over its move ``start`` -> ``end`` (N, 3), where
        it can touch something (see the module docstring); park the others. ``inside``: every
        active UAV's move ends in the world (the lookups skip that check). Whether any capsule
        is placed (else nothing can touch)."""
        needed = active
        if self._cells is not None:
            needed = active & self._may_touch(start, end, active, inside)
        change = needed | self._placed
        if not change.any():
            return False
        rows = change.nonzero()[0].tolist()
        a_all, b_all = start.tolist(), end.tolist()
        for i, on in zip(rows, needed[rows].tolist(), strict=True):
            geom, obj = self._capsules[i], self._uav_objs[i]
            if not on:
                geom.lz = 0.0
                geom.computeLocalAABB()
                obj.setTransform(fcl.Transform(_PARKED + 10.0 * i))
                continue
            (ax, ay, az), (bx, by, bz) = a_all[i], b_all[i]
            dx, dy, dz = bx - ax, by - ay, bz - az
            length = math.sqrt(dx * dx + dy * dy + dz * dz)
            geom.lz = length
            geom.computeLocalAABB()
            obj.setQuatRotation(_quat_z_to(dx, dy, dz, length))
            obj.setTranslation(np.array(((ax + bx) * 0.5, (ay + by) * 0.5, (az + bz) * 0.5)))
        self._placed = needed.copy()
        self._n_placed = np.count_nonzero(needed)
        self._uavs.update()
        return self._n_placed > 0

    def _may_touch(
        self, start: np.ndarray, end: np.ndarray, active: np.ndarray, inside: bool = False
    ) -> np.ndarray:
        """(N,) bool: the move may touch an obstacle or another active UAV's move (exact
        bounds, see the module docstring; True wherever the bounds cannot tell)."""
        lookup = self._cells
        delta = end - start
        half = np.sqrt(np.vecdot(delta, delta)) * _HALF  # bounds only: the margin covers
        last = self._last  # a step starts where the last one ended: reuse that lookup
        reuse = last is not None and last[0] is start
        at_start = last[2] if reuse else lookup.clearance(start)[1]
        cells, at_end = lookup.clearance(end, inside)
        self._last = (end, cells, at_end)
        near = np.minimum(at_start, at_end) - half <= self._near_obstacle
        rows = active.nonzero()[0]
        if len(rows) == len(active):
            rows = slice(None)
        elif len(rows) < 2:
            return near
        if len(active) > 1:  # pairs of active UAVs whose moves may touch
            if isinstance(rows, slice):
                mid = (start + end) * _HALF
            else:
                mid = (start.take(rows, axis=0) + end.take(rows, axis=0)) * _HALF
            diff = mid[:, None, :] - mid[None, :, :]
            reach = half[rows]
            gap = np.sqrt(np.vecdot(diff, diff)) - reach[:, None] - reach[None, :]
            # a move is always "close" to itself (gap -2 reach): another makes it 2 or more
            pair = (gap <= self._near_uav).sum(axis=1) > 1
            if pair.any():
                near[rows] |= pair
        return near

    def hits_obstacles(self) -> np.ndarray:
        """(N,) bool: the swept capsule touches an obstacle."""
        hit = np.zeros(len(self._capsules), dtype=bool)
        if not self._obstacle_objs or self._n_placed == 0:
            return hit
        data = fcl.CollisionData(request=self._request)
        self._uavs.collide(self._obstacles, data, fcl.defaultCollisionCallback)
        for contact in data.result.contacts:
            for geom in (contact.o1, contact.o2):
                i = self._uav_index.get(id(geom))
                if i is not None:
                    hit[i] = True
        return hit

    def hits_uavs(self) -> np.ndarray:
        """(N,) bool: the swept capsule touches another UAV's."""
        hit = np.zeros(len(self._capsules), dtype=bool)
        if self._n_placed < 2:
            return hit
        data = fcl.CollisionData(request=self._request)
        self._uavs.collide(data, fcl.defaultCollisionCallback)
        for contact in data.result.contacts:
            for geom in (contact.o1, contact.o2):
                i = self._uav_index.get(id(geom))
                if i is not None:
                    hit[i] = True
        return hit

    # -------------------------------------------------------------- landing descents
    def descents_clear(self, points: np.ndarray, floor: float) -> np.ndarray:
        """(M,) bool: the UAV's sphere comes straight down from each of ``points`` (M, 3) to the
        height ``floor`` (its centre's lowest, the ground plus its radius) without touching an
        obstacle: the capsule it sweeps, checked with FCL against every obstacle."""
        clear = np.ones(len(points), dtype=bool)
        if not self._obstacle_objs:
            return clear
        for i, (x, y, z) in enumerate(np.asarray(points, dtype=float).tolist()):
            length = max(z - floor, 0.0)
            obj = fcl.CollisionObject(
                fcl.Capsule(self.radius, length),  # along z, centred on its transform
                fcl.Transform(np.array((x, y, floor + 0.5 * length))),
            )
            data = fcl.CollisionData(request=fcl.CollisionRequest())
            self._obstacles.collide(obj, data, fcl.defaultCollisionCallback)
            clear[i] = not data.result.is_collision
        return clear

    # -------------------------------------------------------------- clearance sensor
    def clearance(
        self,
        positions: np.ndarray,
        active: np.ndarray,
        max_range: float,
        live: list[int] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Distance (N,) from each UAV's surface to the nearest obstacle, capped at
        ``max_range``, and the unit direction (N, 3) towards it (zero when out of range);
        ``live``: the indices where ``active`` is True, when already known."""
        n = len(positions)
        which = active.nonzero()[0].tolist() if live is None else live
        if self._obstacle_objs and which:
            which = self._in_reach(positions, which, max_range + self.radius)
        dist = np.array([max_range] * n)
        direction = np.zeros((n, 3))
        if not self._obstacle_objs or not which:
            return dist, direction
        at = (positions if len(which) == n else positions.take(which, axis=0))[:, None]
        gap = np.maximum(np.maximum(self._aabb_lo - at, at - self._aabb_hi), _ZERO)
        box2 = np.vecdot(gap, gap)  # squared lower bounds of the centre's distance to each box
        rows, cols = (box2 < (max_range + self.radius) ** 2).nonzero()
        candidates: dict[int, list[tuple[float, int]]] = {}  # UAV -> [(bound², obstacle)]
        for r, j, b2 in zip(rows.tolist(), cols.tolist(), box2[rows, cols].tolist(), strict=True):
            candidates.setdefault(which[r], []).append((b2, j))
        pos = positions.tolist()
        seen, towards = [], []
        for i, boxes in candidates.items():
            boxes.sort()  # nearest box first
            found = self._nearest(i, positions[i], boxes)
            if found is not None and found[0] < max_range:
                d, result, j = found
                dist[i] = max(d, 0.0)
                nearest = result.nearest_points
                if self._own_point_only[j]:  # a BVH (mesh): FCL gives the sphere's point
                    nearest = nearest[:1]  # in the sphere's frame, use the obstacle's
                seen.append(i)
                towards.append(_towards_obstacle(pos[i], nearest))
        if seen:
            direction[seen] = towards
        return dist, direction

    def _in_reach(self, positions: np.ndarray, which: list[int], reach: float) -> list[int]:
        """The UAVs of ``which`` whose cell may hold a point within ``reach`` of an obstacle's
        bounding box (the others sense nothing in range)."""
        if self._cells is None:
            return which
        if self._sensing is None or self._sensing[0] != reach:
            self._sensing = (
                reach,
                _sensing_mask(self._cells.shape, self._aabb_lo, self._aabb_hi, reach),
            )
        last = self._last  # sensing where the last move ended: its cells are known
        cells = last[1] if last is not None and last[0] is positions else None
        if cells is None:
            cells = self._cells.cells(positions)
        near = self._sensing[1].take(cells, mode="clip").tolist()
        if len(which) == len(near):
            return [i for i, yes in enumerate(near) if yes]
        return [i for i in which if near[i]]

    def _nearest(
        self, i: int, position: np.ndarray, boxes: list[tuple[float, int]]
    ) -> tuple[float, fcl.DistanceResult, int] | None:
        """FCL distance from UAV ``i``'s sphere at ``position`` to the nearest obstacle, trying
        ``boxes`` (squared lower bound, obstacle) in order, nearest first."""
        found = None
        obj = self._spheres[i]
        for b2, j in boxes:
            if found is not None and math.sqrt(b2) - self.radius >= found[0]:
                break  # this box and every later one are farther than the distance found
            if found is None:
                obj.setTranslation(position)
            result = fcl.DistanceResult()
            d = fcl.distance(self._obstacle_objs[j], obj, self._dist_request, result)
            if found is None or d < found[0]:
                found = (d, result, j)
        return found
