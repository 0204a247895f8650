"""Mission files of a fleet's plans: QGroundControl ``.plan``, ``QGC WPL 110`` and KML.

Every position goes through the scenario's ``geo:`` projection (:class:`fleet.envs.geo.
GeoFrame`). Each UAV's mission is, in order: a ``MAV_CMD_NAV_DELAY`` on the ground when the 4D
deconfliction staggered its take-off, a take-off (``MAV_CMD_NAV_TAKEOFF``) to its start, one
``MAV_CMD_NAV_WAYPOINT`` at every waypoint of its checked route (param 1, the hold time: the
inspection hold at an inspection point), a ``MAV_CMD_NAV_LOITER_TIME`` after a waypoint where
the deconfliction holds, and ``MAV_CMD_NAV_LAND`` at the route's end (after a clear spot, when
the column below the end was blocked) or ``MAV_CMD_NAV_RETURN_TO_LAUNCH`` (``geo.finish``).
The planned home position is the ground below the UAV's start; altitudes are relative to it
(MAVLink frame ``MAV_FRAME_GLOBAL_RELATIVE_ALT``, 3), the home's own is the projection's
(``geo.origin.alt`` at the grid's ground).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any
from xml.sax.saxutils import escape

import numpy as np

from fleet.envs.geo import PROJECTION, Geo, GeoFrame
from fleet.envs.shapes import Obstacle
from fleet.field.flightplan import UavPlan

# MAVLink commands and frames
NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF = 16, 19, 20, 21, 22
NAV_DELAY = 93
FRAME_GLOBAL, FRAME_MISSION, FRAME_GLOBAL_RELATIVE_ALT = 0, 2, 3
#: QGroundControl's plan: MAV_AUTOPILOT_GENERIC (any firmware), MAV_TYPE_QUADROTOR
FIRMWARE_GENERIC, VEHICLE_QUADROTOR = 0, 2
#: the waypoint's acceptance radius (m) in the items' param 2
ACCEPT_RADIUS_M = 0.5
FORMATS = ("plan", "wpl", "kml")


@dataclass(frozen=True)
class MissionItem:
    """One mission item: MAVLink ``command`` in ``frame``, params 1-4, lat, lon, alt (m)."""

    command: int
    frame: int
    params: tuple[float, float, float, float]
    lat: float
    lon: float
    alt: float


@dataclass(frozen=True)
class Mission:
    """One UAV's mission: the home (lat, lon, alt) and the items after it."""

    agent: str
    home: tuple[float, float, float]
    items: list[MissionItem]


def mission_of(plan: UavPlan, frame: GeoFrame) -> Mission:
    """The mission of ``plan`` through ``frame`` (see the module)."""
    home = frame.to_wgs84(plan.home[None])[0]
    points = frame.to_wgs84(plan.waypoints)
    rel = points[:, 2] - home[2]
    rel_alt = FRAME_GLOBAL_RELATIVE_ALT
    items = []
    if plan.takeoff_delay > 0:
        items.append(MissionItem(NAV_DELAY, FRAME_MISSION, (plan.takeoff_delay, 0, 0, 0), 0, 0, 0))
    for k, (p, alt) in enumerate(zip(points, rel, strict=True)):
        if k == 0:
            items.append(MissionItem(NAV_TAKEOFF, rel_alt, (0, 0, 0, 0), *p[:2], alt))
        else:
            params = (plan.dwell[k], ACCEPT_RADIUS_M, 0, 0)
            items.append(MissionItem(NAV_WAYPOINT, rel_alt, params, *p[:2], alt))
        if plan.holds[k] > 0:
            hold = (plan.holds[k], 0, 0, 0)
            items.append(MissionItem(NAV_LOITER_TIME, rel_alt, hold, *p[:2], alt))
    if plan.lands:
        end = points[-1]
        items.append(MissionItem(NAV_LAND, rel_alt, (0, 0, 0, 0), *end[:2], 0))
    else:
        items.append(MissionItem(NAV_RETURN_TO_LAUNCH, FRAME_MISSION, (0, 0, 0, 0), 0, 0, 0))
    return Mission(plan.agent, (float(home[0]), float(home[1]), float(home[2])), items)


def _number(value: float) -> float | int:
    return int(value) if float(value).is_integer() and abs(value) < 1e15 else float(value)


# ---------------------------------------------------------------------- QGroundControl
def qgc_plan(mission: Mission, geo: Geo, fence: dict[str, Any], ceiling_m: float) -> dict[str, Any]:
    """QGroundControl's plan (file format version 1, mission version 2) of ``mission``, with
    ``fence`` as its ``geoFence`` (:func:`fleet.field.geofence.fence_json`) and the fence's
    ``ceiling_m`` (metres above home) under ``fleet``, a key QGroundControl ignores."""
    items = []
    for k, item in enumerate(mission.items):
        yaw: float | None = None  # QGroundControl writes NaN params as null
        params = [*(_number(p) for p in item.params[:3]), yaw, item.lat, item.lon, item.alt]
        items.append(
            {
                "AMSLAltAboveTerrain": None,
                "Altitude": item.alt,
                "AltitudeMode": 1,  # relative to home
                "autoContinue": True,
                "command": item.command,
                "doJumpId": k + 1,
                "frame": item.frame,
                "params": params,
                "type": "SimpleItem",
            }
        )
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "geoFence": fence,
        "fleet": {"fenceCeiling": ceiling_m, "maxAltitude": geo.max_altitude},
        "mission": {
            "cruiseSpeed": geo.cruise_speed,
            "firmwareType": FIRMWARE_GENERIC,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": geo.cruise_speed,
            "items": items,
            "plannedHomePosition": list(mission.home),
            "vehicleType": VEHICLE_QUADROTOR,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
    }


def qgc_wpl(mission: Mission) -> str:
    """The ``QGC WPL 110`` text of ``mission``: line 0 is the home (absolute altitude), then
    the items (tab-separated: seq, current, frame, command, params 1-4, lat, lon, alt,
    autocontinue)."""
    lines = ["QGC WPL 110"]
    rows = [MissionItem(NAV_WAYPOINT, FRAME_GLOBAL, (0, 0, 0, 0), *mission.home), *mission.items]
    for seq, item in enumerate(rows):
        fields = [
            str(seq),
            "1" if seq == 0 else "0",
            str(item.frame),
            str(item.command),
            *(f"{p:.6f}" for p in item.params),
            f"{item.lat:.10f}",
            f"{item.lon:.10f}",
            f"{item.alt:.4f}",
            "1",
        ]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------- KML
#: KML colours (aabbggrr) of the UAVs' routes
KML_COLORS = ("ff1f77b4", "ff0e7fff", "ff2ca02c", "ff2827d6", "ffbd6794", "ff4b568c")


def footprint(obstacle: Obstacle, n: int = 24) -> tuple[np.ndarray, float] | None:
    """A structure's ground outline ``(M, 2)`` cells and its top (cells), or None for a line
    (a capsule: drawn as a line instead)."""
    lo, hi = obstacle.aabb()
    top = float(hi[2])
    if obstacle.shape == "box":
        (cx, cy, _), (lx, ly, _) = obstacle.center, obstacle.sizes
        th = math.radians(obstacle.yaw)
        c, s = math.cos(th), math.sin(th)
        corners = [(-lx / 2, -ly / 2), (lx / 2, -ly / 2), (lx / 2, ly / 2), (-lx / 2, ly / 2)]
        return np.array([(cx + c * x - s * y, cy + s * x + c * y) for x, y in corners]), top
    if obstacle.shape in ("cylinder", "sphere"):
        r = obstacle.sizes[0]
        a = np.linspace(0, 2 * math.pi, n, endpoint=False)
        cx, cy = obstacle.center[0], obstacle.center[1]
        return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1), top
    if obstacle.shape == "capsule":
        return None
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]), top


def _coords(points: np.ndarray, frame: GeoFrame) -> str:
    """KML coordinates (lon,lat,height above the plant's ground) of cells ``(M, 3)``."""
    geo = frame.to_wgs84(points)
    up = np.asarray(points)[:, 2] * frame.geo.metres_per_cell
    return " ".join(f"{g[1]:.9f},{g[0]:.9f},{h:.3f}" for g, h in zip(geo, up, strict=True))


def fleet_kml(
    name: str,
    plans: list[UavPlan],
    targets: np.ndarray,
    obstacles: list[Obstacle],
    frame: GeoFrame,
) -> str:
    """A KML document: every UAV's route as a 3D line (take-off from home included), the
    inspection points and the structures' footprints, extruded to their tops; heights are
    above the plant's ground (``relativeToGround``)."""
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<kml xmlns="http://www.opengis.net/kml/2.2">',
        "<Document>",
        f"<name>{escape(name)}</name>",
        f"<description>{escape('fleet plan; projection: ' + PROJECTION)}</description>",
        '<Style id="structure"><LineStyle><color>ff444444</color></LineStyle>'
        "<PolyStyle><color>99888888</color></PolyStyle></Style>",
        '<Style id="point"><IconStyle><color>ff00d7ff</color></IconStyle></Style>',
    ]
    for i, color in enumerate(KML_COLORS):
        out.append(
            f'<Style id="uav{i}"><LineStyle><color>{color}</color><width>3</width>'
            "</LineStyle></Style>"
        )
    out.append("<Folder><name>routes</name>")
    for k, plan in enumerate(plans):
        route = plan.path()
        out.append(
            f"<Placemark><name>{plan.agent}</name><styleUrl>#uav{k % len(KML_COLORS)}"
            "</styleUrl><LineString><altitudeMode>relativeToGround</altitudeMode>"
            f"<coordinates>{_coords(route, frame)}</coordinates></LineString></Placemark>"
        )
    out.append("</Folder><Folder><name>inspection points</name>")
    for j, p in enumerate(np.asarray(targets)):
        out.append(
            f"<Placemark><name>point {j}</name><styleUrl>#point</styleUrl><Point>"
            "<altitudeMode>relativeToGround</altitudeMode>"
            f"<coordinates>{_coords(p[None], frame)}</coordinates></Point></Placemark>"
        )
    out.append("</Folder><Folder><name>structures</name>")
    for j, ob in enumerate(obstacles):
        out.append(_structure(j, ob, frame))
    out += ["</Folder>", "</Document>", "</kml>"]
    return "\n".join(out) + "\n"


def _structure(j: int, ob: Obstacle, frame: GeoFrame) -> str:
    name = f"<name>{escape(ob.kind or ob.shape)} {j}</name><styleUrl>#structure</styleUrl>"
    shape = footprint(ob)
    if shape is None:  # a line: its axis
        half = np.asarray(ob.axis) * ob.sizes[1] / 2
        ends = np.array([np.asarray(ob.center) - half, np.asarray(ob.center) + half])
        return (
            f"<Placemark>{name}<LineString><altitudeMode>relativeToGround</altitudeMode>"
            f"<coordinates>{_coords(ends, frame)}</coordinates></LineString></Placemark>"
        )
    ring, top = shape
    ring = np.vstack([ring, ring[:1]])
    pts = np.column_stack([ring, np.full(len(ring), top)])
    return (
        f"<Placemark>{name}<Polygon><extrude>1</extrude>"
        "<altitudeMode>relativeToGround</altitudeMode><outerBoundaryIs><LinearRing>"
        f"<coordinates>{_coords(pts, frame)}</coordinates></LinearRing></outerBoundaryIs>"
        "</Polygon></Placemark>"
    )


def write_json(mission: dict[str, Any]) -> bytes:
    return (json.dumps(mission, indent=2) + "\n").encode()
