"""Exact collision checks and the clearance sensor, with python-fcl.

Obstacles live in one broadphase manager built at reset. Each UAV is a capsule in a second
manager, updated every step to the volume its sphere *swept* during the step (a capsule from
the old to the new position with the UAV's radius), so a fast UAV cannot tunnel through a thin
power line. UAV–UAV contacts use the same swept capsules (conservative: two UAVs that pass the
same point in the same step crash). The clearance sensor is an FCL distance query from each
UAV's sphere to the obstacle manager, skipped for UAVs whose distance to every obstacle's
bounding box already exceeds the sensor range.
"""

from __future__ import annotations

import math

import fcl
import numpy as np

from .geometry import Obstacle, fcl_object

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


class CollisionWorld:
    """FCL scene of one episode: obstacles (static) and ``n`` UAV spheres of ``radius``."""

    def __init__(self, obstacles: list[Obstacle], n: int, radius: float) -> None:
        self.radius = radius
        self._obstacle_objs = [fcl_object(o) for o in obstacles]
        self._obstacles = fcl.DynamicAABBTreeCollisionManager()
        if self._obstacle_objs:
            self._obstacles.registerObjects(self._obstacle_objs)
        self._obstacles.setup()
        boxes = [o.aabb() for o in obstacles]
        self._aabb_lo = np.array([b[0] for b in boxes]).reshape(-1, 3)
        self._aabb_hi = np.array([b[1] for b in boxes]).reshape(-1, 3)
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
        """Place each active UAV's capsule over its move ``start`` -> ``end`` (N, 3)."""
        # Per-UAV work in plain floats: for a handful of UAVs this beats small numpy calls.
        for i, (a, b, on) in enumerate(zip(start.tolist(), end.tolist(), active.tolist(),
                                           strict=True)):
            geom, obj = self._capsules[i], self._uav_objs[i]
            if not on:
                if geom.lz != 0.0:
                    geom.lz = 0.0
                    geom.computeLocalAABB()
                    obj.setTransform(fcl.Transform(_PARKED + 10.0 * i))
                continue
            dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
            length = math.sqrt(dx * dx + dy * dy + dz * dz)
            mid = np.array(((a[0] + b[0]) * 0.5, (a[1] + b[1]) * 0.5, (a[2] + b[2]) * 0.5))
            geom.lz = length
            geom.computeLocalAABB()
            obj.setQuatRotation(_quat_z_to(dx, dy, dz, length))
            obj.setTranslation(mid)  # also recomputes the object's AABB
        self._uavs.update()

    def hits_obstacles(self) -> np.ndarray:
        """(N,) bool: the swept capsule touches an obstacle."""
        hit = np.zeros(len(self._capsules), dtype=bool)
        if not self._obstacle_objs:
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
        if len(self._capsules) < 2:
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
        gap = np.maximum(self._aabb_lo[None] - positions[:, None],
                         positions[:, None] - self._aabb_hi[None])
        np.maximum(gap, 0.0, out=gap)
        box_dist2 = np.einsum("nmc,nmc->nm", gap, gap).min(axis=1)
        near = active & (box_dist2 < (max_range + self.radius) ** 2)
        pos = positions.tolist()
        for i in near.nonzero()[0].tolist():
            obj = self._spheres[i]
            obj.setTranslation(positions[i])
            data = fcl.DistanceData(request=self._dist_request)
            self._obstacles.distance(obj, data, fcl.defaultDistanceCallback)
            d = data.result.min_distance
            if d < max_range:
                dist[i] = max(d, 0.0)
                nearest = data.result.nearest_points
                if isinstance(data.result.o1, fcl.BVHModel):  # a mesh: FCL gives the
                    nearest = nearest[:1]  # sphere's point in the sphere's frame, use the mesh's
                direction[i] = _towards_obstacle(pos[i], nearest)
        return dist, direction
