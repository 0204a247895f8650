"""Obstacle geometry: one record per obstacle, its FCL object and its signed distance.

An :class:`Obstacle` is a plain record (shape, centre, sizes, yaw). The same record is used
for the FCL collision object, for the rasterised clearance grid built at reset, and for the
JSON scene dict (``env.scene()``, trajectory export) and the renderer.

Conventions: ``box`` sizes are full side lengths (lx, ly, lz) and ``yaw`` rotates the box about
z (degrees); ``cylinder`` is upright, ``center`` is its middle, sizes (radius, height);
``capsule`` has ``center`` = segment middle, sizes (radius, length) and ``axis`` the unit
direction of its segment; ``sphere`` sizes (radius,); ``mesh`` is a triangle mesh read from
``file`` (``.stl`` / ``.obj``, with trimesh), its vertices scaled by ``scale``, turned by ``yaw``
about z and moved by ``position``; its ``center`` and ``sizes`` are the centre and extents of
its axis-aligned bounding box. Meshes are loaded once per process (:func:`load_mesh`) and their
FCL model and clearance grid are cached per (file, scale, yaw, position).
"""

from __future__ import annotations

import functools
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import fcl
import numpy as np

Shape = Literal["box", "cylinder", "capsule", "sphere", "mesh"]
MESH_SUFFIXES = (".stl", ".obj")


@dataclass(frozen=True)
class Obstacle:
    shape: Shape
    center: tuple[float, float, float]
    sizes: tuple[float, ...]
    yaw: float = 0.0
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    kind: str = ""  # what it depicts: building, chimney, tower, line, ...
    file: str = ""  # mesh only: the absolute path of its .stl / .obj file
    scale: float = 1.0  # mesh only
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # mesh only: where its origin goes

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
        if self.shape == "mesh":
            out.update(file=self.file, scale=float(self.scale),
                       position=[float(v) for v in self.position])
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
        if self.shape == "mesh":
            return c - np.asarray(self.sizes) / 2, c + np.asarray(self.sizes) / 2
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


def mesh(file: str | Path, position=(0.0, 0.0, 0.0), scale: float = 1.0, yaw: float = 0.0,
         kind: str = "structure") -> Obstacle:
    """A triangle-mesh obstacle from ``file`` (see the module docstring); raises
    :class:`MeshError` when the file cannot be read."""
    path, position = str(Path(file).resolve()), _t(position)
    verts = _mesh_vertices(path, float(scale), float(yaw), position)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    return Obstacle("mesh", _t((lo + hi) / 2), _t(hi - lo), float(yaw), kind=kind, file=path,
                    scale=float(scale), position=position)


def _t(v) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


# ---------------------------------------------------------------- meshes
class MeshError(ValueError):
    """A mesh file cannot be used: trimesh is missing, the file is unreadable or empty."""


_MESH_EXTRA = 'triangle meshes need trimesh: pip install "fleet-inspect[mesh]"'


@functools.lru_cache(maxsize=32)
def load_mesh(file: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and triangles (F, 3) of the ``.stl`` / ``.obj`` file ``file``, as stored
    in the file (read with trimesh once per process; degenerate triangles are dropped)."""
    try:
        import trimesh
    except ImportError:
        raise MeshError(_MESH_EXTRA) from None
    path = Path(file)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(f"{file}: a mesh file must end in .stl or .obj")
    try:
        loaded = trimesh.load(str(path), force="mesh")
        verts = np.array(loaded.vertices, dtype=float)
        faces = np.array(loaded.faces, dtype=np.int64).reshape(-1, 3)
    except Exception as exc:  # trimesh raises many kinds for a bad file: one line for all
        raise MeshError(f"cannot read mesh {file} ({type(exc).__name__}: "
                        f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    if len(faces) == 0 or not np.isfinite(verts).all():
        raise MeshError(f"{file}: no triangles (or non-finite vertices)")
    tri = verts[faces]
    doubled_area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    faces = faces[doubled_area > 1e-12]
    if len(faces) == 0:
        raise MeshError(f"{file}: every triangle is degenerate")
    verts.setflags(write=False)
    faces.setflags(write=False)
    return verts, faces


def _rot_z(yaw_deg: float) -> np.ndarray:
    th = np.radians(yaw_deg)
    return np.array([[np.cos(th), -np.sin(th), 0.0], [np.sin(th), np.cos(th), 0.0],
                     [0.0, 0.0, 1.0]])


@functools.lru_cache(maxsize=64)
def _mesh_vertices(file: str, scale: float, yaw: float, position: tuple) -> np.ndarray:
    verts, _ = load_mesh(file)
    out = (verts * scale) @ _rot_z(yaw).T + np.asarray(position, dtype=float)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=64)
def mesh_triangles(ob: Obstacle) -> np.ndarray:
    """World coordinates (F, 3, 3) of the triangles of the mesh obstacle ``ob``."""
    _, faces = load_mesh(ob.file)
    tri = _mesh_vertices(ob.file, ob.scale, ob.yaw, ob.position)[faces]
    tri.setflags(write=False)
    return tri


@functools.lru_cache(maxsize=64)
def _mesh_bvh(ob: Obstacle) -> fcl.BVHModel:
    """FCL model of a mesh in world coordinates (placed with the identity transform, so the
    nearest points FCL reports for it are world points)."""
    _, faces = load_mesh(ob.file)
    verts = np.ascontiguousarray(_mesh_vertices(ob.file, ob.scale, ob.yaw, ob.position))
    model = fcl.BVHModel()
    model.beginModel(len(verts), len(faces))
    model.addSubModel(verts, np.ascontiguousarray(faces, dtype=np.int64))
    model.endModel()
    return model


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...c,...c->...", u, v)


def _segment_d2(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(_dot(p - a, ab) / np.maximum(_dot(ab, ab), 1e-300), 0.0, 1.0)
    d = p - a - t[..., None] * ab
    return _dot(d, d)


def _triangle_d2(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Squared distance from points ``p`` (..., 3) to triangles ``a, b, c`` (broadcastable
    (..., 3), non-degenerate): to the plane where the projection falls inside the triangle,
    else to the nearest edge. Everything follows from four dot products per pair."""
    e0, e1 = b - a, c - a
    d00, d01, d11 = _dot(e0, e0), _dot(e0, e1), _dot(e1, e1)
    n = np.cross(e0, e1)
    n = n / np.sqrt(_dot(n, n))[..., None]
    v = p - a
    vv, d20, d21, dn = _dot(v, v), _dot(v, e0), _dot(v, e1), _dot(v, n)
    den = d00 * d11 - d01 * d01
    s = (d11 * d20 - d01 * d21) / den  # barycentric coordinates of the projection
    t = (d00 * d21 - d01 * d20) / den
    inside = (s >= 0) & (t >= 0) & (s + t <= 1)
    u = np.clip(d20 / d00, 0.0, 1.0)  # edge a-b
    best = vv - 2 * u * d20 + u * u * d00
    u = np.clip(d21 / d11, 0.0, 1.0)  # edge a-c
    np.minimum(best, vv - 2 * u * d21 + u * u * d11, out=best)
    ebc = d11 - 2 * d01 + d00  # edge b-c: p - b = v - e0, c - b = e1 - e0
    proj = d21 - d20 - d01 + d00
    u = np.clip(proj / ebc, 0.0, 1.0)
    np.minimum(best, vv - 2 * d20 + d00 - 2 * u * proj + u * u * ebc, out=best)
    return np.where(inside, dn * dn, np.maximum(best, 0.0))


def _winding_inside(p: np.ndarray, tri: np.ndarray, chunk: int = 1 << 19) -> np.ndarray:
    """(M,) bool: points ``p`` (M, 3) inside the closed mesh ``tri`` (F, 3, 3), by the
    generalised winding number (|w| > 1/2; robust to the triangles' orientation). Written per
    component on (points, triangles) arrays: this is the costly part of a mesh's grid."""
    out = np.zeros(len(p), dtype=bool)
    step = max(1, chunk // max(len(tri), 1))
    corners = [tri[:, k, :].T for k in range(3)]  # 3 x (3, F)
    for s in range(0, len(p), step):
        q = p[s : s + step]
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = (
            [v[i][None, :] - q[:, i, None] for i in range(3)] for v in corners
        )
        det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
        la = np.sqrt(ax * ax + ay * ay + az * az)
        lb = np.sqrt(bx * bx + by * by + bz * bz)
        lc = np.sqrt(cx * cx + cy * cy + cz * cz)
        den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
               + (ax * cx + ay * cy + az * cz) * lb + (bx * cx + by * cy + bz * cz) * la)
        w = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
        out[s : s + step] = np.abs(w) > 0.5
    return out


def _mesh_signed_distance(ob: Obstacle, p: np.ndarray, chunk: int = 1 << 20) -> np.ndarray:
    tri = mesh_triangles(ob)
    d2 = np.empty(len(p))
    step = max(1, chunk // len(tri))
    for s in range(0, len(p), step):
        q = p[s : s + step, None, :]
        d2[s : s + step] = _triangle_d2(q, tri[None, :, 0], tri[None, :, 1],
                                        tri[None, :, 2]).min(axis=1)
    d = np.sqrt(d2)
    lo, hi = ob.aabb()
    box = np.all((p >= lo) & (p <= hi), axis=1)
    inside = np.zeros(len(p), dtype=bool)
    inside[box] = _winding_inside(p[box], tri)
    return np.where(inside, -d, d)


_MESH_GRIDS: OrderedDict[tuple, np.ndarray] = OrderedDict()
_MESH_GRIDS_MAX = 64


def _mesh_grid_signed_distance(ob: Obstacle, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray,
                               cap: float) -> np.ndarray:
    """Signed distance to a mesh on the grid ``xs × ys × zs``, capped at ``cap`` (outside
    values beyond it hold ``cap``, inside ones below ``-cap`` hold ``-cap``). Each triangle only
    touches the grid points within ``cap`` of its bounding box; containment (winding number)
    only runs on the points in the mesh's bounding box. Cached: fixed meshes do not change
    between episodes."""
    key = (ob, xs.tobytes(), ys.tobytes(), zs.tobytes(), float(cap))
    hit = _MESH_GRIDS.get(key)
    if hit is not None:
        _MESH_GRIDS.move_to_end(key)
        return hit
    tri = mesh_triangles(ob)
    d2 = np.full((len(xs), len(ys), len(zs)), float(cap) ** 2)
    axes = (xs, ys, zs)
    for t in tri:
        lo, hi = t.min(axis=0) - cap, t.max(axis=0) + cap
        sl = tuple(slice(int(np.searchsorted(ax, lo[k], "left")),
                         int(np.searchsorted(ax, hi[k], "right"))) for k, ax in enumerate(axes))
        if any(s.stop <= s.start for s in sl):
            continue
        pts = np.stack(np.meshgrid(xs[sl[0]], ys[sl[1]], zs[sl[2]], indexing="ij"), axis=-1)
        view = d2[sl]
        np.minimum(view, _triangle_d2(pts, t[0], t[1], t[2]), out=view)
    dist = np.sqrt(d2)
    lo, hi = ob.aabb()
    sl = tuple(slice(int(np.searchsorted(ax, lo[k], "left")),
                     int(np.searchsorted(ax, hi[k], "right"))) for k, ax in enumerate(axes))
    if all(s.stop > s.start for s in sl):
        pts = np.stack(np.meshgrid(xs[sl[0]], ys[sl[1]], zs[sl[2]], indexing="ij"), axis=-1)
        inside = _winding_inside(pts.reshape(-1, 3), tri).reshape(pts.shape[:3])
        view = dist[sl]
        view[inside] *= -1.0
    dist.setflags(write=False)
    _MESH_GRIDS[key] = dist
    if len(_MESH_GRIDS) > _MESH_GRIDS_MAX:
        _MESH_GRIDS.popitem(last=False)
    return dist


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
    if ob.shape == "mesh":
        return fcl.CollisionObject(_mesh_bvh(ob), fcl.Transform())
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
    if ob.shape == "mesh":
        return _mesh_signed_distance(ob, np.asarray(p, dtype=float))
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


def grid_signed_distance(ob: Obstacle, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray,
                         cap: float | None = None) -> np.ndarray:
    """Signed distance to ``ob`` on the grid ``xs × ys × zs`` (1-D axes), shape (X, Y, Z).

    Same values as :func:`signed_distance`, computed by broadcasting the axes (no point list).
    A mesh's values are capped at ``cap`` (``±cap``; the work is limited to what can be below it).
    """
    if ob.shape == "mesh":
        return _mesh_grid_signed_distance(ob, xs, ys, zs, np.inf if cap is None else cap)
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
        sd = grid_signed_distance(ob, *axes, cap=cap)
        view = dist[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]]
        np.minimum(view, sd, out=view, casting="unsafe")
    return ClearanceGrid(dist, cap)
