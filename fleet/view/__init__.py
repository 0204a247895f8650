"""``fleet view``: an interactive 3D replay of evaluated flights, one offline HTML file.

The page is drawn with three.js (vendored in ``assets/``, see docs/guide/viewer.md) from a
trajectory export (:func:`fleet.runs.trajectories`): the plant, the points, every UAV's trail
and marker at the step of a time slider, its line to its assigned point, where and how its
flight ended, the wind, and the picked UAV's battery and numbers.

- :func:`load_export`: a ``fleet eval --export`` file, validated (:mod:`fleet.trajectory`);
- :func:`write_view`: the page of an export;
- :func:`write_result_view`: the page of an evaluation's kept episodes (``fleet eval --view``,
  ``fleet train``), replayed for their battery and inspections.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fleet.trajectory import TrajectoryError, TrajectoryExport, read_export
from fleet.view.page import ViewError, view_data, view_html

if TYPE_CHECKING:
    from fleet.envs.scenario import Scenario
    from fleet.evaluate import EvalResult

__all__ = [
    "CHROMIUM_ARGS",
    "TrajectoryError",
    "ViewError",
    "load_export",
    "view_data",
    "view_html",
    "write_result_view",
    "write_view",
]

VIEW_EPISODES = 10  # the most episodes fleet eval --view and fleet train put in view.html
#: how the tests and scripts/view_screenshot.py start Debian's Chromium: headless, software
#: WebGL, and none of Chromium's own calls home (the network is closed)
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)


def load_export(path: Path) -> TrajectoryExport:
    """The trajectory export in ``path``, validated; :class:`TrajectoryError` (one line) when it
    is none or is damaged."""
    return read_export(path)


def write_view(
    path: Path,
    export: TrajectoryExport | dict[str, Any],
    episodes: int | None = None,
    title: str | None = None,
) -> int:
    """Write the page of the first ``episodes`` (default all) episodes of ``export`` (validated
    if a dict) to ``path``; returns its size in bytes."""
    page = view_html(view_data(export, episodes, title)).encode()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(page)
    os.replace(tmp, path)  # a reader never sees half a page
    return len(page)


def write_result_view(
    path: Path,
    result: EvalResult,
    scenario: Scenario,
    meta: dict[str, Any],
    title: str | None = None,
    episodes: int = VIEW_EPISODES,
) -> int:
    """Write the page of the first ``episodes`` episodes ``result`` kept, flown on ``scenario``
    (the one evaluated: a curriculum's final stage); returns its size in bytes (0: none kept)."""
    from fleet.evaluate import EvalResult
    from fleet.runs import trajectories

    kept = EvalResult([ep for ep in result.episodes if ep.paths][:episodes])
    export = trajectories(kept, meta, scenario)
    if not export["episodes"]:
        return 0
    return write_view(path, export, title=title)
