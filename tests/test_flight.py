"""Macro-moves (``flight.macro_cells``) and spares that land (``targets.spares: land``).

A macro-move is the commanded move repeated cell by cell, each cell a physics step of its own:
these tests fly the same actions through a macro-move env and a one-cell env and ask for the
same positions, battery, wind and rewards, then check where a macro-move stops early and that a
learner discounts it by γ^cells.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import NO_SHAPING, box_spec, make_env, make_scenario

from fleet.algorithms.mixing import TeamNStepAccumulator
from fleet.algorithms.nstep import MAX_MACRO_CELLS, NStepAccumulator
from fleet.envs import CRASH_CODE, HOVER, OUTCOME_CODE, action_of
from fleet.envs.outcomes import FLYING
from fleet.envs.scenario import ScenarioError
from fleet.envs.schema import Flight

EAST = action_of((1, 0, 0))
NORTH_EAST = action_of((1, 1, 0))
GUSTY = {
    "speed_kmh": 20.0,
    "direction_deg": 90.0,
    "gusts": {"sigma_kmh": 6.0, "tau_steps": 5.0},
    "drift_gain": 0.01,
}


def _macro(cells: int, **extra) -> dict:
    return {"macro_cells": cells, **extra}


def test_a_macro_move_is_its_cells_flown_one_by_one():
    """Wind (with gusts), battery and reward of a k-cell move are those of k one-cell steps."""
    far = {"targets": {"points": [[35.5, 20.5, 5.5]]}, "wind": GUSTY}
    one, _, _ = make_env(seed=3, **far)
    macro, _, _ = make_env(seed=3, flight=_macro(4, stop_clearance=0.0), **far)
    summed = 0.0
    for _ in range(4):
        _, rew, _, _, info = one.step({"uav_0": EAST})
        summed += rew["uav_0"]
        assert info["uav_0"]["cells"] == 1
    _, rew, _, _, info = macro.step({"uav_0": EAST})
    assert info["uav_0"]["cells"] == 4
    assert info["uav_0"]["step"] == 4  # the step limit counts cells
    np.testing.assert_array_equal(macro.positions, one.positions)
    assert info["uav_0"]["battery"] == one.agent_info("uav_0")["battery"]
    assert rew["uav_0"] == pytest.approx(summed, abs=1e-12)
    assert len(macro.paths()[0]) == 5  # the start and every cell flown
    np.testing.assert_array_equal(macro.paths()[0], one.paths()[0])
    drift = np.diff(macro.paths()[0], axis=0)[:, 1]
    assert np.ptp(drift) > 0  # the gusts pushed each cell differently


def test_a_macro_move_into_a_wall_crashes_at_the_wall():
    wall = {"fixed": [box_spec((12.5, 5.5, 5.0), (2.0, 10.0, 10.0))]}  # x in [11.5, 13.5]
    env, _, _ = make_env(
        uavs={"positions": [[5.5, 5.5, 5.5]]},
        obstacles=wall,
        flight=_macro(16, stop_clearance=0.0),
        rewards={**NO_SHAPING, "crash": -500.0},
    )
    _, rew, term, _, info = env.step({"uav_0": EAST})
    assert info["uav_0"]["outcome"] == OUTCOME_CODE["crashed"]
    assert info["uav_0"]["crash"] == CRASH_CODE["obstacle"]
    assert term["uav_0"]
    path = env.paths()[0]
    assert info["uav_0"]["cells"] == len(path) - 1 == 6  # x 5.5 -> 11.5: touches at the wall
    assert path[-1][0] == pytest.approx(11.5)
    assert rew["uav_0"] == pytest.approx(-500.0)


def test_a_macro_move_stops_short_of_a_wall_ahead():
    wall = {"fixed": [box_spec((14.5, 5.5, 5.0), (2.0, 10.0, 10.0))]}  # x in [13.5, 15.5]
    env, _, _ = make_env(uavs={"positions": [[5.5, 5.5, 5.5]]}, obstacles=wall, flight=_macro(16))
    _, _, term, _, info = env.step({"uav_0": EAST})
    assert not term["uav_0"]
    assert info["uav_0"]["clearance"] < Flight().stop_clearance
    assert env.positions[0][0] < 13.5 - 0.4  # still clear of the wall
    assert 1 < info["uav_0"]["cells"] < 16


def test_a_macro_move_stops_where_it_would_overshoot_the_goal_axis():
    """Flying north-east to a goal 3 cells east and 20 north: the move stops once x is level
    with the goal, so that the next decision can turn north (the octile path's one turn)."""
    env, _, _ = make_env(
        uavs={"positions": [[5.5, 5.5, 5.5]]},
        targets={"points": [[8.5, 25.5, 5.5]]},
        flight=_macro(10),
    )
    _, _, _, _, info = env.step({"uav_0": NORTH_EAST})
    assert info["uav_0"]["cells"] == 3
    np.testing.assert_allclose(env.positions[0], [8.5, 8.5, 5.5])


def test_a_macro_move_stops_when_two_uavs_close_in():
    """Both fly diagonals towards one target between them: 10 cells apart, 2 closer per cell,
    they stop after 4 cells (2 apart, under 3), before either is level with the target."""
    env, _, _ = make_env(
        uavs={"count": 2, "positions": [[5.5, 10.5, 5.5], [15.5, 10.5, 5.5]]},
        targets={"points": [[10.5, 30.5, 5.5]]},
        flight=_macro(10, stop_clearance=0.0),
    )
    north_west = action_of((-1, 1, 0))
    _, _, term, _, info = env.step({"uav_0": NORTH_EAST, "uav_1": north_west})
    assert info["uav_0"]["cells"] == info["uav_1"]["cells"] == 4
    gap = np.linalg.norm(env.positions[0] - env.positions[1])
    assert gap == pytest.approx(2.0) and gap < Flight().stop_separation
    assert not term["uav_0"] and not term["uav_1"]


def test_a_macro_move_ends_at_the_target():
    env, _, _ = make_env(
        uavs={"positions": [[5.5, 5.5, 5.5]]},
        targets={"points": [[10.5, 5.5, 5.5]]},
        flight=_macro(10),
    )
    _, _, term, _, info = env.step({"uav_0": EAST})
    assert info["uav_0"]["outcome"] == OUTCOME_CODE["reached"] and term["uav_0"]
    assert info["uav_0"]["cells"] == 4  # within 1.5 of x 10.5 after 4 cells


def test_the_same_seed_gives_the_same_macro_episode():
    def episode(seed: int) -> tuple[list, list]:
        env, _, _ = make_env(
            seed=seed,
            uavs={"count": 2, "positions": None, "separation": 3.0},
            targets={"mode": "shared", "count": 3, "points": None},
            obstacles={"random": [{"kind": "buildings", "count": [3, 5]}]},
            wind=GUSTY,
            flight=_macro(5),
        )
        rng = np.random.default_rng(seed)
        rewards = []
        while env.agents:
            acts = {a: int(rng.integers(27)) for a in env.agents}
            rewards.append(env.step(acts)[1])
        return [p.tolist() for p in env.paths()], rewards

    a, b = episode(7), episode(7)
    assert a == b
    assert max(len(p) for p in a[0]) > len(a[1]) + 1  # some moves flew several cells
    assert episode(8)[0] != a[0]


# ---------------------------------------------------------------- the learner's discount
def test_a_k_cell_move_is_discounted_gamma_to_the_k():
    gamma = 0.9
    acc = NStepAccumulator(n_envs=1, n_agents=1, obs_dim=2, n_step=1, gamma=gamma)
    obs = torch.zeros(1, 1, 2)
    out = acc.step(
        obs, torch.zeros(1, 1), torch.full((1, 1), 2.0), obs, *([torch.zeros(1, 1)] * 2),
        torch.ones(1, 1), cells=torch.tensor([4]),
    )  # fmt: skip
    assert out.steps.item() == 4
    assert out.discount.item() == pytest.approx(gamma**4)
    assert out.reward.item() == pytest.approx(2.0)  # the env's sum over its cells


def test_n_macro_moves_sum_their_cells_in_one_window():
    gamma = 0.9
    acc = NStepAccumulator(n_envs=1, n_agents=1, obs_dim=2, n_step=2, gamma=gamma)
    obs, no = torch.zeros(1, 1, 2), torch.zeros(1, 1)
    first = acc.step(obs, no, torch.full((1, 1), 1.0), obs, no, no, torch.ones(1, 1), cells=[3])
    assert len(first) == 0
    out = acc.step(obs, no, torch.full((1, 1), 1.0), obs, no, no, torch.ones(1, 1), cells=[2])
    assert out.steps[0].item() == 5
    assert out.discount[0].item() == pytest.approx(gamma**5)
    assert out.reward[0].item() == pytest.approx(1.0 + gamma**3)


def test_the_team_accumulator_discounts_cells_too():
    """VDN / QMIX windows: the team's transition of a 3-cell move bootstraps with γ^3."""
    acc = TeamNStepAccumulator(n_envs=1, n_agents=2, obs_dim=1, state_dim=2, n_step=1, gamma=0.9)
    obs, no, yes, state = (
        torch.zeros(1, 2, 1),
        torch.zeros(1, 2),
        torch.ones(1, 2),
        torch.ones(1, 2),
    )
    out = acc.step(obs, no, yes, obs, no, no, yes, state, state, cells=[3])
    assert out.agents.steps.tolist() == [[3, 3]]
    assert out.agents.discount[0].tolist() == pytest.approx([0.9**3] * 2)


def test_cells_out_of_range_are_refused():
    acc = NStepAccumulator(n_envs=2, n_agents=1, obs_dim=1, n_step=1, gamma=0.9)
    obs, no, yes = torch.zeros(2, 1, 1), torch.zeros(2, 1), torch.ones(2, 1)
    for bad in ([0, 1], [1], [1, MAX_MACRO_CELLS + 1]):
        with pytest.raises(ValueError, match="cells"):
            acc.step(obs, no, no, obs, no, no, yes, cells=bad)


def test_the_schema_bound_is_the_learners():
    make_scenario(flight=_macro(MAX_MACRO_CELLS))
    with pytest.raises(ScenarioError, match=r"flight\.macro_cells"):
        make_scenario(flight=_macro(MAX_MACRO_CELLS + 1))


# ---------------------------------------------------------------- spares that land
TWO_POINTS = [[25.5, 5.5, 8.5], [25.5, 25.5, 8.5]]


def test_a_spare_lands_and_its_flight_ends_landed():
    env, _, _ = make_env(
        uavs={"count": 3, "positions": [[5.5, 5.5, 8.5], [5.5, 25.5, 8.5], [5.5, 35.5, 8.5]]},
        targets={"mode": "shared", "count": 2, "points": TWO_POINTS, "spares": "land"},
        battery={"capacity": 100.0, "hover": 0.5, "descend": 0.2},
    )
    assert env.assignment.tolist() == [0, 1, -1]  # uav_2 is the spare
    before = env.agent_info("uav_2")["energy"]
    _, _, term, trunc, info = env.step({"uav_0": EAST, "uav_1": EAST, "uav_2": HOVER})
    assert info["uav_2"]["outcome"] == OUTCOME_CODE["landed"] and info["uav_2"]["landed"]
    assert term["uav_2"] and not trunc["uav_2"]
    assert env.agents == ["uav_0", "uav_1"]
    descent = (8.5 - 0.4) * 0.2
    hover = info["uav_2"]["energy"] - before - descent
    assert hover == pytest.approx(0.5)  # its last step's hover, then its descent
    assert info["uav_0"]["outcome"] == info["uav_1"]["outcome"] == 0


def test_a_spare_holds_by_default_until_its_battery_is_empty():
    env, _, _ = make_env(
        uavs={"count": 3, "positions": [[5.5, 5.5, 8.5], [5.5, 25.5, 8.5], [5.5, 35.5, 8.5]]},
        targets={"mode": "shared", "count": 2, "points": TWO_POINTS},
        battery={"capacity": 30.0, "hover": 0.5, "horizontal": 0.6},
    )
    assert env.assignment.tolist() == [0, 1, -1]
    while env.agents:
        env.step({a: HOVER for a in env.agents})
    outcomes = [env.agent_info(a)["outcome"] for a in env.possible_agents]
    assert outcomes == [OUTCOME_CODE["battery"]] * 3


ROOF = box_spec((5.5, 35.5, 3.0), (4.0, 4.0, 6.0))  # x, y in [3.5, 7.5] x [33.5, 37.5], z <= 6
ABOVE_ROOF = [[5.5, 5.5, 8.5], [5.5, 25.5, 8.5], [5.5, 35.5, 8.5]]  # uav_2 over the roof


def _target_offset(env, obs: dict, agent: str) -> np.ndarray:
    """Where ``agent``'s observation says its goal lies, in cells."""
    bounds = np.asarray(env.scenario.world.bounds)
    return obs[agent][env.obs_slices.slices["target_vector"]] * bounds


def test_a_spare_above_a_roof_flies_clear_before_it_lands():
    """The descent is swept with FCL: over the roof uav_2 does not land, its goal becomes the
    nearest spot whose column is clear, and it lands once the column below it is clear."""
    env, obs, _ = make_env(
        uavs={"count": 3, "positions": ABOVE_ROOF},
        obstacles={"fixed": [ROOF]},
        targets={"mode": "shared", "count": 2, "points": TWO_POINTS, "spares": "land"},
    )
    assert env.assignment.tolist() == [0, 1, -1]
    obs, _, term, _, info = env.step({"uav_0": EAST, "uav_1": EAST, "uav_2": HOVER})
    assert info["uav_2"]["outcome"] == 0 and not term["uav_2"]  # did not come down on the roof
    assert "uav_2" in env.agents
    goal = env.positions[2] + _target_offset(env, obs, "uav_2")
    assert np.linalg.norm(goal - env.positions[2]) == pytest.approx(3.0, abs=1e-6)
    clear_of_roof = (goal[0] - 7.5 >= 0.9) or (3.5 - goal[0] >= 0.9)
    clear_of_roof |= (goal[1] - 37.5 >= 0.9) or (33.5 - goal[1] >= 0.9)
    assert clear_of_roof and goal[2] == pytest.approx(8.5)
    flown = 0
    while info["uav_2"]["outcome"] == 0:
        obs, _, _, _, info = env.step({"uav_0": HOVER, "uav_1": HOVER, "uav_2": EAST})
        flown += 1
    assert info["uav_2"]["outcome"] == OUTCOME_CODE["landed"]
    # at x = 7.5 the capsule still touches the roof's edge; at 8.5 it clears it by 0.6
    assert flown == 3 and env.positions[2][0] == pytest.approx(8.5)


def test_a_spare_lands_in_the_middle_of_a_macro_move_as_cell_by_cell():
    """A spare flying a macro-move off a roof lands at the first cell whose column is clear,
    and the move stops there: the cells, positions and landing of one-cell steps (what a
    replay of the record flies)."""
    setup = {
        "uavs": {"count": 3, "positions": ABOVE_ROOF},
        "obstacles": {"fixed": [ROOF]},
        "targets": {"mode": "shared", "count": 2, "points": TWO_POINTS, "spares": "land"},
    }
    actions = {"uav_0": HOVER, "uav_1": HOVER, "uav_2": EAST}
    one, _, _ = make_env(**setup)
    flown = 0
    while "uav_2" in one.agents:
        _, _, _, _, info = one.step(actions)
        flown += 1
    assert info["uav_2"]["outcome"] == OUTCOME_CODE["landed"] and flown == 3
    macro, _, _ = make_env(flight=_macro(8, stop_clearance=0.0), **setup)
    _, _, _, _, info = macro.step(actions)
    assert info["uav_2"]["outcome"] == OUTCOME_CODE["landed"]
    assert info["uav_2"]["cells"] == flown  # not the 8 cells the move asked for
    assert "uav_2" not in macro.agents
    np.testing.assert_array_equal(macro.paths()[2], one.paths()[2])
    assert macro.positions[2][0] == pytest.approx(8.5)


def test_a_spare_with_nowhere_clear_to_land_is_a_landing_crash():
    """A roof over the whole floor (the UAVs fly above it): no column is clear, so the spare's
    flight ends as a ``landing`` crash, with the crash penalty, not as a landing."""
    floor = box_spec((20.0, 20.0, 2.0), (40.0, 40.0, 4.0))
    env, _, _ = make_env(
        uavs={"count": 3, "positions": ABOVE_ROOF},
        obstacles={"fixed": [floor]},
        targets={"mode": "shared", "count": 2, "points": TWO_POINTS, "spares": "land"},
        rewards=NO_SHAPING | {"crash": -77.0, "step": 0.0, "energy": 0.0},
    )
    _, rew, term, _, info = env.step({"uav_0": HOVER, "uav_1": HOVER, "uav_2": HOVER})
    assert info["uav_2"]["outcome"] == OUTCOME_CODE["crashed"] and term["uav_2"]
    assert info["uav_2"]["crash"] == CRASH_CODE["landing"]
    assert rew["uav_2"] == pytest.approx(-77.0)
    assert env.agents == ["uav_0", "uav_1"]


def test_landed_counts_as_success_in_the_rates(tmp_path):
    from fleet.collect import episode_record, flight_rates

    env, _, _ = make_env(
        uavs={"count": 3, "positions": [[5.5, 5.5, 8.5], [5.5, 25.5, 8.5], [5.5, 35.5, 8.5]]},
        targets={"mode": "shared", "count": 2, "points": [[7.5, 5.5, 8.5], [15.5, 25.5, 8.5]]}
        | {"spares": "land"},
    )
    steps = 0
    while env.agents:
        env.step({a: EAST for a in env.agents})
        steps += 1
    record = episode_record(env, np.zeros(3), steps)
    # uav_2 lands at once (a spare from the start), uav_0 once it inspected the near point
    assert record.outcomes == ["landed", "reached", "landed"]
    assert record.inspected == 2
    rates = flight_rates([record])
    assert rates["landed_rate"] == pytest.approx(2 / 3)
    assert rates["reached_rate"] == pytest.approx(1 / 3)
    assert rates["battery_rate"] == 0.0 and rates["success_rate"] == 1.0


# ---------------------------------------------------------------- the policy options and tools
def test_tie_breaks_option_flies_the_old_rules_and_an_option_wins():
    from fleet.settings import TIE_BREAKS, GreedyRule, eval_rule

    plain = GreedyRule()
    assert eval_rule(plain, {"tie_breaks": True}) == TIE_BREAKS
    assert eval_rule(plain, {"tie_breaks": True, "direct_q": 0.5}).direct_q == 0.5
    assert eval_rule(TIE_BREAKS, {"plain_argmax": True, "tie_breaks": True}).is_plain
    assert eval_rule(plain, {}).is_plain


def test_failures_table_says_where_a_failed_flight_ended():
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "failures.py"
    spec = importlib.util.spec_from_file_location("failures", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    wall = {  # as env.scene() writes a box
        "shape": "box", "center": [20.5, 10.5, 5.0], "sizes": [2.0, 10.0, 10.0], "yaw": 0.0,
        "kind": "building",
    }  # fmt: skip
    uav = {"outcome": "battery", "crash": None, "energy": 240.0}
    export = {  # a trajectory export, as fleet.trajectory validates it
        "format": "fleet-trajectories",
        "version": 1,
        "episodes": [
            {
                "episode": 0,
                "seed": 7,
                "steps": 1,
                "scene": {
                    "bounds": [40.0, 20.0, 10.0],
                    "obstacles": [wall],
                    "targets": [{"position": [30.5, 10.5, 5.0]}],
                },
                "uavs": [
                    {
                        **uav,
                        "agent": "uav_0",
                        "positions": [[5.5, 10.5, 5.0], [17.5, 10.5, 5.0]],
                        "assigned": [0, 0],
                    },
                    {
                        **uav,
                        "agent": "uav_1",
                        "outcome": "reached",
                        "positions": [[5.5, 1.5, 5.0]],
                        "assigned": [0],
                    },
                ],
            }
        ],
    }
    (row,) = mod.failures(export, capacity=250.0)
    assert row["outcome"] == "battery" and row["battery_left"] == pytest.approx(10.0)
    assert row["to_target"] == pytest.approx(13.0) and row["behind"]
    assert row["nearest"] == "building" and row["nearest_d"] == pytest.approx(2.0)


def _beside_a_wall_in_a_crosswind(stop_drift: bool, asynchronous: bool = False):
    """Flying east along a wall north of the UAV (y in [8, 10]), in a wind blowing north that
    drifts it about 0.28 cells per cell towards the wall: nothing lies ahead of the move.
    Returns the env, whether the flight ended and the info of the move's last cell."""
    wall = {"fixed": [box_spec((20.0, 9.0, 5.0), (36.0, 2.0, 10.0))]}  # x in [2, 38]
    crosswind = {"speed_kmh": 30.0, "speed_jitter_kmh": 0.0, "direction_deg": 90.0}
    crosswind["gusts"] = {"sigma_kmh": 0.0, "tau_steps": 20.0}
    env, _, _ = make_env(
        uavs={"positions": [[2.5, 3.5, 5.5]]},
        targets={"points": [[38.5, 1.5, 5.5]]},
        obstacles=wall,
        wind=crosswind,
        flight=_macro(20, stop_drift=stop_drift, asynchronous=asynchronous),
    )
    _, _, term, _, info = env.step({"uav_0": EAST})
    cells = info["uav_0"]["cells"]  # asynchronous: 1 per env step
    while asynchronous and not (term["uav_0"] or info["uav_0"]["decides"]):
        _, _, term, _, info = env.step({"uav_0": HOVER})  # ignored: the move flies on
        cells += 1
    return env, term["uav_0"], {**info["uav_0"], "cells": cells}


@pytest.mark.parametrize("asynchronous", [False, True], ids=["synchronous", "asynchronous"])
def test_a_macro_move_beside_a_wall_drifts_into_it_unless_it_stops_on_drift(asynchronous):
    _, ended, info = _beside_a_wall_in_a_crosswind(False, asynchronous)
    assert ended and info["crash"] == CRASH_CODE["obstacle"]  # nothing ahead: it flew on
    assert info["cells"] == 15
    env, ended, info = _beside_a_wall_in_a_crosswind(True, asynchronous)
    assert not ended and info["outcome"] == FLYING
    assert 1 < info["cells"] < 20
    assert info["clearance"] < Flight().stop_clearance  # stopped where the drift closed in
    assert env.positions[0][1] + 0.4 < 8.0  # still clear of the wall
