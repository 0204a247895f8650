"""The greedy policy (``fleet.policy``): its masks are the env's, its two faces fly alike, its
tie-breaks behave, and its settings live in ``training.greedy`` (old run folders still load).

Runs use ``tests/data/runs_tiny.yaml`` (30 x 30 x 12, two UAVs, three shared points, 30-step
episodes, a 32-32 Q-network); one 300-step run is trained for the whole module.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from conftest import SCENARIO_DIR, fails_with_one_line, make_scenario
from tensordict import TensorDict

import fleet.policy
from fleet.algorithms import DQNConfig, DQNLearner, make_qnet
from fleet.algorithms.qnet import MASKED_Q
from fleet.cli import main
from fleet.collect import Collector
from fleet.envs import HOVER, N_ACTIONS, InspectionEnv, outcome_name
from fleet.envs.kinematics import action_of
from fleet.envs.scenario import load_scenario
from fleet.policy import (
    GreedyModule,
    GreedyRule,
    ObsDecoder,
    PlantScale,
    action_mask,
    ahead_moves,
    direct_moves,
    greedy_actor,
    greedy_policy,
    held_moves,
)
from fleet.run_io import load_run_config
from fleet.runs import load_run
from fleet.settings import LEGACY_RULE_KEYS, resolve_settings

DATA = Path(__file__).resolve().parent / "data"
TINY = DATA / "runs_tiny.yaml"
#: the tie-breaks tuned in 2026 (``fleet.settings.TIE_BREAKS``), as single_uav.yaml flew them
#: until 2026-12-25 with Q thresholds five times wider (its model learns with PAL, whose gaps
#: are wider); an option now, which no shipped scenario flies
SINGLE_UAV_RULE = GreedyRule(
    direct_q=0.16,
    hold_q=0.32,
    hold_angle_deg=45.0,
    hold_ahead_cells=0.5,
    hold_clear_cells=8.0,
    hold_side_cells=3.0,
)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("policy") / "run"
    assert main(["train", str(TINY), "--steps", "300", "--out", str(out), "--quiet"]) == 0
    return out


# ---------------------------------------------------------------------- the masks are the env's
def _masked_policy(scenario, seed: int):
    """A real (untrained, seeded) Q-network on ``scenario`` masking all the env can describe:
    blocked cells, and teammates at the env's radius where the observation lists any."""
    env = InspectionEnv(scenario)
    slices = env.obs_slices
    teammates = scenario.sensing.teammate_mask_cells if slices.k else 0.0
    cfg = DQNConfig(hidden=(32, 32), mask_blocked=True, mask_teammates=teammates)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        qnet = make_qnet(
            slices.dim,
            N_ACTIONS,
            scenario.n_agents,
            cfg,
            action_mask=action_mask(scenario, slices),
        )
    return greedy_policy(qnet, scenario, slices, SINGLE_UAV_RULE)


class _Masks:
    """A watcher that checks, at every reset and step, that each flying UAV's mask as the
    policy applies it equals the env's ``infos[agent]["action_mask"]``."""

    def __init__(self, policy) -> None:
        self.policy, self.checked, self.ruled_out = policy, 0, 0

    def _check(self, env, obs, infos) -> None:
        allowed = self.policy.allowed(obs[None])[0]
        for i, agent in enumerate(env.possible_agents):
            if agent in infos:
                mask = infos[agent]["action_mask"]
                assert mask.dtype == np.int8 and mask.shape == (N_ACTIONS,)
                np.testing.assert_array_equal(allowed[i], mask, err_msg=agent)
                assert mask[HOVER] == 1
                self.checked += 1
                self.ruled_out += int((mask == 0).sum())

    def started(self, e, k, env, obs, infos) -> None:
        self._check(env, obs, infos)

    def stepped(self, e, env, actions, obs, infos) -> None:
        self._check(env, obs, infos)

    def ended(self, e, env, record) -> None:
        pass


@pytest.mark.parametrize("name", ["fleet_inspection", "single_uav"])
def test_the_mask_the_policy_applies_is_the_envs_step_for_step(name):
    """Episodes flown by a real Q-network with the tie-breaks: at every reset and step, every
    UAV's mask in the greedy policy equals the env's ``infos[agent]["action_mask"]``, and
    never lets the policy pick a move it rules out."""
    scenario = load_scenario(SCENARIO_DIR / f"{name}.yaml").final
    policy = _masked_policy(scenario, seed=3)
    watch = _Masks(policy)

    def flown(obs: np.ndarray) -> np.ndarray:
        actions = policy(obs)
        allowed = policy.allowed(obs)
        assert np.take_along_axis(allowed, actions[..., None], -1).all()
        return actions

    Collector.for_episodes(scenario, [11, 12, 13], n_envs=3, watcher=watch).play(flown)
    assert watch.checked > 30 * scenario.n_agents
    assert watch.ruled_out > 0  # the masks did rule moves out


def test_the_env_mask_rules_out_blocked_cells_only_without_teammates():
    env = InspectionEnv(make_scenario())
    obs, infos = env.reset(seed=0)
    occupancy = env.obs_slices.slices["occupancy"]
    for agent, o in obs.items():
        mask = infos[agent]["action_mask"]
        moves = [a for a in range(N_ACTIONS) if a != HOVER]
        np.testing.assert_array_equal(mask[moves], (o[occupancy] <= 0.5).astype(np.int8))


def test_the_env_mask_rules_out_the_moves_that_end_near_a_listed_teammate():
    """A teammate listed 1 cell east whose last move was north: the moves ending within
    ``sensing.teammate_mask_cells`` of it (or of where it goes next) are 0, as the learners'
    mask has them; an absent (padding) teammate rules out nothing; at 0 cells no teammate
    rules anything out."""
    scenario = load_scenario(SCENARIO_DIR / "fleet_inspection.yaml").final
    env = InspectionEnv(scenario)
    slices = env.obs_slices
    obs = np.zeros((2, slices.dim), dtype=np.float32)  # no blocked cell anywhere
    first = slices.slices["neighbors"].start
    mate = obs[0, first : first + 8]
    mate[0:3] = np.array([1.0, 0.0, 0.0]) / scenario.sensing.neighbor_range
    mate[3:6] = (0.0, 1.0, 0.0)
    mate[7] = 1.0  # present
    masks = env._masker(obs)
    step = scenario.uavs.step
    ends = {a: np.array(((a // 9) - 1, (a // 3) % 3 - 1, a % 3 - 1)) * step for a in range(27)}
    near = {
        a
        for a, e in ends.items()
        if a != HOVER and min(np.linalg.norm(e - (1, 0, 0)), np.linalg.norm(e - (1, 1, 0))) < 1.5
    }
    radius = scenario.sensing.teammate_mask_cells
    assert near and radius == 1.5
    assert {a for a in range(N_ACTIONS) if masks[0, a] == 0} == near
    assert masks[1].all()  # nothing listed: everything allowed
    learner = action_mask(scenario, slices).configured(True, radius)
    blocked = learner.blocked(torch.from_numpy(obs), N_ACTIONS)
    np.testing.assert_array_equal(masks, (~blocked).numpy().astype(np.int8))
    off = scenario.model_copy(
        update={"sensing": scenario.sensing.model_copy(update={"teammate_mask_cells": 0.0})}
    )
    assert InspectionEnv(off)._masker(obs).all()  # the teammate part is off


# ---------------------------------------------------------------------- two faces, one policy
@pytest.mark.parametrize("rule", [GreedyRule(), SINGLE_UAV_RULE], ids=["plain", "tie_breaks"])
def test_the_torchrl_stack_and_the_numpy_face_fly_the_same_actions(rule):
    """``TensorDictSequential(Q module, GreedyModule)`` reading ``("observation",
    "action_value") -> "action"`` gives the numpy face's actions on a fleet's episodes."""
    scenario = load_scenario(SCENARIO_DIR / "fleet_inspection.yaml").final
    policy = _masked_policy(scenario, seed=5)
    policy = greedy_policy(
        policy.qnet, scenario, InspectionEnv(scenario).obs_slices, rule
    )  # same network and mask, this rule
    actor = greedy_actor(policy.qnet, policy.module)
    seen = []

    def both(obs: np.ndarray) -> np.ndarray:
        actions = policy(obs)
        td = TensorDict({"observation": torch.from_numpy(obs)}, batch_size=[len(obs)])
        with torch.no_grad():
            out = actor(td)
        assert out["action_value"].shape == (*obs.shape[:-1], N_ACTIONS)
        np.testing.assert_array_equal(out["action"].numpy(), actions)
        seen.append(len(obs))
        return actions

    Collector.for_episodes(scenario, [21, 22], n_envs=2).play(both)
    assert len(seen) > 10


def test_the_policy_is_the_learners_greedy_action():
    scn = load_scenario(TINY)
    col = Collector(scn, [0, 1])
    col.reset_all()
    dqn = resolve_settings(scn, {"learner": "independent"}).dqn_config()
    learner = DQNLearner(
        col.obs_dim,
        N_ACTIONS,
        col.n_agents,
        dqn,
        seed=4,
        action_mask=action_mask(scn, col.envs[0].obs_slices),
    )
    policy = greedy_policy(learner.qnet, device=learner.device)
    for _ in range(40):
        greedy = policy(col.obs)
        assert np.array_equal(greedy, learner.act(torch.from_numpy(col.obs), explore=False))
        col.step(greedy)


def test_the_policy_reads_no_observation_column_by_number():
    """Every slice of the observation is read by its name (``env.obs_slices``)."""
    source = Path(fleet.policy.__file__).read_text()
    assert not re.findall(r"\[\s*(?:\.\.\.|:)\s*,\s*-?\d", source)
    assert "ObsSlices(0)" not in source


# ---------------------------------------------------------------------- names and settings
def test_the_rule_names_itself():
    assert GreedyRule().label() == "plain argmax" and GreedyRule().is_plain
    assert SINGLE_UAV_RULE.label() == (
        "argmax + tie-breaks (direct_q 0.16, hold_q 0.32, hold_angle_deg 45, "
        "hold_ahead_cells 0.5, hold_clear_cells 8, hold_side_cells 3)"
    )
    assert GreedyRule.from_settings({"hold_q": 1}).with_overrides(hold_q=None, direct_q=2) == (
        GreedyRule(hold_q=1.0, direct_q=2.0)
    )


def test_every_shipped_scenario_flies_the_plain_argmax(scenario_path):
    """No shipped scenario needs the tie-break rules: its evaluation, validations and renders
    fly the plain argmax, and no rule key hides among its DQN settings."""
    settings = resolve_settings(load_scenario(scenario_path), {})
    assert settings.greedy_rule().is_plain, settings.greedy_rule().label()
    assert not set(settings.dqn_config().to_dict()) & set(GreedyRule.names())


@pytest.mark.parametrize(("old", "new"), sorted(LEGACY_RULE_KEYS.items()))
def test_an_old_dqn_key_is_one_line_naming_the_new_one(tmp_path, capsys, old, new):
    data = yaml.safe_load(TINY.read_text())
    data["training"]["dqn"][old] = 0.1
    path = tmp_path / "old.yaml"
    path.write_text(yaml.safe_dump(data))
    fails_with_one_line(
        ["train", str(path), "--out", str(tmp_path / "run")],
        capsys,
        str(path),
        f"training.dqn.{old}",
        f"training.greedy.{new}",
    )


def test_a_greedy_setting_out_of_bounds_is_one_line(tmp_path, capsys):
    data = yaml.safe_load(TINY.read_text())
    data["training"]["greedy"] = {"hold_angle_deg": 200.0}
    path = tmp_path / "wide.yaml"
    path.write_text(yaml.safe_dump(data))
    fails_with_one_line(
        ["train", str(path), "--out", str(tmp_path / "run")],
        capsys,
        "training.greedy.hold_angle_deg",
        "180",
    )


def test_an_old_run_folder_flies_with_its_rule(run_dir, tmp_path):
    """A run folder written before ``training.greedy`` (the rule in config.json's and
    model.pt's ``dqn:`` under the old keys) loads with the same rule and flies the same
    flights as the same run written now."""
    import shutil

    rule = GreedyRule(direct_q=0.5, hold_q=1.0, hold_angle_deg=40.0)
    old_names = {new: old for old, new in LEGACY_RULE_KEYS.items()}
    new_run, old_run = tmp_path / "new", tmp_path / "old"
    for out in (new_run, old_run):
        shutil.copytree(run_dir, out)
    config = json.loads((new_run / "config.json").read_text())
    config["settings"]["greedy"] = rule.to_json()
    (new_run / "config.json").write_text(json.dumps(config))
    config["settings"].pop("greedy")
    config["settings"]["dqn"].update({old_names[k]: v for k, v in rule.to_json().items()})
    config["dqn"].update({old_names[k]: v for k, v in rule.to_json().items()})
    (old_run / "config.json").write_text(json.dumps(config))
    model = torch.load(old_run / "model.pt", weights_only=True)
    model["dqn"].update({old_names[k]: v for k, v in rule.to_json().items()})
    torch.save(model, old_run / "model.pt")
    assert load_run(old_run).rule == load_run(new_run).rule == rule
    assert load_run_config(old_run)[1] == load_run_config(new_run)[1]  # what --resume reads
    flights = {}
    for out in (new_run, old_run):
        ev = tmp_path / f"eval_{out.name}"
        assert (
            main(["eval", str(out), "--episodes", "3", "--no-oracle", "--out", str(ev), "--quiet"])
            == 0
        )
        data = json.loads((ev / "metrics.json").read_text())
        assert data["policy"] == rule.label()
        flights[out.name] = data["per_episode"]
    assert flights["old"] == flights["new"]


def test_the_summary_names_the_policy_that_flew(run_dir):
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["policy"] == "plain argmax"
    assert GreedyRule(**summary["greedy_rule"]).is_plain


# ---------------------------------------------------------------------- greedy hysteresis (hold)
def _move(offset: tuple[int, int, int]) -> list[float]:
    return [float(c) for c in offset]


def test_held_moves_keep_the_last_move_only_within_the_margin():
    east, north = action_of((1, 0, 0)), action_of((0, 1, 0))
    q = torch.zeros(1, 4, N_ACTIONS)
    q[..., north] = 1.0  # the best move of every UAV
    q[0, 0, east] = 0.95  # within 0.1 of the best: held
    q[0, 1, east] = 0.80  # not within 0.1: the best
    q[0, 2, HOVER] = 0.99  # a last move of hover is never held
    q[0, 3, east] = MASKED_Q  # a masked last move is never held
    last = torch.tensor([[_move((1, 0, 0)), _move((1, 0, 0)), _move((0, 0, 0)), _move((1, 0, 0))]])
    assert held_moves(q, last, 0.1).tolist() == [[east, north, north, north]]
    assert held_moves(q, last, 1e-6).tolist() == [[north] * 4]


def test_held_moves_keep_the_last_move_only_where_it_is_marked():
    east, north = action_of((1, 0, 0)), action_of((0, 1, 0))
    q = torch.zeros(1, 3, N_ACTIONS)
    q[..., north] = 1.0
    q[..., east] = 0.95  # within the margin for every UAV
    last = torch.tensor([[_move((1, 0, 0))] * 3])
    clear = torch.ones(1, 3, N_ACTIONS, dtype=torch.bool)
    clear[0, 1, east] = False  # its ray too short: not held
    clear[0, 2, east - 1] = False  # another direction: does not matter
    assert held_moves(q, last, 0.1, clear).tolist() == [[east, north, east]]
    toward = torch.ones_like(clear)
    toward[0, 0, east] = False  # pointing away from the target: not held either
    assert held_moves(q, last, 0.1, clear, toward).tolist() == [[north, north, east]]
    otherwise = torch.full((1, 3), HOVER)  # where the move is not kept: what the caller says
    assert held_moves(q, last, 0.1, clear, toward, otherwise).tolist() == [[HOVER, HOVER, east]]


def test_direct_moves_take_the_nearest_end_among_the_near_best():
    east, north, up = action_of((1, 0, 0)), action_of((0, 1, 0)), action_of((0, 0, 1))
    q = torch.zeros(1, 4, N_ACTIONS)
    q[..., north] = 1.0  # the best move of every UAV
    q[..., east] = 0.95  # within 0.1: it ends nearest the target, so it flies
    q[0, 1, east] = 0.8  # not within 0.1: the best
    q[0, 2, east] = MASKED_Q  # masked: never
    miss = torch.full((1, 4, N_ACTIONS), 5.0)
    miss[..., east] = 1.0
    miss[..., up] = 0.5  # nearer still, but far from the best Q
    q[0, 0, HOVER] = 1.0  # as good as the best and ending nearest: hover is no direct move
    miss[0, 0, HOVER] = 0.1
    clear = torch.ones(1, 4, N_ACTIONS, dtype=torch.bool)
    assert direct_moves(q, miss, 0.1).tolist() == [[east, north, north, east]]
    clear[0, 3, east] = False  # its ray too short: the next nearest within the margin
    assert direct_moves(q, miss, 0.1, clear).tolist() == [[east, north, north, north]]
    clear[0, 3, north] = False  # nothing within the margin is clear: the argmax
    assert direct_moves(q, miss, 0.1, clear).tolist() == [[east, north, north, north]]


def _open_obs(run, offset: tuple[float, float, float], wind: tuple[float, float, float]):
    """The observation (1, N, D) of each of the run's N UAVs in open air: every ray clear, the
    target ``offset`` cells away and the ``wind`` column as given."""
    slices = InspectionEnv(run.scenario.final).obs_slices.slices
    obs = np.zeros((1, run.dims["n_agents"], run.dims["obs_dim"]), dtype=np.float32)
    obs[..., slices["rays"]] = 1.0
    obs[..., slices["target_local"]] = np.array(offset) / 8.0
    bounds = np.array(run.scenario.final.world.bounds)
    obs[..., slices["target_vector"]] = np.array(offset) / bounds
    obs[..., slices["wind"]] = wind
    return obs, slices


def _the_move(run, rule: GreedyRule, obs: np.ndarray) -> int:
    """The one action that every UAV of ``run`` flies for ``obs`` under ``rule``."""
    actions = run.policy(rule)(obs)
    assert len(set(actions.ravel().tolist())) == 1  # the same for every UAV
    return int(actions[0, 0])


def test_the_direct_policy_flies_at_the_target_and_aims_off_against_the_drift(run_dir):
    """With every move within the margin, the direct policy flies the move that ends nearest
    the target: straight at it in calm air, and, where the observed wind drifts the UAV 0.6
    cells a step sideways, the diagonal that cancels most of it (0.4 cells left, not 0.6)."""
    run = load_run(run_dir)
    scale = PlantScale.from_scenario(run.scenario)
    policy = run.policy(GreedyRule(direct_q=1e6))
    calm, _ = _open_obs(run, (5.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    n = run.dims["n_agents"]
    assert policy(calm).tolist() == [[action_of((1, 0, 0))] * n]
    push = 0.6 / scale.drift_per_wind  # the wind column that drifts 0.6 cells a step
    assert push <= 1.0
    windy, _ = _open_obs(run, (5.0, 0.0, 0.0), (0.0, push, 0.0))
    assert policy(windy).tolist() == [[action_of((1, -1, 0))] * n]
    far, _ = _open_obs(run, (-20.0, 0.0, 3.0), (0.0, 0.0, 0.0))  # target_local clipped
    assert policy(far).tolist() == [[action_of((-1, 0, 1))] * n]


def test_hold_angle_keeps_a_move_only_while_it_points_near_the_target(run_dir):
    """A last move east, with the target 45° north of east: a hold of 50° keeps it, a hold of
    40° does not and the direct move (the diagonal) flies; 0 keeps it in any direction."""
    run = load_run(run_dir)
    obs, slices = _open_obs(run, (4.0, 4.0, 0.0), (0.0, 0.0, 0.0))
    obs[..., slices["last_move"]] = (1.0, 0.0, 0.0)
    east, diagonal = action_of((1, 0, 0)), action_of((1, 1, 0))

    def fly(angle: float) -> int:
        return _the_move(run, GreedyRule(hold_q=1e6, hold_angle_deg=angle, direct_q=1e6), obs)

    assert fly(50.0) == east
    assert fly(40.0) == diagonal
    assert fly(0.0) == east  # 0: any direction


def test_ahead_moves_mark_the_moves_that_carry_no_coordinate_past_the_target():
    moves = torch.tensor([(1, 0, 0), (1, 1, 0), (-1, 0, 0), (0, 0, 1), (0, 0, 0), (1, -1, 0)])
    offset = torch.tensor([[3.0, 0.4, 0.0]])  # 3 cells east, 0.4 north, level
    assert ahead_moves(moves.float(), offset, 0.5).tolist() == [
        [True, False, False, False, True, False]  # east; not north (0.4 < 0.5), back, up or south
    ]
    assert ahead_moves(moves.float(), offset, 0.25)[0, 1]  # 0.4 ahead is enough for 0.25


def test_hold_ahead_lets_go_of_a_diagonal_once_the_target_is_level_with_it(run_dir):
    """A last move north-east, the target 4 cells due east: 45° off, so a hold of 50° alone
    keeps the diagonal (and would carry the UAV north past the target); with ``hold_ahead``
    the target is not ahead to the north, and the direct move (east) flies."""
    run = load_run(run_dir)
    obs, slices = _open_obs(run, (4.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    obs[..., slices["last_move"]] = (1.0, 1.0, 0.0)
    policy = run.policy(GreedyRule(hold_q=1e6, hold_angle_deg=50.0, direct_q=1e6))
    assert set(policy(obs).ravel().tolist()) == {action_of((1, 1, 0))}
    ahead = GreedyRule(hold_q=1e6, hold_angle_deg=50.0, hold_ahead_cells=0.5, direct_q=1e6)
    policy = run.policy(ahead)
    assert set(policy(obs).ravel().tolist()) == {action_of((1, 0, 0))}


def _calm_flight(rule: GreedyRule) -> list[int]:
    """The moves of one UAV flown by ``rule`` with every move within its margins (an untrained
    network: the rule alone decides) in calm, empty air from (5.5, 5.5, 5.5) to a target
    30 east, 12 north and 4 up, until it reaches the target."""
    scn = make_scenario(targets={"points": [[35.5, 17.5, 9.5]]})
    env = InspectionEnv(scn)
    learner = DQNLearner(env.obs_slices.dim, N_ACTIONS, 1, DQNConfig(hidden=(8,)))
    policy = greedy_policy(learner.qnet, scn, env.obs_slices, rule)
    obs, _ = env.reset(seed=0)
    moves = []
    while env.agents:
        action = int(policy(obs["uav_0"][None, None])[0, 0])
        moves.append(action)
        obs, _, _, _, info = env.step({"uav_0": action})
    assert outcome_name(info["uav_0"]["outcome"]) == "reached"
    return moves


def test_the_held_direct_rule_flies_calm_air_in_the_fewest_legs():
    """In calm air the direct move with the angle hold and ``hold_ahead`` flies the shortest
    lattice flight with the fewest turns: 4 body diagonals (the height done), 8 face
    diagonals (north done), then east: two turns. Without ``hold_ahead`` the 45° hold keeps
    each diagonal one step too long and zig-zags back (the known defect it fixes)."""
    rule = GreedyRule(hold_q=1e6, hold_angle_deg=45.0, direct_q=1e6)
    moves = _calm_flight(dataclasses.replace(rule, hold_ahead_cells=0.5))
    legs = [(m, len(list(g))) for m, g in itertools.groupby(moves)]
    diagonal, face, east = action_of((1, 1, 1)), action_of((1, 1, 0)), action_of((1, 0, 0))
    assert [m for m, _ in legs] == [diagonal, face, east]
    assert [n for _, n in legs][:2] == [4, 8]
    zigzag = _calm_flight(rule)
    assert sum(a != b for a, b in itertools.pairwise(zigzag)) > 2


def test_greedy_policy_reads_the_ray_along_the_last_move(run_dir):
    """``hold_clear`` in cells: the policy keeps a move whose ray reads 8 of 8 cells free, and
    flies its argmax where the ray reads 4; without ``hold_clear`` it keeps it everywhere."""
    run = load_run(run_dir)
    assert PlantScale.from_scenario(run.scenario).ray_range == 8
    slices = InspectionEnv(run.scenario.final).obs_slices.slices
    obs = np.zeros((1, 2, run.dims["obs_dim"]), dtype=np.float32)
    obs[..., slices["rays"]] = 1.0
    obs[..., slices["occupancy"]] = 0.0
    plain = run.policy(GreedyRule())
    best = int(plain(obs)[0, 0])
    move = next(a for a in range(N_ACTIONS) if a not in (best, HOVER))
    offset = ((move // 9) - 1, (move // 3) % 3 - 1, move % 3 - 1)
    assert action_of(offset) == move
    obs[..., slices["last_move"]] = offset
    obs[0, 1, slices["rays"].start + move - (move > HOVER)] = 0.5
    held = run.policy(GreedyRule(hold_q=100.0))(obs)
    gated = run.policy(GreedyRule(hold_q=100.0, hold_clear_cells=8.0))
    assert held.tolist() == [[move, move]]
    assert gated(obs).tolist() == [[move, int(plain(obs)[0, 1])]]
    assert gated(obs)[0, 1] != move


def test_hold_side_looks_at_the_side_the_crosswind_drifts_the_uav_to(run_dir):
    """A last move east, the target due east, a wind that drifts the UAV 0.33 cells a step
    north, and a building 2 cells away along the north-east diagonal (its ray reads 2 free
    cells; every other ray is clear). Without ``hold_side`` the hold keeps flying east, along
    the building's side; with 3 cells the east move is not clear, and the direct move among
    the clear ones, south-east against the drift, flies. With 2 cells, or in calm air, east
    is held again; and a move already flying north or south is never looked at sideways."""
    run = load_run(run_dir)
    scale = PlantScale.from_scenario(run.scenario)
    push = 0.33 / scale.drift_per_wind
    obs, slices = _open_obs(run, (5.0, 0.0, 0.0), (0.0, push, 0.0))
    obs[..., slices["last_move"]] = (1.0, 0.0, 0.0)
    north_east = action_of((1, 1, 0))
    obs[..., slices["rays"].start + north_east - (north_east > HOVER)] = 2.0 / scale.ray_range
    east, south_east = action_of((1, 0, 0)), action_of((1, -1, 0))

    def fly(side: float, x: np.ndarray = obs) -> int:
        return _the_move(run, GreedyRule(hold_q=1e6, hold_side_cells=side, direct_q=1e6), x)

    assert fly(0.0) == east
    assert fly(3.0) == south_east
    assert fly(2.0) == east
    calm = obs.copy()
    calm[..., slices["wind"]] = 0.0
    assert fly(3.0, calm) == east
    decoder = ObsDecoder(slices, scale)
    clear = decoder.clear(torch.from_numpy(obs), 0.0, 3.0)[0, 0]
    assert not clear[east] and clear[south_east] and clear[north_east]
    assert clear[action_of((0, 1, 0))] and clear[action_of((0, -1, 0))]
    assert clear[HOVER]  # hover has no side to look at


def test_a_tie_breaking_policy_needs_the_observations_layout(run_dir):
    with pytest.raises(ValueError, match="obs slices"):
        greedy_policy(load_run(run_dir).qnet, rule=GreedyRule(direct_q=0.1))
    with pytest.raises(ValueError, match="ObsDecoder"):
        GreedyModule(GreedyRule(hold_q=0.1))


@pytest.mark.parametrize("key", ["hold_clear_cells", "hold_side_cells"])
def test_a_hold_that_needs_more_cells_than_the_rays_see_is_one_line(run_dir, tmp_path, capsys, key):
    option = "--" + key.replace("_", "-")
    fails_with_one_line(
        ["eval", str(run_dir), "--hold-q", "0.1", option, "9"],
        capsys,
        f"{option} 9",
        "sensing.ray_range",
    )
    data = yaml.safe_load(TINY.read_text())
    data["training"]["greedy"] = {"hold_q": 0.04, key: 9.0}
    scenario = tmp_path / "far.yaml"
    scenario.write_text(yaml.safe_dump(data))
    fails_with_one_line(
        ["train", str(scenario), "--out", str(tmp_path / "run")],
        capsys,
        f"training.greedy.{key}",
        "could never apply",
    )
    assert not (tmp_path / "run").exists()


def test_eval_hold_flies_fewer_turns_and_says_so(run_dir, tmp_path):
    """The same run flown plain and with a hold larger than any Q gap: it turns only where its
    last move is masked, so less than the plain greedy flights; metrics.json records the hold."""
    turns = {}
    for hold in ("0", "10"):
        out = tmp_path / f"hold{hold}"
        args = ["eval", str(run_dir), "--episodes", "6", "--hold-q", hold, "--out", str(out)]
        assert main([*args, "--quiet", "--no-oracle"]) == 0
        data = json.loads((out / "metrics.json").read_text())
        assert data["greedy_rule"]["hold_q"] == float(hold)
        assert data["greedy_rule"]["hold_clear_cells"] == 0.0
        assert data["policy"] == (
            "plain argmax" if hold == "0" else "argmax + tie-breaks (hold_q 10)"
        )
        turns[hold] = data["metrics"]["turns"]["value"]
    assert turns["10"] < turns["0"]


def test_eval_rejects_a_negative_hold(run_dir, capsys):
    fails_with_one_line(["eval", str(run_dir), "--hold-q", "-1"], capsys, "--hold-q")


@pytest.mark.slow
@pytest.mark.parametrize(
    ("greedy", "option"),
    [
        ({"hold_q": 10.0}, ["--hold-q", "0"]),
        ({"hold_q": 10.0, "hold_clear_cells": 8.0}, ["--hold-clear-cells", "0"]),
        ({"direct_q": 10.0, "hold_q": 10.0, "hold_angle_deg": 30.0}, ["--plain-argmax"]),
    ],
    ids=["hold", "hold_clear", "plain_argmax"],
)
def test_a_run_trained_with_a_hold_flies_with_it(tmp_path, greedy, option):
    """``training.greedy`` in the scenario: validation flies with it, the run keeps it, and
    ``fleet eval`` uses it unless the options say otherwise (``--plain-argmax``: none)."""
    data = yaml.safe_load(TINY.read_text())
    data["training"]["greedy"] = greedy
    scenario = tmp_path / "held.yaml"
    scenario.write_text(yaml.safe_dump(data))
    out = tmp_path / "run"
    assert main(["train", str(scenario), "--steps", "200", "--out", str(out), "--quiet"]) == 0
    run = load_run(out)
    assert run.rule == GreedyRule(**greedy)
    assert main(["eval", str(out), "--episodes", "4", "--quiet", "--no-oracle"]) == 0
    held = json.loads((out / "eval" / "metrics.json").read_text())
    assert GreedyRule(**held["greedy_rule"]) == run.rule
    assert held["policy"] == run.rule.label() != "plain argmax"
    assert (out / "eval" / "table.md").read_text().count(f"Policy: {run.rule.label()}") == 1
    summary = json.loads((out / "summary.json").read_text())["eval"]  # the run's own, 4 plants
    for key, value in held["rates"].items():
        assert summary[key] == pytest.approx(value), key
    plain = tmp_path / "plain"
    args = ["eval", str(out), "--episodes", "4", *option, "--out", str(plain)]
    assert main([*args, "--quiet", "--no-oracle"]) == 0
    rates = json.loads((plain / "metrics.json").read_text())["rates"]  # other flights
    assert (rates["mean_steps"], rates["mean_energy"]) != (
        summary["mean_steps"],
        summary["mean_energy"],
    )


@pytest.mark.slow
def test_validations_can_pick_the_model_by_the_plain_argmax(tmp_path):
    """``training.validate_tie_breaks: false``: the validations fly the plain argmax, so a run
    with a hold keeps the model a run without one keeps (training does not depend on the
    tie-breaks), while a run that validates held flies other validations."""

    def train(name: str, greedy: dict, **training) -> dict:
        data = yaml.safe_load(TINY.read_text())
        data["training"]["greedy"] = greedy
        data["training"].update(validate_every=100, validate_episodes=4, **training)
        scenario = tmp_path / f"{name}.yaml"
        scenario.write_text(yaml.safe_dump(data))
        out = tmp_path / name
        assert main(["train", str(scenario), "--steps", "400", "--out", str(out), "--quiet"]) == 0
        return json.loads((out / "summary.json").read_text())

    plain = train("plain", {})
    argmax = train("argmax", {"hold_q": 10.0}, validate_tie_breaks=False)
    held = train("held", {"hold_q": 10.0})
    assert len(plain["validations"]) >= 2
    chosen = argmax["model"].pop("chosen_by")
    assert "plain argmax" in chosen and "plain argmax" not in plain["model"].pop("chosen_by")
    assert argmax["model"] == plain["model"]  # the same validations, the same kept model
    assert held["model"]["validation"] != plain["model"]["validation"]
