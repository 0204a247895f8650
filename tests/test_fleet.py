"""Fleets: target allocation, neighbour features for deconfliction, the separation term and the
global state (hand-built plants: every number below can be worked out by hand)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import yaml
from conftest import (
    NO_SHAPING,
    SCENARIO_DIR,
    SCENARIO_FILES,
    SCENARIO_IDS,
    fails_with_one_line,
    make_env,
    random_actions,
)

from fleet.envs import ACTION_OFFSETS, HOVER, N_ACTIONS, InspectionEnv, action_of, crash_name
from fleet.envs.allocation import SPARE, matching, nearest
from fleet.envs.sensing import NEIGHBOR_FIELDS, NEIGHBOR_SIZE
from fleet.policy import action_mask

EAST, WEST = action_of((1, 0, 0)), action_of((-1, 0, 0))

#: four UAVs in a column at x = 5.5, four points in a column at x = 30.5 (same rows, y = 5.5
#: ... 35.5, z = 5.5): the nearest point of uav_i is point i, except that point 0 is nearest to
#: every UAV when they all sit near y = 5.5 (see ``_bunched``)
_STARTS = [[5.5, 5.5 + 10 * i, 5.5] for i in range(4)]
_POINTS = [[30.5, 5.5 + 10 * i, 5.5] for i in range(4)]


def _fleet(assignment: str = "matching", **over):
    kw = {
        "uavs": {"count": 4, "positions": _STARTS},
        "targets": {"mode": "shared", "count": 4, "points": _POINTS, "assignment": assignment},
        "sensing": {"neighbors": 3},
    }
    kw.update(over)
    return make_env(**kw)


def _bunched(assignment: str):
    """Four UAVs within 3 cells of each other, all nearest to point 0."""
    starts = [[20.5, 2.5, 5.5], [20.5, 5.5, 5.5], [23.5, 2.5, 5.5], [23.5, 5.5, 5.5]]
    points = [[30.5, 4.5, 5.5], [30.5, 14.5, 5.5], [30.5, 24.5, 5.5], [30.5, 34.5, 5.5]]
    return make_env(
        uavs={"count": 4, "positions": starts},
        targets={"mode": "shared", "count": 4, "points": points, "assignment": assignment},
    )


# ---------------------------------------------------------------- allocation rules
def test_matching_gives_distinct_points_while_enough_are_left():
    rng = np.random.default_rng(0)
    for _ in range(50):
        n, k = int(rng.integers(1, 7)), int(rng.integers(1, 10))
        d2 = rng.uniform(0, 100, (n, k))
        flying = rng.uniform(size=n) < 0.8
        left = np.sort(rng.choice(k, size=int(rng.integers(1, k + 1)), replace=False))
        prev = np.full(n, -1)
        got = matching(d2, left, flying, prev)
        np.testing.assert_array_equal(got[~flying], -1)  # not flying: kept as it was
        chosen = got[flying]
        aimed = chosen[chosen != SPARE]
        assert len(set(aimed.tolist())) == len(aimed)  # never two UAVs on one point
        assert len(aimed) == min(flying.sum(), len(left))  # spares only when points run out
        assert set(aimed.tolist()) <= set(left.tolist())


def test_matching_minimises_the_total_distance():
    d2 = np.array([[1.0, 4.0], [1.0, 100.0]])  # both nearest to point 0; uav_1 far from 1
    got = matching(d2, np.arange(2), np.ones(2, bool), np.zeros(2, int))
    np.testing.assert_array_equal(got, [1, 0])  # total 2 + 1 < 1 + 10
    np.testing.assert_array_equal(nearest(d2, np.arange(2)), [0, 0])


def test_env_nearest_sends_the_fleet_to_one_point_matching_spreads_it():
    env, _, _ = _bunched("nearest")
    np.testing.assert_array_equal(env.assignment, [0, 0, 0, 0])
    env, _, _ = _bunched("matching")
    assert sorted(env.assignment.tolist()) == [0, 1, 2, 3]
    assert env.scene()["uavs"]["assigned"] == env.assignment.tolist()
    assert env.scene()["assignment"] == "matching"


def test_matching_holds_while_nothing_changes_and_reallocates_on_inspection():
    env, _, _ = _fleet("matching")
    np.testing.assert_array_equal(env.assignment, [0, 1, 2, 3])
    # uav_0 and uav_1 pass each other (one climbing): their nearest points swap, the
    # matching holds until something happens
    north, south_up = action_of((0, 1, 0)), action_of((0, -1, 1))
    for _ in range(6):
        env.step({"uav_0": north, "uav_1": south_up, "uav_2": HOVER, "uav_3": HOVER})
    assert env.positions[0][1] > env.positions[1][1]  # they have passed each other
    np.testing.assert_array_equal(env.assignment, [0, 1, 2, 3])
    # uav_3 flies east to its point: inspected, and the fleet is matched again
    for _ in range(24):
        _, _, _, _, info = env.step({"uav_0": HOVER, "uav_1": HOVER, "uav_2": HOVER, "uav_3": EAST})
        if info["uav_3"]["inspected"]:
            break
    assert env.inspected.tolist() == [False, False, False, True]
    # matched again: uav_3 to the nearest point left, uav_0 and uav_1 to the points in their
    # rows now (the swap shows), and uav_2, farthest, is a spare (three points, four UAVs)
    np.testing.assert_array_equal(env.assignment, [1, 0, SPARE, 2])


def test_matching_reallocates_when_a_flight_ends():
    """uav_0 takes point P, so uav_1 flies to the far point Q; when uav_0 crashes into the
    ground, uav_1 is matched again, to P."""
    env, _, _ = make_env(
        uavs={"count": 2, "positions": [[28.5, 5.5, 1.0], [26.5, 5.5, 1.0]]},
        targets={"mode": "shared", "count": 2, "points": [[30.5, 5.5, 1.0], [30.5, 35.5, 1.0]]},
    )
    np.testing.assert_array_equal(env.assignment, [0, 1])
    _, _, term, _, info = env.step({"uav_0": action_of((0, 0, -1)), "uav_1": HOVER})
    assert term["uav_0"] and info["uav_0"]["crashed"]
    assert env.agents == ["uav_1"]
    assert env.assignment[1] == 0


def test_spares_hold_their_position_and_take_over_a_crashed_uavs_point():
    """Three UAVs, two points: the UAV left out holds where it is (its target vector is 0 and
    no neighbour shares its point); when the UAV flying to a point crashes, the spare takes it."""
    starts = [[10.5, 5.5, 1.0], [10.5, 30.5, 5.5], [5.5, 20.5, 5.5]]
    points = [[30.5, 5.5, 1.0], [30.5, 30.5, 5.5]]
    env, obs, _ = make_env(
        uavs={"count": 3, "positions": starts},
        targets={"mode": "shared", "count": 2, "points": points},
    )
    np.testing.assert_array_equal(env.assignment, [0, 1, SPARE])
    vec = env.obs_slices.slices["target_vector"]
    np.testing.assert_array_equal(obs["uav_2"][vec], 0.0)  # it holds where it is
    nb = obs["uav_2"][env.obs_slices.slices["neighbors"]].reshape(-1, NEIGHBOR_SIZE)
    np.testing.assert_array_equal(nb[:, NEIGHBOR_FIELDS["same_target"]], 0.0)
    # uav_2 drifts one cell east: its hold point stays, so it sees the way back
    obs, *_ = env.step({"uav_0": HOVER, "uav_1": HOVER, "uav_2": EAST})
    bounds = np.array(env.scenario.world.bounds)
    np.testing.assert_allclose(obs["uav_2"][vec] * bounds, [-1.0, 0.0, 0.0], atol=1e-6)
    # uav_0 crashes into the ground: the spare is matched to its point
    _, _, term, _, _ = env.step({"uav_0": action_of((0, 0, -1)), "uav_1": HOVER, "uav_2": HOVER})
    assert term["uav_0"]
    np.testing.assert_array_equal(env.assignment[1:], [1, 0])
    assert env.scene()["uavs"]["assigned"][1:] == [1, 0]


def test_common_mode_assignment_is_the_one_target():
    env, _, _ = make_env(uavs={"count": 2, "positions": _STARTS[:2]})
    np.testing.assert_array_equal(env.assignment, [0, 0])
    assert env.scene()["assignment"] is None


# ---------------------------------------------------------------- neighbours
def _neighbour(env: InspectionEnv, obs: dict, agent: str, slot: int = 0) -> np.ndarray:
    nb = obs[agent][env.obs_slices.slices["neighbors"]]
    return nb.reshape(env.obs_slices.k, NEIGHBOR_SIZE)[slot]


def test_a_head_on_approach_shows_in_both_neighbour_features():
    """uav_0 flies east, uav_1 west, on one line: each sees the other ahead, closing in, with
    its velocity pointing back at itself."""
    env, obs, _ = make_env(
        uavs={"count": 2, "positions": [[10.5, 20.5, 5.5], [20.5, 20.5, 5.5]]},
        sensing={"neighbors": 1},
    )
    scale = env.scenario.sensing.neighbor_range
    gaps = []
    for _ in range(3):
        obs, *_ = env.step({"uav_0": EAST, "uav_1": WEST})
        a, b = _neighbour(env, obs, "uav_0"), _neighbour(env, obs, "uav_1")
        gap = env.positions[1][0] - env.positions[0][0]
        gaps.append(gap)
        np.testing.assert_allclose(a[NEIGHBOR_FIELDS["offset"]], [gap / scale, 0, 0], atol=1e-6)
        np.testing.assert_allclose(b[NEIGHBOR_FIELDS["offset"]], [-gap / scale, 0, 0], atol=1e-6)
        np.testing.assert_array_equal(a[NEIGHBOR_FIELDS["move"]], [-1, 0, 0])  # uav_1 comes west
        np.testing.assert_array_equal(b[NEIGHBOR_FIELDS["move"]], [1, 0, 0])  # uav_0 comes east
        assert a[NEIGHBOR_FIELDS["present"]] == b[NEIGHBOR_FIELDS["present"]] == 1.0
        assert a[NEIGHBOR_FIELDS["same_target"]] == 1.0  # common mode: one target
        # closing in: the offset and the neighbour's velocity point against each other
        assert a[0] * a[3] < 0 and b[0] * b[3] < 0
    assert gaps == sorted(gaps, reverse=True) and gaps[-1] == pytest.approx(4.0)


def test_same_target_flag_follows_the_assignment():
    env, obs, _ = _bunched("nearest")  # all fly to point 0
    for agent in env.agents:
        nb = obs[agent][env.obs_slices.slices["neighbors"]].reshape(3, NEIGHBOR_SIZE)
        np.testing.assert_array_equal(nb[:, NEIGHBOR_FIELDS["same_target"]], 1.0)
    env, obs, _ = _bunched("matching")  # each to its own
    for agent in env.agents:
        nb = obs[agent][env.obs_slices.slices["neighbors"]].reshape(3, NEIGHBOR_SIZE)
        np.testing.assert_array_equal(nb[:, NEIGHBOR_FIELDS["same_target"]], 0.0)
        np.testing.assert_array_equal(nb[:, NEIGHBOR_FIELDS["present"]], 1.0)


# ---------------------------------------------------------------- separation term
def test_separation_penalises_flying_close_to_a_teammate():
    """Two UAVs 2 cells apart hover: each pays separation x (1 - 2 / radius) a step; a third
    UAV far away pays nothing."""
    positions = [[10.5, 10.5, 5.5], [12.5, 10.5, 5.5], [30.5, 30.5, 5.5]]
    env, _, _ = make_env(
        uavs={"count": 3, "positions": positions},
        rewards={**NO_SHAPING, "separation": -4.0, "separation_radius": 4.0},
    )
    _, rew, *_ = env.step(dict.fromkeys(env.agents, HOVER))
    assert rew["uav_0"] == pytest.approx(-4.0 * (1 - 2 / 4))
    assert rew["uav_1"] == pytest.approx(-4.0 * (1 - 2 / 4))
    assert rew["uav_2"] == 0.0
    env, _, _ = make_env(uavs={"count": 3, "positions": positions}, rewards=NO_SHAPING)
    _, rew, *_ = env.step(dict.fromkeys(env.agents, HOVER))
    assert set(rew.values()) == {0.0}  # off by default


def test_separation_must_be_a_penalty():
    from fleet.envs.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=r"rewards\.separation"):
        make_env(rewards={"separation": 1.0})


# ---------------------------------------------------------------- global state
@pytest.mark.parametrize("path", SCENARIO_FILES, ids=SCENARIO_IDS)
def test_state_lies_in_the_state_space_and_repeats_with_the_seed(path):
    def episode(seed: int) -> list[np.ndarray]:
        env = InspectionEnv(path)
        env.reset(seed=seed)
        rng, states = np.random.default_rng(seed), [env.state()]
        for _ in range(25):
            if not env.agents:
                break
            env.step(random_actions(env, rng))
            states.append(env.state())
        for s in states:
            assert s.dtype == np.float32 and env.state_space.contains(s)
        return states

    a, b = episode(3), episode(3)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not all(np.array_equal(x, y) for x, y in zip(a, episode(4), strict=False))


def test_state_holds_positions_batteries_targets_and_flags():
    env, _, _ = _fleet()
    n, k = 4, 4
    s = env.state()
    assert s.shape == env.state_space.shape == (11 * n + 4 * k + 4,)
    bounds = np.array(env.scenario.world.bounds)
    np.testing.assert_allclose((s[: 3 * n].reshape(n, 3) + 1) * bounds / 2, _STARTS, atol=1e-5)
    battery = s[9 * n : 10 * n]
    alive = s[10 * n : 11 * n]
    np.testing.assert_array_equal(battery, 1.0)
    np.testing.assert_array_equal(alive, 1.0)
    targets = s[11 * n : 11 * n + 3 * k].reshape(k, 3)
    np.testing.assert_allclose((targets + 1) * bounds / 2, _POINTS, atol=1e-5)
    np.testing.assert_array_equal(s[11 * n + 3 * k : 11 * n + 4 * k], 0.0)  # none inspected
    assert s[-1] == 0.0  # time
    for _ in range(6):  # x = 5.5 -> -0.5: out of the world
        env.step({"uav_0": WEST, "uav_1": HOVER, "uav_2": HOVER, "uav_3": HOVER})
    s = env.state()
    assert s[10 * n] == 0.0  # uav_0 left the world: no longer flying
    assert s[9 * n + 1] < 1.0  # uav_1's battery drains


def test_geodesic_progress_of_a_spare_is_measured_to_its_hold_point():
    """With ``distance: geodesic`` a spare has no target field: its progress is the straight
    line to where it holds, and the UAVs with a point keep the geodesic one."""
    starts = [[10.5, 5.5, 5.5], [10.5, 30.5, 5.5], [5.5, 20.5, 5.5]]
    points = [[30.5, 5.5, 5.5], [30.5, 30.5, 5.5]]
    env, _, _ = make_env(
        uavs={"count": 3, "positions": starts},
        targets={"mode": "shared", "count": 2, "points": points},
        rewards={**NO_SHAPING, "target_weight": 1.0, "distance": "geodesic"},
    )
    np.testing.assert_array_equal(env.assignment, [0, 1, SPARE])
    _, rew, *_ = env.step({"uav_0": EAST, "uav_1": EAST, "uav_2": EAST})
    assert rew["uav_0"] == pytest.approx(1.0) and rew["uav_1"] == pytest.approx(1.0)
    assert rew["uav_2"] == pytest.approx(-1.0)  # one cell away from where it holds
    _, rew, *_ = env.step({"uav_0": HOVER, "uav_1": HOVER, "uav_2": WEST})
    assert rew["uav_2"] == pytest.approx(1.0)  # and back


# ---------------------------------------------------------------- the teammate mask
def _teammate_mask(env: InspectionEnv, radius: float):
    mask = action_mask(env.scenario, env.obs_slices).configured(False, radius)
    assert mask is not None and mask.teammates is not None
    return mask


def test_teammate_mask_equals_its_definition():
    """A move is ruled out exactly when its end lies within the radius of a listed teammate's
    position or of that position plus its last move (checked move by move, teammate by
    teammate, on random fleets)."""
    rng = np.random.default_rng(3)
    for trial in range(6):
        starts = [
            [20.5 + rng.integers(-3, 4), 20.5 + rng.integers(-3, 4), 5.5 + i] for i in range(4)
        ]
        env, obs, _ = _fleet(uavs={"count": 4, "positions": starts})
        for _ in range(int(rng.integers(0, 3))):  # give them last moves
            obs, *_ = env.step(random_actions(env, rng))
        radius = float(rng.uniform(0.8, 2.5))
        mask = _teammate_mask(env, radius)
        batch = torch.from_numpy(np.stack([obs[a] for a in env.agents]))
        got = mask.blocked(batch, N_ACTIONS).numpy()
        pos = env.positions
        for row, agent in enumerate(env.agents):
            i = env.possible_agents.index(agent)
            others = [j for j in range(4) if j != i and env.possible_agents[j] in env.agents]
            for a in range(N_ACTIONS):
                end = ACTION_OFFSETS[a] * env.scenario.uavs.step
                want = a != HOVER and any(
                    min(
                        np.linalg.norm(end - (pos[j] - pos[i])),
                        np.linalg.norm(end - (pos[j] - pos[i] + env._st.last_offsets[j])),
                    )
                    < radius
                    for j in others[: env.obs_slices.k]
                )
                assert got[row, a] == want, (trial, agent, a)


def test_teammate_mask_of_a_batch_is_the_mask_of_each_row():
    """On a (B, N, D) batch (as a replay sample) with teammates near and far, the mask is what
    each observation alone gives (the test above checks one row against the definition)."""
    rng = np.random.default_rng(5)
    batch = []
    for _ in range(8):
        starts = [
            [20.5 + rng.integers(-2, 3), 20.5 + rng.integers(-2, 3), 5.5 + i] for i in range(4)
        ]
        env, obs, _ = _fleet(uavs={"count": 4, "positions": starts})
        obs, *_ = env.step(random_actions(env, rng))
        dead = np.zeros(env.obs_slices.dim, dtype=np.float32)  # a crashed UAV's row
        batch.append(np.stack([obs.get(a, dead) for a in env.possible_agents]))
    obs = torch.from_numpy(np.stack(batch))  # (8, 4, D)
    mask = _teammate_mask(env, 1.5)
    got = mask.blocked(obs, N_ACTIONS)
    assert got.shape == (8, 4, N_ACTIONS) and got.any()
    for b in range(8):
        for i in range(4):
            row = mask.blocked(obs[b, i][None], N_ACTIONS)[0]
            assert torch.equal(got[b, i], row), (b, i)


def test_teammate_mask_keeps_two_uavs_flown_head_on_apart():
    """Flown straight at each other, two UAVs collide; with the teammate mask (each takes its
    straight move only when the mask allows it, else hovers) neither crashes."""

    def fly(radius: float | None) -> set:
        env, obs, _ = make_env(
            uavs={"count": 2, "positions": [[10.5, 20.5, 5.5], [20.5, 20.5, 5.5]]},
            sensing={"neighbors": 1},
        )
        want = {"uav_0": EAST, "uav_1": WEST}
        crashes = set()
        for _ in range(12):
            actions = dict(want)
            if radius is not None:
                mask = _teammate_mask(env, radius)
                for agent in env.agents:
                    blocked = mask.blocked(torch.from_numpy(obs[agent])[None], N_ACTIONS)[0]
                    actions[agent] = HOVER if blocked[want[agent]] else want[agent]
            obs, _, _, _, infos = env.step({a: actions[a] for a in env.agents})
            crashes |= {crash_name(infos[a]["crash"]) for a in infos if infos[a]["crash"]}
            if not env.agents:
                break
        return crashes

    assert fly(None) == {"uav"}
    assert fly(1.5) == set()


def test_teammate_mask_needs_listed_teammates():
    env, _, _ = make_env(
        uavs={"count": 2, "positions": [[10.5, 20.5, 5.5], [20.5, 20.5, 5.5]]},
        sensing={"neighbors": 0},
    )
    with pytest.raises(ValueError, match="lists no teammates"):
        action_mask(env.scenario, env.obs_slices).configured(False, 1.5)


def test_a_teammate_mask_without_teammates_is_one_line_in_validate_and_train(tmp_path, capsys):
    from fleet.cli import main

    raw = yaml.safe_load((SCENARIO_DIR / "single_uav.yaml").read_text())
    raw["training"]["dqn"]["mask_teammates"] = 1.5
    path = tmp_path / "one.yaml"
    path.write_text(yaml.safe_dump(raw))
    assert main(["scenarios", "validate", str(path)]) == 2
    out = capsys.readouterr().out
    assert "training.dqn.mask_teammates" in out and "lists no teammates" in out
    fails_with_one_line(
        ["train", str(path), "--out", str(tmp_path / "run")],
        capsys,
        str(path),
        "training.dqn.mask_teammates",
        "lists no teammates",
    )
    assert not (tmp_path / "run").exists()  # refused before anything is written
