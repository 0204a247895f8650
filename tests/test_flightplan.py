"""``fleet plan``: missions that pymavlink and QGroundControl's format read back, checked
segment by segment with FCL; the merge, the check and the split-back on hand-built flights."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.cli import main
from fleet.envs.geo import GeoFrame
from fleet.envs.scenario import load_scenario, scenario_path
from fleet.envs.shapes import box
from fleet.field.flightplan import (
    PlantFlight,
    UavFlight,
    fly_plant,
    merged_turns,
    plan_fleet,
    plan_route,
    segments_hit,
)
from fleet.field.mission import NAV_LAND, NAV_TAKEOFF, NAV_WAYPOINT, mission_of

mavwp = pytest.importorskip("pymavlink.mavwp")

GEO = {
    "origin": {"lat": -33.8568, "lon": 151.2153, "alt": 12.0},
    "metres_per_cell": 2.0,
    "heading_deg": 30.0,
}
SEED = 7


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """``fleet plan pretrained:single_uav`` on single_uav with a geo: section, and the same
    flight's plans from the library."""
    from fleet.pretrained import pretrained_run
    from fleet.runs import load_run

    tmp = tmp_path_factory.mktemp("plan")
    data = yaml.safe_load(Path(scenario_path("single_uav")).read_text())
    scenario_file = tmp / "single_uav_geo.yaml"
    scenario_file.write_text(yaml.safe_dump({**data, "geo": GEO}))
    out = tmp / "out"
    argv = ["plan", "pretrained:single_uav", "--scenario", str(scenario_file), "--out", str(out)]
    code = main([*argv, "--seed", str(SEED), "--quiet"])
    scenario = load_scenario(scenario_file).final
    run = load_run(pretrained_run("single_uav"))
    flight = fly_plant(run.policy(None, scenario), scenario, SEED)
    plans, failures = plan_fleet(flight, 0.1 / 2.0, 0.5 / 2.0)
    return code, out, scenario, flight, plans, failures


def test_plan_writes_every_format(planned):
    code, out, _scn, _flight, plans, failures = planned
    assert code == 0 and not failures and len(plans) == 1
    names = sorted(p.name for p in out.iterdir())
    assert names == ["fleet.kml", "report.json", "uav_0.plan", "uav_0.waypoints"]


def _loaded(path: Path):
    loader = mavwp.MAVWPLoader()
    loader.load(str(path))
    return [loader.wp(i) for i in range(loader.count())]


def test_pymavlink_reads_the_waypoints_back_to_the_same_cells(planned):
    _code, out, scenario, _flight, plans, _f = planned
    frame = GeoFrame(scenario.geo)
    mission = mission_of(plans[0], frame)
    items = _loaded(out / "uav_0.waypoints")
    home, rest = items[0], items[1:]
    assert (home.x, home.y) == pytest.approx(mission.home[:2], abs=1e-7)
    assert home.z == pytest.approx(mission.home[2], abs=1e-4)  # written to 0.1 mm
    assert [w.command for w in rest] == [i.command for i in mission.items]
    assert rest[0].command == NAV_TAKEOFF and rest[-1].command == NAV_LAND
    assert all(w.frame == 3 for w in rest)  # altitudes relative to home
    for w, item in zip(rest, mission.items, strict=True):
        assert abs(w.x - item.lat) < 1e-7 and abs(w.y - item.lon) < 1e-7
    flown = [w for w in rest if w.command in (NAV_TAKEOFF, NAV_WAYPOINT)]
    geo = np.array([[w.x, w.y, w.z + home.z] for w in flown])
    cells = frame.to_cells(geo)
    error_m = np.abs(cells - plans[0].waypoints).max() * scenario.geo.metres_per_cell
    assert error_m < 0.01
    assert len(flown) - 1 == plans[0].turns


def test_the_plan_file_has_qgroundcontrols_fields_and_the_same_waypoints(planned):
    out = planned[1]
    doc = json.loads((out / "uav_0.plan").read_text())
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    assert doc["groundStation"] == "QGroundControl"
    assert {"geoFence", "rallyPoints", "mission"} <= set(doc)
    mission = doc["mission"]
    for key in ("items", "plannedHomePosition", "firmwareType", "vehicleType", "cruiseSpeed"):
        assert key in mission
    assert mission["version"] == 2 and mission["hoverSpeed"] > 0
    items = mission["items"]
    assert items[0]["command"] == 22 and items[-1]["command"] == 21
    assert {i["command"] for i in items[1:-1]} == {16}
    assert all(i["type"] == "SimpleItem" and len(i["params"]) == 7 for i in items)
    wpl = _loaded(out / "uav_0.waypoints")
    home = mission["plannedHomePosition"]
    assert home == pytest.approx([wpl[0].x, wpl[0].y, wpl[0].z], abs=1e-4)  # alt: to 0.1 mm
    assert home[:2] == pytest.approx([wpl[0].x, wpl[0].y], abs=1e-7)
    for item, w in zip(items, wpl[1:], strict=True):
        assert item["params"][4:6] == pytest.approx([w.x, w.y], abs=1e-7)
        assert item["params"][6] == pytest.approx(w.z, abs=1e-4)
    fence = doc["geoFence"]["polygons"][0]
    assert fence["inclusion"] and len(fence["polygon"]) == 4


def test_every_written_segment_passes_the_fcl_check(planned):
    _code, _out, scenario, flight, plans, _f = planned
    radius = scenario.uavs.radius + 0.1 / scenario.geo.metres_per_cell
    wps = plans[0].waypoints
    assert not segments_hit(wps[:-1], wps[1:], flight.obstacles, radius).any()
    assert plans[0].turns < len(flight.uavs[0].actions)  # the merge took out waypoints


def test_kml_holds_routes_points_and_structures(planned):
    import xml.etree.ElementTree as ET

    _code, out, _scn, flight, _plans, _f = planned
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    root = ET.parse(out / "fleet.kml").getroot()
    folders = {f.find("k:name", ns).text: f for f in root.iter(f"{{{ns['k']}}}Folder")}
    assert set(folders) == {"routes", "inspection points", "structures"}
    assert len(folders["routes"].findall("k:Placemark", ns)) == 1
    assert len(folders["inspection points"].findall("k:Placemark", ns)) == len(flight.targets)
    assert len(folders["structures"].findall("k:Placemark", ns)) == len(flight.obstacles)
    coords = folders["routes"].find(".//k:coordinates", ns).text.split()
    lon, lat, height = map(float, coords[1].split(","))
    assert lat == pytest.approx(-33.8568, abs=0.01) and lon == pytest.approx(151.2153, abs=0.01)
    assert height > 0


def test_without_geo_plan_says_what_to_add(tmp_path, capsys):
    code = main(["plan", "pretrained:single_uav", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err
    assert "geo:" in err and "origin" in err
    assert not (tmp_path / "o").exists()


def test_a_uav_without_a_safe_plan_is_named_and_exit_is_1(planned, tmp_path, capsys):
    scenario_file = next(iter(Path(planned[1]).parent.glob("*.yaml")))
    argv = ["plan", "pretrained:single_uav", "--scenario", str(scenario_file)]
    code = main([*argv, "--seed", str(SEED), "--out", str(tmp_path), "--margin", "60"])
    err = capsys.readouterr().err
    assert code == 1
    assert "uav_0: no plan:" in err and "margin" in err
    assert not (tmp_path / "uav_0.plan").exists()


# ---------------------------------------------------------------------- hand-built flights
def _flight(positions, actions, outcome="reached", crash=None) -> UavFlight:
    return UavFlight("uav_0", np.asarray(positions, float), actions, outcome, crash, 10.0, 1)


def test_merge_joins_runs_of_one_move_and_near_straight_legs():
    pos = np.array([[0, 0, 5], [1, 0, 5], [2, 0, 5], [3, 0, 5], [3, 1, 5], [3, 2, 5]], float)
    assert merged_turns(pos, [1, 1, 1, 2, 2], 0.0) == [0, 3, 5]
    wiggle = pos.copy()
    wiggle[1, 1] = 0.05  # a small drift, another commanded move
    assert merged_turns(wiggle, [1, 3, 1, 2, 2], 0.1) == [0, 3, 5]
    assert merged_turns(wiggle, [1, 3, 1, 2, 2], 0.0) == [0, 1, 2, 3, 5]


def test_a_merge_that_cuts_a_corner_is_split_back():
    """A flight around a building's corner, merged into one chord through the building."""
    building = box((5.0, 5.0, 5.0), (4.0, 4.0, 10.0))  # x, y in [3, 7]
    corner = [[1.0 + t, 1.0, 5.0] for t in range(8)] + [[8.0, 1.0 + t, 5.0] for t in range(1, 8)]
    actions = [0] * 7 + [1] * 7
    merged = merged_turns(np.array(corner), actions, 100.0)
    assert merged == [0, 14]  # one chord (1, 1) -> (8, 8): through the building
    route = plan_route(np.array(corner), actions, [building], 0.5, tolerance=100.0)
    assert route.splits == 1 and route.waypoints == [0, 7, 14] and not route.unsafe
    wps = np.array(corner)[route.waypoints]
    assert not segments_hit(wps[:-1], wps[1:], [building], 0.5).any()


def test_segments_hit_is_the_swept_sphere():
    building = box((5.0, 5.0, 5.0), (4.0, 4.0, 10.0))  # face at x = 3
    a, b = np.array([[2.5, 0.0, 5.0]]), np.array([[2.5, 10.0, 5.0]])
    assert not segments_hit(a, b, [building], 0.45)[0]
    assert segments_hit(a, b, [building], 0.55)[0]
    low = np.array([[20.0, 0.0, 0.3]])
    assert segments_hit(low, low + np.array([1.0, 0, 0]), [], 0.4)[0]  # the ground


def test_a_crashed_or_empty_uav_gets_no_plan_and_says_why():
    scenario = load_scenario("single_uav")
    good = _flight([[2, 2, 3], [3, 2, 3], [4, 2, 3]], [1, 1])
    crashed = _flight([[2, 2, 3], [3, 2, 3]], [1], "crashed", "obstacle")
    empty = _flight([[2, 2, 3], [3, 2, 3]], [1], "battery")
    flights = [good, crashed, empty]
    for i, f in enumerate(flights):
        f.agent = f"uav_{i}"
    plant = PlantFlight(0, scenario, [], np.zeros((1, 3)), flights, None)
    plans, failures = plan_fleet(plant, 0.1)
    assert [p.agent for p in plans] == ["uav_0"]
    climb, leg, descent = 3.0, 2.0, 3.0
    assert plans[0].turns == 1 and plans[0].length_cells() == pytest.approx(climb + leg + descent)
    assert [(f.agent, f.reason) for f in failures] == [
        ("uav_1", "its greedy flight did not end: crashed (obstacle)"),
        ("uav_2", "its greedy flight did not end: battery empty"),
    ]


@pytest.mark.slow
def test_fleet_inspection_plans_all_four_uavs_and_pymavlink_loads_them(tmp_path):
    assert main(["plan", "pretrained:fleet_inspection", "--out", str(tmp_path), "--quiet"]) == 0
    for i in range(4):
        items = _loaded(tmp_path / f"uav_{i}.waypoints")
        assert NAV_TAKEOFF in [w.command for w in items[1:3]] and items[-1].command == NAV_LAND
        assert json.loads((tmp_path / f"uav_{i}.plan").read_text())["fileType"] == "Plan"
    report = json.loads((tmp_path / "report.json").read_text())
    required, total = report["required"], report["total"]
    assert total["clearance_m"] >= required["clearance_m"]
    assert total["separation_m"] >= required["separation_m"]
    assert total["mission_items"] / 4 <= 36.8 / 3  # a third of the merged plans' items
