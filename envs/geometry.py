"""Obstacle geometry: one record per obstacle, its FCL object and its signed distance.

An :class:`Obstacle` is a plain record (shape, centre, sizes, yaw). The same record is used
for the FCL collision object, for the rasterised clearance grid built at reset, and for the
JSON scene dict (``env.scene()``, trajectory export) and the renderer.

Conventions: ``box`` sizes are full side lengths (lx, ly, lz) and ``yaw`` rotates the box about
z (degrees); ``cylinder`` is upright, ``center`` is its middle, sizes (radius, height);
``capsule`` has ``center`` = segment middle, sizes (radius, length) and ``axis`` the unit
direction of its segment; ``sphere`` sizes (radius,).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import fcl
import numpy as np

Shape = Literal["box", "cylinder", "capsule", "sphere"]


@dataclass(frozen=True)
class Obstacle:
    shape: Shape
    center: tuple[float, float, float]
    sizes: tuple[float, ...]
    yaw: float = 0.0
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    kind: str = ""  # what it depicts: building, chimney, tower, line, ...

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "shape": self.shape,
            "center": [float(v) for v in self.center],
            "sizes": [float(v) for v in self.sizes],
            "yaw": float(self.yaw),
            "kind": self.kind,
        }
        if self.shape == "capsule":
            out["axis"] = [float(v) for v in self.axis]
        return out

    @property
    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """Segment end points of a capsule (or the axis of a cylinder)."""
        c, a = np.asarray(self.center), np.asarray(self.axis)
        half = self.sizes[1] / 2.0
        return c - a * half, c + a * half

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (low, high)."""
        c = np.asarray(self.center, dtype=float)
        if self.shape == "box":
            lx, ly, lz = self.sizes
            th = np.radians(self.yaw)
            ex = abs(np.cos(th)) * lx / 2 + abs(np.sin(th)) * ly / 2
            ey = abs(np.sin(th)) * lx / 2 + abs(np.cos(th)) * ly / 2
            half = np.array([ex, ey, lz / 2])
        elif self.shape == "cylinder":
            r, h = self.sizes
            half = np.array([r, r, h / 2])
        elif self.shape == "capsule":
            r = self.sizes[0]
            a, b = self.endpoints
            return np.minimum(a, b) - r, np.maximum(a, b) + r
        else:
            half = np.full(3, self.sizes[0])
        return c - half, c + half


def box(center, size, yaw: float = 0.0, kind: str = "building") -> Obstacle:
    return Obstacle("box", _t(center), _t(size), float(yaw), kind=kind)


def cylinder_from_base(base, radius: float, height: float, kind: str = "chimney") -> Obstacle:
    center = (base[0], base[1], base[2] + height / 2.0)
    return Obstacle("cylinder", _t(center), (float(radius), float(height)), kind=kind)


def capsule(start, end, radius: float, kind: str = "line") -> Obstacle:
    a, b = np.asarray(start, float), np.asarray(end, float)
    length = float(np.linalg.norm(b - a))
    axis = (b - a) / length if length > 0 else np.array([0.0, 0.0, 1.0])
    return Obstacle("capsule", _t((a + b) / 2), (float(radius), length), axis=_t(axis), kind=kind)


def sphere(center, radius: float, kind: str = "sphere") -> Obstacle:
    return Obstacle("sphere", _t(center), (float(radius),), kind=kind)


def _t(v) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


# ---------------------------------------------------------------- FCL
def quat_z_to(direction: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) rotating +z onto each unit row of ``direction`` (M, 3)."""
    d = np.atleast_2d(direction)
    w = 1.0 + d[:, 2]
    q = np.stack([w, -d[:, 1], d[:, 0], np.zeros(len(d))], axis=1)
    flip = w < 1e-9  # pointing down: rotate pi about x
    q[flip] = (0.0, 1.0, 0.0, 0.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def fcl_object(ob: Obstacle) -> fcl.CollisionObject:
    """The FCL collision object for ``ob`` (its own geometry, so contacts can be mapped back)."""
    c = np.asarray(ob.center, dtype=float)
    if ob.shape == "box":
        geom = fcl.Box(*ob.sizes)
        th = np.radians(ob.yaw) / 2
        q = np.array([np.cos(th), 0.0, 0.0, np.sin(th)])
    elif ob.shape == "cylinder":
        geom, q = fcl.Cylinder(ob.sizes[0], ob.sizes[1]), np.array([1.0, 0, 0, 0])
    elif ob.shape == "capsule":
        geom = fcl.Capsule(ob.sizes[0], ob.sizes[1])
        q = quat_z_to(np.asarray(ob.axis, dtype=float))[0]
    else:
        geom, q = fcl.Sphere(ob.sizes[0]), np.array([1.0, 0, 0, 0])
    return fcl.CollisionObject(geom, fcl.Transform(q, c))


# ---------------------------------------------------------------- signed distance
def signed_distance(ob: Obstacle, p: np.ndarray) -> np.ndarray:
    """Signed distance (negative inside) from points ``p`` (M, 3) to ``ob``; shape (M,)."""
    c = np.asarray(ob.center, dtype=float)
    d = p - c
    if ob.shape == "box":
        th = np.radians(ob.yaw)
        cs, sn = np.cos(th), np.sin(th)
        local = np.stack([cs * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + cs * d[:, 1], d[:, 2]], 1)
        q = np.abs(local) - np.asarray(ob.sizes) / 2
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)
    if ob.shape == "cylinder":
        r, h = ob.sizes
        q = np.stack([np.hypot(d[:, 0], d[:, 1]) - r, np.abs(d[:, 2]) - h / 2], axis=1)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    if ob.shape == "capsule":
        r, length = ob.sizes
        a = np.asarray(ob.axis, dtype=float)
        s = np.clip(d @ a, -length / 2, length / 2)
        return np.linalg.norm(d - s[:, None] * a, axis=1) - r
    return np.linalg.norm(d, axis=1) - ob.sizes[0]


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


def grid_signed_distance(ob: Obstacle, xs: np.ndarray, ys: np.ndarray,
                         zs: np.ndarray) -> np.ndarray:
    """Signed distance to ``ob`` on the grid ``xs × ys × zs`` (1-D axes), shape (X, Y, Z).

    Same values as :func:`signed_distance`, computed by broadcasting the axes (no point list).
    """
    c = ob.center
    dx, dy, dz = (xs - c[0])[:, None, None], (ys - c[1])[None, :, None], (zs - c[2])[None, None, :]
    if ob.shape == "box" and ob.yaw % 180.0 == 0.0:
        hx, hy, hz = (s / 2 for s in ob.sizes)
        qx, qy, qz = np.abs(dx) - hx, np.abs(dy) - hy, np.abs(dz) - hz
        out = np.sqrt(np.maximum(qx, 0) ** 2 + np.maximum(qy, 0) ** 2 + np.maximum(qz, 0) ** 2)
        return out + np.minimum(np.maximum(np.maximum(qx, qy), qz), 0.0)
    if ob.shape == "box":
        th = np.radians(ob.yaw)
        cs, sn = np.cos(th), np.sin(th)
        hx, hy, hz = (s / 2 for s in ob.sizes)
        qx = np.abs(cs * dx + sn * dy) - hx
        qy = np.abs(-sn * dx + cs * dy) - hy
        qz = np.abs(dz) - hz
        out = np.sqrt(np.maximum(qx, 0) ** 2 + np.maximum(qy, 0) ** 2 + np.maximum(qz, 0) ** 2)
        return out + np.minimum(np.maximum(np.maximum(qx, qy), qz), 0.0)
    if ob.shape == "cylinder":
        r, h = ob.sizes
        qr = np.sqrt(dx**2 + dy**2) - r
        qz = np.abs(dz) - h / 2
        out = np.sqrt(np.maximum(qr, 0) ** 2 + np.maximum(qz, 0) ** 2)
        return out + np.minimum(np.maximum(qr, qz), 0.0)
    if ob.shape == "capsule":
        r, length = ob.sizes
        ax, ay, az = ob.axis
        s = np.clip(dx * ax + dy * ay + dz * az, -length / 2, length / 2)
        return np.sqrt((dx - s * ax) ** 2 + (dy - s * ay) ** 2 + (dz - s * az) ** 2) - r
    return np.sqrt(dx**2 + dy**2 + dz**2) - ob.sizes[0]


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
        sd = grid_signed_distance(ob, *axes)
        view = dist[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]]
        np.minimum(view, sd, out=view, casting="unsafe")
    return ClearanceGrid(dist, cap)
