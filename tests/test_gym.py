"""The Gymnasium face (one UAV) and the registry: Gymnasium's own checker, ``gymnasium.make``
by id, the same episodes as the PettingZoo env, and fleets refused."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from conftest import SCENARIO_DIR, make_scenario
from gymnasium.utils.env_checker import check_env

import fleet.envs
from fleet.envs import InspectionEnv, InspectionGymEnv, action_of
from fleet.envs.registry import gym_id, single_uav_scenarios
from fleet.envs.scenario import ScenarioError, load_scenario, shipped_scenarios

AGENT = "uav_0"
HOVER = action_of((0, 0, 0))
NORTH_EAST = action_of((1, 1, 0))


def _same(a, b) -> bool:
    """Equal to the bit: arrays by their bytes, dicts and tuples element by element."""
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and a.tobytes() == b.tobytes()
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return type(a) is type(b) and len(a) == len(b) and all(map(_same, a, b))
    return type(a) is type(b) and a == b


def _both(scenario, seed: int, actions) -> tuple[list, list]:
    """The same episode through the parallel env (uav_0's view) and through the face."""
    par, face = InspectionEnv(scenario), InspectionGymEnv(scenario)
    obs, infos = par.reset(seed=seed)
    p_rec, f_rec = [(obs[AGENT], infos[AGENT])], [face.reset(seed=seed)]
    for action in actions:
        if not par.agents:
            break
        out = par.step({AGENT: action})
        p_rec.append(tuple(part[AGENT] for part in out))
        f_rec.append(face.step(action))
    return p_rec, f_rec


# ---------------------------------------------------------------- Gymnasium's contract
@pytest.mark.slow
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_gymnasium_env_checker_passes(render_mode):
    """Gymnasium's checker, render modes included (it makes the env by id for each one)."""
    env = gymnasium.make("fleet/single_uav-v0", render_mode=render_mode).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's complaints are warnings: none may come
        check_env(env, skip_render_check=False)
    env.close()


def test_render_is_the_parallel_envs():
    env = InspectionGymEnv("single_uav", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    par = InspectionEnv(SCENARIO_DIR / "single_uav.yaml", render_mode="rgb_array")
    par.reset(seed=0)
    assert _same(frame, par.render())
    env.close()
    par.close()


def test_spaces_are_the_parallel_envs():
    face, par = InspectionGymEnv("single_uav"), InspectionEnv(SCENARIO_DIR / "single_uav.yaml")
    assert face.observation_space == par.observation_space(AGENT)
    assert face.action_space == gymnasium.spaces.Discrete(27)
    assert isinstance(face.observation_space, gymnasium.spaces.Box)


# ---------------------------------------------------------------- the ids
def test_gymnasium_make_by_id():
    env = gymnasium.make("fleet/single_uav-v0")
    assert env.spec.id == "fleet/single_uav-v0"
    assert isinstance(env.unwrapped, InspectionGymEnv)
    obs, info = env.reset(seed=3)
    assert obs in env.observation_space and info["step"] == 0
    obs, reward, terminated, truncated, info = env.step(HOVER)
    assert obs in env.observation_space and isinstance(reward, float)
    assert terminated is False and truncated is False
    assert info["step"] == info["cells"] == env.unwrapped.parallel_env.scenario.flight.macro_cells
    env.close()


def test_gymnasium_make_passes_the_env_arguments_and_imports_fleet_itself():
    env = gymnasium.make("fleet.envs:fleet/single_uav-v0", render_mode="rgb_array", stage=0)
    assert env.render_mode == "rgb_array" and env.unwrapped.parallel_env.stage == 0


def test_every_shipped_one_uav_scenario_has_an_id_and_no_fleet_has():
    ones = {
        name for name, path in shipped_scenarios().items() if load_scenario(path).n_agents == 1
    }  # the fast count agrees with the schema
    assert set(single_uav_scenarios()) == ones and "single_uav" in ones
    ours = {k for k in gymnasium.registry if k.startswith("fleet/")}
    assert ours == {gym_id(name) for name in ones}
    assert fleet.envs.register_gym_envs() == sorted(ours)  # again: nothing new, no warning
    with pytest.raises(gymnasium.error.Error):
        gymnasium.make("fleet/fleet_inspection-v0")


def test_make_gives_the_pettingzoo_env_by_name_or_path():
    env = fleet.envs.make("fleet_inspection")
    assert isinstance(env, InspectionEnv) and len(env.possible_agents) == 4
    env = fleet.envs.make(SCENARIO_DIR / "substation.yaml", render_mode="rgb_array")
    assert env.render_mode == "rgb_array" and env.scenario.name == "substation"
    with pytest.raises(ScenarioError, match="shipped: "):
        fleet.envs.make("no_such_plant")


# ---------------------------------------------------------------- the same episodes
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_same_episode_as_the_parallel_env(seed):
    rng = np.random.default_rng(seed)
    actions = [int(a) for a in rng.integers(27, size=400)]
    par, face = _both(load_scenario("single_uav"), seed, actions)
    assert len(par) > 1 and len(par) == len(face)
    for p, f in zip(par, face, strict=True):
        assert _same(p, f)
    assert par[-1][2] or par[-1][3]  # the episode ended, as the parallel env said


def test_terminated_and_truncated_as_the_parallel_env_reports_them():
    reach = make_scenario()  # from (5.5, 5.5, 5.5) to the target at (35.5, 35.5, 5.5)
    par, face = _both(reach, 0, [NORTH_EAST] * 40)
    assert _same(par, face)
    assert face[-1][2] is True and face[-1][3] is False and face[-1][4]["reached"]
    timeout = make_scenario(episode={"max_steps": 5})
    par, face = _both(timeout, 0, [HOVER] * 10)
    assert _same(par, face) and len(face) == 6
    assert all(not (t or u) for _, _, t, u, _ in face[1:-1])
    assert face[-1][2] is False and face[-1][3] is True and face[-1][4]["timeout"]


# ---------------------------------------------------------------- fleets
@pytest.mark.parametrize("name", ["fleet_inspection", "paper_fleet15"])
def test_a_fleet_is_refused_in_one_line(name):
    with pytest.raises(ScenarioError) as err:
        InspectionGymEnv(name)
    message = str(err.value)
    n = load_scenario(name).n_agents
    assert "\n" not in message and "uavs.count" in message and f"{n} UAVs" in message
    assert "fleet.envs.make" in message
