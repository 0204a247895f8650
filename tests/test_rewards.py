"""The reward terms and the ending rules, on hand-made arrays (no env in the loop).

:class:`fleet.envs.rewards.StepReward` and the rules of :mod:`fleet.envs.outcomes` take plain
arrays, so every value here is worked out by hand and compared exactly (the constants are
binary fractions: no rounding anywhere).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import NO_SHAPING, box_spec, make_env, make_scenario

import fleet.envs
from fleet.envs import HOVER, action_of, outcomes
from fleet.envs.collision import CollisionWorld
from fleet.envs.kinematics import octile
from fleet.envs.outcomes import CRASH_CODE, CRASHED, EMPTY, FLYING, REACHED, TIMEOUT
from fleet.envs.rewards import StepReward
from fleet.oracle import count_turns

EAST = action_of((1, 0, 0))
#: every shaping constant a binary fraction, every end bonus distinct
SETTINGS = {
    "climb_weight": -0.5,
    "target_weight": 2.0,
    "idle": -1.0,
    "step": -0.25,
    "reach": 100.0,
    "crash": -64.0,
    "battery_empty": -32.0,
    "timeout": -16.0,
}


def _reward(**settings) -> StepReward:
    scn = make_scenario(rewards={**SETTINGS, **settings}, targets={"radius": 1.5})
    return StepReward(scn.rewards, scn.targets.radius)


def _terms(n: int = 2, **over) -> dict:
    """A step of ``n`` acting UAVs: one step closer to the goal, 3 cells below it, east."""
    terms = {
        "d_old": np.full(n, 5.0),
        "d_new": np.full(n, 4.0),
        "z": np.full(n, 2.0),
        "z_goal": np.full(n, 5.0),
        "actions": np.full(n, EAST),
        "used": np.full(n, 1.0),
        "acting": np.ones(n, dtype=bool),
    }
    return {**terms, **over}


#: _terms' shaping: -0.5 * 3 + 2 * (5 - 4) - 0.25 (step), no idle, no energy
SHAPED = -0.5 * 3 + 2.0 * 1.0 - 0.25


def _state(n: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fresh ``inspected`` (K,), ``inspected_by`` (N,) and ``outcome`` (N,) arrays."""
    return (np.zeros(k, dtype=bool), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64))


# ---------------------------------------------------------------- shaping
def test_shaping_terms_add_up_exactly():
    reward = _reward(energy=-0.5)
    r = reward(
        **_terms(
            d_old=np.array([5.0, 3.0]),
            d_new=np.array([4.0, 3.0]),
            z=np.array([2.0, 5.0]),
            actions=np.array([EAST, HOVER]),
            used=np.array([1.0, 0.5]),
        )
    )
    # climb + progress + step + idle + energy
    assert r.tolist() == [-1.5 + 2.0 - 0.25 + 0.0 - 0.5, 0.0 + 0.0 - 0.25 - 1.0 - 0.25]


def test_turn_cost_is_paid_where_the_move_changed():
    reward = _reward(turn=-0.5)
    turned = np.array([True, False, True])
    r = reward(**_terms(3, turned=turned))
    assert r.tolist() == [SHAPED - 0.5, SHAPED, SHAPED - 0.5]
    assert reward(**_terms(3)).tolist() == [SHAPED] * 3  # None: no turn this step
    assert _reward().settings.turn == 0.0  # off by default: the paper has no such term


def test_turn_cost_in_the_env_first_move_free_each_change_paid():
    north = action_of((0, 1, 0))
    flight = [EAST, EAST, north, north, EAST, HOVER, HOVER, EAST]
    paid = [0, 0, 1, 0, 1, 1, 0, 1]  # hover counts as a move of its own, as in count_turns
    rewards = {}
    for turn in (0.0, -0.25):
        env, _, _ = make_env(rewards={**SETTINGS, "turn": turn})
        rewards[turn] = [env.step({"uav_0": a})[1]["uav_0"] for a in flight]
    diff = np.array(rewards[-0.25]) - np.array(rewards[0.0])
    assert diff.tolist() == [-0.25 * p for p in paid]
    assert sum(paid) == count_turns(np.array(flight))  # what `fleet eval` reports as turns


def test_length_cost_is_per_cell_of_the_commanded_move():
    reward = _reward(length=-0.5)
    moves = [EAST, action_of((1, 1, 0)), action_of((1, 1, 1)), HOVER]
    r = reward(**_terms(4, actions=np.array(moves)))
    cells = [1.0, 2**0.5, 3**0.5, 0.0]
    expected = [SHAPED - 0.5 * c for c in cells]
    expected[3] -= 1.0  # hovering is idle, and flies no cell
    assert np.allclose(r, expected, rtol=0, atol=1e-12)
    scn = make_scenario(rewards={**SETTINGS, "length": -0.5}, uavs={"step": 2.0})
    doubled = StepReward(scn.rewards, scn.targets.radius, scn.uavs.step)
    assert doubled(**_terms(1))[0] == SHAPED - 0.5 * 2.0  # cells: uavs.step per axis move


def test_length_cost_in_the_env_counts_uavs_step():
    diagonal = action_of((1, 1, 0))
    r = {}
    for length in (0.0, -0.5):
        env, _, _ = make_env(rewards={**SETTINGS, "length": length}, uavs={"step": 2.0})
        r[length] = env.step({"uav_0": diagonal})[1]["uav_0"]
    assert r[-0.5] - r[0.0] == pytest.approx(-0.5 * 2.0 * 2**0.5, abs=1e-12)


def test_octile_distance_pays_a_move_along_a_shortest_flight_its_length():
    """``distance: octile``: progress is measured on the UAV's move lattice. Towards a goal
    30 east and 30 north, the diagonal gains its full length √2; an east move gains only
    √2 − 1 (the straight line would pay it 0.70); the reward is the difference of octile
    distances of the positions the env reports."""
    rewards = {**NO_SHAPING, "target_weight": 1.0, "distance": "octile"}
    env, _, _ = make_env(rewards=rewards)  # at (5.5, 5.5, 5.5), goal (35.5, 35.5, 5.5)
    goal = np.array([35.5, 35.5, 5.5])
    assert env.step({"uav_0": action_of((1, 1, 0))})[1]["uav_0"] == pytest.approx(2**0.5)
    assert env.step({"uav_0": EAST})[1]["uav_0"] == pytest.approx(2**0.5 - 1)
    for a in (action_of((0, 1, 1)), action_of((-1, 0, 0)), HOVER):
        before = env.positions[0]
        r = env.step({"uav_0": a})[1]["uav_0"]
        after = env.positions[0]
        assert r == pytest.approx(float(octile(goal - before) - octile(goal - after)))


def test_proximity_scaling_multiplies_progress_by_d0_over_d_capped():
    reward = _reward(proximity_scaling=True, proximity_cap=4.0, climb_weight=0.0, step=0.0)
    r = reward(
        **_terms(
            3,
            d_start=np.array([8.0, 64.0, 8.0]),
            d_new=np.array([4.0, 4.0, 1.0]),
            d_old=np.array([5.0, 5.0, 2.0]),
        )
    )
    # d0 / d = 2; 16, capped at 4; d below the target radius counts as 1.5: 8 / 1.5, capped
    assert r.tolist() == [2.0 * 2.0, 2.0 * 4.0, 2.0 * 4.0]


def test_crowding_counts_teammates_within_the_separation_radius():
    reward = _reward(separation=-2.0, separation_radius=4.0)
    pos = np.array([[5.0, 5.0, 5.0], [7.0, 5.0, 5.0], [30.0, 5.0, 5.0], [6.0, 5.0, 5.0]])
    rows = np.array([0, 1, 2])  # uav_3 no longer flies: it crowds no one
    crowding = reward.crowding(pos, rows)
    assert crowding.tolist() == [0.5, 0.5, 0.0, 0.0]  # 1 - 2 / 4 for the pair
    r = reward(**_terms(4, crowding=crowding))
    assert r.tolist() == [SHAPED - 1.0, SHAPED - 1.0, SHAPED, SHAPED]


def test_crowding_is_off_without_separation_or_teammates():
    pos = np.array([[5.0, 5.0, 5.0], [6.0, 5.0, 5.0]])
    assert _reward(separation=0.0).crowding(pos, np.array([0, 1])) is None
    assert _reward(separation=-2.0).crowding(pos, np.array([1])) is None


def test_finished_uavs_get_nothing_not_even_the_team_mean():
    reward = _reward(team=True)
    acting = np.array([True, False, True])
    r = reward(
        **_terms(
            3, acting=acting, live_factor=acting.astype(float), d_new=np.array([4.0, 4.0, 5.0])
        )
    )
    mean = (SHAPED + (SHAPED - 2.0)) / 2  # uav_2 made no progress
    assert r.tolist() == [mean, 0.0, mean]


def test_team_reward_is_the_mean_of_the_acting_uavs_with_their_bonuses():
    reward = _reward(team=True)
    r = reward(**_terms(2, paid=[0], ends=np.array([REACHED, CRASHED])))
    assert r.tolist() == [SHAPED + 50.0 - 32.0] * 2  # (reach 100 + crash -64) / 2


# ---------------------------------------------------------------- arrivals
def test_shared_target_is_paid_once_to_the_nearest_uav():
    inspected, by, outcome = _state(3, 2)
    dist2 = np.array([[1.0, 400.0], [0.25, 400.0], [2.0, 400.0]])  # all within 1.5 of target 0
    flying = np.ones(3, dtype=bool)
    paid = outcomes.arrivals(dist2, np.array(2.25), flying, True, False, inspected, by, outcome)
    assert paid == [1]
    assert inspected.tolist() == [True, False] and by.tolist() == [0, 1, 0]
    assert outcome.tolist() == [FLYING] * 3  # shared mode: the flights go on
    r = _reward()(**_terms(3, paid=paid))
    assert r.tolist() == [SHAPED, SHAPED + 100.0, SHAPED]
    # the next step, still within reach: nothing new is paid
    again = outcomes.arrivals(dist2, np.array(2.25), flying, True, False, inspected, by, outcome)
    assert again == [] and by.tolist() == [0, 1, 0]
    assert _reward()(**_terms(3, paid=again)).tolist() == [SHAPED] * 3


def test_one_uav_reaching_two_shared_targets_is_paid_twice():
    inspected, by, outcome = _state(1, 2)
    dist2 = np.array([[1.0, 2.0]])
    paid = outcomes.arrivals(
        dist2, np.array(2.25), np.ones(1, bool), True, False, inspected, by, outcome
    )
    assert paid == [0, 0] and by.tolist() == [2]
    assert _reward()(**_terms(1, paid=paid)).tolist() == [SHAPED + 200.0]


def test_common_target_every_uav_within_reach_reaches_it():
    inspected, by, outcome = _state(3, 1)
    dist2 = np.array([[1.0], [9.0], [2.0]])
    flying = np.array([True, True, False])  # uav_2 crashed this step: it reaches nothing
    paid = outcomes.arrivals(dist2, np.array(2.25), flying, False, True, inspected, by, outcome)
    assert paid == [0]
    assert outcome.tolist() == [REACHED, FLYING, FLYING] and by.tolist() == [1, 0, 0]


def test_no_uav_within_reach_is_none():
    inspected, by, outcome = _state(2, 1)
    dist2 = np.array([[9.0], [16.0]])
    assert (
        outcomes.arrivals(
            dist2, np.array(2.25), np.ones(2, bool), True, True, inspected, by, outcome
        )
        is None
    )
    assert not inspected.any()


# ---------------------------------------------------------------- flights end
def _end(
    crash_now=(0, 0),
    empty=(False, False),
    acting=(True, True),
    outcome=(0, 0),
    all_inspected=False,
    timed_out=False,
):
    out, crash = np.array(outcome, dtype=np.int64), np.zeros(len(acting), dtype=np.int64)
    ended = outcomes.flights_end(
        out, crash, np.array(acting), np.array(crash_now), np.array(empty), all_inspected, timed_out
    )
    return out, crash, ended


def test_a_crash_ends_the_flight_with_the_crash_penalty():
    out, crash, ended = _end(crash_now=(CRASH_CODE["uav"], 0))
    assert out.tolist() == [CRASHED, FLYING] and crash.tolist() == [CRASH_CODE["uav"], 0]
    assert ended.tolist() == [True, False]
    r = _reward()(**_terms(2, ends=out * ended))
    assert r.tolist() == [SHAPED - 64.0, SHAPED]
    assert outcomes.terminated(CRASHED) and not outcomes.truncated(CRASHED)


def test_an_empty_battery_ends_the_flight_as_battery():
    out, crash, ended = _end(empty=(False, True))
    assert out.tolist() == [FLYING, EMPTY] and ended.tolist() == [False, True]
    assert crash.tolist() == [0, 0]
    assert outcomes.outcome_name(out[1]) == "battery"
    assert _reward()(**_terms(2, ends=out * ended)).tolist() == [SHAPED, SHAPED - 32.0]
    assert outcomes.terminated(EMPTY)


def test_the_step_limit_truncates_and_does_not_terminate():
    out, _, ended = _end(timed_out=True)
    assert out.tolist() == [TIMEOUT, TIMEOUT] and ended.all()
    assert _reward()(**_terms(2, ends=out * ended)).tolist() == [SHAPED - 16.0] * 2
    assert outcomes.truncated(TIMEOUT) and not outcomes.terminated(TIMEOUT)
    assert not outcomes.terminated(FLYING) and not outcomes.truncated(FLYING)


def test_first_rule_wins_crash_then_reached_then_battery_then_timeout():
    # a crash beats an empty battery and the step limit
    out, _, _ = _end(crash_now=(CRASH_CODE["ground"], 0), empty=(True, True), timed_out=True)
    assert out.tolist() == [CRASHED, EMPTY]
    # the fleet inspected the last point: the flights still going reach, even on empty
    out, _, _ = _end(
        crash_now=(CRASH_CODE["obstacle"], 0),
        empty=(True, True),
        all_inspected=True,
        timed_out=True,
    )
    assert out.tolist() == [CRASHED, REACHED]
    # common mode's reached (set by the arrival this step) stands
    out, crash, _ = _end(
        outcome=(REACHED, 0), crash_now=(CRASH_CODE["uav"], 0), empty=(True, False)
    )
    assert out.tolist() == [REACHED, FLYING] and crash.tolist() == [0, 0]


def test_flights_that_had_ended_stay_as_they_were():
    out, crash, ended = _end(
        acting=(False, True),
        outcome=(EMPTY, 0),
        crash_now=(CRASH_CODE["ground"], 0),
        timed_out=True,
    )
    assert out.tolist() == [EMPTY, TIMEOUT] and ended.tolist() == [False, True]
    assert crash.tolist() == [0, 0]  # a finished UAV's crash code is not touched


# ---------------------------------------------------------------- crash kinds
def _world(n: int = 3, **overrides) -> CollisionWorld:
    env, _, _ = make_env(**overrides)
    layout = env.layout
    return CollisionWorld(layout.obstacles, n, env.scenario.uavs.radius, layout.grid)


def test_crash_kinds_at_the_world_edge_ground_first():
    low, high = np.array(0.4), np.array([39.6, 39.6, 19.6])
    old = np.array([[1.5, 5.5, 1.5], [10.5, 5.5, 0.5], [20.5, 20.5, 5.5]])
    new = np.array([[0.3, 5.5, 0.3], [10.5, 5.5, 0.3], [20.5, 20.5, 6.5]])
    acting = np.ones(3, dtype=bool)
    kind, inside = outcomes.crashes(old, new, acting, True, low, high, _world(), True)
    assert not inside
    assert kind.tolist() == [CRASH_CODE["ground"], CRASH_CODE["ground"], 0]
    new[0, 2] = 1.5  # only out on x now
    kind, _ = outcomes.crashes(old, new, acting, True, low, high, _world(), True)
    assert kind.tolist() == [CRASH_CODE["out_of_bounds"], CRASH_CODE["ground"], 0]


def test_crash_kinds_ignore_finished_uavs_and_calm_steps():
    low, high = np.array(0.4), np.array([39.6, 39.6, 19.6])
    old = np.array([[0.3, 5.5, 5.5], [10.5, 5.5, 5.5], [20.5, 20.5, 5.5]])  # uav_0 ended out
    new = old + np.array([0.0, 1.0, 0.0])
    acting = np.array([False, True, True])
    kind, inside = outcomes.crashes(old, new, acting, False, low, high, _world(), True)
    assert kind is None and inside


@pytest.mark.parametrize("mutual", [True, False])
def test_crash_kinds_uav_before_obstacle(mutual: bool):
    world = _world(obstacles={"fixed": [box_spec((25.0, 10.5, 5.0), (2.0, 6.0, 10.0))]})
    low, high = np.array(0.4), np.array([39.6, 39.6, 19.6])
    # uav_0 and uav_1 meet at (10.5, 10.5); uav_2 flies into the wall at x = 24 (radius 0.4)
    old = np.array([[9.5, 10.5, 5.5], [11.5, 10.5, 5.5], [22.5, 10.5, 5.5]])
    new = np.array([[10.5, 10.5, 5.5], [10.5, 10.5, 5.5], [24.5, 10.5, 5.5]])
    acting = np.ones(3, dtype=bool)
    kind, inside = outcomes.crashes(old, new, acting, True, low, high, world, mutual)
    assert inside
    met = CRASH_CODE["uav"] if mutual else 0
    assert kind.tolist() == [met, met, CRASH_CODE["obstacle"]]


# ---------------------------------------------------------------- vocabulary
def test_the_vocabulary_is_one_set_of_objects():
    for name in (
        "OUTCOMES",
        "OUTCOME_CODE",
        "CRASH_KINDS",
        "CRASH_CODE",
        "outcome_name",
        "crash_name",
    ):
        assert getattr(fleet.envs, name) is getattr(outcomes, name)
    codes = range(len(outcomes.OUTCOMES) + 1)
    assert [outcomes.outcome_name(c) for c in codes] == [None, *outcomes.OUTCOMES]
    assert [outcomes.crash_name(c) for c in range(6)] == [
        None,
        "obstacle",
        "uav",
        "ground",
        "out_of_bounds",
        "landing",  # a new kind after the old ones: saved runs keep their codes
    ]
    assert outcomes.OUTCOME_CODE == {
        "reached": REACHED,
        "crashed": CRASHED,
        "battery": EMPTY,
        "timeout": TIMEOUT,
        "landed": outcomes.LANDED,
    }
    assert outcomes.LANDED == 5  # a new code after the old ones: saved runs keep theirs


def _discounted_progress(moves: list[tuple[int, int, int]], gamma: float, discount: float) -> float:
    """``Σ γ^t r_t`` of the progress term alone along ``moves`` from make_env's start."""
    rewards = {**NO_SHAPING, "target_weight": 1.0, "progress_discount": discount}
    env, _, _ = make_env(rewards=rewards)  # at (5.5, 5.5, 5.5), goal (35.5, 35.5, 5.5)
    rs = [env.step({"uav_0": action_of(m)})[1]["uav_0"] for m in moves]
    return float(np.polynomial.polynomial.polyval(gamma, rs))


def test_progress_with_the_learners_discount_is_potential_based_shaping():
    """``progress_discount: γ`` makes the progress term ``γ Φ(s') − Φ(s)`` with ``Φ = −d``:
    its discounted sum telescopes to ``d_0 − γ^T d_T``, so two flights of the same steps to the
    same cell earn the same, in any order of their moves (Ng, Harada & Russell 1999). With the
    paper's term (1) the flight that gains straight-line distance first earns more."""
    gamma = 0.75  # a binary fraction
    first = [(1, 1, 0), (1, 1, 0), (1, 0, 0), (1, 0, 0)]
    last = [(1, 0, 0), (1, 0, 0), (1, 1, 0), (1, 1, 0)]
    start, end = np.array([30.0, 30.0, 0.0]), np.array([26.0, 28.0, 0.0])  # goal - position
    telescoped = np.linalg.norm(start) - gamma**4 * np.linalg.norm(end)
    for moves in (first, last):
        assert _discounted_progress(moves, gamma, gamma) == pytest.approx(telescoped, abs=1e-9)
    paper = [_discounted_progress(m, gamma, 1.0) for m in (first, last)]
    assert paper[0] > paper[1] + 0.1
