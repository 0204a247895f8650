"""Where the plant lies on Earth: the scenario's optional ``geo:`` section and its projection.

A scenario's grid is a local frame: cells along x, y (the ground plane) and z (up from the
ground). ``geo:`` ties it to the WGS-84 ellipsoid::

    geo:
      origin: {lat: 51.4779, lon: -0.0015, alt: 45.0}   # the cell (0, 0, 0): degrees, metres
      metres_per_cell: 1.0
      heading_deg: 90.0        # compass bearing of +x (90: +x east, +y north)
      finish: land             # the mission's last item: land where the flight ends, or rtl
      cruise_speed: 5.0        # m/s, the mission's cruise and hover speed
      climb_rate: 3.0          # m/s up, and descent_rate: 1.0 m/s down (the time profile)
      inspection_hold: 2.0     # s at each inspection point
      separation: null         # m between airborne UAVs at one moment (null: 2 radius + 2 m)
      max_altitude: 120.0      # m above ground; the geofence's ceiling
      max_hold: 300.0          # s of holds the deconfliction may add to one mission

**The projection** is the local tangent plane (East-North-Up, ENU) at the origin on the
WGS-84 ellipsoid: a cell ``(x, y, z)`` is the point ``metres_per_cell * (x, y, z)`` of the
grid's frame, turned by ``heading_deg`` into east/north/up at the origin, then taken through
Earth-centred Earth-fixed (ECEF) coordinates to geodetic latitude, longitude and height, both
ways exactly (no flat-Earth approximation): a round trip cells -> WGS-84 -> cells is exact to
well under a millimetre anywhere on Earth. ``alt`` is the height of the grid's ground (z = 0) at
the origin; heights are carried as heights above the ellipsoid plus the same offset, so an
altitude AMSL given for ``alt`` stays AMSL to within the geoid's slope across the plant.
+z is the origin's up: a point ``d`` metres away horizontally at z = 0 lies ``d² / 2R`` higher
above the ellipsoid (0.8 mm at 100 m).

Torch-free, imported by :mod:`fleet.envs.schema` (the model) and used by ``fleet plan``.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StrictFloat

#: WGS-84 semi-major axis (m) and flattening
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_B = WGS84_A * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)  # second eccentricity squared
#: the name of the projection, as the docs and the plan files' comments give it
PROJECTION = "local tangent plane (ENU) at the origin on the WGS-84 ellipsoid, via ECEF"

Number = Annotated[StrictFloat, Field(allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class GeoOrigin(_Strict):
    """The place of the grid's cell (0, 0, 0) on the WGS-84 ellipsoid."""

    lat: Number = Field(ge=-90, le=90, description="Latitude, degrees (WGS-84), -90..90.")
    lon: Number = Field(ge=-180, le=180, description="Longitude, degrees (WGS-84), -180..180.")
    alt: Number = Field(
        0.0,
        ge=-1e4,
        le=1e5,
        description="Altitude of the grid's ground (z = 0) at the origin, metres (the "
        "planned home positions' altitude; waypoint altitudes are relative to home).",
    )


class Geo(_Strict):
    """Where the plant lies on Earth (``fleet plan``); no part of an episode."""

    origin: GeoOrigin = Field(
        description="Where the grid's cell (0, 0, 0) lies: `lat`, `lon` (degrees) and `alt` "
        "(metres)."
    )
    metres_per_cell: Number = Field(1.0, gt=0, le=1e4, description="Metres of one grid cell.")
    heading_deg: Number = Field(
        90.0,
        ge=-360,
        le=360,
        description="Compass bearing of the grid's +x, degrees clockwise from north (90: +x "
        "east and +y north; +y always points 90 degrees left of +x).",
    )
    finish: Literal["land", "rtl"] = Field(
        "land",
        description="The mission's last item: `land` where the flight ends (NAV_LAND), or "
        "`rtl` (NAV_RETURN_TO_LAUNCH: the autopilot's own way home, not checked by fleet).",
    )
    cruise_speed: Number = Field(
        5.0, gt=0, le=100, description="The mission's cruise and hover speed, m/s."
    )
    climb_rate: Number = Field(
        3.0,
        gt=0,
        le=50,
        description="Vertical speed of a climb (the take-off, a rising leg), m/s: a leg takes "
        "the longer of its length at `cruise_speed` and its rise at this rate (PX4's "
        "MPC_Z_VEL_MAX_UP default).",
    )
    descent_rate: Number = Field(
        1.0,
        gt=0,
        le=50,
        description="Vertical speed of a descent (a sinking leg, the landing), m/s (PX4's "
        "MPC_Z_VEL_MAX_DN default).",
    )
    inspection_hold: Number = Field(
        2.0,
        ge=0,
        le=3600,
        description="Seconds a UAV holds at each inspection point (the waypoint's hold "
        "time, param 1 of NAV_WAYPOINT).",
    )
    separation: Number | None = Field(
        None,
        gt=0,
        le=1e4,
        description="Smallest distance, metres, between two airborne UAVs at the same moment "
        "of their planned missions (the 4D check); null: 2 x uavs.radius (in metres) + 2 m, "
        "the UAVs' size plus about 1 m of position error each (GNSS and tracking).",
    )
    max_altitude: Number = Field(
        120.0,
        gt=0,
        le=1e4,
        description="Highest a mission may fly, metres above the ground (120 m: the usual "
        "limit of open-category drone rules); the geofence's ceiling is the lower of this and "
        "the world's top.",
    )
    max_hold: Number = Field(
        300.0,
        ge=0,
        le=86400,
        description="Most seconds of holds the 4D deconfliction may add to one UAV's mission "
        "(take-off delay included); a conflict that needs more is an error of `fleet plan`.",
    )


# ---------------------------------------------------------------------- the ellipsoid
def geodetic_to_ecef(lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
    """ECEF ``(..., 3)`` metres of geodetic latitude, longitude (degrees) and height (m)."""
    phi, lam = np.radians(lat), np.radians(lon)
    sin_phi = np.sin(phi)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sin_phi**2)
    return np.stack(
        [
            (n + h) * np.cos(phi) * np.cos(lam),
            (n + h) * np.cos(phi) * np.sin(lam),
            (n * (1.0 - WGS84_E2) + h) * sin_phi,
        ],
        axis=-1,
    )


def ecef_to_geodetic(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic latitude, longitude (degrees) and height (m) of ECEF points ``(..., 3)``:
    Bowring's formula iterated to convergence (three rounds: far below a micrometre near the
    surface), the height in the form that holds at the poles too."""
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    p = np.hypot(x, y)
    lam = np.arctan2(y, x)
    beta = np.arctan2(z * WGS84_A, p * WGS84_B)
    for _ in range(3):
        phi = np.arctan2(
            z + WGS84_EP2 * WGS84_B * np.sin(beta) ** 3,
            p - WGS84_E2 * WGS84_A * np.cos(beta) ** 3,
        )
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(phi), np.cos(phi))
    sin_phi = np.sin(phi)
    h = p * np.cos(phi) + z * sin_phi - WGS84_A * np.sqrt(1.0 - WGS84_E2 * sin_phi**2)
    return np.degrees(phi), np.degrees(lam), h


def _enu_rotation(lat: float, lon: float) -> np.ndarray:
    """Rows: the east, north and up unit vectors at (lat, lon), in ECEF."""
    phi, lam = math.radians(lat), math.radians(lon)
    sp, cp, sl, cl = math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam)
    return np.array([[-sl, cl, 0.0], [-sp * cl, -sp * sl, cp], [cp * cl, cp * sl, sp]])


class GeoFrame:
    """The projection of one ``geo:`` section: cells <-> WGS-84 (see the module)."""

    def __init__(self, geo: Geo) -> None:
        self.geo = geo
        o = geo.origin
        self.origin_ecef = geodetic_to_ecef(np.array(o.lat), np.array(o.lon), np.array(o.alt))
        self.rotation = _enu_rotation(o.lat, o.lon)
        h = math.radians(geo.heading_deg)
        s, c, m = math.sin(h), math.cos(h), geo.metres_per_cell
        # cells (x, y, z) -> (east, north, up) metres; +y is 90 degrees left of +x
        self.cells_to_enu = m * np.array([[s, -c, 0.0], [c, s, 0.0], [0.0, 0.0, 1.0]])
        self.enu_to_cells = np.linalg.inv(self.cells_to_enu)

    def to_wgs84(self, cells: np.ndarray) -> np.ndarray:
        """``(M, 3)`` latitude, longitude (degrees) and height (m, as ``origin.alt``) of the
        cells ``(M, 3)``."""
        enu = np.asarray(cells, dtype=float) @ self.cells_to_enu.T
        lat, lon, h = ecef_to_geodetic(self.origin_ecef + enu @ self.rotation)
        return np.stack([lat, lon, h], axis=-1)

    def to_cells(self, wgs84: np.ndarray) -> np.ndarray:
        """``(M, 3)`` cells of latitude, longitude (degrees) and height (m) ``(M, 3)``."""
        g = np.asarray(wgs84, dtype=float)
        ecef = geodetic_to_ecef(g[..., 0], g[..., 1], g[..., 2])
        enu = (ecef - self.origin_ecef) @ self.rotation.T
        return enu @ self.enu_to_cells.T
