"""Write the example meshes of ``scenarios/mesh_plant.yaml`` (run from anywhere)::

    python examples/meshes/make_meshes.py

Both go to ``scenarios/assets/`` (shipped with the package, next to the scenario files):

- ``cooling_tower.stl``: a solid hyperboloid cooling tower, 18 cells high, 7 cells base radius
  (binary STL, 288 triangles);
- ``lattice_tower.obj``: a transmission tower of square struts, 16 cells high with a cross-arm
  at 14 cells for the conductors (Wavefront OBJ, 348 triangles).

Both have their origin at the centre of their footprint on the ground, so a scenario places
them with ``position: [x, y, 0]``. Plain numpy: no trimesh needed to write them.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

#: where the meshes go: the shipped scenarios' assets (paths in mesh_plant.yaml are
#: relative to the scenario file)
ASSETS = Path(__file__).resolve().parents[2] / "scenarios" / "assets"


def cooling_tower(segments: int = 16, bands: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and outward triangles of a closed hyperboloid: radius 7 at the ground, a throat
    of 4.5 at z = 13, top at z = 18."""
    height, throat, z_throat, base = 18.0, 4.5, 13.0, 7.0
    c = z_throat / np.sqrt((base / throat) ** 2 - 1.0)
    z = np.linspace(0.0, height, bands + 1)
    r = throat * np.sqrt(1.0 + ((z - z_throat) / c) ** 2)
    th = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(th), np.sin(th)], axis=1)
    verts = [
        np.column_stack([ring * rk, np.full(segments, zk)]) for rk, zk in zip(r, z, strict=True)
    ]
    verts = np.vstack([*verts, [[0.0, 0.0, 0.0], [0.0, 0.0, height]]])
    bottom, top = len(verts) - 2, len(verts) - 1
    faces = []
    for k in range(bands):
        for i in range(segments):
            a, b = k * segments + i, k * segments + (i + 1) % segments
            faces += [(a, b, b + segments), (a, b + segments, a + segments)]
    last = bands * segments
    for i in range(segments):
        j = (i + 1) % segments
        faces += [(bottom, j, i), (top, last + i, last + j)]
    return verts, np.array(faces)


def _strut(a, b, width: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed square prism of side ``width`` from ``a`` to ``b`` (8 vertices, 12 triangles)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = (b - a) / np.linalg.norm(b - a)
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    h = width / 2
    corners = [(-h, -h), (h, -h), (h, h), (-h, h)]
    verts = np.array([end + su * u + sv * v for end in (a, b) for su, sv in corners])
    faces = [(0, 2, 1), (0, 3, 2), (4, 5, 6), (4, 6, 7)]  # the two end caps
    for i in range(4):
        j = (i + 1) % 4
        faces += [(i, j, j + 4), (i, j + 4, i + 4)]
    return verts, np.array(faces)


def lattice_tower(width: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Four tapering legs, horizontal braces at three levels, one diagonal per face and
    section, and a cross-arm at z = 14 (29 struts)."""
    levels = np.array([0.0, 6.0, 11.0, 16.0])
    half = 3.0 - 2.0 * levels / 16.0  # half-width of the square section at each level
    signs = [(-1, -1), (1, -1), (1, 1), (-1, 1)]

    def corner(level: int, k: int) -> np.ndarray:
        sx, sy = signs[k % 4]
        return np.array([sx * half[level], sy * half[level], levels[level]])

    struts = [(corner(0, k), corner(3, k)) for k in range(4)]  # legs
    for lv in (1, 2, 3):
        struts += [(corner(lv, k), corner(lv, k + 1)) for k in range(4)]  # braces
    for lv in range(3):
        struts += [(corner(lv, k), corner(lv + 1, k + 1)) for k in range(4)]  # diagonals
    struts.append((np.array([-6.0, 0.0, 14.0]), np.array([6.0, 0.0, 14.0])))  # cross-arm
    verts, faces = [], []
    for a, b in struts:
        v, f = _strut(a, b, width)
        faces.append(f + sum(len(x) for x in verts))
        verts.append(v)
    return np.vstack(verts), np.vstack(faces)


def write_stl(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    tri = verts[faces].astype(np.float32)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    with open(path, "wb") as fh:
        fh.write(b"fleet example mesh".ljust(80, b" "))
        fh.write(struct.pack("<I", len(tri)))
        for n, t in zip(normals.astype(np.float32), tri, strict=True):
            fh.write(n.tobytes() + t.tobytes() + b"\0\0")


def write_obj(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    lines = ["# fleet example mesh: lattice transmission tower"]
    lines += [f"v {x:.4f} {y:.4f} {z:.4f}" for x, y, z in verts]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    ASSETS.mkdir(parents=True, exist_ok=True)
    write_stl(ASSETS / "cooling_tower.stl", *cooling_tower())
    write_obj(ASSETS / "lattice_tower.obj", *lattice_tower())
    for name in ("cooling_tower.stl", "lattice_tower.obj"):
        print(ASSETS / name)


if __name__ == "__main__":
    main()
