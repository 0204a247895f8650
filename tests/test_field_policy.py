"""``fleet.load_policy`` flies ``fleet eval``'s episodes bit for bit in a plain PettingZoo loop,
and ``fleet export --onnx`` gives the same Q-values and actions under onnxruntime."""

from __future__ import annotations

import numpy as np
import pytest

import fleet
from fleet.envs import InspectionEnv
from fleet.evaluate import eval_seed, evaluate
from fleet.pretrained import pretrained_run
from fleet.runs import load_run


def _plain_loop(policy, scenario, seeds):
    """Each episode as a PettingZoo user flies it: actions for ``env.agents``, from the
    observations the env returned."""
    env = InspectionEnv(scenario)
    episodes = []
    for seed in seeds:
        obs, _infos = env.reset(seed=seed)
        actions = {a: [] for a in env.possible_agents}
        while env.agents:
            act = policy.act({a: obs[a] for a in env.agents})
            obs, _r, _te, _tr, infos = env.step(act)
            for agent, action in act.items():  # the record: one action per cell flown
                actions[agent].extend([action] * infos[agent]["cells"])
        outcomes = [env.agent_info(a)["outcome"] for a in env.possible_agents]
        episodes.append((env.paths(), [actions[a] for a in env.possible_agents], outcomes))
    return episodes


def _same_as_eval(name: str, episodes: int) -> None:
    policy = fleet.load_policy(f"pretrained:{name}")
    run = load_run(pretrained_run(name))
    scenario = run.scenario.final
    result = evaluate(run.policy(None, scenario), scenario, episodes, run.seed, keep=episodes)
    seeds = [eval_seed(run.seed, k) for k in range(episodes)]
    flown = _plain_loop(policy, scenario, seeds)
    for k, (paths, actions, _codes) in enumerate(flown):
        ep = result.episodes[k]
        assert ep.seed == seeds[k]
        assert actions == ep.actions, f"episode {k}: other actions"
        for i, path in enumerate(paths):
            assert np.array_equal(path, ep.paths[i]), f"episode {k}, uav_{i}: other positions"
    outcomes = [[fleet_outcome for fleet_outcome in ep.record.outcomes] for ep in result.episodes]
    from fleet.envs import outcome_name

    assert outcomes == [[outcome_name(c) or "timeout" for c in codes] for *_, codes in flown]


def test_load_policy_flies_fleet_evals_episodes_bit_for_bit():
    _same_as_eval("single_uav", 20)


@pytest.mark.slow
def test_load_policy_flies_fleet_evals_fleet_episodes_bit_for_bit():
    """The 4-UAV fleet (masks with teammates): 8 episodes, about a minute on 2 cores."""
    _same_as_eval("fleet_inspection", 8)


def test_the_policy_face_has_no_torch_and_applies_the_masks():
    policy = fleet.load_policy("pretrained:fleet_inspection")
    env = InspectionEnv(policy.scenario)
    obs, infos = env.reset(seed=3)
    act = policy.act(obs)
    assert set(act) == set(env.possible_agents)
    assert all(type(v) is int and 0 <= v < 27 for v in act.values())
    allowed = policy.allowed(obs)
    for agent, mask in allowed.items():
        assert mask.dtype == np.int8
        assert np.array_equal(mask, infos[agent]["action_mask"])  # the run's masks = the env's
        assert mask[act[agent]] == 1
    public = [getattr(policy, n) for n in dir(policy) if not n.startswith("_")]
    assert not any(type(v).__module__.startswith("torch") for v in public)
    with pytest.raises(KeyError, match="uav_9"):
        policy.act({"uav_9": obs["uav_0"]})
    with pytest.raises(ValueError, match="shape"):
        policy.act({"uav_0": obs["uav_0"][:5]})


def test_onnx_export_matches_torch(tmp_path):
    from fleet.cli import main
    from fleet.field.onnx_export import onnx_session, parity, recorded_observations

    path = tmp_path / "fleet.onnx"
    assert main(["export", "pretrained:fleet_inspection", "--onnx", str(path), "--quiet"]) == 0
    run = load_run(pretrained_run("fleet_inspection"))
    observations = recorded_observations(run, 2000)
    assert observations.shape[1:] == (4, run.dims["obs_dim"])
    check = parity(run.qnet, onnx_session(path), observations)
    assert check["decisions"] >= 2000
    assert check["max_abs_error"] <= 1e-5
    assert check["mismatches"] == 0 and check["compared"] > 0.9 * check["decisions"]
    # the masked moves are in the graph: some recorded decisions have them
    q, _ = onnx_session(path).run(None, {"observation": observations})
    assert (q <= -1e5).any()


def test_export_without_a_model_is_one_line(tmp_path, capsys):
    from fleet.cli import main

    code = main(["export", str(tmp_path), "--onnx", str(tmp_path / "x.onnx")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err
