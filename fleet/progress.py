"""What a training run reports while it trains, and how far it has come.

- :class:`MetricsLog`: ``metrics.jsonl``, one JSON line per finished episode;
- :class:`WindowStats`: the rates over the last episodes (the progress line, summary.json);
- :class:`CurriculumTracker`: the run's stage of the scenario's curriculum;
- :class:`Progress` and :func:`status_line`: the live progress bar or line;
- :class:`Scalars`: the optional TensorBoard scalars; :func:`write_plots`: the run's pictures;
- :func:`torchrl_warnings_only`: keeps torchrl's INFO lines out of the progress output while a
  run trains.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import sys
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fleet.collect import EpisodeRecord, describe_rates, flight_rates
from fleet.envs.scenario import Scenario
from fleet.errors import RunError
from fleet.run_io import atomic_write_bytes


@dataclass
class MetricsLog:
    """``metrics.jsonl``: one JSON line per episode, flushed as written."""

    path: Path

    def truncate(self, episodes: int) -> None:
        """Keep exactly the first ``episodes`` complete lines (after a resume)."""
        lines = self.read()[:episodes]
        if len(lines) < episodes:
            raise RunError(
                f"{self.path}: holds {len(lines)} episodes, checkpoint expects {episodes}"
            )
        atomic_write_bytes(self.path, "".join(json.dumps(m) + "\n" for m in lines).encode())

    def read(self) -> list[dict[str, Any]]:
        if not self.path.exists():
            return []
        out = []
        for line in self.path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                break  # a line cut by a kill: it and anything after it are dropped
        return out

    def open(self) -> None:
        self._fh = open(self.path, "a", buffering=1)  # noqa: SIM115 - kept open for the run

    def sync(self) -> None:
        """Put the rows written so far on disk (before a checkpoint that counts them)."""
        if getattr(self, "_fh", None):
            self._fh.flush()
            os.fsync(self._fh.fileno())

    def write(self, row: dict[str, Any]) -> None:
        self._fh.write(json.dumps(row) + "\n")

    def close(self) -> None:
        if getattr(self, "_fh", None):
            self._fh.close()
            self._fh = None


@dataclass
class WindowStats:
    """Moving-window rates for the progress bar and the logs."""

    window: int
    records: deque = field(default_factory=deque)

    def __post_init__(self) -> None:
        self.records = deque(self.records, maxlen=self.window)

    def add(self, rec: EpisodeRecord) -> None:
        self.records.append(rec)

    def rates(self) -> dict[str, float]:
        return flight_rates(list(self.records))


@dataclass
class CurriculumTracker:
    """The run's progress through the scenario's curriculum (whose schema is
    :class:`fleet.envs.scenario.Curriculum`): promote to the next stage when the success rate
    over ``window`` episodes (all in the current stage) reaches the stage's ``promote_at``."""

    scenario: Scenario
    enabled: bool
    stage: int | None = None
    history: deque = field(default_factory=deque)

    def __post_init__(self) -> None:
        if self.enabled and self.scenario.curriculum.stages and self.stage is None:
            self.stage = 0
        self.window = self.scenario.curriculum.window
        self.history = deque(self.history, maxlen=self.window)

    @property
    def name(self) -> str:
        if self.stage is None:
            return "-"
        return self.scenario.curriculum.stages[self.stage].name

    @property
    def final(self) -> bool:
        """Whether the run plays the scenario's final stage (or has no curriculum)."""
        return self.stage in (None, self.scenario.n_stages - 1)

    def record(self, success: float) -> bool:
        """Add one episode's success; True when this promotes to the next stage."""
        if self.stage is None:
            return False
        self.history.append(success)
        stages = self.scenario.curriculum.stages
        if self.stage + 1 >= len(stages) or len(self.history) < self.window:
            return False
        if np.mean(self.history) >= stages[self.stage].promote_at:
            self.stage += 1
            self.history.clear()
            return True
        return False

    def state(self) -> dict[str, Any]:
        return {
            "stage": -1 if self.stage is None else self.stage,
            "history": [float(x) for x in self.history],
        }

    def load_state(self, state: dict[str, Any]) -> None:
        self.stage = None if state["stage"] < 0 else int(state["stage"])
        self.history.extend(state["history"])


class Progress:
    """A live progress bar on a terminal, a line every few seconds elsewhere (logs, CI)."""

    def __init__(self, total: int, unit: str, quiet: bool = False) -> None:
        self.total, self.unit, self.quiet = total, unit, quiet
        self._last = 0.0
        self._bar = None
        if not quiet and sys.stdout.isatty():
            from rich.progress import BarColumn, TextColumn, TimeElapsedColumn
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(
                TextColumn("[bold]train"),
                BarColumn(),
                TextColumn("{task.percentage:>3.0f}%"),
                TimeElapsedColumn(),
                TextColumn("{task.fields[info]}"),
                refresh_per_second=4,
            )
            self._task = self._bar.add_task("train", total=total, info="")
            self._bar.start()

    def update(self, done: int, info: str) -> None:
        if self.quiet:
            return
        if self._bar is not None:
            self._bar.update(self._task, completed=min(done, self.total), info=info)
            return
        now = time.monotonic()
        if now - self._last >= 10.0:
            self._last = now
            print(f"[{100 * min(done, self.total) / self.total:5.1f}%] {info}", flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


def status_line(
    episodes: int,
    rate: float,
    epsilon: float,
    stats: WindowStats,
    curriculum: CurriculumTracker,
    scenario: Scenario,
) -> str:
    """The progress line: episodes, agent-steps/s, ε, the window's rates, score and stage."""
    r = stats.rates()
    stages = scenario.n_stages if curriculum.stage is not None else 0
    stage = f"{curriculum.stage + 1}/{stages} {curriculum.name}" if stages else "-"
    return (
        f"ep {episodes}  {rate:,.0f} agent-steps/s  ε {epsilon:.3f}  "
        f"{describe_rates(r, scenario, decimals=0)}  "
        f"score {r['mean_return_sum']:.1f}  stage {stage}"
    )


class Scalars:
    """The run's TensorBoard scalars in ``folder`` (``tb/``); nothing without tensorboard."""

    def __init__(self, folder: Path) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard is optional
            self.writer = None
        else:
            self.writer = SummaryWriter(str(folder))

    def episode(self, n: int, rec: EpisodeRecord, row: dict[str, Any], epsilon: float) -> None:
        """Episode ``n`` of the run (``row``: its metrics.jsonl line)."""
        if self.writer is not None:
            self.writer.add_scalar("episode/return_sum", row["return_sum"], n)
            self.writer.add_scalar("episode/success", rec.success, n)
            self.writer.add_scalar("train/epsilon", epsilon, n)
            self.writer.add_scalar("train/stage", rec.stage, n)

    def validation(self, env_steps: int, rates: dict[str, float]) -> None:
        if self.writer is not None:
            self.writer.add_scalar("validation/success", rates["success_rate"], env_steps)
            self.writer.add_scalar("validation/crashed", rates["crashed_rate"], env_steps)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def write_plots(
    out: Path, title: str, rows: list[dict[str, Any]], result: Any, window: int
) -> None:
    """``learning_curve.png`` from metrics rows (when there are any), ``paths.png`` and
    ``view.html`` (:mod:`fleet.view`) from the flights an evaluation ``result`` kept."""
    # matplotlib: only once a run is done
    from fleet.plots import flight_grid, kept_flights, learning_curve

    if rows:
        learning_curve(rows, out / "learning_curve.png", title, window=window)
    flight_grid(kept_flights(result), out / "paths.png", f"greedy flights — {title}")
    write_run_view(out, title, result)


def write_run_view(out: Path, title: str, result: Any) -> None:
    """``out/view.html``: the 3D replay of the kept flights of the run in ``out`` (flown on the
    final stage of the scenario in its config.json)."""
    from fleet.run_io import load_run_config
    from fleet.view import write_result_view

    if not any(ep.paths for ep in result.episodes):
        return
    scenario, settings = load_run_config(out)
    meta = {
        "run": str(out),
        "scenario": scenario.name,
        "learner": settings.get("learner"),
        "train_seed": settings.get("seed"),
    }
    write_result_view(out / "view.html", result, scenario.final, meta, title)


@contextlib.contextmanager
def torchrl_warnings_only() -> Iterator[None]:
    """torchrl's logger at WARNING or above inside (its INFO lines, such as the replay
    storage's "Initialized LazyTensorStorage", would break the progress output); its own level
    again after, so the process's logging is as the caller left it."""
    logger = logging.getLogger("torchrl")
    level = logger.level
    logger.setLevel(max(level, logging.WARNING))
    try:
        yield
    finally:
        logger.setLevel(level)
