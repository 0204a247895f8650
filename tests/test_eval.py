"""``fleet eval``: the table, the export, the oracle, and bad input.

Runs use ``tests/data/runs_tiny.yaml`` (30 x 30 x 12, two UAVs, three shared points, 30-step
episodes, a 32-32 Q-network); one 300-step run is trained for the whole module.
"""

from __future__ import annotations

import heapq
import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import fails_with_one_line

from fleet.cli import main
from fleet.collect import Collector
from fleet.envs import ACTION_OFFSETS, N_ACTIONS, OUTCOMES, InspectionEnv, outcome_name
from fleet.envs import geometry as geo
from fleet.envs.collision import CollisionWorld
from fleet.envs.kinematics import octile
from fleet.envs.scenario import load_scenario
from fleet.evaluate import METRICS, bootstrap_ratio, eval_seed, evaluate
from fleet.oracle import Lattice, Oracle, count_turns
from fleet.runs import load_run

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
@pytest.mark.slow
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
    split += m["crash_landing_rate"]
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


@pytest.mark.slow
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


# ---------------------------------------------------------------------- export
@pytest.mark.slow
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


def test_the_point_ratios_set_a_leg_beside_the_oracle_to_the_point_it_flew_to(tmp_path):
    """One UAV flies straight to the far one of two points: against the nearest point its leg is
    2.2 times the oracle's; against the point it reached it is exactly the oracle's."""
    path = _write_scenario(
        tmp_path / "two_points.yaml",
        obstacles={"fixed": [], "random": []},
        uavs={"count": 1, "start": {"low": [15.5, 15.5, 5.5], "high": [15.5, 15.5, 5.5]}},
        targets={
            "mode": "shared",
            "count": 2,
            "points": [[21.5, 15.5, 5.5], [3.5, 15.5, 5.5]],  # 6 cells east, 12 cells west
            "region": {"low": [2.0, 2.0, 2.0], "high": [28.0, 28.0, 10.0]},
            "radius": 1.0,
            "clearance": 0.0,
            "min_start_distance": 0.0,
        },
        wind={"speed_kmh": 0.0, "gusts": {"sigma_kmh": 0.0, "tau_steps": 20.0}},
    )
    west = int(np.flatnonzero((ACTION_OFFSETS == (-1, 0, 0)).all(axis=1))[0])
    result = evaluate(
        lambda obs: np.full(obs.shape[:2], west), load_scenario(path), 2, 0, 1, oracle=True
    )
    for ep in result.episodes:
        (fl,) = ep.flights
        assert fl.first_leg_length == pytest.approx(11.0)  # into the west point's radius
        assert fl.oracle_length == pytest.approx(5.0)  # into the east point's
        assert fl.point_oracle_length == pytest.approx(11.0)
    m = result.metrics()
    assert m["length_ratio"].value == pytest.approx(2.2)
    assert m["point_length_ratio"].value == pytest.approx(1.0)
    assert m["point_turns_ratio"].value is None  # no turns on either side: 0 / 0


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


def test_oracle_heuristic_filled_on_demand_is_the_octile_bound_at_every_node():
    """A* asks for the heuristic node by node and gets it a block at a time; at every node, in
    any order, it is max(min over targets of octile(node - target) - rho, 0), where rho is the
    largest octile distance from a target to one of its goal nodes."""
    env = InspectionEnv(load_scenario("scenarios/fleet_inspection.yaml"))
    env.reset(seed=3)
    layout, scn = env.layout, env.scenario
    lat = Lattice(layout.obstacles, scn.world.bounds, scn.uavs.radius, 1.0, layout.starts[0])
    goal, h = lat.goals(layout.targets, scn.targets.radius)
    nodes = np.stack(np.meshgrid(*lat.axes, indexing="ij"), axis=-1)  # (X, Y, Z, 3)
    flat = (np.indices(lat.shape) + 1).reshape(3, -1).T @ np.array(lat.strides)
    order = np.random.default_rng(0).permutation(flat.size)
    got = np.empty(flat.size)
    got[order] = [h[int(f)] for f in flat[order]]
    usable = np.frombuffer(lat.level, dtype=np.uint8)[flat].reshape(lat.shape) > 0
    d = nodes[None] - layout.targets[:, None, None, None]  # (K, X, Y, Z, 3)
    near = (np.linalg.norm(d, axis=-1) <= scn.targets.radius) & usable
    assert near.any(axis=(1, 2, 3)).all()
    dist = octile(d)
    rho = np.array([dist[k][near[k]].max() for k in range(len(dist))])
    want = np.maximum(dist - rho[:, None, None, None], 0.0).min(axis=0)
    np.testing.assert_array_equal(got.reshape(lat.shape), want)
    marks = np.asarray(goal)[flat].reshape(lat.shape)
    first = np.where(near.any(axis=0), near.argmax(axis=0) + 1, 0)  # the lowest target wins
    np.testing.assert_array_equal(marks, first)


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


@pytest.mark.slow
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
