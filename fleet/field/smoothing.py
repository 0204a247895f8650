"""Smoothed legs: string-pulling of a flown path, checked with FCL.

The policy's flight zig-zags on a grid of 27 moves. :func:`smooth_route` pulls the string: from
each kept waypoint it jumps to the farthest flown position ``j`` that two checks allow, and
keeps ``j``:

1. **Clear.** The capsule that the UAV's sphere sweeps from the waypoint to ``j`` (radius:
   ``uavs.radius`` plus the margin) touches no structure (FCL, the env's own swept-sphere
   check) and stays that far above the ground (:func:`fleet.field.sweep.segments_hit`).
2. **The same way around.** The surface between the shortcut and the flown positions it
   replaces (a fan of triangles from the waypoint over the flown path) touches no structure.
   So no structure lies between the flown path and the shortcut: the route passes every
   structure on the side the policy chose, and never cuts one of its corners.

The inspection points (and the route's end) are *kept*: a shortcut never jumps over one, so
each stays a waypoint where the UAV holds. A single flown step that fails the check (the
margin is wider than the berth the simulated UAV kept) leaves the route unsafe, as in
:func:`fleet.field.flightplan.plan_route`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from fleet.envs.shapes import Obstacle
from fleet.field.sweep import Structures, segments_hit


@dataclass
class Smoothed:
    """A smoothed route: ``waypoints`` index the flown positions (the first and the last, and
    every kept index among them); ``unsafe``: flown steps ``t -> t + 1`` that fail the check
    (then the route is not flyable)."""

    waypoints: list[int]
    unsafe: list[int]


def fan(positions: np.ndarray, i: int, j: int) -> np.ndarray:
    """The triangles ``(j - i - 1, 3, 3)`` from ``positions[i]`` over the flown path
    ``positions[i + 1 .. j]``: a surface spanning the shortcut ``i -> j`` and the path."""
    inner = np.arange(i + 1, j)
    apex = np.broadcast_to(positions[i], (len(inner), 3))
    return np.stack([apex, positions[inner], positions[inner + 1]], axis=1)


def smooth_route(
    positions: np.ndarray,
    keep: list[int],
    obstacles: list[Obstacle],
    radius: float,
    structures: Structures | None = None,
) -> Smoothed:
    """The string-pulled route of flown ``positions`` ``(T + 1, 3)`` (cells) through the kept
    indices ``keep`` (sorted; the first and the last position are always kept), every
    shortcut clear with ``radius`` (the UAV's plus the margin, cells) and the same way around
    every structure (see the module)."""
    positions = np.asarray(positions, dtype=float)
    last = len(positions) - 1
    stops = sorted({0, last, *(k for k in keep if 0 <= k <= last)})
    structures = structures or Structures(obstacles)
    route, unsafe = [0], []
    for a, b in itertools.pairwise(stops):
        i = a
        while i < b:
            j = _farthest_shortcut(positions, i, b, obstacles, radius, structures)
            if j is None:
                unsafe.append(i)
                j = i + 1
            route.append(j)
            i = j
    return Smoothed(route, unsafe)


def _farthest_shortcut(
    positions: np.ndarray,
    i: int,
    b: int,
    obstacles: list[Obstacle],
    radius: float,
    structures: Structures,
) -> int | None:
    """The farthest ``j`` in ``(i, b]`` whose shortcut ``i -> j`` is clear and keeps the way
    around every structure; None when not even the flown step ``i -> i + 1`` is clear."""
    ends = np.arange(i + 1, b + 1)
    hit = segments_hit(
        np.repeat(positions[i][None], len(ends), 0), positions[ends], obstacles, radius
    )
    for j in ends[~hit][::-1].tolist():
        if j == i + 1 or not structures.touch_triangles(fan(positions, i, j)):
            return j
    return None
