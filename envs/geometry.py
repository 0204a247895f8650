"""Obstacle geometry: the obstacles, their signed distance and the clearance grid built from it.

The obstacles are instances of the shape classes of :mod:`fleet.envs.shapes` (one class per
shape: box, cylinder, capsule, sphere, mesh; each owns its FCL object, extent, signed distance,
scene dict and drawing), re-exported here with their constructors (:func:`box`,
:func:`cylinder_from_base`, :func:`capsule`, :func:`sphere`, :func:`mesh`) for plugins. The same
obstacle is used for the FCL collision object, for the rasterised clearance grid built at
reset (:func:`rasterise`), for the JSON scene dict (``env.scene()``, trajectory export) and the
renderer.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import fcl
import numpy as np

from .shapes import (
    MESH_SUFFIXES,
    SHAPES,
    Box,
    Capsule,
    Cylinder,
    Mesh,
    MeshError,
    Obstacle,
    Sphere,
    box,
    capsule,
    cylinder_from_base,
    load_mesh,
    mesh,
    mesh_triangles,
    obstacle_from_dict,
    obstacle_from_spec,
    quat_z_to,
    register_shape,
    shape_class,
    sphere,
)

__all__ = [
    "MESH_SUFFIXES",
    "SHAPES",
    "Box",
    "Capsule",
    "ClearanceGrid",
    "Cylinder",
    "Mesh",
    "MeshError",
    "Obstacle",
    "Sphere",
    "box",
    "capsule",
    "cylinder_from_base",
    "fcl_object",
    "grid_signed_distance",
    "load_mesh",
    "mesh",
    "mesh_triangles",
    "obstacle_from_dict",
    "obstacle_from_spec",
    "quat_z_to",
    "rasterise",
    "register_shape",
    "shape_class",
    "signed_distance",
    "sphere",
]


def fcl_object(ob: Obstacle) -> fcl.CollisionObject:
    """The FCL collision object for ``ob`` (its own geometry, so contacts can be mapped back)."""
    return ob.fcl_object()


def signed_distance(ob: Obstacle, p: np.ndarray) -> np.ndarray:
    """Signed distance (negative inside) from points ``p`` (M, 3) to ``ob``; shape (M,)."""
    return ob.signed_distance(p)


def grid_signed_distance(
    ob: Obstacle, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, cap: float | None = None
) -> np.ndarray:
    """Signed distance to ``ob`` on the grid ``xs × ys × zs`` (1-D axes), shape (X, Y, Z).

    Same values as :func:`signed_distance`, computed by broadcasting the axes (no point list).
    A mesh's values are capped at ``cap`` (``±cap``; the work is limited to what can be below it).
    """
    return ob.grid_signed_distance(xs, ys, zs, cap)


@dataclass
class ClearanceGrid:
    """Distance from each unit cell centre ``(i + 0.5, j + 0.5, k + 0.5)`` to the nearest
    obstacle, capped at ``cap`` (cells farther than ``cap`` hold ``cap``). Built at reset."""

    dist: np.ndarray  # (X, Y, Z) float32
    cap: float
    shape: tuple[int, int, int] = field(init=False)

    def __post_init__(self) -> None:
        self.shape = self.dist.shape  # type: ignore[assignment]

    def cell_of(self, p: np.ndarray) -> np.ndarray:
        """Integer cell index of points ``p`` (..., 3) (may be out of range)."""
        return np.floor(p).astype(np.int64)

    def at(self, p: np.ndarray, outside: float = -1.0) -> np.ndarray:
        """Clearance at the cells holding ``p`` (..., 3); ``outside`` where out of the grid."""
        idx = self.cell_of(p)
        upper = np.asarray(self.shape)
        ok = np.all((idx >= 0) & (idx < upper), axis=-1)
        safe = np.where(ok[..., None], idx, 0)
        vals = self.dist[safe[..., 0], safe[..., 1], safe[..., 2]]
        return np.where(ok, vals, outside)


def rasterise(obstacles: list[Obstacle], bounds, cap: float) -> ClearanceGrid:
    """Cap-limited clearance of every unit cell centre of the world ``[0, bounds]``."""
    shape = tuple(int(np.ceil(b)) for b in bounds)
    dist = np.full(shape, cap, dtype=np.float32)
    for ob in obstacles:
        lo, hi = ob.aabb()
        i0 = np.clip(np.floor(lo - cap).astype(int), 0, shape)
        i1 = np.clip(np.ceil(hi + cap).astype(int) + 1, 0, shape)
        if np.any(i1 <= i0):
            continue
        axes = [np.arange(a, b) + 0.5 for a, b in zip(i0, i1, strict=True)]
        sd = ob.grid_signed_distance(*axes, cap=cap)
        view = dist[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]]
        np.minimum(view, sd, out=view, casting="unsafe")
    return ClearanceGrid(dist, cap)
