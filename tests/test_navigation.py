"""Geodesic distance field (``rewards.distance: geodesic``): grid search and reward."""

from __future__ import annotations

import itertools
from collections import deque

import numpy as np
import pytest

from fleet.envs import InspectionEnv
from fleet.envs.kinematics import action_of
from fleet.envs.navigation import GeodesicField, geodesic_steps
from tests.conftest import make_scenario

MOVES = [m for m in itertools.product((-1, 0, 1), repeat=3) if m != (0, 0, 0)]


def _reference(free: np.ndarray, target: tuple[int, int, int]) -> np.ndarray:
    """Plain breadth-first search with a queue: free cells pass the search on, blocked ones
    only receive a count; unreached cells read the largest count + 1."""
    steps = np.full(free.shape, -1)
    steps[target] = 0
    queue = deque([target])
    while queue:
        c = queue.popleft()
        if c != target and not free[c]:
            continue
        for m in MOVES:
            n = tuple(a + b for a, b in zip(c, m, strict=True))
            if all(0 <= v < s for v, s in zip(n, free.shape, strict=True)) and steps[n] < 0:
                steps[n] = steps[c] + 1
                queue.append(n)
    steps[steps < 0] = steps.max() + 1
    return steps


def test_geodesic__open_space_is_the_chebyshev_distance():
    free = np.ones((9, 7, 5), dtype=bool)
    target = np.array([2.5, 3.5, 1.5])
    steps = geodesic_steps(free, target)
    cells = np.stack(np.meshgrid(*map(np.arange, free.shape), indexing="ij"), axis=-1)
    assert np.array_equal(steps, np.abs(cells - [2, 3, 1]).max(axis=-1))


@pytest.mark.parametrize("seed", range(6))
def test_geodesic__matches_a_plain_breadth_first_search(seed: int):
    rng = np.random.default_rng(seed)
    free = rng.uniform(size=(12, 10, 6)) > 0.35
    target = (int(rng.integers(12)), int(rng.integers(10)), int(rng.integers(6)))
    free[target] = True
    got = geodesic_steps(free, np.array(target) + 0.5)
    assert np.array_equal(got, _reference(free, target))


def test_geodesic__a_wall_makes_the_way_longer_than_the_straight_line():
    free = np.ones((20, 20, 4), dtype=bool)
    free[10, 2:18, :] = False  # a wall across y, as tall as the world: go round its ends
    steps = geodesic_steps(free, np.array([15.5, 10.5, 1.5]))
    # round the wall's end at y = 18: 7 moves to (9, 17), 2 past the end, 7 to the target
    assert steps[5, 10, 1] == 16
    assert steps[5, 10, 1] > abs(15 - 5)  # the straight line would say 10


def test_geodesic__unreachable_cells_read_one_more_than_the_largest_count():
    free = np.ones((10, 10, 3), dtype=bool)
    free[5, :, :] = False  # a wall that closes off x > 5
    steps = geodesic_steps(free, np.array([1.5, 1.5, 1.5]))
    assert steps[5, 3, 1] == 4  # the wall itself: next to free cells, one more than them
    reached = steps[:6].max()
    assert np.all(steps[7:] == reached + 1)


def test_geodesic_field__reads_each_uav_goal_and_clips_positions_to_the_grid():
    free = np.ones((10, 10, 3), dtype=bool)
    targets = np.array([[1.5, 1.5, 1.5], [8.5, 8.5, 1.5]])
    field = GeodesicField(free, targets)
    pos = np.array([[4.2, 1.7, 1.1], [4.2, 1.7, 1.1], [-3.0, 1.5, 1.5]])
    assert field(pos, np.array([0, 1, 0])).tolist() == [3.0, 7.0, 1.0]


def _walled_env(distance: str) -> InspectionEnv:
    """A UAV at (10, 10, 2) facing a wall at x = 14 that spans the world's height; the target
    lies straight behind it."""
    scn = make_scenario(
        world={"bounds": [30, 30, 6]},
        obstacles={
            "fixed": [{"shape": "box", "center": [14.5, 15, 3], "size": [1, 20, 6]}],
            "random": [],
        },
        uavs={
            "count": 1,
            "positions": [[10.5, 10.5, 2.5]],
            "start": {"low": [1, 1, 1], "high": [29, 29, 5]},
        },
        targets={
            "count": 1,
            "points": [[20.5, 10.5, 2.5]],
            "clearance": 1.0,
            "region": {"low": [1, 1, 1], "high": [29, 29, 5]},
        },
        wind={"speed_kmh": 0.0, "speed_jitter_kmh": 0.0, "gusts": {"sigma_kmh": 0.0}},
        rewards={"distance": distance, "climb_weight": 0.0, "idle": 0.0, "step": 0.0},
    )
    return InspectionEnv(scn)


def test_geodesic_reward__moving_towards_the_wall_gains_nothing_going_round_it_gains():
    straight, sideways = action_of((1, 0, 0)), action_of((0, -1, 0))
    rewards = {}
    for distance in ("euclidean", "geodesic"):
        for name, action in (("straight", straight), ("sideways", sideways)):
            env = _walled_env(distance)
            env.reset(seed=0)
            _, rew, *_ = env.step({"uav_0": action})
            rewards[distance, name] = rew["uav_0"]
    # straight line: heading into the wall looks like progress, going round like a loss
    assert rewards["euclidean", "straight"] == pytest.approx(2.0)
    assert rewards["euclidean", "sideways"] < 0
    # geodesic: the way round the wall's near end (y = 5) is the real progress
    assert rewards["geodesic", "sideways"] == pytest.approx(2.0)
    assert rewards["geodesic", "straight"] <= 0.0


@pytest.mark.parametrize("step", [1.0, 2.0])
def test_geodesic_reward__counts_cells_like_the_straight_line_in_open_air(step: float):
    """Away from obstacles both distances agree on a straight move: step cells gained."""
    gained = {}
    for distance in ("euclidean", "geodesic"):
        scn = make_scenario(
            uavs={"step": step},
            targets={"points": [[35.5, 5.5, 5.5]]},
            rewards={"distance": distance, "climb_weight": 0.0, "idle": 0.0, "step": 0.0},
        )
        env = InspectionEnv(scn)
        env.reset(seed=0)
        _, rew, *_ = env.step({"uav_0": action_of((1, 0, 0))})
        gained[distance] = rew["uav_0"]
    assert gained["geodesic"] == pytest.approx(2.0 * step)  # target_weight 2 x step cells
    assert gained["euclidean"] == pytest.approx(gained["geodesic"])
