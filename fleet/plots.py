"""Run pictures: the learning curve (paper's figures 4 and 5) and greedy flights (figures 6, 7)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fleet.envs.render import draw_scene


def moving_average(x: Sequence[float], window: int) -> np.ndarray:
    """Trailing mean over up to ``window`` values (same length as ``x``)."""
    x = np.asarray(x, dtype=float)
    if len(x) == 0:
        return x
    c = np.cumsum(np.insert(x, 0, 0.0))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def learning_curve(metrics: list[dict[str, Any]], out: Path, title: str, window: int = 100) -> None:
    """Score per episode with its moving average, and the success rate, against episodes."""
    ep = np.arange(1, len(metrics) + 1)
    score = [m["return_sum"] for m in metrics]
    success = [m["success"] for m in metrics]
    crashed = [np.mean([o == "crashed" for o in m["outcome"]]) for m in metrics]
    shared = any(m.get("targets", 1) > 1 for m in metrics)
    what = "points inspected" if shared else "flights reached"
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(ep, score, color="#9ecae1", linewidth=0.6, label="score (episode)")
    ax.plot(
        ep,
        moving_average(score, window),
        color="#08519c",
        linewidth=1.8,
        label=f"score, mean of last {window}",
    )
    ax.set_xlabel("episode")
    ax.set_ylabel("score (sum of UAV returns)")
    ax2 = ax.twinx()
    ax2.plot(
        ep,
        moving_average(success, window),
        color="#31a354",
        linewidth=1.6,
        label=f"{what}, fraction (last {window})",
    )
    ax2.plot(
        ep,
        moving_average(crashed, window),
        color="#cb181d",
        linewidth=1.2,
        label=f"flights crashed, fraction (last {window})",
    )
    ax2.set_ylim(0, 1.02)
    ax2.set_ylabel(f"fraction: {what} / flights crashed")
    reached = 0  # mark where each stage is first played (copies still finish older ones)
    for i, stage in enumerate(m.get("stage", 0) for m in metrics):
        if stage > reached:
            reached = stage
            ax.axvline(ep[i], color="#999999", linestyle="--", linewidth=0.8)
            ax.text(  # upright beside its line: close promotions do not print over each other
                ep[i],
                ax.get_ylim()[1],
                f"stage {stage} ",
                fontsize=7,
                rotation=90,
                ha="right",
                va="top",
                color="#666666",
            )
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], loc="lower right", fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def outcome_caption(seed: int, outcomes: list[str]) -> str:
    """``seed S: reached, crashed`` for a few UAVs; for a fleet of more than four, how many
    flights ended each way, in the order the outcomes first appear among the UAVs
    (``seed S: 20 landed, 3 reached, 1 crashed``)."""
    if len(outcomes) <= 4:
        return f"seed {seed}: {', '.join(outcomes)}"
    counts = Counter(outcomes)
    return f"seed {seed}: {', '.join(f'{n} {name}' for name, n in counts.items())}"


def kept_flights(result: Any) -> list[tuple]:
    """The flights an evaluation ``result`` kept, as :func:`flight_grid` takes them."""
    return [
        (ep.scene, ep.paths, outcome_caption(ep.seed, ep.record.outcomes), ep.record.outcomes)
        for ep in result.episodes
        if ep.paths
    ]


def flight_grid(flights: list[tuple], out: Path, title: str) -> None:
    """Up to four greedy flights ``(scene, paths, caption)`` or ``(scene, paths, caption,
    outcomes)`` in 3D, side by side (outcomes: the end markers, see ``draw_scene``)."""
    flights = flights[:4]
    if not flights:
        return
    cols = 2 if len(flights) > 1 else 1
    rows = int(np.ceil(len(flights) / cols))
    fig = plt.figure(figsize=(6.2 * cols, 4.8 * rows))
    for i, (scene, paths, caption, *outcomes) in enumerate(flights):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        draw_scene(ax, scene, paths, caption, outcomes[0] if outcomes else ())
        ax.view_init(elev=35, azim=-60)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
