"""The exact filters in front of FCL give FCL's own answers (collisions and clearance)."""

from __future__ import annotations

import fcl
import numpy as np
import pytest

from fleet.envs import InspectionEnv
from fleet.envs import geometry as geo
from fleet.envs.collision import CollisionWorld
from tests.conftest import SCENARIO_DIR

RADIUS = 0.4


def _plant(name: str, seed: int):
    env = InspectionEnv(SCENARIO_DIR / f"{name}.yaml")
    env.reset(seed=seed)
    return env.layout, np.asarray(env.scenario.world.bounds, dtype=float)


def _moves(rng: np.random.Generator, layout, bounds: np.ndarray, n: int, steps: int):
    """Random walks of n UAVs that start next to the obstacles (where the filters must not
    skip anything) and cross them, with jumps to fresh random points."""
    near = np.argwhere((layout.grid.dist > 0.0) & (layout.grid.dist < 1.5)) + 0.5
    p = near[rng.integers(len(near), size=n)]
    for _ in range(steps):
        q = p + rng.uniform(-1.3, 1.3, (n, 3))
        yield p, q, rng.uniform(size=n) < 0.9
        jump = rng.uniform(size=(n, 1)) < 0.05
        p = np.where(jump, rng.uniform(0.0, 1.0, (n, 3)) * bounds, q)


def _around_obstacles(rng: np.random.Generator, layout, bounds: np.ndarray, n: int, steps: int):
    """Points from right beside the obstacles to beyond the sensor's range of them (and a
    move ending at each, for the sweep)."""
    near = np.argwhere((layout.grid.dist > 0.0) & (layout.grid.dist < 1.5)) + 0.5
    for _ in range(steps):
        away = rng.normal(size=(n, 3))
        away *= rng.uniform(0.0, 11.0, (n, 1)) / np.linalg.norm(away, axis=1, keepdims=True)
        end = np.clip(near[rng.integers(len(near), size=n)] + away, 0.5, bounds - 0.5)
        yield end - rng.uniform(-1.0, 1.0, (n, 3)), end, rng.uniform(size=n) < 0.9


@pytest.mark.slow
@pytest.mark.parametrize("n", [1, 8])
@pytest.mark.parametrize("name", ["fleet_inspection", "substation", "mesh_plant"])
def test_filtered_sweep_finds_exactly_the_contacts_fcl_finds_for_every_capsule(name: str, n: int):
    layout, bounds = _plant(name, seed=3)
    filtered = CollisionWorld(layout.obstacles, n, RADIUS, layout.grid)
    plain = CollisionWorld(layout.obstacles, n, RADIUS)  # every active capsule placed
    rng = np.random.default_rng(0)
    contacts = 0
    for start, end, active in _moves(rng, layout, bounds, n, steps=2000 if n == 1 else 150):
        filtered.sweep(start, end, active)
        plain.sweep(start, end, active)
        expect_obs, expect_uav = plain.hits_obstacles() & active, plain.hits_uavs() & active
        assert np.array_equal(filtered.hits_obstacles() & active, expect_obs)
        assert np.array_equal(filtered.hits_uavs() & active, expect_uav)
        contacts += int(expect_obs.sum() + expect_uav.sum())
    assert contacts > (5 if n == 1 else 20)  # the walks really touch obstacles (and each other)


@pytest.mark.parametrize("after_sweep", [False, True])
@pytest.mark.parametrize("name", ["fleet_inspection", "mesh_plant"])
def test_clearance_equals_fcl_distance_to_the_whole_obstacle_manager(name: str, after_sweep: bool):
    """Also right after a sweep that ended where the UAVs sense (the env's order: the
    sensor then reuses the sweep's cell lookups)."""
    layout, bounds = _plant(name, seed=5)
    n, max_range = 6, 8.0
    world = CollisionWorld(layout.obstacles, n, RADIUS, layout.grid)
    manager = fcl.DynamicAABBTreeCollisionManager()
    objs = world._obstacle_objs
    manager.registerObjects(objs)
    manager.setup()
    probe = fcl.CollisionObject(fcl.Sphere(RADIUS), fcl.Transform())
    request = fcl.DistanceRequest(enable_signed_distance=True)
    rng = np.random.default_rng(1)
    in_range = band = capped = 0
    for start, pos, active in _around_obstacles(rng, layout, bounds, n, steps=60):
        if after_sweep:
            world.sweep(start, pos, active)
        dist, direction = world.clearance(pos, active, max_range)
        for i in range(n):
            if not active[i]:
                assert dist[i] == max_range and not direction[i].any()
                continue
            probe.setTranslation(pos[i])
            data = fcl.DistanceData(request=request)
            manager.distance(probe, data, fcl.defaultDistanceCallback)
            expect = min(max(data.result.min_distance, 0.0), max_range)
            assert dist[i] == pytest.approx(expect, abs=1e-6)
            if 0.0 < expect < max_range:
                in_range += 1
                band += expect > max_range - 2.0
                assert np.linalg.norm(direction[i]) == pytest.approx(1.0)
            capped += expect == max_range
    assert in_range > 50 and band > 10 and capped > 5  # near, at the edge of range, beyond


def test_filtered_sweep_is_exact_for_moves_that_leave_the_world():
    """A wall standing across the world's edge: moves that end outside the world through it
    touch it, and moves beside it do not, with the filter as with plain FCL."""
    bounds = (20.0, 20.0, 10.0)
    wall = geo.box((0.0, 10.0, 5.0), (2.0, 6.0, 10.0))  # x -1..1: half outside the world
    grid = geo.rasterise([wall], bounds, cap=3.0)
    filtered = CollisionWorld([wall], 1, RADIUS, grid)
    plain = CollisionWorld([wall], 1, RADIUS)
    one = np.array([True])
    for y, hits in ((10.5, True), (17.5, False)):
        start, end = np.array([[2.5, y, 5.5]]), np.array([[-1.5, y, 5.5]])
        for world in (filtered, plain):
            world.sweep(start, end, one)
            assert world.hits_obstacles()[0] == hits
