"""Tables and pictures of evaluations and comparisons: markdown tables with 95 % intervals,
learning curves with bootstrap bands, and the compare report's verdicts."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fleet.evaluate import METRICS, Metric, bootstrap_mean
from fleet.plots import moving_average

#: +1: higher is better, -1: lower is better, 0: neither (descriptive: a UAV that crashes early
#: flies a short path on little energy)
DIRECTION: dict[str, int] = {
    "reached_rate": 1, "crashed_rate": -1, "crash_obstacle_rate": -1, "crash_uav_rate": -1,
    "crash_ground_rate": -1, "crash_landing_rate": -1, "battery_rate": -1, "timeout_rate": -1,
    "landed_rate": 0,
    "targets_inspected": 1,
    "inspected_rate": 1,
    "mean_return": 1, "path_length": 0, "turns": 0, "energy": 0, "first_leg_length": 0,
    "oracle_length": 0, "length_ratio": -1, "first_leg_turns": 0, "oracle_turns": 0,
    "turns_ratio": -1, "point_length_ratio": -1, "point_turns_ratio": -1,
}  # fmt: skip
_LEARNER_COLORS = ["#08519c", "#d94801", "#238b45", "#6a51a3", "#cb181d", "#525252"]


def fmt(key: str, value: float | None) -> str:
    """A metric value as the tables show it (rates in %, ratios with 2 decimals)."""
    if value is None:
        return "—"
    if key.endswith("_rate"):
        return f"{100 * value:.1f}%"
    if key.endswith("_ratio"):
        return f"{value:.2f}×"
    return f"{value:.1f}" if abs(value) < 1e4 else f"{value:.0f}"


def fmt_metric(key: str, m: Metric) -> str:
    if m.value is None:
        return "—"
    if m.low is None:
        return fmt(key, m.value)
    return f"{fmt(key, m.value)} [{fmt(key, m.low)}, {fmt(key, m.high)}]"


def shown_metrics(shared: bool) -> list[str]:
    """Metric keys of the tables (targets inspected only in shared mode)."""
    return [k for k in METRICS if shared or k not in ("targets_inspected", "inspected_rate")]


def eval_table(metrics: dict[str, Metric], shared: bool) -> str:
    """One evaluation as a markdown table: metric, value, 95 % bootstrap interval."""
    lines = ["| metric | value | 95% CI |", "|---|---:|---:|"]
    for key in shown_metrics(shared):
        m = metrics[key]
        ci = "" if m.low is None else f"[{fmt(key, m.low)}, {fmt(key, m.high)}]"
        lines.append(f"| {METRICS[key]} | {fmt(key, m.value)} | {ci} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------- compare
def over_seeds(values: Sequence[float | None], seed: int = 0) -> Metric:
    """Mean over seeds with a 95 % bootstrap interval (resampling seeds); one seed has a mean
    but no interval (resampling one value would give the point as its own interval)."""
    known = [v for v in values if v is not None]
    if len(known) < 2:
        return Metric(float(known[0]) if known else None)
    return bootstrap_mean(np.array(values, dtype=object), seed=seed)


def compare_table(by_learner: dict[str, dict[str, Metric]], shared: bool) -> str:
    """Learners side by side: mean over seeds [95 % bootstrap interval over seeds]."""
    learners = list(by_learner)
    lines = ["| metric | " + " | ".join(learners) + " |", "|---|" + "---:|" * len(learners)]
    for key in shown_metrics(shared):
        cells = [fmt_metric(key, by_learner[name][key]) for name in learners]
        lines.append(f"| {METRICS[key]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def verdicts(by_learner: dict[str, dict[str, Metric]], shared: bool) -> list[str]:
    """Who wins on what: the best mean wins when its interval overlaps no other learner's."""
    out = []
    for key in shown_metrics(shared):
        sign = DIRECTION.get(key, 0)
        rows = [(name, m[key]) for name, m in by_learner.items() if m[key].value is not None]
        if sign == 0 or len(rows) < 2:
            continue
        rows.sort(key=lambda r: -sign * r[1].value)
        (best, bm), others = rows[0], rows[1:]
        label = METRICS[key]
        numbers = ", ".join(f"{n} {fmt_metric(key, m)}" for n, m in rows)
        if all(bm.value == m.value for _, m in others):
            out.append(f"- **{label}**: a tie ({numbers}).")
        elif bm.low is None or any(m.low is None for _, m in others):
            out.append(
                f"- **{label}**: not decided — fewer than 2 seeds give no interval over seeds "
                f"({numbers}); {best} is ahead on the mean."
            )
        elif all(_apart(bm, m) for _, m in others):
            out.append(f"- **{label}**: **{best}** wins ({numbers}); the intervals do not overlap.")
        else:
            out.append(
                f"- **{label}**: no clear winner — the intervals overlap ({numbers}); "
                f"{best} is ahead on the mean."
            )
    return out


def _apart(a: Metric, b: Metric) -> bool:
    if a.low is None or b.low is None:
        return False
    return a.high < b.low or b.high < a.low


# ---------------------------------------------------------------------- curves
def run_curve(rows: list[dict[str, Any]], x_key: str, window: int) -> tuple[np.ndarray, ...]:
    """x (env steps or episodes) and the moving averages of score and success of one run."""
    x = np.array([r[x_key] for r in rows], dtype=float)
    score = moving_average([r["return_sum"] for r in rows], window)
    success = moving_average([r["success"] for r in rows], window)
    return x, score, success


def band(curves: np.ndarray, n_boot: int = 1000, seed: int = 0) -> tuple[np.ndarray, ...]:
    """Mean over runs (axis 0) and its 95 % bootstrap band, pointwise, for (S, G) curves."""
    mean = curves.mean(axis=0)
    if len(curves) < 2:
        return mean, mean, mean
    idx = np.random.default_rng(seed).integers(0, len(curves), size=(n_boot, len(curves)))
    boot = curves[idx].mean(axis=1)  # (B, G)
    lo, hi = np.percentile(boot, [2.5, 97.5], axis=0)
    return mean, lo, hi


def learning_curves(
    runs: dict[str, list[list[dict[str, Any]]]],
    out: Path,
    title: str,
    x_key: str = "env_steps",
    window: int = 100,
    points: int = 200,
) -> None:
    """Mean learning curve of each learner over its seeds with a 95 % bootstrap band.

    ``runs[learner]`` holds one metrics.jsonl (list of rows) per seed. Each run's moving
    averages are interpolated to a common grid of ``x_key`` from 0 to the shortest run's end.
    """
    curves = {
        name: [run_curve(rows, x_key, window) for rows in seeds if rows]
        for name, seeds in runs.items()
    }
    ends = [c[0][-1] for cs in curves.values() for c in cs]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    if ends:
        starts = [c[0][0] for cs in curves.values() for c in cs]
        grid = np.linspace(max(starts), min(ends), points)
        for i, (name, cs) in enumerate(curves.items()):
            if not cs:
                continue
            color = _LEARNER_COLORS[i % len(_LEARNER_COLORS)]
            for ax, col in zip(axes, (1, 2), strict=True):
                ys = np.stack([np.interp(grid, c[0], c[col]) for c in cs])
                mean, lo, hi = band(ys)
                ax.plot(
                    grid,
                    mean,
                    color=color,
                    linewidth=1.8,
                    label=f"{name} (mean of {len(cs)} seed{'s' if len(cs) > 1 else ''})",
                )
                ax.fill_between(grid, lo, hi, color=color, alpha=0.22, linewidth=0)
    xlabel = "env steps" if x_key == "env_steps" else "episodes"
    axes[0].set_ylabel(f"score (sum of UAV returns), mean of last {window} episodes")
    axes[1].set_ylabel(f"success rate, mean of last {window} episodes")
    axes[1].set_ylim(-0.02, 1.02)
    for ax in axes:
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(f"{title}\nshaded: 95% bootstrap confidence band over seeds", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
