"""``fleet render``: one greedy flight as an animated 3D picture (GIF, or MP4 with ffmpeg).

The plant, its targets (yellow, grey once inspected), every UAV with its trail (in shared mode a
dashed line to the point it is assigned), and a caption
with the step, each UAV's battery and the wind at the fleet. Headless (matplotlib's Agg).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fleet.collect import Collector, EpisodeRecord
from fleet.envs import InspectionEnv
from fleet.envs.render import UAV_COLORS, draw_scene
from fleet.envs.scenario import Scenario
from fleet.envs.sensing import WIND_SCALE_KMH
from fleet.errors import RunError
from fleet.policy import Policy


@dataclass
class Flight:
    """One episode step by step: ``positions[t]`` (N, 3), battery fractions, wind, targets."""

    seed: int
    scene: dict[str, Any]
    positions: list[np.ndarray] = field(default_factory=list)
    alive: list[np.ndarray] = field(default_factory=list)
    battery: list[np.ndarray] = field(default_factory=list)
    wind: list[np.ndarray] = field(default_factory=list)  # km/h at the first flying UAV
    inspected: list[np.ndarray] = field(default_factory=list)
    assigned: list[np.ndarray] = field(default_factory=list)  # (N,) target index, -1: spare
    outcomes: list[str] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return len(self.positions) - 1


def fly(policy: Policy, scenario: Scenario, seed: int) -> Flight:
    """Fly one greedy episode of ``scenario`` reset with ``seed`` (the rollout of
    :class:`fleet.collect.Collector`, one copy) and record every step."""
    frames = _Frames(seed)
    Collector.for_episodes(scenario, [seed], 1, watcher=frames).play(policy)
    return frames.flight


@dataclass
class _Frames:
    """The :class:`fleet.collect.Watcher` of :func:`fly`: one :class:`Flight` frame after the
    reset and after each step."""

    seed: int
    flight: Flight = field(init=False)

    def started(
        self, e: int, k: int, env: InspectionEnv, obs: np.ndarray, infos: dict[str, dict]
    ) -> None:
        self.flight = Flight(seed=self.seed, scene=env.scene())
        self._add(env, obs, infos, np.ones(len(env.possible_agents), dtype=bool))

    def stepped(
        self,
        e: int,
        env: InspectionEnv,
        actions: list[int],
        obs: np.ndarray,
        infos: dict[str, dict],
    ) -> None:
        self._add(env, obs, infos, np.array([a in env.agents for a in env.possible_agents]))

    def ended(self, e: int, env: InspectionEnv, record: EpisodeRecord) -> None:
        self.flight.outcomes = list(record.outcomes)

    def _add(
        self,
        env: InspectionEnv,
        obs: np.ndarray,
        infos: dict[str, dict[str, Any]],
        alive: np.ndarray,
    ) -> None:
        """One frame: ``obs`` the UAVs' observation rows (finished ones: their last), ``infos``
        those of the UAVs that just reset or acted (the others keep their last battery)."""
        flight, agents = self.flight, env.possible_agents
        flight.positions.append(env.positions)
        flight.alive.append(alive.copy())
        last = flight.battery[-1] if flight.battery else np.ones(len(agents))
        flight.battery.append(
            np.array([infos[a]["battery"] if a in infos else last[i] for i, a in enumerate(agents)])
        )
        who = int(np.argmax(alive)) if alive.any() else 0
        flight.wind.append(obs[who, env.obs_slices.slices["wind"]] * WIND_SCALE_KMH)
        flight.inspected.append(env.inspected)
        flight.assigned.append(env.assignment)


_TODO, _DONE = "#ffbf00", "#999999"  # a target's colour before and after its inspection


def frame_steps(steps: int, max_frames: int) -> np.ndarray:
    """The steps shown: every step, or ``max_frames`` evenly spaced ones (first and last kept)."""
    if steps + 1 <= max_frames:
        return np.arange(steps + 1)
    return np.unique(np.linspace(0, steps, max_frames).round().astype(int))


def _caption(flight: Flight, t: int) -> str:
    w = flight.wind[t]
    speed = float(np.hypot(w[0], w[1]))
    heading = float(np.degrees(np.arctan2(w[1], w[0])) % 360)
    battery = " ".join(f"{100 * b:.0f}%" for b in flight.battery[t][:8])
    more = " …" if len(flight.battery[t]) > 8 else ""
    done = int(flight.inspected[t].sum())
    end = f"   {', '.join(flight.outcomes)}" if t == flight.steps and flight.outcomes else ""
    return (
        f"step {t}/{flight.steps}   targets {done}/{len(flight.inspected[t])}   "
        f"wind {speed:.0f} km/h towards {heading:.0f}°\nbattery {battery}{more}{end}"
    )


def animate(
    flight: Flight, out: Path, title: str, fps: int = 10, max_frames: int = 200, dpi: int = 80
) -> int:
    """Write ``flight`` to ``out`` (.gif with Pillow, .mp4 with ffmpeg); returns the frames."""
    from matplotlib import animation

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    elif suffix == ".mp4":
        if not shutil.which("ffmpeg"):
            raise RunError(
                f"{out}: writing .mp4 needs ffmpeg on the PATH (apt-get install "
                "ffmpeg), or use --out flight.gif"
            )
        writer = animation.FFMpegWriter(fps=fps)
    else:
        raise RunError(f"{out}: unknown picture format {suffix or '(none)'}; use .gif or .mp4")
    steps = frame_steps(flight.steps, max_frames)
    scene = {**flight.scene, "targets": []}  # drawn below, recoloured as they are inspected
    fig = plt.figure(figsize=(7.0, 5.6))
    ax = fig.add_subplot(111, projection="3d")
    draw_scene(ax, scene, (), title)
    ax.view_init(elev=35, azim=-60)
    n = len(flight.positions[0])
    colors = [UAV_COLORS[i % len(UAV_COLORS)] for i in range(n)]
    trails = [ax.plot([], [], [], color=c, linewidth=1.6)[0] for c in colors]
    heads = [
        ax.plot([], [], [], marker="o", markersize=5, color=c, linestyle="")[0] for c in colors
    ]
    # a thin dashed line from each flying UAV to the point it is assigned (shared mode)
    shared = flight.scene.get("target_mode") == "shared"
    links = [ax.plot([], [], [], color=c, linewidth=0.8, linestyle="--")[0] for c in colors]
    targets = np.array([t["position"] for t in flight.scene["targets"]]).reshape(-1, 3)
    marks = ax.scatter(*targets.T, marker="*", s=120, color=_TODO, edgecolors="k", depthshade=False)
    caption = fig.text(0.02, 0.02, "", fontsize=8, family="monospace")
    track = np.stack(flight.positions)  # (T + 1, N, 3)

    def draw(t: int) -> list:
        for i in range(n):
            path = track[: t + 1, i]
            trails[i].set_data_3d(path[:, 0], path[:, 1], path[:, 2])
            heads[i].set_data_3d(path[-1:, 0], path[-1:, 1], path[-1:, 2])
            heads[i].set_alpha(1.0 if flight.alive[t][i] else 0.35)
            goal = int(flight.assigned[t][i]) if flight.assigned else -1
            if shared and flight.alive[t][i] and goal >= 0:
                seg = np.stack((path[-1], targets[goal]))
                links[i].set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
            else:
                links[i].set_data_3d([], [], [])
        marks.set_facecolor([_DONE if done else _TODO for done in flight.inspected[t]])
        caption.set_text(_caption(flight, t))
        return [*trails, *heads, *links, marks, caption]

    anim = animation.FuncAnimation(fig, draw, frames=steps.tolist(), blit=False)
    if out.parent != Path():
        out.parent.mkdir(parents=True, exist_ok=True)
    try:
        anim.save(str(out), writer=writer, dpi=dpi)
    finally:
        plt.close(fig)
    return len(steps)
