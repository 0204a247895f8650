"""The geofence of a plan: the plant's footprint and ceiling, and ``geo.max_altitude``.

Each ``.plan`` carries one inclusion polygon, the world's ground rectangle ``[0, bx] x
[0, by]`` (the plant's footprint, every structure and route inside it), and the fence's
ceiling: the lower of the world's top (``world.bounds[2]`` cells) and ``geo.max_altitude``
(metres above the ground). :func:`too_high` is the check of a route against
``geo.max_altitude``: a plan that flies higher is refused.
"""

from __future__ import annotations

import numpy as np

from fleet.envs.geo import GeoFrame
from fleet.envs.scenario import Scenario


def fence_of(bounds: tuple[float, float, float], frame: GeoFrame) -> list[tuple[float, float]]:
    """The world's ground rectangle ``[0, bx] × [0, by]`` as (lat, lon) corners."""
    bx, by = bounds[0], bounds[1]
    corners = np.array([[0, 0, 0], [bx, 0, 0], [bx, by, 0], [0, by, 0]], dtype=float)
    return [(float(p[0]), float(p[1])) for p in frame.to_wgs84(corners)]


def ceiling_m(scenario: Scenario) -> float:
    """The fence's ceiling, metres above the ground: the world's top or ``geo.max_altitude``,
    the lower."""
    assert scenario.geo is not None
    top = scenario.world.bounds[2] * scenario.geo.metres_per_cell
    return float(min(top, scenario.geo.max_altitude))


def too_high(waypoints: np.ndarray, scenario: Scenario) -> str | None:
    """Why a route of ``waypoints`` ``(K, 3)`` (cells) flies above ``geo.max_altitude`` (one
    line), or None."""
    assert scenario.geo is not None
    up = np.asarray(waypoints)[:, 2] * scenario.geo.metres_per_cell
    k = int(np.argmax(up))
    if up[k] <= scenario.geo.max_altitude:
        return None
    return (
        f"its waypoint {k} is {up[k]:.1f} m above the ground, above geo.max_altitude "
        f"({scenario.geo.max_altitude:g} m)"
    )


def fence_json(scenario: Scenario, frame: GeoFrame) -> dict:
    """QGroundControl's ``geoFence`` (version 2): the footprint as one inclusion polygon."""
    polygon = [list(c) for c in fence_of(scenario.world.bounds, frame)]
    return {
        "circles": [],
        "polygons": [{"inclusion": True, "polygon": polygon, "version": 1}],
        "version": 2,
    }
