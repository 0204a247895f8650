"""Replay a kept evaluation episode from its seed and actions, for what the record lacks.

An evaluation keeps each UAV's positions, actions and assigned points (:class:`EvalEpisode`);
the trajectory export and the 3D viewer also want each UAV's battery at every step and which
UAV inspected which point when. The env is deterministic given its reset seed and the
actions, so flying the recorded actions again in a fresh :class:`InspectionEnv` gives them
exactly; the replayed positions are checked against the recorded ones.
:func:`replay_exported` does the same for an episode read back from an export
(:class:`fleet.trajectory.Episode`, validated by :func:`fleet.trajectory.read_export`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fleet.envs import InspectionEnv
from fleet.envs.scenario import Scenario
from fleet.trajectory import Episode


class ReplayError(RuntimeError):
    """The recorded actions do not fly the recorded positions on this scenario."""


@dataclass
class Replayed:
    """What a replay adds to a kept episode."""

    battery: list[list[float]]
    """Each UAV's battery fraction (0..1) at each of its positions (initial one included)."""
    inspected_at: list[tuple[int, int] | None]
    """For each point: ``(step, uav)``, the step after which it was inspected and the index of
    the UAV that inspected it (the nearest of those within reach), or None."""


def replay(
    scenario: Scenario,
    seed: int,
    actions: Sequence[Sequence[int]],
    paths: Sequence[np.ndarray] | None = None,
) -> Replayed:
    """Fly ``actions`` (one list per UAV, one action per step it flew) on ``scenario`` (the
    one that was flown: a curriculum's final stage) reset with ``seed``; with ``paths`` (each
    UAV's recorded positions, (T_i, 3)), raise :class:`ReplayError` where the flight differs.

    The record holds one action per cell (a macro-move of k cells: its action k times), and a
    macro-move is exactly its cells flown one by one, so the replay flies one cell a step."""
    one_cell = scenario.flight.model_copy(update={"macro_cells": 1})
    env = InspectionEnv(scenario.model_copy(update={"flight": one_cell}))
    _, infos = env.reset(seed=seed)
    names = env.possible_agents
    battery = [[float(infos[a]["battery"])] for a in names]
    inspected_at: list[tuple[int, int] | None] = [None] * len(env.targets)
    counts = np.zeros(len(names), dtype=np.int64)
    t = 0
    while env.agents:
        before = env.inspected
        step_actions = {a: _action(actions, names.index(a), t) for a in env.agents}
        _, _, _, _, infos = env.step(step_actions)
        t += 1
        gained = np.zeros(len(names), dtype=bool)
        for a, info in infos.items():  # the UAVs that flew this step
            i = names.index(a)
            battery[i].append(float(info["battery"]))
            gained[i] = info["inspected"] > counts[i]
            counts[i] = info["inspected"]
        new = (env.inspected & ~before).nonzero()[0]
        if len(new):
            _attribute(env, new, gained, inspected_at, t)
    if paths is not None:
        _check(env.paths(), paths)
    return Replayed(battery, inspected_at)


def replay_exported(scenario: Scenario, episode: Episode) -> Replayed:
    """:func:`replay` of an exported ``episode`` (its seed, actions and positions) on
    ``scenario``; :class:`ReplayError` where it holds no actions or flies otherwise."""
    if any(not u.actions and len(u.positions) > 1 for u in episode.uavs):
        raise ReplayError("the export holds no actions to replay (an export of an older fleet?)")
    if len(episode.uavs) != scenario.n_agents:
        raise ReplayError(
            f"{len(episode.uavs)} UAVs in the episode, {scenario.n_agents} in {scenario.name}"
        )
    paths = [np.asarray(u.positions, dtype=float) for u in episode.uavs]
    return replay(scenario, episode.seed, [u.actions for u in episode.uavs], paths)


def _action(actions: Sequence[Sequence[int]], i: int, t: int) -> int:
    if t >= len(actions[i]):
        raise ReplayError(
            f"uav_{i}: still flies after its {len(actions[i])} recorded actions "
            "(another scenario or fleet version?)"
        )
    return int(actions[i][t])


def _attribute(
    env: InspectionEnv,
    new: np.ndarray,
    gained: np.ndarray,
    inspected_at: list[tuple[int, int] | None],
    t: int,
) -> None:
    """Give each point of ``new`` (inspected at step ``t``) to the nearest UAV among those
    whose count of inspected points went up (``gained``, (N,) bool)."""
    pos, targets = env.positions, env.targets
    who = gained.nonzero()[0] if gained.any() else np.arange(len(pos))
    for k in new.tolist():
        d2 = ((pos[who] - targets[k]) ** 2).sum(axis=1)
        inspected_at[k] = (t, int(who[int(d2.argmin())]))


def _check(flown: list[np.ndarray], recorded: Sequence[np.ndarray]) -> None:
    for i, (a, b) in enumerate(zip(flown, recorded, strict=True)):
        b = np.asarray(b, dtype=float)
        if a.shape != b.shape or not np.allclose(a, b, rtol=0.0, atol=1e-9):
            raise ReplayError(
                f"uav_{i}: the replayed flight differs from the recorded one "
                "(another scenario or fleet version?)"
            )
