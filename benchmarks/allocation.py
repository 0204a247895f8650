"""Target allocation rules under one scripted controller: how often teammates meet.

A benchmark, not a test: it prints a markdown table and never fails.

The controller is the same for every rule and learns nothing: each flying UAV takes, of the 27
moves, the one that brings it closest (straight line) to its assigned point among those whose
neighbouring cell is free (the observation's ``occupancy`` slice) and that keep it at least
``--keep`` cells from every teammate's current position; with no such move it hovers. A spare
(:data:`fleet.envs.allocation.SPARE`, ``matching`` only) hovers. Nothing else changes between
the rules: the plant, the seeds and the controller are the same, so the differences come from
who is sent where.

Reported per episode on ``scenarios/fleet_inspection.yaml`` (4 UAVs, 12 points): close
encounters (pairs of flying UAVs within 2.5 cells of each other after a step, counted per
step), UAV–UAV crashes per UAV flight, and points inspected.

Usage::

    python benchmarks/allocation.py                # 50 plants per rule, about a minute
    python benchmarks/allocation.py --episodes 10  # quicker
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import get_args

import numpy as np

from fleet.envs import ACTION_OFFSETS, CRASH_CODE, HOVER, InspectionEnv
from fleet.envs.allocation import SPARE
from fleet.envs.scenario import Targets, load_scenario
from fleet.envs.sensing import NEIGHBOR_OFFSETS

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "fleet_inspection.yaml"
ENCOUNTER = 2.5  # cells
_MOVES = np.delete(np.arange(len(ACTION_OFFSETS)), HOVER)  # the 26 moves, in occupancy order


def _actions(env: InspectionEnv, obs: dict[str, np.ndarray], keep: float) -> dict[str, int]:
    pos, goals, targets = env.positions, env.assignment, env.targets
    step = env.scenario.uavs.step
    occ = env.obs_slices.slices["occupancy"]
    out: dict[str, int] = {}
    flying = [env.possible_agents.index(a) for a in env.agents]
    for a in env.agents:
        i = env.possible_agents.index(a)
        if goals[i] == SPARE:
            out[a] = HOVER
            continue
        ends = pos[i] + NEIGHBOR_OFFSETS * step  # (26, 3)
        free = obs[a][occ] == 0
        others = pos[[j for j in flying if j != i]]
        if len(others):
            gap = np.linalg.norm(ends[:, None, :] - others[None], axis=2).min(axis=1)
            free &= gap >= keep
        if not free.any():
            out[a] = HOVER
            continue
        dist = np.linalg.norm(ends - targets[goals[i]], axis=1)
        dist[~free] = np.inf
        out[a] = int(_MOVES[int(dist.argmin())])
    return out


def run(rule: str, episodes: int, keep: float) -> dict[str, float]:
    scn = load_scenario(SCENARIO)
    scn = scn.model_copy(update={"targets": scn.targets.model_copy(update={"assignment": rule})})
    env = InspectionEnv(scn)
    encounters, uav_crashes, flights, inspected = 0, 0, 0, 0
    t0 = time.perf_counter()
    for k in range(episodes):
        obs, _ = env.reset(seed=10_000 + k)
        while env.agents:
            obs, _, _, _, _ = env.step(_actions(env, obs, keep))
            p = env.positions[[env.possible_agents.index(a) for a in env.agents]]
            if len(p) > 1:
                d = np.linalg.norm(p[:, None] - p[None], axis=2)
                encounters += int(np.triu(d < ENCOUNTER, 1).sum())
        infos = [env.agent_info(a) for a in env.possible_agents]
        uav_crashes += sum(i["crash"] == CRASH_CODE["uav"] for i in infos)
        flights += len(infos)
        inspected += int(env.inspected.sum())
    return {
        "encounters": encounters / episodes,
        "uav_crashes": uav_crashes / flights,
        "inspected": inspected / episodes,
        "seconds": time.perf_counter() - t0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument(
        "--keep",
        type=float,
        default=1.5,
        help="cells the controller keeps from every teammate (default 1.5)",
    )
    args = parser.parse_args()
    print(
        f"fleet_inspection, {args.episodes} plants per rule, scripted controller "
        f"(keeps {args.keep} cells from teammates)\n"
    )
    print(
        "| assignment | close encounters per episode (< 2.5 cells) | UAV–UAV crashes per "
        "flight | points inspected (of 12) | seconds |"
    )
    print("|---|---:|---:|---:|---:|")
    for rule in get_args(Targets.model_fields["assignment"].annotation):
        r = run(rule, args.episodes, args.keep)
        print(
            f"| {rule} | {r['encounters']:.1f} | {100 * r['uav_crashes']:.1f}% | "
            f"{r['inspected']:.1f} | {r['seconds']:.0f} |"
        )


if __name__ == "__main__":
    main()
