"""The PettingZoo / TorchRL contract on every shipped scenario."""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import NO_SHAPING, SCENARIO_DIR, make_env, make_scenario, random_actions
from pettingzoo.test import parallel_api_test, parallel_seed_test

from fleet.envs import CRASH_CODE, InspectionEnv, action_of

SINGLE = SCENARIO_DIR / "single_uav.yaml"
FLEET = SCENARIO_DIR / "fleet_inspection.yaml"


def _layout_key(env: InspectionEnv) -> tuple:
    """What identifies an episode's layout: obstacles, starts and targets."""
    lay = env.layout
    return (
        tuple(tuple(o.to_dict()["center"]) + tuple(o.sizes) for o in lay.obstacles),
        lay.starts.round(6).tobytes(),
        lay.targets.round(6).tobytes(),
    )


def _rollout(env: InspectionEnv, seed: int, steps: int, action_seed: int = 0) -> list:
    """Everything the env returns over ``steps`` steps with seeded random actions."""
    rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    record = [(obs, infos)]
    for _ in range(steps):
        if not env.agents:
            break
        record.append(env.step(random_actions(env, rng)))
    return record


def _assert_same(a, b, where: str = "") -> None:
    """Deep equality of nested dicts / tuples / lists / arrays (exact, not approximate)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, type(a)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


# ---------------------------------------------------------------- PettingZoo's own tests
def test_parallel_api(scenario_path: Path):
    env = InspectionEnv(scenario_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "Live agent was not given ..." etc. are failures here
        parallel_api_test(env, num_cycles=250)


def test_parallel_seed(scenario_path: Path):
    parallel_seed_test(lambda: InspectionEnv(scenario_path), num_cycles=100)


def test_metadata_and_agents(scenario_path: Path):
    env = InspectionEnv(scenario_path)
    n = env.scenario.n_agents
    assert env.possible_agents == [f"uav_{i}" for i in range(n)]
    assert env.agents == []  # set by reset, not __init__
    assert env.metadata["name"]
    assert "rgb_array" in env.metadata["render_modes"]
    assert env.metadata["render_fps"] > 0
    env.reset(seed=0)
    assert env.agents == env.possible_agents
    assert env.agents is not env.possible_agents


def test_spaces_are_cached_objects(scenario_path: Path):
    env = InspectionEnv(scenario_path)
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
        assert env.observation_space(a).shape == (env.obs_slices.dim,)
        assert env.observation_space(a).dtype == np.float32
        assert env.action_space(a).n == 27


def test_observations_stay_in_space(scenario_path: Path):
    """An explicit contains() assert on every observation of random rollouts."""
    env = InspectionEnv(scenario_path)
    rng = np.random.default_rng(1)
    n_checked = 0
    for episode in range(30):  # macro-moves end random flights in fewer decisions
        if n_checked > 300:
            break
        obs, _ = env.reset(seed=100 + episode)
        for _ in range(120):
            for agent, o in obs.items():
                space = env.observation_space(agent)
                assert np.all(np.isfinite(o)), (agent, o)
                assert space.contains(o), (agent, o[(o < -1) | (o > 1)])
                n_checked += 1
            if not env.agents:
                break
            obs, rewards, terms, truncs, infos = env.step(random_actions(env, rng))
            assert all(np.isfinite(r) for r in rewards.values())
            assert set(obs) == set(rewards) == set(terms) == set(truncs) == set(infos)
    assert n_checked > 100


def test_finished_agents_actions_are_ignored():
    """TorchRL's wrapper keeps sending actions for agents that are done: they must not matter."""
    env = InspectionEnv(FLEET)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    while len(env.agents) == len(env.possible_agents):
        env.step(random_actions(env, rng))
    gone = [a for a in env.possible_agents if a not in env.agents]
    before = env.positions
    actions = {a: 26 for a in env.possible_agents}  # includes the finished ones
    obs, rewards, *_ = env.step(actions)
    after = env.positions
    for a in gone:
        i = env.possible_agents.index(a)
        np.testing.assert_array_equal(before[i], after[i])
        assert a not in obs and a not in rewards


def test_step_after_the_episode_ended_says_call_reset():
    env = InspectionEnv(SINGLE)
    env.reset(seed=0)
    while env.agents:
        env.step(dict.fromkeys(env.agents, 0))
    with pytest.raises(RuntimeError, match=r"episode is over.*call reset\(\)"):
        env.step({})
    env.reset(seed=1)  # and the env goes on
    assert env.agents


def test_step_before_reset_raises():
    env = InspectionEnv(SINGLE)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"uav_0": 13})


# ---------------------------------------------------------------- determinism
@pytest.mark.parametrize("path", [SINGLE, FLEET], ids=["single_uav", "fleet_inspection"])
def test_same_seed_same_episode(path: Path):
    a = _rollout(InspectionEnv(path), seed=7, steps=80)
    b = _rollout(InspectionEnv(path), seed=7, steps=80)
    assert len(a) > 1
    _assert_same(a, b)


def test_same_env_reseeded_repeats_episode():
    env = InspectionEnv(FLEET)
    a = _rollout(env, seed=11, steps=60)
    _rollout(env, seed=12, steps=30)
    b = _rollout(env, seed=11, steps=60)
    _assert_same(a, b)


@pytest.mark.parametrize("path", [SINGLE, FLEET], ids=["single_uav", "fleet_inspection"])
def test_different_seeds_different_layouts(path: Path):
    env = InspectionEnv(path)
    keys = set()
    for seed in range(6):
        env.reset(seed=seed)
        keys.add(_layout_key(env))
    assert len(keys) == 6


def test_unseeded_reset_continues_the_rng():
    env = InspectionEnv(SINGLE)
    env.reset(seed=1)
    first = _layout_key(env)
    env.reset()
    second = _layout_key(env)
    env.reset(seed=None)
    third = _layout_key(env)
    assert len({first, second, third}) == 3  # seed=None does not reseed

    other = InspectionEnv(SINGLE)
    other.reset(seed=1)
    assert _layout_key(other) == first
    other.reset()
    assert _layout_key(other) == second
    other.reset(seed=None)
    assert _layout_key(other) == third


def test_unseeded_envs_differ():
    a, b = InspectionEnv(SINGLE), InspectionEnv(SINGLE)
    a.reset()
    b.reset()
    assert _layout_key(a) != _layout_key(b)


# ---------------------------------------------------------------- TorchRL
def _check_torchrl(env) -> None:
    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    logging.getLogger("torchrl").setLevel(logging.WARNING)
    n = len(env.possible_agents)
    wrapped = PettingZooWrapper(env, use_mask=True, done_on_any=False, return_state=True)
    check_env_specs(wrapped, seed=0)
    assert wrapped.observation_spec["state"].shape == env.state_space.shape
    assert len(wrapped.group_map["uav"]) == n
    td = wrapped.rollout(5)
    assert td["uav", "observation"].shape[:2] == (5, n)
    assert td["uav", "action"].dtype == torch.int64
    assert td["next", "uav", "reward"].shape == (5, n, 1)
    assert td["uav", "mask"].shape == (5, n)
    assert td["state"].shape == (5, *env.state_space.shape)


TORCHRL_VERSION_WARNING = "ignore:PettingZoo in TorchRL is tested:UserWarning"


@pytest.mark.filterwarnings(TORCHRL_VERSION_WARNING)
def test_torchrl_check_env_specs(scenario_path: Path):
    """TorchRL's PettingZooWrapper(use_mask=True, done_on_any=False, return_state=True) carries
    everything on every shipped scenario: infos (all numbers and flags) and the global state."""
    _check_torchrl(InspectionEnv(scenario_path))


# ---------------------------------------------------------------- curriculum stages
LOW_START = [[5.5, 5.5, 1.5], [5.5, 15.5, 1.5], [5.5, 25.5, 1.5]]  # one step above the ground


def _staged_scenario():
    return make_scenario(
        uavs={"count": 3, "positions": LOW_START},
        rewards={**NO_SHAPING, "crash": -500.0},
        curriculum={
            "stages": [
                {"name": "few_neighbours", "overrides": {"sensing": {"neighbors": 1}}},
                {"name": "other_fleet", "overrides": {
                    "uavs": {"count": 2, "positions": LOW_START[:2]},
                    "rewards": {"crash": -1.0}, "world": {"bounds": [40.0, 40.0, 19.5]}}},
                {"name": "as_written"},
            ]
        },
    )  # fmt: skip


def test_set_stage_keeps_agents_and_spaces():
    env = InspectionEnv(_staged_scenario())
    space = env.observation_space("uav_0")
    env.set_stage(0)
    assert env.stage == 0 and env.scenario.sensing.neighbors == 1
    obs, _ = env.reset(seed=0)
    assert env.observation_space("uav_0") is space
    assert env.possible_agents == ["uav_0", "uav_1", "uav_2"]
    for o in obs.values():
        assert space.contains(o)
    env.set_stage(None)  # takes effect at the next reset, not in the middle of an episode
    assert env.stage == 0 and env.scenario.sensing.neighbors == 1
    env.reset()
    assert env.stage is None and env.scenario == env.base_scenario


def test_set_stage_refuses_another_fleet_size_and_changes_nothing():
    env = InspectionEnv(_staged_scenario())
    with pytest.raises(ValueError, match="number of UAVs"):
        env.set_stage(1)
    assert env.stage is None and env.scenario == env.base_scenario
    # none of the refused stage's constants may leak into the next episode
    obs, _ = env.reset(seed=0)
    position = obs["uav_0"][env.obs_slices.slices["position"]]
    np.testing.assert_allclose((position + 1) / 2 * [40.0, 40.0, 20.0], LOW_START[0], atol=1e-5)
    down = {a: action_of((0, 0, -1)) for a in env.possible_agents}
    env.step(down)
    _, rew, _, _, info = env.step(down)
    assert [info[a]["crash"] for a in env.possible_agents] == [CRASH_CODE["ground"]] * 3
    assert rew == {a: -500.0 for a in env.possible_agents}


def test_missing_actions_mean_hover():
    env, _, _ = make_env()
    before = env.positions
    _, rew, term, _, info = env.step({})
    np.testing.assert_array_equal(env.positions, before)
    assert rew["uav_0"] == pytest.approx(env.scenario.rewards.idle)
    assert info["uav_0"]["outcome"] == 0 and not term["uav_0"]


def test_returned_observations_are_not_overwritten_later():
    """Observations may be stored (replay buffers): later steps must not change them."""
    env = InspectionEnv(FLEET)
    obs, _ = env.reset(seed=2)
    first = {a: o.copy() for a, o in obs.items()}
    rng = np.random.default_rng(0)
    stepped, _, _, _, _ = env.step(random_actions(env, rng))
    kept = {a: o.copy() for a, o in stepped.items()}
    for _ in range(3):
        if env.agents:
            env.step(random_actions(env, rng))
    for a in first:
        np.testing.assert_array_equal(obs[a], first[a])
    for a in kept:
        np.testing.assert_array_equal(stepped[a], kept[a])


@pytest.mark.parametrize("action", [-1, 27, 100])
def test_invalid_action_is_an_error(action: int):
    env, _, _ = make_env()
    with pytest.raises(ValueError, match="uav_0"):
        env.step({"uav_0": action})


def test_numpy_integer_actions_are_accepted():
    env, _, _ = make_env(targets={"points": [[8.5, 5.5, 5.5]]})
    env.step({"uav_0": np.int64(action_of((1, 0, 0)))})
    np.testing.assert_allclose(env.positions[0], [6.5, 5.5, 5.5])
