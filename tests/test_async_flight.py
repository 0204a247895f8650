"""Each UAV flies its own macro-moves (``flight.asynchronous``): the env, the macro
transitions the learners store (``MacroAccumulator``), the settings that go with it, and a real
training run.

The planted pair: ``uav_0`` flies east through open space, far from its goal's axes, so its
macro-move runs its full 8 cells; ``uav_1`` flies north, comes level with the goal's y after 2
cells (its first decision) and stops 3 cells later short of the world's edge (its second),
while ``uav_0`` flies on.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import yaml
from conftest import make_env, make_scenario

from fleet.algorithms import MacroAccumulator
from fleet.cli import main
from fleet.envs import HOVER, action_of
from fleet.envs.scenario import ScenarioError
from fleet.settings import resolve_settings

EAST, NORTH, WEST = action_of((1, 0, 0)), action_of((0, 1, 0)), action_of((-1, 0, 0))
PAIR = {
    "uavs": {"count": 2, "positions": [[5.5, 5.5, 5.5], [5.5, 33.5, 5.5]]},
    "flight": {"macro_cells": 8, "asynchronous": True},
}
GAMMA = 0.9


def _fly_pair(steps: int = 8):
    """Fly the planted pair ``steps`` cells; uav_0 is told WEST (and HOVER) whenever it does
    not decide, uav_1 NORTH, NORTH again at its first decision and EAST at its second (and
    WEST in between). Returns the env and the per-step arrays the accumulator reads."""
    env, obs, infos = make_env(**PAIR)
    names = env.possible_agents
    rows = []
    decides = np.array([infos[a]["decides"] for a in names])
    told, decisions = [EAST, NORTH], 0
    for t in range(steps):
        flown = env.flown(told)
        before = np.stack([obs[a] for a in names])
        obs, rew, _, _, infos = env.step(dict(zip(names, told, strict=True)))
        after = np.stack([obs[a] for a in names])
        next_decides = np.array([infos[a]["decides"] for a in names])
        rows.append((before, flown, [rew[a] for a in names], after, decides, next_decides))
        decides = next_decides
        decisions += int(decides[1])
        told = [WEST if t % 2 else HOVER, [WEST, NORTH, EAST][decisions if decides[1] else 0]]
    return env, rows


def test_each_uav_flies_its_move_on_while_a_teammate_decides():
    env, rows = _fly_pair()
    np.testing.assert_allclose(env.positions[0], [13.5, 5.5, 5.5])  # 8 cells east, as first told
    decided = [r[5].tolist() for r in rows]
    assert [d[1] for d in decided] == [False, True, False, False, True, False, False, False]
    assert [d[0] for d in decided] == [False] * 7 + [True]  # its 8 cells flown: it decides
    assert [r[1][0] for r in rows] == [EAST] * 8  # flown, whatever it was told meanwhile
    assert [r[1][1] for r in rows] == [NORTH] * 5 + [EAST] * 3  # its decisions are read
    assert all(env.agent_info(a)["cells"] == 1 for a in env.possible_agents)


def test_a_macro_transition_spans_its_own_cells_discounted_by_gamma_tau():
    """uav_0's one transition spans 8 env steps while uav_1 makes two decisions: its reward
    is Σ γ^j r_j over its 8 cells, ``steps`` 8, discount γ^8, ``next_obs`` its observation at
    its next decision; uav_1's are 2 and 3 cells long."""
    _, rows = _fly_pair()
    acc = MacroAccumulator(1, 2, rows[0][0].shape[1], GAMMA)
    emitted = []
    no = np.zeros((1, 2), dtype=bool)
    for obs, flown, rew, after, _, decides in rows:
        out = acc.step(
            obs[None], np.array([flown]), np.array([rew]), after[None], no, no, ~no, decides[None]
        )
        emitted.append(out)
    sizes = [len(t) for t in emitted]
    assert sizes == [0, 1, 0, 0, 1, 0, 0, 1]
    first, second, last = emitted[1], emitted[4], emitted[7]
    assert first.mask.tolist() == [[False, True]] and second.mask.tolist() == [[False, True]]
    assert last.mask.tolist() == [[True, False]]
    assert first.steps[0, 1] == 2 and second.steps[0, 1] == 3 and last.steps[0, 0] == 8
    r0 = [r[2][0] for r in rows]
    expected = sum(GAMMA**j * r for j, r in enumerate(r0))
    assert last.reward[0, 0].item() == pytest.approx(expected, rel=1e-6)
    assert last.discount[0, 0].item() == pytest.approx(GAMMA**8, rel=1e-6)
    torch.testing.assert_close(last.obs[0, 0], torch.as_tensor(rows[0][0][0]))
    torch.testing.assert_close(last.next_obs[0, 0], torch.as_tensor(rows[7][3][0]))
    assert last.action[0, 0] == EAST and second.action[0, 1] == NORTH
    r1 = [r[2][1] for r in rows]
    assert second.reward[0, 1].item() == pytest.approx(
        r1[2] + GAMMA * r1[3] + GAMMA**2 * r1[4], rel=1e-6
    )
    assert acc.pending == 1  # uav_1's third move is open


def test_a_flight_that_ends_closes_its_move_without_bootstrapping():
    acc = MacroAccumulator(1, 2, 3, GAMMA)
    obs = np.zeros((1, 2, 3), dtype=np.float32)
    yes, no = np.ones((1, 2), bool), np.zeros((1, 2), bool)
    acc.step(obs, np.array([[EAST, EAST]]), np.ones((1, 2)), obs, no, no, yes, no)
    ended = np.array([[True, False]])
    out = acc.step(obs, np.array([[EAST, EAST]]), np.ones((1, 2)), obs, ended, no, yes, no)
    assert out.mask.tolist() == [[True, False]] and out.terminated.tolist() == [[True, False]]
    assert out.discount[0, 0] == 0.0 and out.steps[0, 0] == 2
    assert out.reward[0, 0].item() == pytest.approx(1 + GAMMA)
    state = acc.state_dict()
    again = MacroAccumulator(1, 2, 3, GAMMA)
    again.load_state_dict(state)
    assert again.pending == acc.pending == 1


def test_the_same_seed_gives_the_same_asynchronous_episode():
    def episode(seed: int) -> list:
        env, _, _ = make_env(seed=seed, **PAIR)
        rng, out = np.random.default_rng(seed), []
        while env.agents:
            _, rew, _, _, infos = env.step({a: int(rng.integers(27)) for a in env.agents})
            out.append((env.positions.tolist(), sorted(rew.items()), sorted(infos)))
        return out

    assert episode(3) == episode(3)


@pytest.mark.parametrize(
    ("training", "key", "words"),
    [
        ({"learner": "vdn"}, "training.learner", "learns joint transitions"),
        ({"learner": "qmix"}, "training.learner", "train shared or independent"),
        ({"dqn": {"n_step": 3}}, "training.dqn.n_step", "one macro-move"),
    ],
)
def test_settings_that_cannot_learn_asynchronous_moves_are_one_line(training, key, words):
    scn = make_scenario(**PAIR, training=training)
    with pytest.raises(ScenarioError) as err:
        resolve_settings(scn, {})
    assert key in str(err.value) and words in str(err.value)
    assert "\n" not in str(err.value)


def test_an_asynchronous_fleet_trains_resumes_and_repeats(tmp_path):
    """A real run on the tiny two-UAV plant, with macro transitions in its replay: the same seed
    run again, stopped half way and resumed, is the run never stopped, bit for bit."""
    from test_resume import TWO_UAVS, _assert_same_run

    data = yaml.safe_load(TWO_UAVS.read_text())
    data["flight"] = {"macro_cells": 4, "asynchronous": True}
    data["training"].update(validate_every=400, validate_episodes=3, eval_episodes=3)
    data["training"]["learner"] = "shared"
    data["training"]["dqn"]["n_step"] = 1
    path = tmp_path / "async.yaml"
    path.write_text(yaml.safe_dump(data))
    args = ["--quiet", "--eval-episodes", "3"]
    whole, halves = tmp_path / "whole", tmp_path / "halves"
    assert main(["train", str(path), "--steps", "500", "--out", str(whole), *args]) == 0
    assert main(["train", str(path), "--steps", "250", "--out", str(halves), *args]) == 0
    assert main(["train", "--resume", str(halves), "--steps", "500", "--quiet"]) == 0
    _assert_same_run(whole, halves)
    summary = json.loads((whole / "summary.json").read_text())
    assert summary["env_steps"] == 500
