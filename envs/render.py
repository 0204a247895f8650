"""Matplotlib 3D drawing of a plant scene: buildings as solids, chimneys, power lines,
targets and UAV paths, as in the paper's figures. Works headless (Agg)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .shapes import obstacle_from_dict

_COLORS = {
    "building": "#8c8c8c",
    "chimney": "#a0522d",
    "tower": "#5a5a5a",
    "line": "#1f1f1f",
    "sphere": "#6a8caf",
    "structure": "#9a9a8a",
}
UAV_COLORS = [
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#9467bd",
    "#ff7f0e",
    "#17becf",
    "#e377c2",
    "#bcbd22",
]


#: how a flight's end is marked, by outcome (matplotlib marker; flying or unknown: a dot)
END_MARKERS = {"reached": "o", "crashed": "X", "battery": "s", "timeout": "d", "landed": "v"}


def draw_scene(
    ax,
    scene: dict[str, Any],
    paths: Sequence[np.ndarray] = (),
    title: str | None = None,
    outcomes: Sequence[str | None] = (),
) -> None:
    """Draw ``scene`` (``env.scene()``) and optional UAV ``paths`` [(T, 3)] on 3D axes; with
    ``outcomes`` (one per path) each flight's end is marked by :data:`END_MARKERS`, and a landed
    UAV's descent is drawn down to the ground, dotted."""
    for ob in scene["obstacles"]:  # each drawn by its shape class
        obstacle_from_dict(ob).draw(ax, _COLORS.get(ob.get("kind", ""), "#8c8c8c"))
    for tgt in scene["targets"]:
        p = tgt["position"]
        ax.scatter(
            *p,
            marker="*",
            s=120,
            color="#999999" if tgt["inspected"] else "#ffbf00",
            edgecolors="k",
            depthshade=False,
            zorder=5,
        )
    starts = np.asarray(scene["uavs"]["starts"])
    for i, path in enumerate(paths):
        color = UAV_COLORS[i % len(UAV_COLORS)]
        path = np.asarray(path)
        ax.plot(*path.T, color=color, linewidth=1.6)
        outcome = outcomes[i] if i < len(outcomes) else None
        end = path[-1]
        if outcome == "landed":
            ax.plot([end[0]] * 2, [end[1]] * 2, [end[2], 0.0], color=color, linestyle=":")
            end = np.array([end[0], end[1], 0.0])
        marker = END_MARKERS.get(outcome or "", ".")
        size = 18 if marker == "." else 40
        ax.scatter(*end, color=color, marker=marker, s=size, edgecolors="k", depthshade=False)
    if len(starts):
        ax.scatter(*starts.T, marker="o", s=20, color="#2ca02c", edgecolors="k", depthshade=False)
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


def figure_of_scene(
    scene: dict[str, Any],
    paths: Sequence[np.ndarray] = (),
    title: str | None = None,
    size=(7.0, 5.5),
):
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


class Canvas:
    """Where an env's frames are drawn: the figure of the last frame (each new frame closes
    the one before); the env holds one and closes it in its ``close()``."""

    def __init__(self) -> None:
        self.figure = None

    def close(self) -> None:
        """Close the last frame's figure, if any."""
        if self.figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self.figure)
            self.figure = None


def render_env(env, mode: str, canvas: Canvas) -> np.ndarray | None:
    """``rgb_array``: an (H, W, 3) uint8 picture; ``human``: show it in a window. The figure
    is kept on ``canvas`` (the one before is closed)."""
    import matplotlib.pyplot as plt

    scene = env.scene()
    title = f"{scene['scenario']}  step {scene['step']}"
    canvas.close()
    fig = canvas.figure = figure_of_scene(scene, env.paths(), title)
    if mode == "human":
        plt.pause(0.001)
        return None
    return figure_to_rgb(fig)
