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
  apart cannot touch each other. Such a UAV's capsule stays parked out of the way (the
  filter runs when at least ``FILTER_MIN`` UAVs fly: for fewer, placing them all is cheaper);
- the clearance sensor is an FCL distance query (``fcl.distance``) from each UAV's sphere to
  the obstacles whose bounding boxes are within the sensor range, nearest box first, stopping
  once the next box is farther than the distance found.
"""

from __future__ import annotations

import math

import fcl
import numpy as np

from .geometry import ClearanceGrid, Obstacle, fcl_object

HALF_DIAGONAL = math.sqrt(3.0) / 2.0  # farthest a point lies from its cell's centre
FILTER_MIN = 3  # fewer active UAVs: placing every capsule costs less than the filter
_MARGIN = 1e-4  # the filters err this much on the side of asking FCL (float32 grid rounding)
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
    for q in nearest:
        v = (q[0] - p[0], q[1] - p[1], q[2] - p[2])
        d2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
        if d2 > best_d2:
            best, best_d2 = v, d2
    if best_d2 <= 1e-18:
        return (0.0, 0.0, 0.0)
    inv = 1.0 / math.sqrt(best_d2)
    return (best[0] * inv, best[1] * inv, best[2] * inv)


class _PaddedClearance:
    """The clearance grid as a flat array padded with ``-inf`` (outside the world: no bound),
    read at points with one index computation."""

    def __init__(self, grid: ClearanceGrid) -> None:
        padded = np.pad(grid.dist, 1, constant_values=-np.inf)  # float32, as the grid
        self._flat = padded.ravel()
        self._strides = np.array([padded.shape[1] * padded.shape[2], padded.shape[2], 1.0])
        self._limit = np.asarray(padded.shape, dtype=float) - 1.0

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """(M,) clearance at the cell centre holding each point (M, 3); -inf outside."""
        cells = np.floor(points)
        cells += 1.0
        np.maximum(cells, 0.0, out=cells)
        np.minimum(cells, self._limit, out=cells)
        return self._flat[(cells @ self._strides).astype(np.intp)]


class CollisionWorld:
    """FCL scene of one episode: obstacles (static) and ``n`` UAV spheres of ``radius``.

    ``grid``: the episode's clearance grid, for the exact filter above (without it every
    active UAV's capsule is placed every step)."""

    def __init__(self, obstacles: list[Obstacle], n: int, radius: float,
                 grid: ClearanceGrid | None = None) -> None:
        self.radius = radius
        self._grid = grid
        self._clear: _PaddedClearance | None = None  # built when the filter first runs
        self._placed = np.zeros(n, dtype=bool)  # capsules not parked
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # (end, its clearance)
        self._obstacle_objs = [fcl_object(o) for o in obstacles]
        self._obstacles = fcl.DynamicAABBTreeCollisionManager()
        if self._obstacle_objs:
            self._obstacles.registerObjects(self._obstacle_objs)
        self._obstacles.setup()
        boxes = [o.aabb() for o in obstacles]
        self._aabb_lo = np.array([b[0] for b in boxes]).reshape(-1, 3)
        self._aabb_hi = np.array([b[1] for b in boxes]).reshape(-1, 3)
        self._is_mesh = [o.shape == "mesh" for o in obstacles]
        self._capsules = [fcl.Capsule(radius, 0.0) for _ in range(n)]
        self._uav_objs = [fcl.CollisionObject(g, fcl.Transform(_PARKED + 10.0 * i))
                          for i, g in enumerate(self._capsules)]
        self._uav_index = {id(g): i for i, g in enumerate(self._capsules)}
        self._uavs = fcl.DynamicAABBTreeCollisionManager()
        self._uavs.registerObjects(self._uav_objs)
        self._uavs.setup()
        sphere_geoms = [fcl.Sphere(radius) for _ in range(n)]
        self._spheres = [fcl.CollisionObject(g, fcl.Transform()) for g in sphere_geoms]
        self._geoms = (self._capsules, sphere_geoms)  # keep the geometries alive
        self._request = fcl.CollisionRequest(num_max_contacts=100_000)
        self._dist_request = fcl.DistanceRequest(enable_nearest_points=True,
                                                 enable_signed_distance=True)

    # -------------------------------------------------------------- swept volumes
    def sweep(self, start: np.ndarray, end: np.ndarray, active: np.ndarray) -> None:
        """Place each active UAV's capsule over its move ``start`` -> ``end`` (N, 3), where
        it can touch something (see the module docstring); park the others."""
        needed = active.copy()
        if self._grid is not None and np.count_nonzero(active) >= FILTER_MIN:
            needed &= self._may_touch(start, end, active)
        change = needed | self._placed
        rows = change.nonzero()[0].tolist()
        if not rows:
            return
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
        self._placed = needed
        self._uavs.update()

    def _may_touch(self, start: np.ndarray, end: np.ndarray, active: np.ndarray) -> np.ndarray:
        """(N,) bool: the move may touch an obstacle or another active UAV's move (exact
        bounds, see the module docstring; True wherever the bounds cannot tell)."""
        if self._clear is None:
            self._clear = _PaddedClearance(self._grid)
        lookup = self._clear
        delta = end - start
        half = 0.5 * np.sqrt(np.einsum("nc,nc->n", delta, delta))
        # a step starts where the last one ended: reuse that lookup
        last = self._last
        at_start = last[1] if last is not None and last[0] is start else lookup(start)
        at_end = lookup(end)
        self._last = (end, at_end)
        clear = np.minimum(at_start, at_end)
        near = clear - HALF_DIAGONAL - half <= self.radius + _MARGIN
        rows = active.nonzero()[0]
        if len(rows) > 1:  # pairs of active UAVs whose moves may touch
            mid = 0.5 * (start[rows] + end[rows])
            diff = mid[:, None, :] - mid[None, :, :]
            reach = half[rows]
            gap = np.sqrt(np.einsum("ijc,ijc->ij", diff, diff)) - reach[:, None] - reach[None, :]
            close = gap <= 2.0 * self.radius + _MARGIN
            np.fill_diagonal(close, False)
            near[rows] |= close.any(axis=1)
        return near

    def hits_obstacles(self) -> np.ndarray:
        """(N,) bool: the swept capsule touches an obstacle."""
        hit = np.zeros(len(self._capsules), dtype=bool)
        if not self._obstacle_objs or not self._placed.any():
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
        if np.count_nonzero(self._placed) < 2:
            return hit
        data = fcl.CollisionData(request=self._request)
        self._uavs.collide(data, fcl.defaultCollisionCallback)
        for contact in data.result.contacts:
            for geom in (contact.o1, contact.o2):
                i = self._uav_index.get(id(geom))
                if i is not None:
                    hit[i] = True
        return hit

    # -------------------------------------------------------------- clearance sensor
    def clearance(self, positions: np.ndarray, active: np.ndarray,
                  max_range: float) -> tuple[np.ndarray, np.ndarray]:
        """Distance (N,) from each UAV's surface to the nearest obstacle, capped at
        ``max_range``, and the unit direction (N, 3) towards it (zero when out of range)."""
        n = len(positions)
        dist = np.full(n, max_range)
        direction = np.zeros((n, 3))
        if not self._obstacle_objs:
            return dist, direction
        which = active.nonzero()[0]
        at = positions[which, None]
        gap = np.maximum(self._aabb_lo[None] - at, at - self._aabb_hi[None])
        np.maximum(gap, 0.0, out=gap)
        box = np.sqrt(np.einsum("nmc,nmc->nm", gap, gap)) - self.radius  # lower bounds
        rows, cols = (box < max_range).nonzero()
        if len(rows) == 0:
            return dist, direction
        box, rows = box[rows, cols], which[rows]
        pos, bound = positions.tolist(), box.tolist()
        order = np.lexsort((bound, rows)).tolist()  # by UAV, nearest box first
        rows_l, cols_l = rows.tolist(), cols.tolist()
        best: dict[int, tuple[float, fcl.DistanceResult, int]] = {}
        for o in order:
            i, j = rows_l[o], cols_l[o]
            found = best.get(i)
            if found is not None and bound[o] >= found[0]:
                continue  # this box (and every later one of UAV i) is farther than found
            obj = self._spheres[i]
            if found is None:
                obj.setTranslation(positions[i])
            result = fcl.DistanceResult()
            d = fcl.distance(self._obstacle_objs[j], obj, self._dist_request, result)
            if found is None or d < found[0]:
                best[i] = (d, result, j)
        for i, (d, result, j) in best.items():
            if d < max_range:
                dist[i] = max(d, 0.0)
                nearest = result.nearest_points
                if self._is_mesh[j]:  # a mesh: FCL gives the sphere's point in the sphere's
                    nearest = nearest[:1]  # frame, use the mesh's
                direction[i] = _towards_obstacle(pos[i], nearest)
        return dist, direction
