"""The ``geo:`` section and its projection (a local tangent plane, ENU, on WGS-84 via ECEF):
validated like every key, no part of an episode, and exact both ways over the whole Earth."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fleet.envs.geo import Geo, GeoFrame, ecef_to_geodetic, geodetic_to_ecef
from fleet.envs.scenario import ScenarioError, load_scenario, scenario_from_dict

LATITUDES = (-90.0, -89.99, -61.3, -23.5, 0.0, 12.0, 47.397742, 78.2, 89.999, 90.0)
LONGITUDES = (-180.0, -122.4, 0.0, 8.545594, 179.999, 180.0)
HEADINGS = (0.0, 37.5, 90.0, 211.0, -45.0)


def _geo(lat=47.0, lon=8.0, alt=400.0, heading=90.0, mpc=1.0) -> Geo:
    return Geo.model_validate(
        {
            "origin": {"lat": lat, "lon": lon, "alt": alt},
            "metres_per_cell": mpc,
            "heading_deg": heading,
        }
    )


def _world_points(bounds=(100.0, 100.0, 22.0), n=200, seed=0) -> np.ndarray:
    """The world's 8 corners and ``n`` points drawn inside it, cells."""
    corners = np.array(list(itertools.product(*[(0.0, b) for b in bounds])))
    inside = np.random.default_rng(seed).uniform(0, 1, (n, 3)) * np.array(bounds)
    return np.vstack([corners, inside])


@pytest.mark.parametrize("lat", LATITUDES)
def test_round_trip_is_exact_within_a_millimetre(lat):
    cells = _world_points()
    for lon, heading, mpc in itertools.product(LONGITUDES, HEADINGS, (0.5, 1.0, 4.0)):
        frame = GeoFrame(_geo(lat, lon, 250.0, heading, mpc))
        back = frame.to_cells(frame.to_wgs84(cells))
        error_m = np.abs(back - cells).max() * mpc
        assert error_m < 1e-3, (lat, lon, heading, mpc, error_m)


def test_ecef_and_geodetic_invert_each_other():
    rng = np.random.default_rng(1)
    lat = rng.uniform(-90, 90, 2000)
    lon = rng.uniform(-180, 180, 2000)
    h = rng.uniform(-500, 9000, 2000)
    lat2, lon2, h2 = ecef_to_geodetic(geodetic_to_ecef(lat, lon, h))
    assert np.abs(h2 - h).max() < 1e-6
    assert np.abs(lat2 - lat).max() < 1e-11
    # longitude is only defined off the poles
    off_pole = np.abs(lat) < 89.9
    wrapped = (lon2 - lon + 180.0) % 360.0 - 180.0
    assert np.abs(wrapped[off_pole]).max() < 1e-10


def test_heading_turns_the_grid_as_a_compass_bearing():
    metres_per_degree_lat = 111_195.0  # about, at 47 N
    east = GeoFrame(_geo(heading=90.0)).to_wgs84(np.array([[0, 0, 0], [100, 0, 0], [0, 100, 0]]))
    assert east[1, 0] == pytest.approx(east[0, 0], abs=1e-6)  # +x: east, same latitude
    assert east[1, 1] > east[0, 1]
    assert east[2, 0] - east[0, 0] == pytest.approx(100 / metres_per_degree_lat, rel=0.01)
    north = GeoFrame(_geo(heading=0.0)).to_wgs84(np.array([[0, 0, 0], [100, 0, 0], [0, 100, 0]]))
    assert north[1, 0] > north[0, 0]  # +x: north
    assert north[2, 1] < north[0, 1]  # +y: 90 degrees left of +x, west
    # one cell up is metres_per_cell higher
    up = GeoFrame(_geo(mpc=2.5)).to_wgs84(np.array([[0, 0, 0], [0, 0, 4]]))
    assert up[1, 2] - up[0, 2] == pytest.approx(10.0, abs=1e-6)


@pytest.mark.parametrize(
    ("geo", "key"),
    [
        ({"origin": {"lat": 91.0, "lon": 0.0}}, "geo.origin.lat"),
        ({"origin": {"lat": -90.5, "lon": 0.0}}, "geo.origin.lat"),
        ({"origin": {"lat": 10.0, "lon": 181.0}}, "geo.origin.lon"),
        ({"origin": {"lat": 10.0, "lon": 0.0}, "metres_per_cell": 0}, "geo.metres_per_cell"),
        ({"origin": {"lat": 10.0, "lon": 0.0}, "metres_per_cell": -2.0}, "geo.metres_per_cell"),
        ({"metres_per_cell": 1.0}, "geo.origin"),
        ({"origin": {"lat": 10.0, "lon": 0.0}, "finish": "hover"}, "geo.finish"),
        ({"origin": {"lat": "north", "lon": 0.0}}, "geo.origin.lat"),
        ({"origin": {"lat": 10.0, "lon": 0.0}, "heading": 3}, "geo.heading"),
        ({"origin": {"lat": 10.0, "lon": 0.0}, "climb_rate": 0}, "geo.climb_rate"),
        ({"origin": {"lat": 10.0, "lon": 0.0}, "descent_rate": -1.0}, "geo.descent_rate"),
        ({"origin": {"lat": 10.0, "lon": 0.0}, "separation": 0.0}, "geo.separation"),
        ({"origin": {"lat": 10.0, "lon": 0.0}, "max_altitude": 0}, "geo.max_altitude"),
        ({"origin": {"lat": 10.0, "lon": 0.0}, "inspection_hold": -2.0}, "geo.inspection_hold"),
        ({"origin": {"lat": 10.0, "lon": 0.0}, "max_hold": -1.0}, "geo.max_hold"),
    ],
)
def test_a_bad_geo_key_is_one_line_naming_it(geo, key):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({"name": "x", "geo": geo}, "plant.yaml")
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(f"plant.yaml: {key}: "), text


def test_geo_is_optional_and_changes_no_episode():
    from fleet.envs import InspectionEnv

    shipped = load_scenario("fleet_inspection")
    assert shipped.geo is not None and shipped.geo.origin.lat == pytest.approx(47.397742)
    data = shipped.model_dump(mode="json", exclude={"source"})
    without = scenario_from_dict({k: v for k, v in data.items() if k != "geo"})
    assert without.geo is None
    runs = []
    for scn in (shipped, without):
        env = InspectionEnv(scn)
        obs, _ = env.reset(seed=5)
        rng = np.random.default_rng(0)
        trace = [np.concatenate([obs[a] for a in sorted(obs)])]
        for _ in range(15):
            if not env.agents:
                break
            obs, *_ = env.step({a: int(rng.integers(27)) for a in env.agents})
            trace.append(np.concatenate([obs[a] for a in sorted(obs)]))
        runs.append(trace)
    assert all(np.array_equal(a, b) for a, b in zip(*runs, strict=True))


def test_the_pretrained_model_still_accepts_its_scenario_with_geo(tmp_path):
    """geo: was added to fleet_inspection.yaml after its model was trained: not a change."""
    from fleet.pretrained import NOT_THE_PLANT, changed_keys, plant_dump, pretrained_run

    assert "geo" in NOT_THE_PLANT
    assert pretrained_run("fleet_inspection").is_dir()
    shipped = load_scenario("fleet_inspection").model_dump(mode="json", exclude={"source"})
    moved = {**shipped, "geo": {**shipped["geo"], "heading_deg": 10.0}}
    assert changed_keys(plant_dump(shipped), plant_dump(moved)) == []
    # a real change of the plant is still one
    bigger = {**shipped, "uavs": {**shipped["uavs"], "radius": 0.5}}
    assert changed_keys(plant_dump(shipped), plant_dump(bigger)) == ["uavs.radius"]


def test_fleet_settings_shows_the_geo_keys(capsys):
    import json

    from fleet.cli import main

    assert main(["settings", "fleet_inspection", "--json"]) == 0
    rows = {r["key"]: r for r in json.loads(capsys.readouterr().out)["settings"]}
    assert rows["geo.origin.lat"]["value"] == pytest.approx(47.397742)
    assert rows["geo.origin.lat"]["source"] == "scenario"
    assert rows["geo.cruise_speed"]["source"] == "default"
    assert main(["settings", "single_uav", "--json"]) == 0
    rows = {r["key"]: r for r in json.loads(capsys.readouterr().out)["settings"]}
    assert rows["geo"]["value"] is None and rows["geo"]["source"] == "default"
