"""The vectorised sensors equal plain, one-point-at-a-time references.

The rays, occupancy and neighbour slices are built with table lookups and gathers for speed
(see :mod:`fleet.envs.sensing`); here each is recomputed point by point, straight from its
definition, on real plants, near the world's borders and for fleets with finished UAVs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from conftest import SCENARIO_DIR, make_env, merged

from fleet.envs import InspectionEnv, action_of
from fleet.envs.scenario import scenario_from_dict
from fleet.envs.sensing import NEIGHBOR_OFFSETS, OccupancySensor, neighbor_features

WEST, EAST = action_of((-1, 0, 0)), action_of((1, 0, 0))


def _blocked_at(grid_dist: np.ndarray, radius: float, point, margin: float = 0.0) -> bool:
    """The definition: a point's cell is blocked when it is outside the world or its centre
    is within ``radius + 0.5 + margin`` of an obstacle."""
    cell = [math.floor(c) for c in point]
    if any(c < 0 or c >= n for c, n in zip(cell, grid_dist.shape, strict=True)):
        return True
    return bool(grid_dist[tuple(cell)] < radius + 0.5 + margin)


def _reference(grid_dist, radius: float, step: float, ray_range: int, p, margin: float = 0.0):
    """Rays (26,) and occupancy (26,) at ``p``, one sample at a time (rays: the free cells
    before the first blocked one, as a count; the sensor divides it by ``ray_range``)."""
    rays, occupancy = [], []
    for offset in NEIGHBOR_OFFSETS:
        unit = offset / np.linalg.norm(offset)
        free = 0
        for k in range(1, ray_range + 1):
            if _blocked_at(grid_dist, radius, p + k * unit, margin):
                break
            free += 1
        rays.append(free)
        occupancy.append(_blocked_at(grid_dist, radius, p + step * offset, margin))
    return np.array(rays), np.array(occupancy)


@pytest.mark.parametrize(
    ("name", "step", "ray_range", "margin"),
    [
        ("fleet_inspection", 1.0, 8, 0.0),
        ("fleet_inspection", 1.0, 8, 0.5),
        ("substation", 1.0, 5, 0.0),
        ("single_uav", 2.0, 8, 0.0),
        ("single_uav", 1.0, 6, 1.25),
    ],
)
def test_occupancy_sensor_equals_the_point_by_point_definition(name, step, ray_range, margin):
    raw = yaml.safe_load((SCENARIO_DIR / f"{name}.yaml").read_text())
    env = InspectionEnv(scenario_from_dict(merged(raw, {"sensing": {"occupancy_margin": margin}})))
    obs, _ = env.reset(seed=2)
    grid = env.layout.grid
    radius = env.scenario.uavs.radius
    # the env's own observation uses the margin (at each UAV's start, with its own step)
    for a, p in zip(env.possible_agents, env.positions, strict=True):
        want = _reference(grid.dist, radius, env.scenario.uavs.step, 1, p, margin)[1]
        np.testing.assert_array_equal(obs[a][env.obs_slices.slices["occupancy"]], want)
    assert grid.cap > radius + 0.5 + margin  # the grid sees every distance the sensor asks
    sensor = OccupancySensor(grid, radius, step, ray_range, margin)
    bounds = np.asarray(env.scenario.world.bounds, dtype=float)
    rng = np.random.default_rng(0)
    # in the world: near obstacles, anywhere, and hugging the borders (rays leave the world)
    near = np.argwhere((grid.dist > 0.0) & (grid.dist < 2.0)) + rng.uniform(0, 1, (1, 3))
    anywhere = rng.uniform(radius, 1.0, (40, 3)) * (bounds - radius)
    border = rng.uniform(0, 1, (40, 3)) * bounds
    border[np.arange(40), rng.integers(3, size=40)] = rng.choice([radius, 0.9], 40)
    inside = np.concatenate((near[rng.integers(len(near), size=40)], anywhere, border))
    outside = inside + rng.choice([-1.0, 1.0], (len(inside), 3)) * bounds * 0.6
    for points, in_world in ((inside, True), (outside, False)):
        rays, occupancy = sensor.sense(points, inside=in_world)
        for p, r, o in zip(points, rays, occupancy, strict=True):
            want_r, want_o = _reference(grid.dist, radius, step, ray_range, p, margin)
            np.testing.assert_array_equal(np.rint(r * ray_range), want_r)
            np.testing.assert_allclose(r, want_r / ray_range, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(o, want_o)
    # the fast path (no clamping) answers what the clamped one does, for points in the world
    for a, b in zip(sensor.sense(inside, inside=True), sensor.sense(inside), strict=True):
        np.testing.assert_array_equal(a, b)


def _neighbors_reference(
    positions, alive, k: int, scale: float, row: int, moves, goals
) -> np.ndarray:
    """The k nearest other alive UAVs of ``row``, nearest first, ties to the lower index:
    offset, last move, same target, present."""
    others = [j for j in range(len(positions)) if alive[j] and j != row]
    others.sort(key=lambda j: (float(np.sum((positions[j] - positions[row]) ** 2)), j))
    out = np.zeros((k, 8), dtype=np.float32)
    for slot, j in enumerate(others[:k]):
        out[slot, :3] = np.clip((positions[j] - positions[row]) / scale, -1.0, 1.0)
        out[slot, 3:6] = moves[j]
        out[slot, 6] = goals[j] == goals[row]
        out[slot, 7] = 1.0
    return out.ravel()


@pytest.mark.parametrize("k", [1, 3, 6])
def test_neighbor_features_equal_the_definition(k: int):
    rng = np.random.default_rng(k)
    for _ in range(30):
        n = int(rng.integers(2, 9))
        positions = rng.integers(0, 6, (n, 3)).astype(float)  # integer grid: many exact ties
        positions[: n // 2] += rng.uniform(-30, 30, (n // 2, 3))  # and some far away
        alive = rng.uniform(size=n) < 0.7
        rows = np.sort(rng.choice(n, size=int(rng.integers(1, n + 1)), replace=False))
        moves = rng.integers(-1, 2, (n, 3)).astype(float)
        goals = rng.integers(0, 3, n)
        got = neighbor_features(positions, alive, k, 20.0, rows, moves, goals)
        assert got.shape == (len(rows), 8 * k)
        for out, row in zip(got, rows, strict=True):
            np.testing.assert_array_equal(
                out, _neighbors_reference(positions, alive, k, 20.0, row, moves, goals)
            )


def test_a_uav_that_left_the_world_does_not_disturb_the_others_sensing():
    """uav_0 flies out of the world (and stays there, finished); uav_1 flies on along the
    border, where its rays leave the world: its rays and occupancy stay the definition's."""
    env, _, _ = make_env(
        uavs={"count": 2, "positions": [[0.9, 10.5, 5.5], [1.5, 30.5, 5.5]]},
        obstacles={"fixed": [{"shape": "box", "center": [6.0, 33.0, 5.0], "size": [2, 2, 10]}]},
    )
    grid, radius = env.layout.grid.dist, env.scenario.uavs.radius
    scn = env.scenario
    obs, _, term, _, info = env.step({"uav_0": WEST, "uav_1": EAST})
    assert info["uav_0"]["crashed"] and term["uav_0"]
    # its last observation, taken out of the world, reads as the definition does there
    want_r, want_o = _reference(
        grid, radius, scn.uavs.step, scn.sensing.ray_range, env.positions[0]
    )
    last = obs["uav_0"]
    np.testing.assert_array_equal(
        np.rint(last[env.obs_slices.slices["rays"]] * scn.sensing.ray_range), want_r
    )
    np.testing.assert_array_equal(last[env.obs_slices.slices["occupancy"]], want_o)
    for _ in range(4):
        obs, _, _, _, _ = env.step({"uav_1": EAST})
        p = env.positions[1]
        want_r, want_o = _reference(grid, radius, scn.uavs.step, scn.sensing.ray_range, p)
        o = obs["uav_1"]
        rays = o[env.obs_slices.slices["rays"]]
        np.testing.assert_array_equal(np.rint(rays * scn.sensing.ray_range), want_r)
        np.testing.assert_array_equal(o[env.obs_slices.slices["occupancy"]], want_o)
    assert env.positions[0][0] < 0.0  # uav_0 is still out there
