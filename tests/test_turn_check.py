"""scripts/turn_check.py: the Monte Carlo check of the argmax's turns replays episodes exactly."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from fleet.evaluate import eval_seed
from fleet.pretrained import pretrained_run
from fleet.runs import load_run

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _turn_check():
    spec = importlib.util.spec_from_file_location("turn_check", REPO / "scripts" / "turn_check.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["turn_check"] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def replayer():
    tc = _turn_check()
    return tc, tc.Replayer(load_run(pretrained_run("single_uav")), None, 0.95)


def _greedy_return(replayer, seed: int, skip: int) -> float:
    """The argmax's own discounted return from its move ``skip`` on, flown without replay."""
    env = replayer.env
    obs, _ = env.reset(seed=seed)
    agent = env.agents[0]
    total, discount, k = 0.0, 1.0, 0
    while env.agents:
        obs, reward, term, trunc, _ = env.step({agent: int(replayer.q(obs[agent]).argmax())})
        if k >= skip:
            total += discount * float(reward[agent])
            discount *= replayer.gamma
        k += 1
        if term[agent] or trunc[agent]:
            break
    return total


def test_a_replayed_turn_flies_the_argmax_episode_again(replayer) -> None:
    _, rp = replayer
    seed = eval_seed(0, 0)
    turns, decisions = rp.greedy_flight(seed)
    assert turns and decisions > len(turns[0][0])
    prefix, turn, hold, _ = turns[len(turns) // 2]
    assert turn != hold
    # the turn then the argmax is the greedy flight itself, from that decision on: bit for bit
    assert rp.discounted_return(seed, prefix, turn) == _greedy_return(rp, seed, len(prefix))
    # holding instead flies another episode
    assert rp.discounted_return(seed, prefix, hold) != rp.discounted_return(seed, prefix, turn)


def test_the_check_samples_every_kth_turn_and_its_table_names_the_measures(replayer) -> None:
    tc, rp = replayer
    samples, n_turns, n_decisions = tc.check(rp, 0, plants=1, every=4)
    assert len(samples) == -(-n_turns // 4) and 0 < n_turns < n_decisions
    assert all(np.isfinite([s.return_turn, s.return_hold, s.q_gap]).all() for s in samples)
    text = tc.table(samples, n_turns, n_decisions)
    assert f"({n_turns} of {n_decisions})" in text and "holding returns more" in text


def test_a_fleet_is_refused_in_one_line(capsys) -> None:
    assert _turn_check().main(["pretrained:fleet_inspection"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("turn_check: one UAV only") and err.count("\n") == 1
