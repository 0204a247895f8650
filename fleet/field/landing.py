"""Landing that checks what is below: every landing descent swept with FCL.

A mission that ends with ``NAV_LAND`` comes straight down from its last waypoint to the
ground. :func:`safe_landing` sweeps that column as any leg: the capsule of the UAV's radius
plus the margin, from the last waypoint down to the ground, against every structure. Where
it is clear, the UAV lands in place. Where it is not (the route ends above a roof, under a
line), the UAV first flies to the nearest clear spot at its altitude: the nearest point of a
ring search around the end (``step`` cells apart, out to ``reach``) whose leg from the end
and whose column down are both clear and that lies inside the world. Where no spot is found,
it flies its checked route back and lands at home, down its take-off column
(``"home"``). Positions are cells.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleet.envs.shapes import Obstacle
from fleet.field.sweep import segments_hit

#: the kinds of landing, as the plans and the report name them
IN_PLACE, CLEAR_SPOT, HOME = "in place", "clear spot", "home"
#: how far (cells) the clear-spot search goes, and its spacing
SEARCH_REACH, SEARCH_STEP = 30.0, 1.0


@dataclass(frozen=True)
class Landing:
    """Where a mission lands: ``kind`` (in place, clear spot, home), the waypoints to fly
    before the descent (``(M, 3)``: none in place, the spot, or the way home), and the
    ``spot`` (3,) the descent starts from."""

    kind: str
    detour: np.ndarray
    spot: np.ndarray


def column_clear(tops: np.ndarray, obstacles: list[Obstacle], radius: float) -> np.ndarray:
    """``(M,)`` bool: the descent from each of ``tops`` ``(M, 3)`` straight down to the ground
    (the capsule of ``radius``) touches no structure."""
    tops = np.asarray(tops, dtype=float).reshape(-1, 3)
    feet = tops * np.array([1.0, 1.0, 0.0])
    return ~segments_hit(tops, feet, obstacles, radius, ground=False)


def ring_candidates(end: np.ndarray, reach: float, step: float) -> np.ndarray:
    """Points ``(M, 3)`` at the altitude of ``end`` on a square grid of ``step`` around it,
    nearest first, out to ``reach`` (the end itself left out)."""
    n = int(reach // step)
    offsets = np.arange(-n, n + 1) * step
    dx, dy = np.meshgrid(offsets, offsets, indexing="ij")
    d = np.hypot(dx, dy).ravel()
    order = np.argsort(d, kind="stable")
    keep = order[(d[order] > 0) & (d[order] <= reach)]
    xy = np.stack([dx.ravel()[keep], dy.ravel()[keep]], axis=1)
    return np.column_stack([end[0] + xy[:, 0], end[1] + xy[:, 1], np.full(len(xy), end[2])])


def safe_landing(
    route: np.ndarray,
    obstacles: list[Obstacle],
    radius: float,
    bounds: tuple[float, float, float],
    reach: float = SEARCH_REACH,
    step: float = SEARCH_STEP,
) -> Landing:
    """Where the mission of checked ``route`` ``(K, 3)`` (start first, end last) lands (see
    the module); ``radius``: the UAV's plus the margin, ``bounds``: the world's box."""
    route = np.asarray(route, dtype=float)
    end = route[-1]
    if column_clear(end[None], obstacles, radius)[0]:
        return Landing(IN_PLACE, np.zeros((0, 3)), end)
    spots = ring_candidates(end, reach, step)
    inside = np.all((spots >= radius) & (spots <= np.asarray(bounds) - radius), axis=1)
    spots = spots[inside]
    for chunk in np.array_split(spots, max(1, len(spots) // 64)):
        if not len(chunk):
            continue
        ok = column_clear(chunk, obstacles, radius)
        ok &= ~segments_hit(np.repeat(end[None], len(chunk), 0), chunk, obstacles, radius)
        if ok.any():
            spot = chunk[int(np.argmax(ok))]
            return Landing(CLEAR_SPOT, spot[None], spot)
    back = route[::-1][1:]
    return Landing(HOME, back, route[0])
