"""The FCL tests of a route: swept capsules, surfaces and clearances against the structures.

Every test is FCL's, on the structures' own FCL objects (:meth:`fleet.envs.shapes.Obstacle.
fcl_object`); the capsule sweep is the env's own (:class:`fleet.envs.collision.
CollisionWorld`). Positions are cells.
"""

from __future__ import annotations

import itertools
import math

import fcl
import numpy as np

from fleet.envs.collision import CollisionWorld
from fleet.envs.shapes import Obstacle

_FLAT = 1e-12  # a triangle with a smaller area (cells²) is a line: left out
_IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])


def segments_hit(
    a: np.ndarray, b: np.ndarray, obstacles: list[Obstacle], radius: float, ground: bool = True
) -> np.ndarray:
    """``(M,)`` bool: the capsule of ``radius`` from ``a[m]`` to ``b[m]`` (``(M, 3)`` cells)
    touches an obstacle (FCL) or, with ``ground``, comes within ``radius`` of the ground."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    low = np.minimum(a[:, 2], b[:, 2]) < radius  # a straight segment is lowest at an end
    low &= ground
    if not obstacles or not len(a):
        return low
    world = CollisionWorld(obstacles, len(a), radius)
    world.sweep(a, b, np.ones(len(a), dtype=bool))
    return world.hits_obstacles() | low


def _segment_object(a: np.ndarray, b: np.ndarray) -> tuple[fcl.CollisionObject, fcl.Capsule]:
    """A capsule of radius 0 (the segment itself) from ``a`` to ``b``."""
    d = np.asarray(b, float) - np.asarray(a, float)
    length = float(np.linalg.norm(d))
    geom = fcl.Capsule(0.0, length)
    q = _IDENTITY_Q
    if length > 1e-12:
        w = 1.0 + d[2] / length
        if w < 1e-9:
            q = np.array([0.0, 1.0, 0.0, 0.0])
        else:
            v = np.array([w, -d[1] / length, d[0] / length, 0.0])
            q = v / np.linalg.norm(v)
    return fcl.CollisionObject(geom, fcl.Transform(q, (np.asarray(a) + np.asarray(b)) / 2)), geom


class Structures:
    """The plant's structures in one FCL broadphase manager: surfaces and distances."""

    def __init__(self, obstacles: list[Obstacle]) -> None:
        self.obstacles = list(obstacles)
        self._objects = [o.fcl_object() for o in self.obstacles]
        self._manager = fcl.DynamicAABBTreeCollisionManager()
        if self._objects:
            self._manager.registerObjects(self._objects)
        self._manager.setup()
        self._request = fcl.DistanceRequest(enable_signed_distance=True)

    def touch_triangles(self, triangles: np.ndarray) -> bool:
        """Whether any of the triangles ``(M, 3, 3)`` (cells) touches a structure."""
        if not self._objects or not len(triangles):
            return False
        edge = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        tris = triangles[np.linalg.norm(edge, axis=1) > _FLAT]
        if not len(tris):
            return False
        model = fcl.BVHModel()
        model.beginModel(3 * len(tris), len(tris))
        model.addSubModel(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3))
        model.endModel()
        obj = fcl.CollisionObject(model, fcl.Transform())
        data = fcl.CollisionData(request=fcl.CollisionRequest())
        self._manager.collide(obj, data, fcl.defaultCollisionCallback)
        return bool(data.result.is_collision)

    def clearance(self, a: np.ndarray, b: np.ndarray) -> float:
        """The smallest distance (cells) from the segment ``a -> b`` to a structure (FCL's
        signed distance: negative inside one; ``inf`` without structures)."""
        if not self._objects:
            return math.inf
        obj, _geom = _segment_object(a, b)
        best = math.inf
        for other in self._objects:
            result = fcl.DistanceResult()
            best = min(best, fcl.distance(obj, other, self._request, result))
        return float(best)

    def route_clearance(self, points: np.ndarray) -> tuple[float, int]:
        """The smallest :meth:`clearance` over the legs of ``points`` ``(K, 3)``, and the leg."""
        values = [self.clearance(p, q) for p, q in itertools.pairwise(points)]
        if not values:
            return math.inf, -1
        k = int(np.argmin(values))
        return float(values[k]), k
