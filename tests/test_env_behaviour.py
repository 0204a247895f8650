"""Behaviour on hand-built plants: every outcome, the wind, the battery, rewards and sensors.

Each test builds a small calm plant (see ``conftest.make_scenario``) with fixed starts and
targets, so the expected positions, rewards and sensor readings can be worked out by hand.
"""

from __future__ import annotations

import json

import fcl
import numpy as np
import pytest
from conftest import NO_SHAPING, SCENARIO_DIR, box_spec, make_env, make_scenario
from scipy import ndimage

from fleet.envs import CRASH_CODE, HOVER, OUTCOME_CODE, InspectionEnv, action_of
from fleet.envs import geometry as geo
from fleet.envs.layout import LayoutError
from fleet.envs.scenario import ScenarioError
from fleet.envs.sensing import NEIGHBOR_OFFSETS, WIND_SCALE_KMH

EAST, WEST = action_of((1, 0, 0)), action_of((-1, 0, 0))
NORTH, SOUTH = action_of((0, 1, 0)), action_of((0, -1, 0))
UP, DOWN = action_of((0, 0, 1)), action_of((0, 0, -1))


def _slice(env: InspectionEnv, obs: np.ndarray, name: str) -> np.ndarray:
    return obs[env.obs_slices.slices[name]]


# ---------------------------------------------------------------- crashes
def test_env__crash_into_building():
    env, _, _ = make_env(
        uavs={"positions": [[5.5, 10.5, 5.5]]},
        targets={"points": [[5.5, 30.5, 5.5]]},
        obstacles={"fixed": [box_spec((9.5, 10.5, 5.0), (4.0, 6.0, 10.0))]},  # x in [7.5, 11.5]
        rewards={**NO_SHAPING, "crash": -777.0},
    )
    obs, rew, term, trunc, info = env.step({"uav_0": EAST})  # x 6.5: 1.0 from the wall
    assert env.agents == ["uav_0"]
    assert info["uav_0"]["outcome"] == 0 and not term["uav_0"]
    assert rew["uav_0"] == 0.0

    obs, rew, term, trunc, info = env.step({"uav_0": EAST})  # x 7.5: inside the wall
    assert info["uav_0"]["outcome"] == OUTCOME_CODE["crashed"]
    assert info["uav_0"]["crash"] == CRASH_CODE["obstacle"]
    assert rew["uav_0"] == pytest.approx(-777.0)
    assert term["uav_0"] is True and trunc["uav_0"] is False
    assert env.agents == []
    assert "uav_0" in obs  # the last observation is still delivered


def test_env__crash_leaves_the_others_flying():
    env, _, _ = make_env(
        uavs={"count": 2, "positions": [[5.5, 10.5, 5.5], [5.5, 30.5, 5.5]]},
        obstacles={"fixed": [box_spec((9.5, 10.5, 5.0), (4.0, 6.0, 10.0))]},
    )
    for _ in range(2):
        _, _, term, _, info = env.step({"uav_0": EAST, "uav_1": EAST})
    assert info["uav_0"]["crash"] == CRASH_CODE["obstacle"] and term["uav_0"]
    assert info["uav_1"]["outcome"] == 0 and not term["uav_1"]
    assert env.agents == ["uav_1"]
    obs, rew, *_ = env.step({"uav_1": EAST})
    assert set(obs) == set(rew) == {"uav_1"}


def test_env__crash_through_thin_power_line():
    """A diagonal step whose segment crosses the line crashes, though no end point touches it."""
    line = {"shape": "capsule", "start": [10.0, 2.0, 8.0], "end": [10.0, 38.0, 8.0],
            "radius": 0.15}  # fmt: skip
    env, _, _ = make_env(
        uavs={"positions": [[7.5, 20.5, 10.5]]},
        targets={"points": [[15.5, 20.5, 12.5]]},
        obstacles={"fixed": [line]},
    )
    wire = geo.capsule(line["start"], line["end"], line["radius"])
    radius = env.scenario.uavs.radius
    down_east = action_of((1, 0, -1))
    ends = []
    for step in range(3):
        _, _, term, _, info = env.step({"uav_0": down_east})
        ends.append(env.positions[0])
        crashed = step == 2
        assert term["uav_0"] is crashed, step
        assert info["uav_0"]["outcome"] == (OUTCOME_CODE["crashed"] if crashed else 0)
    assert info["uav_0"]["crash"] == CRASH_CODE["obstacle"]
    np.testing.assert_allclose(ends[-1], [10.5, 20.5, 7.5])
    # the premise: no end position of any step is within the UAV's radius of the line
    assert np.all(geo.signed_distance(wire, np.array(ends)) > radius)


@pytest.mark.parametrize("mutual", [True, False], ids=["mutual", "pass_through"])
def test_env__uavs_fly_into_each_other(mutual: bool):
    """They swap places in one step: the swept volumes meet though the end points do not."""
    env, _, _ = make_env(
        uavs={"count": 2, "positions": [[10.5, 20.5, 5.5], [13.5, 20.5, 5.5]],
              "mutual_collisions": mutual},
        rewards={**NO_SHAPING, "crash": -500.0},
    )  # fmt: skip
    actions = {"uav_0": EAST, "uav_1": WEST}
    _, _, term, _, info = env.step(actions)  # 1.0 apart, > 2 radii
    assert not any(term.values())
    _, rew, term, _, info = env.step(actions)  # swapped
    if mutual:
        for a in ("uav_0", "uav_1"):
            assert info[a]["outcome"] == OUTCOME_CODE["crashed"]
            assert info[a]["crash"] == CRASH_CODE["uav"]
            assert term[a] and rew[a] == pytest.approx(-500.0)
        assert env.agents == []
    else:
        assert not any(term.values())
        assert env.agents == ["uav_0", "uav_1"]
        env.step(actions)
        np.testing.assert_allclose(env.positions[:, 0], [13.5, 10.5])


@pytest.mark.parametrize(
    ("start", "offset", "kind"),
    [
        ((10.5, 10.5, 1.5), (0, 0, -1), "ground"),
        ((1.5, 10.5, 5.5), (-1, 0, 0), "out_of_bounds"),
        ((10.5, 38.5, 5.5), (0, 1, 0), "out_of_bounds"),
        ((10.5, 10.5, 18.5), (0, 0, 1), "out_of_bounds"),
    ],
    ids=["ground", "west_edge", "north_edge", "ceiling"],
)
def test_env__crash_into_ground_or_world_edge(start, offset, kind):
    env, _, _ = make_env(uavs={"positions": [list(start)]}, rewards=NO_SHAPING)
    action = action_of(offset)
    _, _, term, _, info = env.step({"uav_0": action})  # 1 cell from the edge: still inside
    assert not term["uav_0"] and info["uav_0"]["outcome"] == 0
    _, rew, term, trunc, info = env.step({"uav_0": action})
    assert info["uav_0"]["outcome"] == OUTCOME_CODE["crashed"]
    assert info["uav_0"]["crash"] == CRASH_CODE[kind]
    assert term["uav_0"] and not trunc["uav_0"]
    assert rew["uav_0"] == pytest.approx(env.scenario.rewards.crash)


# ---------------------------------------------------------------- wind
def test_env__side_wind_drifts_hovering_uav():
    env, obs, _ = make_env(
        uavs={"positions": [[10.5, 10.5, 10.5]]},
        wind={"speed_kmh": 30.0, "direction_deg": 90.0, "drift_gain": 0.01},
    )
    w = env.scenario.wind
    per_step = 0.01 * 30.0 * (10.5 / w.reference_height) ** w.shear_exponent
    assert per_step == pytest.approx(0.3, abs=0.01)
    np.testing.assert_allclose(
        _slice(env, obs["uav_0"], "wind"),
        [0.0, per_step / 0.01 / WIND_SCALE_KMH, 0.0],
        atol=1e-6,
    )
    for k in range(1, 6):
        env.step({"uav_0": HOVER})
        x, y, z = env.positions[0]
        assert x == pytest.approx(10.5, abs=1e-9)
        assert y == pytest.approx(10.5 + k * per_step, abs=1e-9)
        assert z == pytest.approx(10.5, abs=1e-9)


def test_env__wind_grows_with_height():
    env, obs, _ = make_env(
        uavs={"count": 2, "positions": [[10.5, 10.5, 3.5], [10.5, 30.5, 15.5]]},
        wind={"speed_kmh": 30.0, "direction_deg": 0.0, "shear_exponent": 0.14},
    )
    low = np.linalg.norm(_slice(env, obs["uav_0"], "wind"))
    high = np.linalg.norm(_slice(env, obs["uav_1"], "wind"))
    assert high > low > 0
    assert high / low == pytest.approx((15.5 / 3.5) ** 0.14, rel=1e-5)
    x0 = env.positions[:, 0].copy()
    env.step({"uav_0": HOVER, "uav_1": HOVER})
    drift = env.positions[:, 0] - x0
    assert drift[1] > drift[0] > 0


def _wind_series(seed: int, sigma: float, steps: int = 15) -> np.ndarray:
    env, obs, _ = make_env(
        seed=seed,
        uavs={"positions": [[20.5, 20.5, 10.5]]},
        wind={"speed_kmh": 10.0, "direction_deg": 0.0,
              "gusts": {"sigma_kmh": sigma, "tau_steps": 5.0}},
    )  # fmt: skip
    series = [_slice(env, obs["uav_0"], "wind")]
    for _ in range(steps):
        obs, *_ = env.step({"uav_0": HOVER})
        series.append(_slice(env, obs["uav_0"], "wind"))
    return np.array(series)


def test_env__gusts_reproduce_and_vary():
    a, b = _wind_series(3, sigma=5.0), _wind_series(3, sigma=5.0)
    np.testing.assert_array_equal(a, b)  # same seed, same gusts
    assert np.ptp(a[:, 0]) > 1e-3 and np.ptp(a[:, 1]) > 1e-3  # they vary over time
    assert not np.array_equal(a, _wind_series(4, sigma=5.0))
    calm = _wind_series(3, sigma=0.0)
    np.testing.assert_allclose(calm, np.broadcast_to(calm[0], calm.shape), atol=1e-7)


# ---------------------------------------------------------------- battery
def test_env__battery_runs_out():
    env, _, _ = make_env(
        battery={"capacity": 30.0, "hover": 0.5, "horizontal": 0.6},
        rewards={**NO_SHAPING, "battery_empty": -33.0},
        episode={"max_steps": 200},
    )
    per_step = 0.5 + 0.6  # hover + one cell horizontally, no wind
    expected = int(np.ceil(30.0 / per_step))
    for t in range(1, 200):
        _, rew, term, trunc, info = env.step({"uav_0": NORTH if t % 2 else SOUTH})
        if term["uav_0"] or trunc["uav_0"]:
            break
        assert info["uav_0"]["battery"] > 0
    assert t == expected < env.scenario.episode.max_steps
    assert info["uav_0"]["outcome"] == OUTCOME_CODE["battery"]
    assert term["uav_0"] and not trunc["uav_0"]
    assert rew["uav_0"] == pytest.approx(-33.0)
    assert info["uav_0"]["battery"] == 0.0
    assert info["uav_0"]["energy"] == pytest.approx(expected * per_step)
    assert env.agents == []


def test_env__climbing_costs_more_than_hovering():
    env, _, _ = make_env(
        uavs={"count": 2, "positions": [[10.5, 10.5, 5.5], [10.5, 30.5, 5.5]]},
    )
    _, _, _, _, info = env.step({"uav_0": UP, "uav_1": HOVER})
    b = env.scenario.battery
    assert info["uav_0"]["energy"] == pytest.approx(b.hover + b.climb)
    assert info["uav_1"]["energy"] == pytest.approx(b.hover)
    assert info["uav_0"]["energy"] > info["uav_1"]["energy"]
    assert info["uav_0"]["battery"] < info["uav_1"]["battery"]


def test_env__flying_against_the_wind_costs_more():
    env, _, _ = make_env(
        uavs={"count": 2, "positions": [[20.5, 10.5, 5.5], [20.5, 30.5, 5.5]]},
        wind={"speed_kmh": 30.0, "direction_deg": 0.0, "shear_exponent": 0.0},
    )
    _, _, _, _, info = env.step({"uav_0": WEST, "uav_1": EAST})  # wind blows towards +x
    b = env.scenario.battery
    with_wind = b.hover + b.horizontal + b.wind_hover * 30.0
    against = with_wind + b.headwind * 30.0 * 1.0
    assert info["uav_0"]["energy"] == pytest.approx(against)
    assert info["uav_1"]["energy"] == pytest.approx(with_wind)
    assert info["uav_0"]["energy"] > info["uav_1"]["energy"]


# ---------------------------------------------------------------- timeout, arrival
def test_env__timeout_truncates():
    env, _, _ = make_env(episode={"max_steps": 5}, rewards={**NO_SHAPING, "timeout": -44.0})
    for _ in range(4):
        _, rew, term, trunc, info = env.step({"uav_0": HOVER})
        assert not term["uav_0"] and not trunc["uav_0"] and rew["uav_0"] == 0.0
    _, rew, term, trunc, info = env.step({"uav_0": HOVER})
    assert trunc["uav_0"] is True and term["uav_0"] is False
    assert info["uav_0"]["outcome"] == OUTCOME_CODE["timeout"]
    assert rew["uav_0"] == pytest.approx(-44.0)
    assert env.agents == []


def test_env__reach_target_common_mode():
    env, _, _ = make_env(targets={"points": [[8.5, 5.5, 5.5]]})  # 3 cells east of the start
    rw = env.scenario.rewards
    _, rew, term, _, info = env.step({"uav_0": EAST})  # distance 2 > radius 1.5
    assert not term["uav_0"] and info["uav_0"]["outcome"] == 0
    assert rew["uav_0"] == pytest.approx(rw.target_weight * 1.0)
    _, rew, term, trunc, info = env.step({"uav_0": EAST})  # distance 1
    assert info["uav_0"]["outcome"] == OUTCOME_CODE["reached"]
    assert term["uav_0"] and not trunc["uav_0"]
    assert rew["uav_0"] == pytest.approx(rw.reach + rw.target_weight * 1.0)
    assert info["uav_0"]["inspected"] == 1
    assert env.agents == []
    assert env.inspected.tolist() == [True]


def test_env__common_mode_every_uav_must_arrive():
    env, _, _ = make_env(
        uavs={"count": 2, "positions": [[5.5, 5.5, 5.5], [5.5, 25.5, 5.5]]},
        targets={"points": [[8.5, 5.5, 5.5]]},
    )
    for _ in range(2):
        _, rew, term, _, info = env.step({"uav_0": EAST, "uav_1": HOVER})
    assert info["uav_0"]["outcome"] == OUTCOME_CODE["reached"] and term["uav_0"]
    assert info["uav_1"]["outcome"] == 0 and not term["uav_1"]
    assert rew["uav_1"] < env.scenario.rewards.reach / 2
    assert env.agents == ["uav_1"]


def test_env__shared_targets_count_once_for_the_fleet():
    env, obs, _ = make_env(
        uavs={"count": 2, "positions": [[10.5, 10.5, 5.5], [10.5, 30.5, 5.5]]},
        targets={
            "mode": "shared",
            "count": 2,
            "points": [[13.5, 10.5, 5.5], [10.5, 33.5, 5.5]],
            "assignment": "nearest",
        },  # matching makes uav_0 a spare (tests/test_fleet.py)
    )
    rw = env.scenario.rewards
    assert _slice(env, obs["uav_1"], "targets_left") == pytest.approx(1.0)
    for _ in range(2):
        obs, rew, term, _, info = env.step({"uav_0": EAST, "uav_1": HOVER})
    # uav_0 inspected the first target: only it gets the reach bonus
    assert rew["uav_0"] == pytest.approx(rw.reach + rw.target_weight * 1.0)
    assert rew["uav_1"] == pytest.approx(rw.idle)
    assert env.inspected.tolist() == [True, False]
    assert _slice(env, obs["uav_1"], "targets_left") == pytest.approx(0.5)
    assert _slice(env, obs["uav_0"], "targets_left") == pytest.approx(0.5)
    assert info["uav_0"]["inspected"] == 1 and info["uav_1"]["inspected"] == 0
    assert not any(term.values()) and env.agents == ["uav_0", "uav_1"]
    # uav_0's target is now the other one (10.5, 33.5, 5.5)
    np.testing.assert_allclose(
        _slice(env, obs["uav_0"], "target_vector") * np.array(env.scenario.world.bounds),
        np.array([10.5, 33.5, 5.5]) - env.positions[0],
        atol=1e-5,
    )
    for _ in range(2):
        obs, rew, term, trunc, info = env.step({"uav_0": HOVER, "uav_1": NORTH})
    assert rew["uav_1"] == pytest.approx(rw.reach + rw.target_weight * 1.0)
    assert rew["uav_0"] == pytest.approx(rw.idle)  # no bonus for the other's inspection
    assert env.inspected.tolist() == [True, True]
    for a in ("uav_0", "uav_1"):
        assert info[a]["outcome"] == OUTCOME_CODE["reached"] and term[a] and not trunc[a]
        assert _slice(env, obs[a], "targets_left") == pytest.approx(0.0)
    assert env.agents == []


def test_env__shared_target_goes_to_one_uav_only():
    """Two UAVs arrive at one target in the same step: it counts once."""
    env, _, _ = make_env(
        uavs={"count": 2, "positions": [[10.5, 10.5, 5.5], [16.5, 10.5, 5.5]],
              "mutual_collisions": False},
        targets={"mode": "shared", "count": 2, "points": [[13.5, 10.5, 5.5], [30.5, 30.5, 5.5]]},
    )  # fmt: skip
    _, rew, _, _, info = env.step({"uav_0": EAST, "uav_1": WEST})
    _, rew, _, _, info = env.step({"uav_0": EAST, "uav_1": WEST})
    assert info["uav_0"]["inspected"] + info["uav_1"]["inspected"] == 1
    bonus = sum(r >= env.scenario.rewards.reach for r in rew.values())
    assert bonus == 1
    assert env.inspected.tolist() == [True, False]


# ---------------------------------------------------------------- rewards
def test_env__progress_term_rewards_steps_toward_the_target():
    kw = {"targets": {"points": [[30.5, 5.5, 5.5]]}}
    toward, _, _ = make_env(**kw)
    away, _, _ = make_env(**kw)
    up, _, _ = make_env(**kw)
    idle, _, _ = make_env(**kw)
    rw = toward.scenario.rewards
    r_toward = toward.step({"uav_0": EAST})[1]["uav_0"]
    r_away = away.step({"uav_0": WEST})[1]["uav_0"]
    r_up = up.step({"uav_0": UP})[1]["uav_0"]
    r_idle = idle.step({"uav_0": HOVER})[1]["uav_0"]
    assert r_toward > r_away
    assert r_toward == pytest.approx(rw.target_weight * 1.0)
    assert r_away == pytest.approx(-rw.target_weight * 1.0)
    d_up = np.hypot(25.0, 1.0)
    assert r_up == pytest.approx(rw.climb_weight * 1.0 + rw.target_weight * (25.0 - d_up))
    assert r_idle == pytest.approx(rw.idle)


def test_env__proximity_scaling():
    env, _, _ = make_env(
        targets={"points": [[25.5, 5.5, 5.5]]},
        rewards={"proximity_scaling": True, "proximity_cap": 5.0},
    )
    rw = env.scenario.rewards
    r = env.step({"uav_0": EAST})[1]["uav_0"]
    assert r == pytest.approx(rw.target_weight * 1.0 * 20.0 / 19.0)


def test_env__team_reward_is_the_fleet_mean():
    env, _, _ = make_env(
        uavs={"count": 2, "positions": [[5.5, 5.5, 5.5], [5.5, 25.5, 5.5]]},
        targets={"points": [[30.5, 5.5, 5.5]]},
        rewards={"team": True},
    )
    _, rew, *_ = env.step({"uav_0": EAST, "uav_1": HOVER})
    assert rew["uav_0"] == rew["uav_1"]
    assert rew["uav_0"] != 0.0


# ---------------------------------------------------------------- sensors
BOX = box_spec((20.0, 20.5, 5.0), (4.0, 4.0, 10.0))  # x [18, 22], y [18.5, 22.5], z [0, 10]
CYLINDER = {"shape": "cylinder", "base": [20.0, 20.0, 0.0], "radius": 2.0, "height": 10.0}
SPHERE = {"shape": "sphere", "center": [20.0, 20.0, 10.0], "radius": 2.0}


@pytest.mark.parametrize(
    ("obstacle", "position", "gap", "direction"),
    [
        (BOX, (14.5, 20.5, 5.5), 3.5, (1.0, 0.0, 0.0)),
        (BOX, (20.5, 20.5, 14.5), 4.5, (0.0, 0.0, -1.0)),
        (
            box_spec((20.0, 20.0, 5.0), (4.0, 4.0, 10.0), yaw=45.0),
            (20.0, 14.5, 5.5),
            5.5 - 2.0 * np.sqrt(2.0),
            (0.0, 1.0, 0.0),
        ),
        (CYLINDER, (20.0, 25.5, 5.5), 3.5, (0.0, -1.0, 0.0)),
        (SPHERE, (20.0, 20.0, 15.5), 3.5, (0.0, 0.0, -1.0)),
    ],
    ids=["box_face", "box_top", "box_yaw45_edge", "cylinder", "sphere"],
)
def test_env__clearance_sensor(obstacle, position, gap, direction):
    """A UAV ``gap`` from the obstacle reads (gap - radius) / range, pointing at it;
    a second, far one reads 1 (nothing in range) and no direction."""
    env, obs, info = make_env(
        uavs={"count": 2, "positions": [list(position), [4.5, 36.5, 5.5]]},
        obstacles={"fixed": [obstacle]},
    )
    r, rng = env.scenario.uavs.radius, env.scenario.sensing.clearance_range
    near, far = obs["uav_0"], obs["uav_1"]
    assert _slice(env, near, "clearance")[0] == pytest.approx((gap - r) / rng, abs=1e-4)
    assert info["uav_0"]["clearance"] == pytest.approx(gap - r, abs=1e-3)
    np.testing.assert_allclose(_slice(env, near, "clearance_direction"), direction, atol=1e-3)
    assert _slice(env, far, "clearance")[0] == pytest.approx(1.0)
    np.testing.assert_array_equal(_slice(env, far, "clearance_direction"), 0.0)


def test_env__clearance_sensor_follows_the_uav():
    env, obs, _ = make_env(uavs={"positions": [[12.5, 20.5, 5.5]]}, obstacles={"fixed": [BOX]})
    r, rng = env.scenario.uavs.radius, env.scenario.sensing.clearance_range
    readings = [_slice(env, obs["uav_0"], "clearance")[0]]
    for _ in range(3):
        obs, *_ = env.step({"uav_0": EAST})
        readings.append(_slice(env, obs["uav_0"], "clearance")[0])
    np.testing.assert_allclose(readings, (np.array([5.5, 4.5, 3.5, 2.5]) - r) / rng, atol=1e-5)


@pytest.mark.parametrize(
    ("position", "obstacles", "blocked_if"),
    [
        ((16.5, 20.5, 5.5), [BOX], lambda o: o[:, 0] == 1),  # the wall 1.5 east
        ((0.5, 20.5, 0.5), [], lambda o: (o[:, 0] == -1) | (o[:, 2] == -1)),  # world corner
    ],
    ids=["building_wall", "world_edge"],
)
def test_env__occupancy_marks_cells_toward_a_wall(position, obstacles, blocked_if):
    env, obs, _ = make_env(uavs={"positions": [list(position)]}, obstacles={"fixed": obstacles})
    occ = _slice(env, obs["uav_0"], "occupancy")
    assert occ.shape == (26,)
    np.testing.assert_array_equal(occ, blocked_if(NEIGHBOR_OFFSETS).astype(np.float32))


def test_env__observation_slices_are_named():
    env, obs, _ = make_env(
        uavs={"count": 3, "positions": [[5.5, 5.5, 5.5], [5.5, 15.5, 5.5], [5.5, 25.5, 5.5]]},
        sensing={"neighbors": 3},
    )
    slices = env.obs_slices.slices
    assert list(slices) == [
        "position", "last_move", "target_vector", "target_local", "target_distance",
        "battery", "wind", "clearance", "clearance_direction", "rays", "occupancy", "neighbors",
        "targets_left", "time",
    ]  # fmt: skip
    assert env.obs_slices.k == 2  # min(neighbors, N - 1)
    ends = 0
    for s in slices.values():
        assert s.start == ends
        ends = s.stop
    assert ends == env.obs_slices.dim == env.observation_space("uav_0").shape[0]
    bounds = np.array(env.scenario.world.bounds)
    o = obs["uav_1"]
    np.testing.assert_allclose(
        (_slice(env, o, "position") + 1) * bounds / 2, [5.5, 15.5, 5.5], atol=1e-5
    )
    np.testing.assert_allclose(
        _slice(env, o, "target_vector") * bounds,
        np.array([35.5, 35.5, 5.5]) - [5.5, 15.5, 5.5],
        atol=1e-5,
    )
    assert _slice(env, o, "battery")[0] == 1.0
    assert _slice(env, o, "time")[0] == 0.0
    np.testing.assert_array_equal(_slice(env, o, "last_move"), 0.0)
    # neighbours of uav_1: uav_0 and uav_2, both 10 cells away, both present
    nb = _slice(env, o, "neighbors").reshape(2, 8)
    np.testing.assert_array_equal(nb[:, 7], 1.0)  # present
    np.testing.assert_array_equal(nb[:, 6], 1.0)  # common mode: the same target
    np.testing.assert_array_equal(nb[:, 3:6], 0.0)  # nobody has moved yet
    scale = env.scenario.sensing.neighbor_range
    assert sorted(nb[:, 1].tolist()) == pytest.approx([-10.0 / scale, 10.0 / scale])
    obs, *_ = env.step({"uav_0": HOVER, "uav_1": action_of((1, -1, 0)), "uav_2": HOVER})
    np.testing.assert_array_equal(_slice(env, obs["uav_1"], "last_move"), [1.0, -1.0, 0.0])
    assert _slice(env, obs["uav_1"], "time")[0] == pytest.approx(1 / env.scenario.episode.max_steps)
    assert _slice(env, obs["uav_1"], "battery")[0] < 1.0


# ---------------------------------------------------------------- layouts
#: a move along one axis between two cell centres never leaves the half-cell around one of them,
#: so a cell whose centre is radius + HALF_CELL clear can be flown to from a face neighbour
HALF_CELL = 0.5
FACE_OFFSETS = NEIGHBOR_OFFSETS[np.abs(NEIGHBOR_OFFSETS).sum(axis=1) == 1].astype(int)  # (6, 3)


def _assert_really_clear(obstacles, free: np.ndarray, margin: float) -> None:
    """Every ``free`` cell centre is at least ``margin`` from every obstacle (brute force over
    each obstacle's neighbourhood; cells farther than its bounding box plus ``margin`` are)."""
    for ob in obstacles:
        lo, hi = ob.aabb()
        i0 = np.clip(np.floor(lo - margin - 1).astype(int), 0, free.shape)
        i1 = np.clip(np.ceil(hi + margin + 1).astype(int), 0, free.shape)
        window = free[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]]
        pts = np.argwhere(window) + i0 + 0.5
        if len(pts):
            d = geo.signed_distance(ob, pts)
            assert d.min() >= margin - 1e-6, (ob, pts[d.argmin()], d.min())


def _fcl_clearance(obstacles, point, radius: float) -> float:
    """FCL distance from a sphere of ``radius`` at ``point`` to the nearest obstacle."""
    probe = fcl.CollisionObject(fcl.Sphere(radius), fcl.Transform(np.asarray(point, float)))
    req = fcl.DistanceRequest(enable_signed_distance=True)
    best = np.inf
    for ob in obstacles:
        res = fcl.DistanceResult()
        best = min(best, fcl.distance(probe, geo.fcl_object(ob), req, res))
    return best


def _pairwise(points: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(points[:, None] - points[None], axis=2)
    return d[np.triu_indices(len(points), 1)]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["single_uav", "fleet_inspection"])
def test_env__generated_layouts_are_solvable(name: str):
    """Over 30 seeds: starts and targets where the scenario asks, with clearance (FCL), and a
    collision-free path between all of them through cells that are really clear (brute force)."""
    env = InspectionEnv(SCENARIO_DIR / f"{name}.yaml")
    scn = env.scenario
    u, t = scn.uavs, scn.targets
    for seed in range(30):
        env.reset(seed=seed)
        lay = env.layout
        assert lay.starts.shape == (u.count, 3) and lay.targets.shape == (t.count, 3)
        for p in lay.starts:
            assert u.start.contains(tuple(p))
            assert _fcl_clearance(lay.obstacles, p, u.radius) >= HALF_CELL - 1e-6, (seed, p)
        for p in lay.targets:
            assert t.region.contains(tuple(p))
            clear = _fcl_clearance(lay.obstacles, p, 1e-3) + 1e-3
            assert clear >= t.clearance - 1e-6, (seed, p, clear)
            if t.near_structures is not None:
                assert clear <= t.clearance + t.near_structures + 1e-6, (seed, p, clear)
        assert np.all(_pairwise(lay.starts) >= u.separation - 1e-9)
        assert np.all(_pairwise(lay.targets) >= 2 * t.radius - 1e-9)
        to_start = np.linalg.norm(lay.targets[:, None] - lay.starts[None], axis=2)
        assert np.all(to_start >= t.min_start_distance - 1e-9)
        # every certified cell is really clear for axis moves: brute-force clearance, world walls
        _assert_really_clear(lay.obstacles, lay.free, u.radius + HALF_CELL)
        centres = np.argwhere(lay.free) + 0.5
        assert np.all((centres >= u.radius) & (centres <= np.array(scn.world.bounds) - u.radius))
        # ... and one face-connected component of them holds every start and target
        labels, _ = ndimage.label(lay.free)  # scipy's default structure: face neighbours
        cells = np.floor(np.vstack([lay.starts, lay.targets])).astype(int)
        comp = labels[tuple(cells.T)]
        assert comp[0] > 0 and np.all(comp == comp[0]), (seed, comp)


def test_env__certified_free_moves_are_collision_free():
    """The layout's promise checked with FCL: an axis move between certified cells is clear."""
    env = InspectionEnv(SCENARIO_DIR / "fleet_inspection.yaml")
    rng = np.random.default_rng(0)
    r = env.scenario.uavs.radius
    req, checked = fcl.CollisionRequest(), 0
    for seed in range(3):
        env.reset(seed=seed)
        lay = env.layout
        objs = [geo.fcl_object(o) for o in lay.obstacles]
        tight = np.argwhere(lay.free & (lay.grid.dist < r + 1.5))  # the cells nearest a wall
        for cell in tight[rng.choice(len(tight), size=min(200, len(tight)), replace=False)]:
            nxt = cell + FACE_OFFSETS[rng.integers(len(FACE_OFFSETS))]
            if np.any(nxt < 0) or np.any(nxt >= lay.free.shape) or not lay.free[tuple(nxt)]:
                continue
            a, b = cell + 0.5, nxt + 0.5
            q = geo.quat_z_to(b - a)[0]
            sweep = fcl.CollisionObject(fcl.Capsule(r * 0.999, 1.0), fcl.Transform(q, (a + b) / 2))
            for o in objs:
                assert fcl.collide(sweep, o, req, fcl.CollisionResult()) == 0, (seed, a, b)
            checked += 1
    assert checked > 100


def test_env__unsolvable_fixed_layout_is_a_clear_error():
    scn = make_scenario(
        targets={"points": [[20.5, 20.5, 5.5]]},
        obstacles={"fixed": [box_spec((20.0, 20.0, 5.0), (6.0, 6.0, 10.0))]},  # target inside
    )
    env = InspectionEnv(scn)
    with pytest.raises(LayoutError) as info:
        env.reset(seed=0)
    assert isinstance(info.value, ScenarioError)
    assert "\n" not in str(info.value) and "target" in str(info.value)


@pytest.mark.parametrize("name", ["single_uav", "fleet_inspection", "substation"])
def test_env__scene_is_json(name: str):
    env = InspectionEnv(SCENARIO_DIR / f"{name}.yaml")
    env.reset(seed=5)
    _, _, _, _, infos = env.step({a: HOVER for a in env.agents})
    scene = json.loads(json.dumps(env.scene()))
    assert len(scene["obstacles"]) == len(env.layout.obstacles) > 0
    assert {o["shape"] for o in scene["obstacles"]} <= {"box", "cylinder", "capsule", "sphere"}
    assert len(scene["targets"]) == env.scenario.targets.count
    np.testing.assert_allclose([t["position"] for t in scene["targets"]], env.targets)
    assert len(scene["uavs"]["positions"]) == env.scenario.n_agents
    np.testing.assert_allclose(scene["uavs"]["positions"], env.positions)
    cells = env.scenario.flight.macro_cells  # a hover macro-move hovers its cells
    assert scene["step"] == infos["uav_0"]["cells"] == cells


# ---------------------------------------------------------------- rendering
def test_env__render_rgb_array():
    env = InspectionEnv(SCENARIO_DIR / "fleet_inspection.yaml", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(3):
        env.step({a: EAST for a in env.agents})
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.shape[0] > 100 and frame.shape[1] > 100
    assert frame.std() > 0  # something was drawn
    env.close()


def test_env__render_modes():
    env = InspectionEnv(SCENARIO_DIR / "single_uav.yaml")
    env.reset(seed=0)
    assert env.render() is None
    with pytest.raises(ValueError, match="render_mode"):
        InspectionEnv(SCENARIO_DIR / "single_uav.yaml", render_mode="ascii")


def test_env__rays_see_a_wall_ahead():
    """The range rays count the free cells before the first blocked one along each direction:
    3 free cells ahead in +x read 3 / ray_range there, and 1 (clear) behind."""
    env, obs, _ = make_env(
        uavs={"count": 1, "positions": [[10.5, 20.5, 5.5]]},
        obstacles={"fixed": [{"shape": "box", "center": [16.0, 20.0, 5.0], "size": [2, 30, 10]}]},
        sensing={"ray_range": 8},
    )
    rays = _slice(env, obs["uav_0"], "rays")
    from fleet.envs.sensing import NEIGHBOR_OFFSETS

    ahead = int(np.flatnonzero((NEIGHBOR_OFFSETS == [1, 0, 0]).all(axis=1))[0])
    behind = int(np.flatnonzero((NEIGHBOR_OFFSETS == [-1, 0, 0]).all(axis=1))[0])
    # the wall's face is at x = 15; cells within radius + 0.5 of it are blocked: x >= 14
    assert rays[ahead] == pytest.approx(3 / 8)
    assert rays[behind] == 1.0
    assert np.all((rays >= 0) & (rays <= 1))


def test_env__step_cost_is_paid_every_step():
    """rewards.step is added to every acting UAV's reward on every step (a time cost)."""
    plain, _, _ = make_env(rewards={**NO_SHAPING})
    costly, _, _ = make_env(rewards={**NO_SHAPING, "step": -0.5})
    up = {"uav_0": action_of((0, 0, 1))}
    _, r_plain, _, _, _ = plain.step(up)
    _, r_costly, _, _, _ = costly.step(up)
    assert r_costly["uav_0"] == pytest.approx(r_plain["uav_0"] - 0.5)


@pytest.mark.parametrize("move", [(0, 0, 1), (1, 1, 0), (0, 0, 0)])
def test_env__energy_cost_is_paid_per_unit_of_battery_used(move):
    """rewards.energy × the energy the step used (what the battery lost) joins the reward."""
    plain, _, _ = make_env(rewards={**NO_SHAPING})
    costly, _, _ = make_env(rewards={**NO_SHAPING, "energy": -0.25})
    action = {"uav_0": action_of(move)}
    _, r_plain, _, _, _ = plain.step(action)
    _, r_costly, _, _, info = costly.step(action)
    used = info["uav_0"]["energy"]
    assert used > 0
    assert r_costly["uav_0"] == pytest.approx(r_plain["uav_0"] - 0.25 * used)
