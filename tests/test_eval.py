"""``fleet eval``: the table, the export, the oracle, and bad input.

Runs use ``tests/data/runs_tiny.yaml`` (30 x 30 x 12, two UAVs, three shared points, 30-step
episodes, a 32-32 Q-network); one 300-step run is trained for the whole module.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from conftest import fails_with_one_line, make_scenario

from fleet.algorithms import DQNConfig, DQNLearner
from fleet.algorithms.qnet import MASKED_Q
from fleet.cli import main
from fleet.collect import (
    Collector,
    GreedyRule,
    MoveTables,
    PlantScale,
    action_mask,
    ahead_moves,
    direct_moves,
    greedy_policy,
    held_moves,
)
from fleet.envs import HOVER, N_ACTIONS, OUTCOMES, InspectionEnv, outcome_name
from fleet.envs import geometry as geo
from fleet.envs.collision import CollisionWorld
from fleet.envs.kinematics import action_of, octile
from fleet.envs.scenario import load_scenario
from fleet.evaluate import METRICS, bootstrap_ratio, eval_seed, evaluate
from fleet.oracle import Lattice, Oracle, count_turns
from fleet.runs import load_run
from fleet.settings import resolve_settings

DATA = Path(__file__).resolve().parent / "data"
TINY = DATA / "runs_tiny.yaml"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("eval") / "run"
    assert main(["train", str(TINY), "--steps", "300", "--out", str(out), "--quiet"]) == 0
    return out


def _write_scenario(path: Path, **changes) -> Path:
    data = yaml.safe_load(TINY.read_text())
    data.update(changes)
    path.write_text(yaml.safe_dump(data))
    return path


# ---------------------------------------------------------------------- the table
def test_eval_table_is_consistent(run_dir, tmp_path, capsys):
    out = tmp_path / "ev"
    assert main(["eval", str(run_dir), "--episodes", "6", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for label in METRICS.values():
        assert label in printed
    data = json.loads((out / "metrics.json").read_text())
    m = {k: v["value"] for k, v in data["metrics"].items()}
    assert data["episodes"] == 6 and len(data["per_episode"]) == 6
    assert sum(m[f"{k}_rate"] for k in OUTCOMES) == pytest.approx(1.0)
    split = m["crash_obstacle_rate"] + m["crash_uav_rate"] + m["crash_ground_rate"]
    assert split == pytest.approx(m["crashed_rate"])
    for key, v in data["metrics"].items():
        if v["value"] is not None and v["low"] is not None:
            assert v["low"] - 1e-9 <= v["value"] <= v["high"] + 1e-9, key
    assert 0 <= m["targets_inspected"] <= 3
    assert m["path_length"] > 0 and m["energy"] > 0 and m["turns"] >= 0
    for ep in data["per_episode"]:
        for f in ep["flights"]:
            if f["oracle_length"] is not None and f["first_leg_length"] is not None:
                # calm air is the oracle's world; light wind may shorten a leg a little
                assert f["first_leg_length"] >= 0.9 * f["oracle_length"]
    table = (out / "table.md").read_text()
    assert "95% CI" in table and "[" in table
    assert (out / "paths.png").read_bytes()[:4] == b"\x89PNG"


def test_eval_repeats_the_runs_own_evaluation(run_dir, tmp_path):
    """Same policy, same unseen plants (training.eval_episodes = 4): the same rates."""
    out = tmp_path / "ev"
    assert (
        main(["eval", str(run_dir), "--episodes", "4", "--out", str(out), "--quiet", "--no-oracle"])
        == 0
    )
    rates = json.loads((out / "metrics.json").read_text())["rates"]
    summary = json.loads((run_dir / "summary.json").read_text())["eval"]
    for key, value in rates.items():
        assert summary[key] == pytest.approx(value), key


def test_bootstrap_interval():
    m = bootstrap_ratio(np.array([1.0, 1.0, 1.0]), np.array([2.0, 2.0, 2.0]))
    assert (m.value, m.low, m.high) == (0.5, 0.5, 0.5)
    m = bootstrap_ratio(np.arange(50.0), np.ones(50))
    assert m.low < 24.5 < m.high and m.value == pytest.approx(24.5)
    assert bootstrap_ratio(np.zeros(3), np.zeros(3)).value is None


# ---------------------------------------------------------------------- the one rollout
def _obs_policy(obs: np.ndarray) -> np.ndarray:
    """A deterministic policy, each UAV's action a function of its own observation row."""
    return (np.abs(obs).sum(axis=-1) * 1000).astype(np.int64) % N_ACTIONS


def _lone_episode(scenario, seed: int) -> tuple[list[float], list[np.ndarray], int]:
    """``_obs_policy``'s episode on one env reset with ``seed``: returns, paths, steps."""
    env = InspectionEnv(scenario)
    obs, _ = env.reset(seed=seed)
    agents = env.possible_agents
    x = np.stack([obs[a] for a in agents]).astype(np.float32)
    returns, steps = np.zeros(len(agents)), 0
    while env.agents:
        acts = _obs_policy(x[None])[0]
        live = list(env.agents)
        obs, rew, _, _, _ = env.step({a: int(acts[agents.index(a)]) for a in live})
        for a in live:
            x[agents.index(a)] = obs[a]
            returns[agents.index(a)] += rew[a]
        steps += 1
    return returns.tolist(), env.paths(), steps


def test_evaluation_episodes_are_lone_env_and_training_episodes():
    """Evaluation's copies (5 episodes on 3: two copies play a second one, one idles) play each
    episode as one env reset with its seed does, and as the training rollout's copy seeded
    with it plays its first episode: the same record."""
    scn = load_scenario(TINY).final
    result = evaluate(_obs_policy, scn, 5, seed=2, n_envs=3, keep=5)
    assert [ep.seed for ep in result.episodes] == [eval_seed(2, k) for k in range(5)]
    for ep in result.episodes:
        returns, paths, steps = _lone_episode(scn, ep.seed)
        assert ep.record.returns == returns and ep.record.steps == steps
        for got, want in zip(ep.paths, paths, strict=True):
            np.testing.assert_array_equal(got, want)
        train = Collector(scn, [ep.seed])
        train.reset_all()
        finished = []
        while not finished:
            finished = train.step(_obs_policy(train.obs))[6]
        assert finished == [ep.record]


def test_greedy_policy_is_the_learners_greedy_action():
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
    policy = greedy_policy(learner.qnet, learner.device)
    for _ in range(40):
        greedy = policy(col.obs)
        assert np.array_equal(greedy, learner.act(torch.from_numpy(col.obs), explore=False))
        col.step(greedy)


# ---------------------------------------------------------------------- export
def test_export_round_trips_and_replays(run_dir, tmp_path):
    traj = tmp_path / "traj.json"
    assert (
        main(
            [
                "eval",
                str(run_dir),
                "--episodes",
                "3",
                "--out",
                str(tmp_path / "ev"),
                "--export",
                str(traj),
                "--quiet",
            ]
        )
        == 0
    )
    data = json.loads(traj.read_text())
    assert json.loads(json.dumps(data)) == data
    assert data["format"] == "fleet-trajectories" and data["version"] == 1
    assert len(data["episodes"]) == 3
    run = load_run(run_dir)
    scenario = run.scenario.final
    policy = run.policy()
    for k, ep in enumerate(data["episodes"]):
        assert ep["seed"] == eval_seed(run.seed, k)
        env = InspectionEnv(scenario)
        obs, _ = env.reset(seed=ep["seed"])
        agents = env.possible_agents
        uavs = {u["agent"]: u for u in ep["uavs"]}
        first = policy(np.stack([obs[a] for a in agents])[None])[0]
        for i, a in enumerate(agents):  # the exported actions are the greedy policy's
            assert uavs[a]["actions"][0] == int(first[i])
        assigned = {a: [int(g)] for a, g in zip(agents, env.assignment, strict=True)}
        t = 0
        while env.agents:
            live = list(env.agents)
            env.step({a: uavs[a]["actions"][t] for a in live})
            for a in live:  # the assignment at every position the UAV flew through
                assigned[a].append(int(env.assignment[agents.index(a)]))
            t += 1
        assert t == ep["steps"]
        for a in agents:  # a fleet run's export carries who was assigned what, step by step
            assert uavs[a]["assigned"] == assigned[a]
            assert len(uavs[a]["assigned"]) == len(uavs[a]["positions"])
        assert ep["scene"]["assignment"] == "matching"
        assert ep["scene"]["uavs"]["assigned"] == env.assignment.tolist()
        for a, path in zip(agents, env.paths(), strict=True):
            np.testing.assert_array_equal(np.array(uavs[a]["positions"]), path)
            assert len(uavs[a]["actions"]) == len(path) - 1
        for a in agents:
            assert uavs[a]["outcome"] == outcome_name(env.agent_info(a)["outcome"])
        assert ep["scene"] == json.loads(json.dumps(env.scene()))


# ---------------------------------------------------------------------- bad input
def test_eval_not_a_run_folder(tmp_path, capsys):
    plain = tmp_path / "plain"
    plain.mkdir()
    fails_with_one_line(["eval", str(plain)], capsys, str(plain), "not a run")
    fails_with_one_line(["eval", str(tmp_path / "absent")], capsys, "not a run")


def test_eval_run_without_model(run_dir, tmp_path, capsys):
    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "config.json").write_text((run_dir / "config.json").read_text())
    fails_with_one_line(["eval", str(partial)], capsys, "model.pt")


def test_eval_on_a_plant_with_another_n(run_dir, tmp_path, capsys):
    other = _write_scenario(
        tmp_path / "three.yaml", uavs={"count": 3, "start": {"low": [2, 2, 2], "high": [8, 28, 5]}}
    )
    fails_with_one_line(
        ["eval", str(run_dir), "--scenario", str(other)], capsys, str(other), "3 UAVs", "2"
    )


def test_eval_on_another_plant_with_the_same_n(run_dir, tmp_path):
    other = _write_scenario(
        tmp_path / "calm.yaml",
        name="calm_tiny",
        wind={"speed_kmh": 0.0, "gusts": {"sigma_kmh": 0.0, "tau_steps": 20.0}},
    )
    assert main(["eval", str(run_dir), "--scenario", str(other), "--episodes", "2", "--quiet"]) == 0
    data = json.loads((run_dir / "eval__calm_tiny" / "metrics.json").read_text())
    assert data["scenario"] == "calm_tiny" and data["episodes"] == 2


# ---------------------------------------------------------------------- oracle
BOUNDS = (30.0, 30.0, 12.0)
RADIUS = 0.4


def _flight(obstacles, start, target, radius=0.5, bounds=BOUNDS):
    oracle = Oracle(obstacles, bounds, RADIUS, 1.0, np.array([target]), radius)
    return oracle.flight(np.array(start, dtype=float))


@pytest.mark.parametrize(
    "delta", [(10, 0, 0), (0, -7, 0), (0, 0, 6), (6, 6, 6), (-5, 5, 0), (5, 0, -5)]
)
def test_oracle_flies_straight_in_an_empty_world(delta):
    start = np.array([10.5, 12.5, 5.5])
    target = start + np.array(delta, dtype=float)
    best = _flight([], start, target)
    assert best.length == pytest.approx(np.linalg.norm(delta))
    assert best.length == pytest.approx(octile(np.array(delta, dtype=float)))
    assert best.turns == 0
    np.testing.assert_allclose(best.positions[0], start)
    np.testing.assert_allclose(best.positions[-1], target)


def test_oracle_length_is_octile_with_fewest_turns_in_an_empty_world():
    start = np.array([2.5, 3.5, 1.5])
    delta = np.array([12.0, 5.0, 2.0])  # 2 body diagonals, 3 face diagonals, 7 axis moves
    best = _flight([], start, start + delta)
    assert best.length == pytest.approx(2 * math.sqrt(3) + 3 * math.sqrt(2) + 7)
    assert best.turns == 2
    assert count_turns(best.moves) == best.turns


def _assert_clear(path: np.ndarray, obstacles) -> None:
    """Every node and every move of ``path`` keeps the UAV's sphere off every obstacle."""
    for ob in obstacles:
        assert np.all(geo.signed_distance(ob, path) >= RADIUS)
    world = CollisionWorld(obstacles, 1, RADIUS)
    for a, b in itertools.pairwise(path):
        world.sweep(a[None], b[None], np.array([True]))
        assert not world.hits_obstacles()[0], f"move {a} -> {b} hits an obstacle"


def test_oracle_goes_around_a_wall():
    wall = geo.box((15.0, 15.0, 6.0), (2.0, 20.0, 12.0))  # x 14..16, y 5..25, full height
    start, target = np.array([5.5, 15.5, 5.5]), np.array([25.5, 15.5, 5.5])
    best = _flight([wall], start, target)
    assert best is not None
    straight = octile(target - start)
    assert best.length > straight + 5.0  # had to go round an end of the wall
    assert best.turns >= 2
    _assert_clear(best.positions, [wall])
    assert np.abs(best.positions[:, 1] - 15.5).max() >= 10.0  # past y = 5 or y = 25


def test_oracle_never_passes_through_obstacles_of_a_generated_plant():
    env = InspectionEnv(load_scenario(DATA / "runs_tiny.yaml"))
    for seed in range(3):
        env.reset(seed=seed)
        layout, scn = env.layout, env.scenario
        oracle = Oracle(
            layout.obstacles,
            scn.world.bounds,
            scn.uavs.radius,
            1.0,
            layout.targets,
            scn.targets.radius,
        )
        for start in layout.starts:
            best = oracle.flight(start)
            assert best is not None  # layouts are certified solvable
            _assert_clear(best.positions, layout.obstacles)
            d = np.linalg.norm(layout.targets - best.positions[-1], axis=1).min()
            assert d <= scn.targets.radius + 1e-9


def test_oracle_lattice_at_step_1_is_the_envs_clearance_grid():
    env = InspectionEnv(load_scenario("scenarios/fleet_inspection.yaml"))
    env.reset(seed=3)
    layout, scn = env.layout, env.scenario
    lat = Lattice(layout.obstacles, scn.world.bounds, scn.uavs.radius, 1.0, layout.starts[0])
    cap = min(layout.grid.cap, scn.uavs.radius + 2.0)
    np.testing.assert_allclose(
        np.minimum(lat.clearance, cap), np.minimum(layout.grid.dist, cap), atol=1e-5
    )


def _brute_force(lat: Lattice, start: int, goals: set[int]) -> tuple[float, int]:
    """Dijkstra over (node, last move) with cost (length, turns), lexicographic."""
    best: dict[tuple[int, int], tuple[float, int]] = {(start, -1): (0.0, 0)}
    heap = [(0.0, 0, start, -1)]
    while heap:
        length, turns, u, d_prev = heapq.heappop(heap)
        if best.get((u, d_prev), (math.inf, 0)) < (length - 1e-9, turns):
            continue
        if u in goals:
            return length, turns
        for d, off in enumerate(lat.offsets):
            if not lat.edge_clear(u, d):
                continue
            cost = (round(length + lat.lengths[d], 9), turns + (d_prev not in (-1, d)))
            if cost < best.get((u + off, d), (math.inf, 0)):
                best[(u + off, d)] = cost
                heapq.heappush(heap, (*cost, u + off, d))
    return math.inf, 0


@pytest.mark.parametrize("seed", [0, 1])
def test_oracle_matches_a_brute_force_search(seed):
    rng = np.random.default_rng(seed)
    bounds = (14.0, 12.0, 6.0)
    obstacles = [
        geo.box(
            (rng.uniform(4, 10), rng.uniform(3, 9), 2.0),
            (rng.uniform(1, 3), rng.uniform(2, 6), 4.0),
            rng.uniform(0, 90),
        )
        for _ in range(3)
    ]
    start, target = np.array([1.5, 1.5, 1.5]), np.array([12.5, 10.5, 2.5])
    oracle = Oracle(obstacles, bounds, RADIUS, 1.0, target[None], 1.5)
    best = oracle.flight(start)
    lat = oracle.lattice(start)
    goal, _ = lat.goals(target[None], 1.5)
    goals = {i for i, g in enumerate(goal) if g}
    length, turns = _brute_force(lat, lat.index(start), goals)
    assert best.length == pytest.approx(length)
    assert best.turns == turns
    _assert_clear(best.positions, obstacles)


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
    actions = greedy_policy(run.qnet, rule=rule, scale=PlantScale.of(run.scenario))(obs)
    assert len(set(actions.ravel().tolist())) == 1  # the same for every UAV
    return int(actions[0, 0])


def test_the_direct_policy_flies_at_the_target_and_aims_off_against_the_drift(run_dir):
    """With every move within the margin, the direct policy flies the move that ends nearest
    the target: straight at it in calm air, and, where the observed wind drifts the UAV 0.6
    cells a step sideways, the diagonal that cancels most of it (0.4 cells left, not 0.6)."""
    run = load_run(run_dir)
    scale = PlantScale.of(run.scenario)
    policy = greedy_policy(run.qnet, rule=GreedyRule(direct=1e6), scale=scale)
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
        return _the_move(run, GreedyRule(hold=1e6, hold_angle=angle, direct=1e6), obs)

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
    scale = PlantScale.of(run.scenario)
    obs, slices = _open_obs(run, (4.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    obs[..., slices["last_move"]] = (1.0, 1.0, 0.0)
    policy = greedy_policy(
        run.qnet, rule=GreedyRule(hold=1e6, hold_angle=50.0, direct=1e6), scale=scale
    )
    assert set(policy(obs).ravel().tolist()) == {action_of((1, 1, 0))}
    ahead = GreedyRule(hold=1e6, hold_angle=50.0, hold_ahead=0.5, direct=1e6)
    policy = greedy_policy(run.qnet, rule=ahead, scale=scale)
    assert set(policy(obs).ravel().tolist()) == {action_of((1, 0, 0))}


def _calm_flight(rule: GreedyRule) -> list[int]:
    """The moves of one UAV flown by ``rule`` with every move within its margins (an untrained
    network: the rule alone decides) in calm, empty air from (5.5, 5.5, 5.5) to a target
    30 east, 12 north and 4 up, until it reaches the target."""
    scn = make_scenario(targets={"points": [[35.5, 17.5, 9.5]]})
    env = InspectionEnv(scn)
    learner = DQNLearner(env.obs_slices.dim, N_ACTIONS, 1, DQNConfig(hidden=(8,)))
    policy = greedy_policy(learner.qnet, rule=rule, scale=PlantScale.of(scn))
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
    rule = GreedyRule(hold=1e6, hold_angle=45.0, direct=1e6)
    moves = _calm_flight(dataclasses.replace(rule, hold_ahead=0.5))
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
    scale = PlantScale.of(run.scenario)
    assert scale.ray_range == 8
    slices = InspectionEnv(run.scenario.final).obs_slices.slices
    obs = np.zeros((1, 2, run.dims["obs_dim"]), dtype=np.float32)
    obs[..., slices["rays"]] = 1.0
    obs[..., slices["occupancy"]] = 0.0
    plain = greedy_policy(run.qnet)
    best = int(plain(obs)[0, 0])
    move = next(a for a in range(N_ACTIONS) if a not in (best, HOVER))
    offset = ((move // 9) - 1, (move // 3) % 3 - 1, move % 3 - 1)
    assert action_of(offset) == move
    obs[..., slices["last_move"]] = offset
    obs[0, 1, slices["rays"].start + move - (move > HOVER)] = 0.5
    held = greedy_policy(run.qnet, rule=GreedyRule(hold=100.0), scale=scale)(obs)
    gated = greedy_policy(run.qnet, rule=GreedyRule(hold=100.0, hold_clear=8.0), scale=scale)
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
    scale = PlantScale.of(run.scenario)
    push = 0.33 / scale.drift_per_wind
    obs, slices = _open_obs(run, (5.0, 0.0, 0.0), (0.0, push, 0.0))
    obs[..., slices["last_move"]] = (1.0, 0.0, 0.0)
    north_east = action_of((1, 1, 0))
    obs[..., slices["rays"].start + north_east - (north_east > HOVER)] = 2.0 / scale.ray_range
    east, south_east = action_of((1, 0, 0)), action_of((1, -1, 0))

    def fly(side: float, x: np.ndarray = obs) -> int:
        return _the_move(run, GreedyRule(hold=1e6, hold_side=side, direct=1e6), x)

    assert fly(0.0) == east
    assert fly(3.0) == south_east
    assert fly(2.0) == east
    calm = obs.copy()
    calm[..., slices["wind"]] = 0.0
    assert fly(3.0, calm) == east
    tables = MoveTables(scale, "cpu")
    clear = tables.clear(torch.from_numpy(obs), 0.0, 3.0)[0, 0]
    assert not clear[east] and clear[south_east] and clear[north_east]
    assert clear[action_of((0, 1, 0))] and clear[action_of((0, -1, 0))]
    assert clear[HOVER]  # hover has no side to look at


def test_a_tie_breaking_policy_needs_the_plants_scale(run_dir):
    with pytest.raises(ValueError, match="scale"):
        greedy_policy(load_run(run_dir).qnet, rule=GreedyRule(direct=0.1))


@pytest.mark.parametrize("key", ["hold_clear", "hold_side"])
def test_a_hold_that_needs_more_cells_than_the_rays_see_is_one_line(run_dir, tmp_path, capsys, key):
    option = "--" + key.replace("_", "-")
    fails_with_one_line(
        ["eval", str(run_dir), "--hold", "0.1", option, "9"],
        capsys,
        f"{option} 9",
        "sensing.ray_range",
    )
    data = yaml.safe_load(TINY.read_text())
    data["training"]["dqn"].update({"hold": 0.04, key: 9.0})
    scenario = tmp_path / "far.yaml"
    scenario.write_text(yaml.safe_dump(data))
    fails_with_one_line(
        ["train", str(scenario), "--out", str(tmp_path / "run")],
        capsys,
        f"training.dqn.{key}",
        "could never apply",
    )
    assert not (tmp_path / "run").exists()


def test_eval_hold_flies_fewer_turns_and_says_so(run_dir, tmp_path):
    """The same run flown plain and with a hold larger than any Q gap: it turns only where its
    last move is masked, so less than the plain greedy flights; metrics.json records the hold."""
    turns = {}
    for hold in ("0", "10"):
        out = tmp_path / f"hold{hold}"
        args = ["eval", str(run_dir), "--episodes", "6", "--hold", hold, "--out", str(out)]
        assert main([*args, "--quiet", "--no-oracle"]) == 0
        data = json.loads((out / "metrics.json").read_text())
        assert data["hold"] == float(hold)
        assert data["hold_clear"] == 0.0
        turns[hold] = data["metrics"]["turns"]["value"]
    assert turns["10"] < turns["0"]


def test_eval_rejects_a_negative_hold(run_dir, capsys):
    fails_with_one_line(["eval", str(run_dir), "--hold", "-1"], capsys, "--hold")


@pytest.mark.parametrize(
    ("dqn", "option"),
    [
        ({"hold": 10.0}, ["--hold", "0"]),
        ({"hold": 10.0, "hold_clear": 8.0}, ["--hold-clear", "0"]),
        ({"direct": 10.0, "hold": 10.0, "hold_angle": 30.0}, ["--direct", "0", "--hold", "0"]),
    ],
    ids=["hold", "hold_clear", "direct"],
)
def test_a_run_trained_with_a_hold_flies_with_it(tmp_path, dqn, option):
    """``dqn.hold`` (and ``hold_clear``, ``direct``, ``hold_angle``) in the scenario: validation
    flies with it, model.pt keeps it, and ``fleet eval`` uses it unless the options say
    otherwise."""
    data = yaml.safe_load(TINY.read_text())
    data["training"]["dqn"].update(dqn)
    scenario = tmp_path / "held.yaml"
    scenario.write_text(yaml.safe_dump(data))
    out = tmp_path / "run"
    assert main(["train", str(scenario), "--steps", "200", "--out", str(out), "--quiet"]) == 0
    run = load_run(out)
    assert run.rule == GreedyRule(**dqn)
    assert main(["eval", str(out), "--episodes", "4", "--quiet", "--no-oracle"]) == 0
    held = json.loads((out / "eval" / "metrics.json").read_text())
    assert GreedyRule(**{k: held[k] for k in GreedyRule().to_json()}) == run.rule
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


def test_validations_can_pick_the_model_by_the_plain_argmax(tmp_path):
    """``training.validate_tie_breaks: false``: the validations fly the plain argmax, so a run
    with a hold keeps the model a run without one keeps (training does not depend on the
    tie-breaks), while a run that validates held flies other validations."""

    def train(name: str, dqn: dict, **training) -> dict:
        data = yaml.safe_load(TINY.read_text())
        data["training"]["dqn"].update(dqn)
        data["training"].update(validate_every=100, validate_episodes=4, **training)
        scenario = tmp_path / f"{name}.yaml"
        scenario.write_text(yaml.safe_dump(data))
        out = tmp_path / name
        assert main(["train", str(scenario), "--steps", "400", "--out", str(out), "--quiet"]) == 0
        return json.loads((out / "summary.json").read_text())

    plain = train("plain", {})
    argmax = train("argmax", {"hold": 10.0}, validate_tie_breaks=False)
    held = train("held", {"hold": 10.0})
    assert len(plain["validations"]) >= 2
    chosen = argmax["model"].pop("chosen_by")
    assert "plain argmax" in chosen and "plain argmax" not in plain["model"].pop("chosen_by")
    assert argmax["model"] == plain["model"]  # the same validations, the same kept model
    assert held["model"]["validation"] != plain["model"]["validation"]
