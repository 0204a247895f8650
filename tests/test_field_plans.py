"""The field package on planted plants: landings that look below, string-pulled legs that keep
the way around the structures, a crossing pair deconflicted in time, the geofence, pymavlink on
the new commands, and the report's battery against the env's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.cli import main
from fleet.envs import ACTION_OFFSETS, InspectionEnv
from fleet.envs.geo import GeoFrame
from fleet.envs.scenario import load_scenario, scenario_from_dict, scenario_path
from fleet.envs.shapes import box, cylinder_from_base
from fleet.field.deconflict import closest, deconflict, profile, separation_m
from fleet.field.flightplan import PlantFlight, UavFlight, UavPlan, plan_fleet
from fleet.field.landing import CLEAR_SPOT, IN_PLACE, column_clear
from fleet.field.mission import NAV_DELAY, NAV_LAND, NAV_LOITER_TIME, mission_of, qgc_wpl
from fleet.field.report import MeanWind, leg_energy
from fleet.field.smoothing import smooth_route
from fleet.field.sweep import Structures, segments_hit

mavwp = pytest.importorskip("pymavlink.mavwp")

GEO = {"origin": {"lat": 47.397742, "lon": 8.545594, "alt": 488.0}, "metres_per_cell": 1.0}
RADIUS = 0.5  # the UAV's 0.4 + a 0.1 margin


def _scenario(**over):
    data = yaml.safe_load(Path(scenario_path("single_uav")).read_text())
    data.pop("curriculum", None)
    data.pop("training", None)
    return scenario_from_dict({**data, "geo": {**GEO, **over.pop("geo", {})}, **over})


def _uav(agent, positions, inspections=(), outcome="landed") -> UavFlight:
    positions = np.asarray(positions, dtype=float)
    n = len(positions) - 1
    return UavFlight(agent, positions, [0] * n, outcome, None, 10.0, len(inspections),
                     list(inspections), [0] * len(inspections))  # fmt: skip


def _line(a, b, n) -> np.ndarray:
    return np.linspace(a, b, n + 1)


# ---------------------------------------------------------------------- landing
def test_a_spare_above_a_roof_does_not_descend_through_it():
    roof = box((30.0, 30.0, 5.0), (10.0, 10.0, 10.0))  # x, y in [25, 35], top at 10
    path = _line([10.0, 30.0, 12.0], [30.0, 30.0, 12.0], 20)  # ends above the roof's middle
    flight = PlantFlight(0, _scenario(), [roof], np.zeros((1, 3)), [_uav("uav_0", path)], None)
    assert not column_clear(path[-1:], [roof], RADIUS)[0]  # straight down: through the roof
    plans, failures = plan_fleet(flight, 0.1)
    assert not failures
    plan = plans[0]
    assert plan.landing == CLEAR_SPOT
    end = plan.waypoints[-1]
    assert column_clear(end[None], [roof], RADIUS)[0]
    assert not (25 - RADIUS < end[0] < 35 + RADIUS and 25 - RADIUS < end[1] < 35 + RADIUS)
    full = plan.path()  # home, legs, the descent to the ground: every leg clear
    hit = segments_hit(full[:-1], full[1:], [roof], RADIUS, ground=False)
    assert not hit.any()
    assert mission_of(plan, GeoFrame(flight.scenario.geo)).items[-1].command == NAV_LAND


def test_a_clear_column_lands_in_place():
    roof = box((30.0, 30.0, 5.0), (10.0, 10.0, 10.0))
    path = _line([10.0, 30.0, 12.0], [20.0, 30.0, 12.0], 10)
    flight = PlantFlight(0, _scenario(), [roof], np.zeros((1, 3)), [_uav("uav_0", path)], None)
    plan = plan_fleet(flight, 0.1)[0][0]
    assert plan.landing == IN_PLACE and np.allclose(plan.waypoints[-1], path[-1])


# ---------------------------------------------------------------------- smoothing
def test_a_shortcut_never_cuts_a_planted_corner_of_a_building():
    building = box((5.0, 5.0, 5.0), (4.0, 4.0, 10.0))  # x, y in [3, 7]
    zig = [[1.0 + t, 1.0 + 0.3 * (t % 2), 5.0] for t in range(8)]  # a zig-zag along the south
    up = [[8.0, 1.0 + t, 5.0] for t in range(1, 9)]  # then north along the east side
    path = np.array(zig + up)
    smooth = smooth_route(path, [], [building], RADIUS)
    wps = path[smooth.waypoints]
    assert not smooth.unsafe and len(wps) < len(path) / 3
    assert not segments_hit(wps[:-1], wps[1:], [building], RADIUS).any()
    # the corner (7, 3) stays on the inside of the route: every leg keeps the radius from it
    structures = Structures([building])
    assert structures.route_clearance(wps)[0] >= RADIUS


def test_a_shortcut_keeps_the_way_around_a_structure():
    """A flight that passes a chimney on its left: the straight chord right of the chimney is
    clear, but it would pass it on the other side, so the route keeps a waypoint on the left."""
    chimney = cylinder_from_base((10.0, 0.0, 0.0), 1.0, 20.0)
    out = _line([0.0, 0.0, 5.0], [10.0, 3.0, 5.0], 10)
    back = _line([10.0, 3.0, 5.0], [20.0, -5.0, 5.0], 12)[1:]  # crosses to the right after it
    path = np.vstack([out, back])
    wps = path[smooth_route(path, [], [chimney], RADIUS).waypoints]
    chord_clear = not segments_hit(path[:1], path[-1:], [chimney], RADIUS)[0]
    assert chord_clear and len(wps) > 2  # the chord is clear, yet not taken
    at_chimney = wps[np.argmin(np.abs(wps[:, 0] - 10.0))]
    assert at_chimney[1] > 0  # the route still passes the chimney on its left (+y)


def test_inspection_points_stay_waypoints():
    path = _line([0.0, 0.0, 5.0], [20.0, 0.0, 5.0], 20)
    smooth = smooth_route(path, [7, 13], [], RADIUS)
    assert smooth.waypoints == [0, 7, 13, 20]


# ---------------------------------------------------------------------- 4D
def _crossing_pair(**geo):
    """Two UAVs whose routes cross at (20, 20, 5) at the same moment."""
    scn = _scenario(geo=geo)
    a = _line([10.0, 20.0, 5.0], [30.0, 20.0, 5.0], 20)
    b = _line([20.0, 10.0, 5.0], [20.0, 30.0, 5.0], 20)
    uavs = [_uav("uav_0", a), _uav("uav_1", b)]
    return scn, PlantFlight(0, scn, [], np.zeros((1, 3)), uavs, None)


def test_a_crossing_pair_gets_a_hold_and_then_passes_the_4d_check():
    scn, flight = _crossing_pair()
    plans, _ = plan_fleet(flight, 0.1)
    sep = separation_m(scn)
    before = closest(profile(plans[0], scn.geo), profile(plans[1], scn.geo))
    assert before.distance < 0.5 and before.time > 0  # they meet over the crossing
    done = deconflict(plans, scn)
    assert not done.unresolved and [p.agent for p in done.plans] == ["uav_0", "uav_1"]
    first, second = done.plans
    assert sum(first.holds) == first.takeoff_delay == 0  # uav_0 keeps its profile
    assert sum(second.holds) + second.takeoff_delay > 0
    after = closest(*done.profiles)
    assert after.distance >= sep - 1e-9
    commands = [i.command for i in mission_of(second, GeoFrame(scn.geo)).items]
    assert NAV_LOITER_TIME in commands or NAV_DELAY in commands


def test_an_unresolvable_conflict_is_named_with_place_and_time():
    scn, flight = _crossing_pair(max_hold=0.0)
    plans, _ = plan_fleet(flight, 0.1)
    done = deconflict(plans, scn)
    assert [p.agent for p in done.plans] == ["uav_0"]
    (conflict,) = done.unresolved
    assert (conflict.a, conflict.b) == ("uav_1", "uav_0") and conflict.time > 0  # a: left out
    assert np.allclose(conflict.place[:2], (20.0, 20.0), atol=2.0)


def test_the_default_separation_is_the_uavs_size_plus_two_metres():
    assert separation_m(_scenario()) == pytest.approx(2 * 0.4 + 2.0)
    assert separation_m(_scenario(geo={"separation": 7.5})) == 7.5


# ---------------------------------------------------------------------- files
def _held_plan(scn) -> UavPlan:
    wps = np.array([[10.0, 10.0, 4.0], [20.0, 10.0, 6.0], [20.0, 25.0, 6.0]])
    return UavPlan("uav_0", np.array([10.0, 10.0, 0.0]), wps, [0.0, 2.0, 0.0], 0.3, 1,
                   holds=[0.0, 0.0, 4.0], takeoff_delay=3.0)  # fmt: skip


def test_pymavlink_loads_a_mission_with_the_new_commands(tmp_path):
    scn = _scenario()
    mission = mission_of(_held_plan(scn), GeoFrame(scn.geo))
    (tmp_path / "m.waypoints").write_text(qgc_wpl(mission))
    loader = mavwp.MAVWPLoader()
    loader.load(str(tmp_path / "m.waypoints"))
    items = [loader.wp(i) for i in range(1, loader.count())]
    assert [w.command for w in items] == [93, 22, 16, 16, 19, 21]
    assert items[0].param1 == 3.0  # the take-off delay (NAV_DELAY)
    assert items[2].param1 == 2.0  # the inspection hold (NAV_WAYPOINT's hold time)
    assert items[4].param1 == 4.0 and (items[4].x, items[4].y) == (items[3].x, items[3].y)


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("plan")
    data = yaml.safe_load(Path(scenario_path("single_uav")).read_text())
    file = tmp / "plant.yaml"
    file.write_text(yaml.safe_dump({**data, "geo": {**GEO, "max_altitude": 15.0}}))
    out = tmp / "out"
    code = main(["plan", "pretrained:single_uav", "--scenario", str(file), "--out", str(out),
                 "--seed", "7", "--quiet"])  # fmt: skip
    return code, out, load_scenario(file).final


def test_the_geofence_round_trips_through_the_plan(planned):
    code, out, scn = planned
    assert code == 0
    doc = json.loads((out / "uav_0.plan").read_text())
    fence = doc["geoFence"]
    assert fence["version"] == 2 and len(fence["polygons"]) == 1
    poly = fence["polygons"][0]
    assert poly["inclusion"] is True
    frame = GeoFrame(scn.geo)
    lat_lon = np.array(poly["polygon"])
    cells = frame.to_cells(np.column_stack([lat_lon, np.full(len(lat_lon), scn.geo.origin.alt)]))
    bx, by, bz = scn.world.bounds
    corners = np.array([[0, 0], [bx, 0], [bx, by], [0, by]], dtype=float)
    assert np.abs(cells[:, :2] - corners).max() < 0.01  # metres, 1 m per cell
    assert doc["fleet"]["fenceCeiling"] == min(bz, 15.0) and doc["fleet"]["maxAltitude"] == 15.0


def test_the_report_is_written_and_meets_its_requirements(planned):
    _code, out, _scn = planned
    report = json.loads((out / "report.json").read_text())
    (row,) = report["uavs"]
    assert row["clearance_m"] >= report["required"]["clearance_m"]
    assert 0 < row["battery"] < 1 and row["flight_time_s"] > 0
    assert row["waypoints"] <= row["before_waypoints"]


def test_a_route_above_max_altitude_gets_no_plan():
    scn = _scenario(geo={"max_altitude": 10.0})
    path = _line([10.0, 30.0, 12.0], [20.0, 30.0, 12.0], 10)
    flight = PlantFlight(0, scn, [], np.zeros((1, 3)), [_uav("uav_0", path)], None)
    plans, failures = plan_fleet(flight, 0.1)
    assert not plans and "geo.max_altitude" in failures[0].reason


# ---------------------------------------------------------------------- battery
def test_the_reports_battery_is_the_envs_on_a_straight_leg():
    """An env UAV flies 6 one-cell steps east in a steady wind (no gusts, no drift): the
    report's energy of the same leg at cruise speed is the env's to rounding."""
    scn = _scenario(
        obstacles={"fixed": [], "random": []},
        flight={"macro_cells": 1},  # one cell per step (single_uav flies macro-moves of 8)
        wind={"speed_kmh": 30.0, "gusts": {"sigma_kmh": 0.0, "tau_steps": 20.0}, "drift_gain": 0.0},
    )
    env = InspectionEnv(scn)
    env.reset(seed=3)
    east = int(np.flatnonzero((ACTION_OFFSETS == [1, 0, 0]).all(axis=1))[0])
    start = env.positions.copy()[0]
    for _ in range(6):
        _obs, _r, _te, _tr, infos = env.step({"uav_0": east})
    end = env.positions[0]
    assert np.allclose(end - start, [6.0, 0.0, 0.0])
    wind = MeanWind(scn, np.asarray(env.scene()["wind_kmh"]))
    seconds = 6.0 * scn.geo.metres_per_cell / scn.geo.cruise_speed
    assert leg_energy(start, end, seconds, scn, wind) == pytest.approx(
        infos["uav_0"]["energy"], rel=1e-9
    )
