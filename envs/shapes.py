"""Obstacle shapes: one class per shape, each carrying its own geometry.

Every obstacle is an instance of a shape class, a frozen dataclass subclass of
:class:`Obstacle` registered under its name (``shape:`` in a scenario file, ``"shape"`` in a
scene dict) in :data:`SHAPES`. A shape class is the one place that knows, for its shape:

- :meth:`~Obstacle.from_spec`: its obstacle from a scenario's ``obstacles.fixed`` entry;
- :meth:`~Obstacle.fcl_object`: its FCL collision object (crashes, the clearance sensor);
- :meth:`~Obstacle.aabb`: its axis-aligned extent;
- :meth:`~Obstacle.signed_distance` and :meth:`~Obstacle.grid_signed_distance`: its signed
  distance, at points and on a grid (the clearance grid rasterised at reset, the oracle);
- :meth:`~Obstacle.draw`: its matplotlib drawing (:mod:`fleet.envs.render`).

Its scene dict (``env.scene()``, trajectory export) is written by :meth:`Obstacle.to_dict` and
read back by :func:`obstacle_from_dict`, once for every shape: ``shape``, then the dataclass
fields in order (the common ``center``, ``sizes``, ``yaw``, ``kind``, then the shape's own).
A new shape is one such class, decorated with :func:`register_shape` (and, to be written in
scenario files, its spec in :data:`fleet.envs.schema.ObstacleSpec`).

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
import numbers
from abc import ABC, abstractmethod
from collections import OrderedDict
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import fcl
import numpy as np

if TYPE_CHECKING:
    from .schema import BoxSpec, CapsuleSpec, CylinderSpec, MeshSpec, SphereSpec

MESH_SUFFIXES = (".stl", ".obj")
_IDENTITY_Q = np.array([1.0, 0, 0, 0])


# ---------------------------------------------------------------- the shape protocol
@dataclass(frozen=True)
class Obstacle(ABC):
    """One obstacle: the fields every shape has (a subclass adds its own, with defaults)."""

    center: tuple[float, float, float]
    sizes: tuple[float, ...]
    yaw: float = 0.0
    kind: str = ""  # what it depicts: building, chimney, tower, line, ...

    #: the registered name (``shape:`` in a scenario file, ``"shape"`` in a scene dict)
    shape: ClassVar[str] = ""
    #: its FCL object is a BVH model placed with the identity transform: of a distance
    #: query's two nearest points only the obstacle's own is in world coordinates
    fcl_bvh: ClassVar[bool] = False

    @classmethod
    def from_spec(cls, spec: Any) -> Obstacle:
        """The obstacle of a scenario's ``obstacles.fixed`` entry of this shape."""
        raise TypeError(f"obstacle shape {cls.shape!r} has no scenario spec")

    @abstractmethod
    def fcl_object(self) -> fcl.CollisionObject:
        """The FCL collision object (its own geometry, so contacts can be mapped back)."""

    @abstractmethod
    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (low, high)."""

    @abstractmethod
    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        """Signed distance (negative inside) from points ``p`` (M, 3); shape (M,)."""

    def grid_signed_distance(
        self, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, cap: float | None = None
    ) -> np.ndarray:
        """Signed distance on the grid ``xs × ys × zs`` (1-D axes), shape (X, Y, Z): the same
        values as :meth:`signed_distance`; values beyond ``±cap`` may hold ``±cap``. This
        default asks :meth:`signed_distance` at every grid point."""
        pts = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1)
        return self.signed_distance(pts.reshape(-1, 3)).reshape(pts.shape[:3])

    @abstractmethod
    def draw(self, ax: Any, color: str) -> None:
        """Draw the obstacle on the matplotlib 3D axes ``ax``."""

    def to_dict(self) -> dict[str, Any]:
        """The scene dict: ``shape``, then every field (tuples as lists of floats)."""
        out: dict[str, Any] = {"shape": self.shape}
        for f in fields(self):
            out[f.name] = _plain(getattr(self, f.name))
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Obstacle:
        """The obstacle of its scene dict (:meth:`to_dict`): missing optional keys take their
        defaults, keys that are not fields are ignored."""
        return cls(**{f.name: _from_plain(d[f.name]) for f in fields(cls) if f.name in d})


def _plain(v: Any) -> Any:
    """A field's value as a scene dict holds it: tuples as lists of floats, numbers as floats."""
    if isinstance(v, tuple):
        return [float(x) for x in v]
    return float(v) if isinstance(v, numbers.Real) and not isinstance(v, bool) else v


def _from_plain(v: Any) -> Any:
    """A scene dict's value as its field holds it: lists as tuples of floats, numbers as
    floats."""
    if isinstance(v, list | tuple):
        return tuple(float(x) for x in v)
    return float(v) if isinstance(v, numbers.Real) and not isinstance(v, bool) else v


# ---------------------------------------------------------------- the registry
#: shape classes by name: what a scenario's ``shape:`` and a scene dict's ``"shape"`` name
SHAPES: dict[str, type[Obstacle]] = {}
S = TypeVar("S", bound=type[Obstacle])


def register_shape(cls: S) -> S:
    """Class decorator: register the shape class ``cls`` under ``cls.shape``."""
    if not cls.shape:
        raise ValueError(f"{cls.__qualname__}: a shape class needs a name (shape = ...)")
    known = SHAPES.get(cls.shape)
    if known is not None and known is not cls:
        raise ValueError(f"obstacle shape {cls.shape!r} is already {known.__qualname__}")
    SHAPES[cls.shape] = cls
    return cls


def shape_class(name: str) -> type[Obstacle]:
    """The shape class registered as ``name``."""
    try:
        return SHAPES[name]
    except KeyError:
        raise ValueError(
            f"unknown obstacle shape {name!r} (known: {', '.join(sorted(SHAPES))})"
        ) from None


def obstacle_from_spec(spec: Any) -> Obstacle:
    """The obstacle of a scenario's ``obstacles.fixed`` entry (any shape)."""
    return shape_class(spec.shape).from_spec(spec)


def obstacle_from_dict(d: dict[str, Any]) -> Obstacle:
    """The obstacle of its scene dict (``env.scene()["obstacles"]``, any shape)."""
    return shape_class(d["shape"]).from_dict(d)


def _t(v) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


def _placed(geom: Any, q: np.ndarray, center: tuple[float, ...]) -> fcl.CollisionObject:
    return fcl.CollisionObject(geom, fcl.Transform(q, np.asarray(center, dtype=float)))


def _grid_offsets(center, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray):
    """The grid's offsets from ``center`` per axis, broadcastable to (X, Y, Z)."""
    c = center
    return (xs - c[0])[:, None, None], (ys - c[1])[None, :, None], (zs - c[2])[None, None, :]


def _poly(faces: list[np.ndarray], color: str, edge: str, width: float, alpha: float):
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    return Poly3DCollection(faces, facecolor=color, edgecolor=edge, linewidths=width, alpha=alpha)


def _box_faces(center, sizes, yaw: float) -> list[np.ndarray]:
    c, (lx, ly, lz), th = np.asarray(center), sizes, np.radians(yaw)
    corners = np.array(
        [
            [sx * lx / 2, sy * ly / 2, sz * lz / 2]
            for sx in (-1, 1)
            for sy in (-1, 1)
            for sz in (-1, 1)
        ]
    )
    rot = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    v = corners @ rot.T + c
    quads = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [v[list(q)] for q in quads]


# ---------------------------------------------------------------- box
@register_shape
@dataclass(frozen=True)
class Box(Obstacle):
    """A box: full side lengths ``sizes`` (lx, ly, lz), turned by ``yaw`` degrees about z."""

    shape: ClassVar[str] = "box"

    @classmethod
    def from_spec(cls, spec: BoxSpec) -> Box:
        return box(spec.center, spec.size, spec.yaw)

    def fcl_object(self) -> fcl.CollisionObject:
        th = np.radians(self.yaw) / 2
        return _placed(
            fcl.Box(*self.sizes), np.array([np.cos(th), 0.0, 0.0, np.sin(th)]), self.center
        )

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(self.center, dtype=float)
        lx, ly, lz = self.sizes
        th = np.radians(self.yaw)
        ex = abs(np.cos(th)) * lx / 2 + abs(np.sin(th)) * ly / 2
        ey = abs(np.sin(th)) * lx / 2 + abs(np.cos(th)) * ly / 2
        half = np.array([ex, ey, lz / 2])
        return c - half, c + half

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        d = p - np.asarray(self.center, dtype=float)
        th = np.radians(self.yaw)
        cs, sn = np.cos(th), np.sin(th)
        local = np.stack([cs * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + cs * d[:, 1], d[:, 2]], 1)
        q = np.abs(local) - np.asarray(self.sizes) / 2
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)

    def grid_signed_distance(
        self, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, cap: float | None = None
    ) -> np.ndarray:
        dx, dy, dz = _grid_offsets(self.center, xs, ys, zs)
        hx, hy, hz = (s / 2 for s in self.sizes)
        if self.yaw % 180.0 == 0.0:
            qx, qy, qz = np.abs(dx) - hx, np.abs(dy) - hy, np.abs(dz) - hz
        else:
            th = np.radians(self.yaw)
            cs, sn = np.cos(th), np.sin(th)
            qx = np.abs(cs * dx + sn * dy) - hx
            qy = np.abs(-sn * dx + cs * dy) - hy
            qz = np.abs(dz) - hz
        out = np.sqrt(np.maximum(qx, 0) ** 2 + np.maximum(qy, 0) ** 2 + np.maximum(qz, 0) ** 2)
        return out + np.minimum(np.maximum(np.maximum(qx, qy), qz), 0.0)

    def draw(self, ax: Any, color: str) -> None:
        ax.add_collection3d(
            _poly(_box_faces(self.center, self.sizes, self.yaw), color, "#444444", 0.3, 0.85)
        )


def box(center, size, yaw: float = 0.0, kind: str = "building") -> Box:
    return Box(_t(center), _t(size), float(yaw), kind=kind)


# ---------------------------------------------------------------- cylinder
@register_shape
@dataclass(frozen=True)
class Cylinder(Obstacle):
    """An upright cylinder: ``center`` is its middle, sizes (radius, height)."""

    shape: ClassVar[str] = "cylinder"

    @classmethod
    def from_spec(cls, spec: CylinderSpec) -> Cylinder:
        return cylinder_from_base(spec.base, spec.radius, spec.height, kind="tower")

    def fcl_object(self) -> fcl.CollisionObject:
        return _placed(fcl.Cylinder(self.sizes[0], self.sizes[1]), _IDENTITY_Q, self.center)

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(self.center, dtype=float)
        r, h = self.sizes
        half = np.array([r, r, h / 2])
        return c - half, c + half

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        d = p - np.asarray(self.center, dtype=float)
        r, h = self.sizes
        q = np.stack([np.hypot(d[:, 0], d[:, 1]) - r, np.abs(d[:, 2]) - h / 2], axis=1)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)

    def grid_signed_distance(
        self, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, cap: float | None = None
    ) -> np.ndarray:
        dx, dy, dz = _grid_offsets(self.center, xs, ys, zs)
        r, h = self.sizes
        qr = np.sqrt(dx**2 + dy**2) - r
        qz = np.abs(dz) - h / 2
        out = np.sqrt(np.maximum(qr, 0) ** 2 + np.maximum(qz, 0) ** 2)
        return out + np.minimum(np.maximum(qr, qz), 0.0)

    def draw(self, ax: Any, color: str) -> None:
        c, (r, h) = np.asarray(self.center), self.sizes
        theta, z = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.array([-h / 2, h / 2]))
        ax.plot_surface(
            c[0] + r * np.cos(theta),
            c[1] + r * np.sin(theta),
            c[2] + z,
            color=color,
            alpha=0.9,
            linewidth=0,
            shade=True,
        )


def cylinder_from_base(base, radius: float, height: float, kind: str = "chimney") -> Cylinder:
    center = (base[0], base[1], base[2] + height / 2.0)
    return Cylinder(_t(center), (float(radius), float(height)), kind=kind)


# ---------------------------------------------------------------- capsule
@register_shape
@dataclass(frozen=True)
class Capsule(Obstacle):
    """A capsule (power line): ``center`` the segment's middle, sizes (radius, length),
    ``axis`` the unit direction of its segment."""

    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)

    shape: ClassVar[str] = "capsule"

    @classmethod
    def from_spec(cls, spec: CapsuleSpec) -> Capsule:
        return capsule(spec.start, spec.end, spec.radius)

    @property
    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """The end points of its segment."""
        c, a = np.asarray(self.center), np.asarray(self.axis)
        half = self.sizes[1] / 2.0
        return c - a * half, c + a * half

    def fcl_object(self) -> fcl.CollisionObject:
        q = quat_z_to(np.asarray(self.axis, dtype=float))[0]
        return _placed(fcl.Capsule(self.sizes[0], self.sizes[1]), q, self.center)

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        r = self.sizes[0]
        a, b = self.endpoints
        return np.minimum(a, b) - r, np.maximum(a, b) + r

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        d = p - np.asarray(self.center, dtype=float)
        r, length = self.sizes
        a = np.asarray(self.axis, dtype=float)
        s = np.clip(d @ a, -length / 2, length / 2)
        return np.linalg.norm(d - s[:, None] * a, axis=1) - r

    def grid_signed_distance(
        self, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, cap: float | None = None
    ) -> np.ndarray:
        dx, dy, dz = _grid_offsets(self.center, xs, ys, zs)
        r, length = self.sizes
        ax, ay, az = self.axis
        s = np.clip(dx * ax + dy * ay + dz * az, -length / 2, length / 2)
        return np.sqrt((dx - s * ax) ** 2 + (dy - s * ay) ** 2 + (dz - s * az) ** 2) - r

    def draw(self, ax: Any, color: str) -> None:
        c, a, length = np.asarray(self.center), np.asarray(self.axis), self.sizes[1]
        seg = np.stack([c - a * length / 2, c + a * length / 2])
        ax.plot(*seg.T, color=color, linewidth=1.5)


def capsule(start, end, radius: float, kind: str = "line") -> Capsule:
    a, b = np.asarray(start, float), np.asarray(end, float)
    length = float(np.linalg.norm(b - a))
    axis = (b - a) / length if length > 0 else np.array([0.0, 0.0, 1.0])
    return Capsule(_t((a + b) / 2), (float(radius), length), axis=_t(axis), kind=kind)


def quat_z_to(direction: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) rotating +z onto each unit row of ``direction`` (M, 3)."""
    d = np.atleast_2d(direction)
    w = 1.0 + d[:, 2]
    q = np.stack([w, -d[:, 1], d[:, 0], np.zeros(len(d))], axis=1)
    flip = w < 1e-9  # pointing down: rotate pi about x
    q[flip] = (0.0, 1.0, 0.0, 0.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# ---------------------------------------------------------------- sphere
@register_shape
@dataclass(frozen=True)
class Sphere(Obstacle):
    """A sphere: sizes (radius,)."""

    shape: ClassVar[str] = "sphere"

    @classmethod
    def from_spec(cls, spec: SphereSpec) -> Sphere:
        return sphere(spec.center, spec.radius)

    def fcl_object(self) -> fcl.CollisionObject:
        return _placed(fcl.Sphere(self.sizes[0]), _IDENTITY_Q, self.center)

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(self.center, dtype=float)
        half = np.full(3, self.sizes[0])
        return c - half, c + half

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        d = p - np.asarray(self.center, dtype=float)
        return np.linalg.norm(d, axis=1) - self.sizes[0]

    def grid_signed_distance(
        self, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, cap: float | None = None
    ) -> np.ndarray:
        dx, dy, dz = _grid_offsets(self.center, xs, ys, zs)
        return np.sqrt(dx**2 + dy**2 + dz**2) - self.sizes[0]

    def draw(self, ax: Any, color: str) -> None:
        c, r = np.asarray(self.center), self.sizes[0]
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(0, np.pi, 10))
        ax.plot_surface(
            c[0] + r * np.cos(u) * np.sin(v),
            c[1] + r * np.sin(u) * np.sin(v),
            c[2] + r * np.cos(v),
            color=color,
            alpha=0.8,
            linewidth=0,
        )


def sphere(center, radius: float, kind: str = "sphere") -> Sphere:
    return Sphere(_t(center), (float(radius),), kind=kind)


# ---------------------------------------------------------------- mesh
@register_shape
@dataclass(frozen=True)
class Mesh(Obstacle):
    """A triangle mesh read from ``file`` (see the module docstring): ``center`` and ``sizes``
    are those of its axis-aligned bounding box."""

    file: str = ""  # the absolute path of its .stl / .obj file
    scale: float = 1.0
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # where its origin goes

    shape: ClassVar[str] = "mesh"
    fcl_bvh: ClassVar[bool] = True

    @classmethod
    def from_spec(cls, spec: MeshSpec) -> Mesh:
        return mesh(spec.file, spec.position, spec.scale, spec.yaw, kind=spec.kind)

    def fcl_object(self) -> fcl.CollisionObject:
        return fcl.CollisionObject(_mesh_bvh(self), fcl.Transform())

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(self.center, dtype=float)
        return c - np.asarray(self.sizes) / 2, c + np.asarray(self.sizes) / 2

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        return _mesh_signed_distance(self, np.asarray(p, dtype=float))

    def grid_signed_distance(
        self, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, cap: float | None = None
    ) -> np.ndarray:
        """Capped at ``cap`` (``±cap``; the work is limited to what can be below it)."""
        return _mesh_grid_signed_distance(self, xs, ys, zs, np.inf if cap is None else cap)

    def draw(self, ax: Any, color: str) -> None:
        """Its triangles (from its file); its bounding box when the file is gone."""
        try:
            faces = list(mesh_triangles(self))
        except (MeshError, OSError):
            faces = _box_faces(self.center, self.sizes, 0.0)
        ax.add_collection3d(_poly(faces, color, "#555555", 0.1, 0.8))


def mesh(
    file: str | Path,
    position=(0.0, 0.0, 0.0),
    scale: float = 1.0,
    yaw: float = 0.0,
    kind: str = "structure",
) -> Mesh:
    """A triangle-mesh obstacle from ``file`` (see the module docstring); raises
    :class:`MeshError` when the file cannot be read."""
    path, position = str(Path(file).resolve()), _t(position)
    verts = _mesh_vertices(path, float(scale), float(yaw), position)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    return Mesh(
        _t((lo + hi) / 2),
        _t(hi - lo),
        float(yaw),
        kind=kind,
        file=path,
        scale=float(scale),
        position=position,
    )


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
        raise MeshError(
            f"cannot read mesh {file} ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''})"
        ) from None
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
    return np.array(
        [[np.cos(th), -np.sin(th), 0.0], [np.sin(th), np.cos(th), 0.0], [0.0, 0.0, 1.0]]
    )


@functools.lru_cache(maxsize=64)
def _mesh_vertices(file: str, scale: float, yaw: float, position: tuple) -> np.ndarray:
    verts, _ = load_mesh(file)
    out = (verts * scale) @ _rot_z(yaw).T + np.asarray(position, dtype=float)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=64)
def mesh_triangles(ob: Mesh) -> np.ndarray:
    """World coordinates (F, 3, 3) of the triangles of the mesh obstacle ``ob``."""
    _, faces = load_mesh(ob.file)
    tri = _mesh_vertices(ob.file, ob.scale, ob.yaw, ob.position)[faces]
    tri.setflags(write=False)
    return tri


@functools.lru_cache(maxsize=64)
def _mesh_bvh(ob: Mesh) -> fcl.BVHModel:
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
        den = (
            la * lb * lc
            + (ax * bx + ay * by + az * bz) * lc
            + (ax * cx + ay * cy + az * cz) * lb
            + (bx * cx + by * cy + bz * cz) * la
        )
        w = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
        out[s : s + step] = np.abs(w) > 0.5
    return out


def _mesh_signed_distance(ob: Mesh, p: np.ndarray, chunk: int = 1 << 20) -> np.ndarray:
    tri = mesh_triangles(ob)
    d2 = np.empty(len(p))
    step = max(1, chunk // len(tri))
    for s in range(0, len(p), step):
        q = p[s : s + step, None, :]
        d2[s : s + step] = _triangle_d2(q, tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]).min(
            axis=1
        )
    d = np.sqrt(d2)
    lo, hi = ob.aabb()
    box = np.all((p >= lo) & (p <= hi), axis=1)
    inside = np.zeros(len(p), dtype=bool)
    inside[box] = _winding_inside(p[box], tri)
    return np.where(inside, -d, d)


_MESH_GRIDS: OrderedDict[tuple, np.ndarray] = OrderedDict()
_MESH_GRIDS_MAX = 64


def _mesh_grid_signed_distance(
    ob: Mesh, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, cap: float
) -> np.ndarray:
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
        sl = tuple(
            slice(int(np.searchsorted(ax, lo[k], "left")), int(np.searchsorted(ax, hi[k], "right")))
            for k, ax in enumerate(axes)
        )
        if any(s.stop <= s.start for s in sl):
            continue
        pts = np.stack(np.meshgrid(xs[sl[0]], ys[sl[1]], zs[sl[2]], indexing="ij"), axis=-1)
        view = d2[sl]
        np.minimum(view, _triangle_d2(pts, t[0], t[1], t[2]), out=view)
    dist = np.sqrt(d2)
    lo, hi = ob.aabb()
    sl = tuple(
        slice(int(np.searchsorted(ax, lo[k], "left")), int(np.searchsorted(ax, hi[k], "right")))
        for k, ax in enumerate(axes)
    )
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
