"""Matplotlib 3D drawing of a plant scene: buildings as solids, chimneys, power lines,
targets and UAV paths, as in the paper's figures. Works headless (Agg)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

_COLORS = {"building": "#8c8c8c", "chimney": "#a0522d", "tower": "#5a5a5a", "line": "#1f1f1f",
           "sphere": "#6a8caf", "structure": "#9a9a8a"}
UAV_COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#e377c2",
               "#bcbd22"]


def _box_faces(ob: dict[str, Any]) -> list[np.ndarray]:
    c, (lx, ly, lz), th = np.asarray(ob["center"]), ob["sizes"], np.radians(ob["yaw"])
    corners = np.array([[sx * lx / 2, sy * ly / 2, sz * lz / 2]
                        for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    rot = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    v = corners @ rot.T + c
    quads = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [v[list(q)] for q in quads]


def _cylinder(ax, ob: dict[str, Any], color: str) -> None:
    c, (r, h) = np.asarray(ob["center"]), ob["sizes"]
    theta, z = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.array([-h / 2, h / 2]))
    ax.plot_surface(c[0] + r * np.cos(theta), c[1] + r * np.sin(theta), c[2] + z,
                    color=color, alpha=0.9, linewidth=0, shade=True)


def _sphere(ax, ob: dict[str, Any], color: str) -> None:
    c, r = np.asarray(ob["center"]), ob["sizes"][0]
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(0, np.pi, 10))
    ax.plot_surface(c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v),
                    c[2] + r * np.cos(v), color=color, alpha=0.8, linewidth=0)


def _mesh_faces(ob: dict[str, Any]) -> list[np.ndarray]:
    """A mesh obstacle's triangles (from its file); its bounding box when the file is gone."""
    from .geometry import MeshError, mesh, mesh_triangles

    try:
        return list(mesh_triangles(mesh(ob["file"], ob["position"], ob["scale"], ob["yaw"])))
    except (MeshError, OSError, KeyError):
        return _box_faces({**ob, "yaw": 0.0})


def draw_scene(ax, scene: dict[str, Any], paths: Sequence[np.ndarray] = (),
               title: str | None = None) -> None:
    """Draw ``scene`` (``env.scene()``) and optional UAV ``paths`` [(T, 3)] on 3D axes."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    for ob in scene["obstacles"]:
        color = _COLORS.get(ob.get("kind", ""), "#8c8c8c")
        if ob["shape"] == "box":
            ax.add_collection3d(Poly3DCollection(_box_faces(ob), facecolor=color,
                                                 edgecolor="#444444", linewidths=0.3, alpha=0.85))
        elif ob["shape"] == "cylinder":
            _cylinder(ax, ob, color)
        elif ob["shape"] == "mesh":
            ax.add_collection3d(Poly3DCollection(_mesh_faces(ob), facecolor=color,
                                                 edgecolor="#555555", linewidths=0.1, alpha=0.8))
        elif ob["shape"] == "capsule":
            c, a, length = np.asarray(ob["center"]), np.asarray(ob["axis"]), ob["sizes"][1]
            seg = np.stack([c - a * length / 2, c + a * length / 2])
            ax.plot(*seg.T, color=color, linewidth=1.5)
        else:
            _sphere(ax, ob, color)
    for tgt in scene["targets"]:
        p = tgt["position"]
        ax.scatter(*p, marker="*", s=120, color="#999999" if tgt["inspected"] else "#ffbf00",
                   edgecolors="k", depthshade=False, zorder=5)
    starts = np.asarray(scene["uavs"]["starts"])
    for i, path in enumerate(paths):
        color = UAV_COLORS[i % len(UAV_COLORS)]
        path = np.asarray(path)
        ax.plot(*path.T, color=color, linewidth=1.6)
        ax.scatter(*path[-1], color=color, s=18, depthshade=False)
    if len(starts):
        ax.scatter(*starts.T, marker="o", s=20, color="#2ca02c", edgecolors="k",
                   depthshade=False)
    bx, by, bz = scene["bounds"]
    ax.set_xlim(0, bx)
    ax.set_ylim(0, by)
    ax.set_zlim(0, bz)
    ax.set_zticks(np.linspace(0, bz, 3))
    ax.set_box_aspect((bx, by, max(bz, 0.25 * max(bx, by))))
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    if title:
        ax.set_title(title, fontsize=9)


def figure_of_scene(scene: dict[str, Any], paths: Sequence[np.ndarray] = (),
                    title: str | None = None, size=(7.0, 5.5)):
    """A new matplotlib Figure with the scene drawn."""
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg",) and not _has_display():
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=size)
    ax = fig.add_subplot(111, projection="3d")
    draw_scene(ax, scene, paths, title)
    fig.tight_layout()
    return fig


def _has_display() -> bool:
    import os

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def figure_to_rgb(fig) -> np.ndarray:
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def render_env(env, mode: str) -> np.ndarray | None:
    """``rgb_array``: an (H, W, 3) uint8 picture; ``human``: show it in a window."""
    import matplotlib.pyplot as plt

    scene = env.scene()
    title = f"{scene['scenario']}  step {scene['step']}"
    if env._figure is not None:
        plt.close(env._figure)
    fig = figure_of_scene(scene, env.paths(), title)
    env._figure = fig
    if mode == "human":
        plt.pause(0.001)
        return None
    return figure_to_rgb(fig)
