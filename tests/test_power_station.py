"""The plant-scale scenario, ``scenarios/power_station.yaml``: 24 UAVs share 96 points on a
200 x 200 x 40 station. Allocation at that size, the battery that makes it matter, and a
scaled-down copy that learns. (PettingZoo's ``parallel_api_test``, TorchRL's
``check_env_specs`` and the other per-scenario tests run on it with every shipped scenario.)"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from conftest import SCENARIO_DIR
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial.distance import cdist

from fleet.cli import main
from fleet.envs import ACTION_OFFSETS, HOVER, N_ACTIONS, InspectionEnv
from fleet.envs.allocation import SPARE, matching
from fleet.envs.battery import step_energy
from fleet.envs.scenario import load_scenario
from fleet.evaluate import evaluate
from fleet.policy import action_mask

STATION = SCENARIO_DIR / "power_station.yaml"


def test_the_station_is_plant_scale():
    scn = load_scenario(STATION)
    assert tuple(scn.world.bounds) == (200, 200, 40)
    assert scn.n_agents == 24 and scn.targets.count == 96
    assert scn.targets.mode == "shared" and scn.targets.assignment == "matching"
    assert scn.targets.spares == "land"
    assert len(scn.curriculum.stages) >= 2 and scn.training["steps"] > 0
    kinds = {o.shape for o in scn.obstacles.fixed}
    assert {"box", "cylinder", "capsule"} <= kinds  # halls, chimneys and towers, lines


def _cells_on_one_battery(scn) -> float:
    """The most cells a full battery flies, in still air, on its cheapest move per cell."""
    moves = ACTION_OFFSETS[np.arange(N_ACTIONS) != HOVER] * scn.uavs.step
    energy = step_energy(moves, np.zeros_like(moves), scn.battery)
    return scn.battery.capacity / float((energy / np.linalg.norm(moves, axis=1)).min())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_uav_can_inspect_every_point_alone(seed):
    """A tour through all 96 points is at least as long as their minimum spanning tree, and
    that is longer than a full battery flies: the fleet must share them."""
    env = InspectionEnv(STATION)
    env.reset(seed=seed)
    points = env._st.layout.targets
    tree = minimum_spanning_tree(cdist(points, points)).sum()
    reach = _cells_on_one_battery(env.scenario)
    assert tree > reach, (tree, reach)


def test_matching_at_96_points_gives_distinct_points_while_enough_are_left():
    rng = np.random.default_rng(0)
    for left_count in (96, 40, 24, 10, 1):
        d2 = rng.uniform(0, 200**2, (24, 96))
        left = np.sort(rng.choice(96, size=left_count, replace=False))
        got = matching(d2, left, np.ones(24, bool), np.full(24, -1))
        aimed = got[got != SPARE]
        assert len(set(aimed.tolist())) == len(aimed) == min(24, left_count)
        assert set(aimed.tolist()) <= set(left.tolist())


def _towards_goals(env: InspectionEnv, obs: dict, mask) -> dict[str, int]:
    """Each flying UAV's unblocked move that ends nearest its point (hover when none helps)."""
    agents = list(obs)
    blocked = mask.blocked(torch.from_numpy(np.stack([obs[a] for a in agents])), N_ACTIONS)
    out = {}
    for row, agent in enumerate(agents):
        i = env.possible_agents.index(agent)
        ends = env.positions[i] + ACTION_OFFSETS * env.scenario.uavs.step
        d = np.linalg.norm(ends - env._st.goal[i], axis=1)
        d[blocked[row].numpy()] = np.inf
        out[agent] = int(np.argmin(d))
    return out


def test_the_station_reallocates_after_each_inspection():
    """24 UAVs flown straight at their points: at the start each has its own point; after each
    step that inspects a point, no UAV is sent to an inspected point, no two share one, and
    the UAV that inspected flies on to a new one."""
    env = InspectionEnv(STATION)
    obs, _ = env.reset(seed=0)
    mask = action_mask(env.scenario, env.obs_slices).configured(True, 1.5)
    assert sorted(env.assignment.tolist()) == sorted(set(env.assignment.tolist()))
    assert (env.assignment >= 0).all()
    inspections = 0
    counts = dict.fromkeys(env.agents, 0)  # points each UAV has inspected so far
    for _ in range(200):
        before = env.assignment.copy()
        obs, _, _, _, infos = env.step(_towards_goals(env, obs, mask))
        done = [a for a, info in infos.items() if info["inspected"] > counts[a]]
        counts.update({a: info["inspected"] for a, info in infos.items()})
        if not done:
            continue
        inspections += len(done)
        flying = [env.possible_agents.index(a) for a in env.agents]
        aimed = env.assignment[flying]
        aimed = aimed[aimed != SPARE]
        assert len(set(aimed.tolist())) == len(aimed)
        assert not env.inspected[aimed].any()
        for agent in done:
            i = env.possible_agents.index(agent)
            if agent in env.agents:
                assert env.assignment[i] != before[i]
        if inspections >= 5:
            break
    assert inspections >= 5


def _small_copy(tmp_path: Path, n: int, steps: int) -> Path:
    """power_station with n UAVs and 4 n points, its open stage only, a short budget."""
    data = yaml.safe_load(STATION.read_text())
    data["uavs"]["count"] = n
    data["targets"]["count"] = 4 * n
    data["curriculum"]["stages"] = data["curriculum"]["stages"][:1]
    data["training"].update(steps=steps, eval_episodes=20, validate_every=10**9)
    # the 1.5-cell teammate mask the bar below was measured with: at 4 UAVs the station's 2.0
    # (a 24-UAV fleet's setting) learns more slowly in so short a budget (48 % of the points)
    data["training"]["dqn"].update(
        batch_size=264 // n, learning_starts=500, eps_anneal_steps=steps // 2, mask_teammates=1.5
    )
    path = tmp_path / "station_small.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.slow
def test_a_scaled_down_station_learns_to_inspect(tmp_path):
    """4 UAVs, 16 points on the 200 x 200 x 40 station, 6,000 env steps (about 40 s): the
    greedy fleet inspects most points where a random one inspects almost none, and the
    episodes inspect more as training goes on. (Measured: 74 % of the points after 6,000
    steps; 19 %, 25 %, 44 % in the first episodes.)"""
    path = _small_copy(tmp_path, 4, 6000)
    scn = load_scenario(path)
    rng = np.random.default_rng(0)
    random_policy = lambda obs: rng.integers(0, N_ACTIONS, size=obs.shape[:2])  # noqa: E731
    baseline = evaluate(random_policy, scn.final, 20, seed=0).rates()

    out = tmp_path / "run"
    assert main(["train", str(path), "--out", str(out), "--quiet"]) == 0
    trained = json.loads((out / "summary.json").read_text())["eval"]
    assert baseline["inspected_rate"] <= 0.1, baseline
    assert trained["inspected_rate"] >= 0.5, trained
    assert trained["crashed_rate"] <= max(baseline["crashed_rate"], 0.1), (trained, baseline)
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    half = len(rows) // 2
    assert half >= 4
    early = np.mean([r["success"] for r in rows[:half]])
    late = np.mean([r["success"] for r in rows[half:]])
    assert late > early + 0.2, (early, late)


def test_the_scaling_benchmark_plant_has_four_points_per_uav():
    """benchmarks/scaling.py flies the station at N UAVs and 4 N points: the env it builds
    has them, at the smallest and largest N of its table."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "scaling.py"
    spec = importlib.util.spec_from_file_location("scaling", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for n in (min(module.SIZES), max(module.SIZES)):
        env = InspectionEnv(module.plant(n))
        env.reset(seed=0)
        assert len(env.agents) == n and len(env._st.layout.targets) == 4 * n
    dqn = module.dqn_for(64, joint=False)
    assert dqn["batch_size"] * 64 == pytest.approx(264, abs=64)
