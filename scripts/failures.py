"""Where the flights that fail end: a table from a trajectory export (``fleet eval --export``).

    python scripts/failures.py TRAJ.json [--capacity 250] [--limit 30]

For every UAV flight that did not succeed (crashed, battery, timeout): the episode's seed, the
outcome (and crash kind), the cells flown, the battery left, where it ended, the distance left
to its target, the nearest obstacle's kind and distance, and whether an obstacle stands on the
straight line from there to the target ("behind"). A summary counts the failures by outcome
and by whether they ended behind an obstacle.
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

import numpy as np

from fleet.envs.shapes import MeshError, obstacle_from_dict
from fleet.trajectory import TrajectoryError, TrajectoryExport, read_export, validate_export

SUCCESS = frozenset({"reached", "landed"})


def _sight_blocked(obstacles: list, start: np.ndarray, end: np.ndarray, samples: int = 64) -> bool:
    """Whether some obstacle holds a point of the segment ``start`` -> ``end``."""
    ts = np.linspace(0.0, 1.0, samples)[1:-1, None]
    points = start[None] + ts * (end - start)[None]
    return any(bool((ob.signed_distance(points) <= 0.0).any()) for ob in obstacles)


def failures(data: TrajectoryExport | dict, capacity: float) -> list[dict]:
    """A row per failed flight of the export ``data`` (validated first if a dict)."""
    if not isinstance(data, TrajectoryExport):
        data = validate_export(data, "export")
    rows = []
    for ep in data.episodes:
        scene = ep.scene
        shapes = [
            (ob, obstacle_from_dict(ob.model_dump(exclude_none=True))) for ob in scene.obstacles
        ]
        targets = [np.asarray(t.position, dtype=float) for t in scene.targets]
        for i, uav in enumerate(ep.uavs):
            if uav.outcome in SUCCESS:
                continue
            end = np.asarray(uav.positions[-1], dtype=float)
            assigned = uav.assigned
            goal = targets[assigned[-1]] if assigned and assigned[-1] >= 0 else None
            goal = goal if goal is not None else (targets[0] if targets else end)
            near = min(
                ((float(s.signed_distance(end[None])[0]), ob.kind or ob.shape) for ob, s in shapes),
                default=(float("inf"), "-"),
            )
            rows.append(
                {
                    "seed": ep.seed,
                    "uav": i,
                    "outcome": f"{uav.outcome}" + (f" ({uav.crash})" if uav.crash else ""),
                    "cells": len(uav.positions) - 1,
                    "battery_left": capacity - uav.energy,
                    "end": end.round(1).tolist(),
                    "to_target": float(np.linalg.norm(goal - end)),
                    "nearest": near[1],
                    "nearest_d": near[0],
                    "behind": _sight_blocked([s for _, s in shapes], end, goal),
                }
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("export", type=Path)
    parser.add_argument("--capacity", type=float, default=250.0, help="battery.capacity")
    parser.add_argument("--limit", type=int, default=30, help="rows of the table at most")
    args = parser.parse_args(argv)
    try:
        data = read_export(args.export)
        rows = failures(data, args.capacity)
    except (TrajectoryError, MeshError, OSError) as exc:
        print(f"failures.py: error: {exc}", file=sys.stderr)
        return 2
    flights = sum(len(ep.uavs) for ep in data.episodes)
    print(f"{len(rows)} failed flights of {flights} in {len(data.episodes)} episodes\n")
    print("| seed | uav | outcome | cells | battery left | end (x, y, z) | to target | nearest "
          "obstacle (cells) | behind an obstacle |")  # fmt: skip
    print("|---:|---:|---|---:|---:|---|---:|---|---|")
    for r in rows[: args.limit]:
        print(
            f"| {r['seed']} | {r['uav']} | {r['outcome']} | {r['cells']} | "
            f"{r['battery_left']:.1f} | {tuple(r['end'])} | {r['to_target']:.1f} | "
            f"{r['nearest']} ({r['nearest_d']:.1f}) | {'yes' if r['behind'] else 'no'} |"
        )
    by = collections.Counter((r["outcome"].split(" ")[0], r["behind"]) for r in rows)
    print()
    for (outcome, behind), n in sorted(by.items()):
        print(f"{outcome}: {n} ({'behind an obstacle' if behind else 'in the open'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
