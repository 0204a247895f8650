"""Scaling: what the env, the allocation, the learner and the training loop cost as the fleet
grows, on the plant-scale scenario.

A benchmark, not a test: it prints a markdown table and never fails on time.

Plant: ``scenarios/power_station.yaml`` (200 x 200 x 40, its fixed station and 6..12 random
buildings, 35 km/h wind with gusts) with ``uavs.count = N`` and ``targets.count = 4 N``, for
N = 4, 8, 16, 32, 64, as written (no curriculum). Each N runs in its own process, so that its
peak RSS is its own.

Training settings are the scenario's, with the replay counted per UAV: ``batch_size`` and
``buffer_size`` count joint steps (N UAV rows each), so they are scaled by 24 / N from the
scenario's (which are for 24 UAVs), keeping about 264 UAV rows per gradient step and 480,000
UAV rows in the buffer at every N. Without that, the update's cost and the buffer's memory grow
linearly with N (the ``--joint`` option keeps them as written, to show it).

Columns, per N:

- **env agent-steps/s**: one env copy stepped alone, each flying UAV taking a random move
  among those its ``infos[agent]["action_mask"]`` allows (as exploration draws them), resets
  included (a
  new plant and its clearance grid each episode); with the UAVs flying per step beside it.
  **step ms** is one ``env.step`` and **reset ms** one ``env.reset``, on the same rollout.
- **state ms**: one ``env.state()`` (the global state QMIX's mixer reads), on the same rollout.
- **allocation ms**: one re-allocation (``allocation.matching``, ``linear_sum_assignment`` on
  the flying UAVs x the points left), timed inside the env's own calls on the same rollout;
  it runs after each inspection and each flight that ends.
- **update ms**: one ``learner.update()`` on the trainer's filled buffer.
- **train agent-steps/s**: the real loop (:class:`fleet.train.Trainer`) once updates run.
- **peak RSS**: of the process that did all of the above for this N.

With ``--quality``, also **time to quality**: ``fleet train`` at N = 4, 8, 16, 24
(``--quality-sizes``) with the scenario's curriculum, a budget of ``--quality-steps`` env steps
and a validation every ``--quality-every``. It reports the first validation with at least 95 %
of the points inspected and at most 2 % of the flights crashed (``training.quality_success`` /
``quality_crashed``), in env steps and wall seconds.

Usage::

    python benchmarks/scaling.py                  # the cost table, about 10 minutes
    python benchmarks/scaling.py --quick          # fewer steps, about 3 minutes
    python benchmarks/scaling.py --quality        # and time to quality (about 25 minutes)
    python benchmarks/scaling.py --sizes --quality --quality-sizes 4 8   # only that, for 4 and 8
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "power_station.yaml"
SIZES = (4, 8, 16, 32, 64)
QUALITY_SIZES = (4, 8, 16, 24)
POINTS_PER_UAV = 4
BASE_N = 24  # the fleet the scenario's batch_size and buffer_size are written for


def plant(n: int, curriculum: bool = False):
    """The plant-scale scenario with N UAVs and 4 N points (its curriculum only when asked)."""
    from fleet.envs.scenario import load_scenario, scenario_from_dict

    data = load_scenario(SCENARIO).model_dump(exclude={"source"})
    data["uavs"]["count"] = n
    data["targets"]["count"] = POINTS_PER_UAV * n
    if not curriculum:
        data["curriculum"] = {"window": 100, "stages": []}
    return scenario_from_dict(data, source=f"{SCENARIO.name} (N={n})")


def dqn_for(n: int, joint: bool) -> dict[str, Any]:
    """The scenario's ``dqn`` settings, the replay scaled per UAV unless ``joint``."""
    from fleet.envs.scenario import load_scenario

    dqn = dict(load_scenario(SCENARIO).training["dqn"])
    if not joint:
        for key in ("batch_size", "buffer_size"):
            dqn[key] = max(1, round(dqn[key] * BASE_N / n))
    return dqn


def settings_for(n: int, joint: bool, **over: Any):
    """``TrainSettings`` for N UAVs: the scenario's, replay scaled, no curriculum unless
    ``over`` says so."""
    from fleet.envs.scenario import load_scenario
    from fleet.settings import TrainSettings

    base = dict(load_scenario(SCENARIO).training)
    fields: dict[str, Any] = {
        "learner": base.get("learner", "shared"),
        "n_envs": base.get("n_envs", 8),
        "curriculum": False,
        "eval_episodes": 0,
        "seed": 0,
        "checkpoint_seconds": 1e9,
        "checkpoint_buffer": False,
        "dqn": dqn_for(n, joint),
    }
    return TrainSettings(**{**fields, **over})


class TimedMatching:
    """``allocation.matching`` with a stopwatch: the env's own calls, counted and timed."""

    def __init__(self) -> None:
        from fleet.envs import allocation

        self.module, self.inner = allocation, allocation.matching
        self.calls, self.seconds = 0, 0.0

    def __call__(self, *args: Any) -> np.ndarray:
        t0 = time.perf_counter()
        out = self.inner(*args)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return out

    def __enter__(self) -> TimedMatching:
        self.module.matching = self
        return self

    def __exit__(self, *exc: object) -> None:
        self.module.matching = self.inner


def time_env(scenario, env_steps: int, seed: int = 0) -> dict[str, float]:
    """One env copy, resets included, each flying UAV taking a random move among those its
    ``infos[agent]["action_mask"]`` allows (as exploration draws them, so flights last as in
    training); ``env.state()`` and the re-allocations timed on the same rollout."""
    from fleet.envs import InspectionEnv

    env = InspectionEnv(scenario)
    for k, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + k)
    clock = time.perf_counter
    seconds = state_s = reset_s = 0.0
    agent_steps = resets = 0
    with TimedMatching() as matching:
        t0 = clock()
        _, infos = env.reset(seed=seed)
        reset_s += clock() - t0
        for _ in range(env_steps):
            actions = {a: env.action_space(a).sample(infos[a]["action_mask"]) for a in env.agents}
            t0 = clock()
            *_, infos = env.step(actions)
            seconds += clock() - t0
            if not env.agents:
                t0 = clock()
                _, infos = env.reset()
                reset_s += clock() - t0
                resets += 1
            agent_steps += len(actions)
            t0 = clock()
            env.state()
            state_s += clock() - t0
    return {
        "env_per_s": agent_steps / (seconds + reset_s),
        "flying": agent_steps / env_steps,
        "step_ms": 1e3 * seconds / env_steps,
        "reset_ms": 1e3 * reset_s / (resets + 1),
        "resets": resets,
        "state_ms": 1e3 * state_s / env_steps,
        "alloc_ms": 1e3 * matching.seconds / max(matching.calls, 1),
        "alloc_calls": matching.calls,
    }


def measure_one(n: int, env_steps: int, loop_steps: int, updates: int, joint: bool) -> dict:
    """Every cost column for N UAVs (run in a process of its own)."""
    from train_throughput import time_training, time_updates

    torch.set_num_threads(1)
    scenario = plant(n)
    row: dict[str, Any] = {"n": n, "k": POINTS_PER_UAV * n, **time_env(scenario, env_steps)}
    trainer, settings, loop = time_training(
        scenario, lambda steps: settings_for(n, joint, steps=steps), loop_steps
    )
    cfg = settings.dqn_config()
    row.update(
        batch=cfg.batch_size,
        rows=cfg.batch_size * n,
        buffer=cfg.buffer_size,
        update_ms=1e3 * time_updates(trainer.learner, updates),
        train_per_s=loop.per_s,
        rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    )
    return row


def quality_one(n: int, steps: int, every: int, seed: int) -> dict:
    """``fleet train`` at N UAVs with validations every ``every`` env steps: the first one at the
    bar (env steps, wall seconds) and the best validation, from the run's summary."""
    from fleet.train import train

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        budget = {"steps": steps, "validate_every": every, "validate_episodes": 20}
        settings = settings_for(n, False, seed=seed, curriculum=True, **budget)
        t0 = time.perf_counter()
        summary = train(plant(n, curriculum=True), settings, Path(tmp) / "run", quiet=True)
        wall = time.perf_counter() - t0
    best = summary["model"]["validation"]
    return {
        "n": n,
        "quality": summary["time_to_quality"],
        "wall": wall,
        "best": {k: best.get(k) for k in ("success_rate", "crashed_rate")},
    }


def in_child(flag: str, *args: Any) -> dict:
    """Run this script with ``flag args`` in a new process; its last line is the JSON row."""
    cmd = [sys.executable, __file__, flag, *map(str, args)]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if out.returncode:
        sys.exit(f"{' '.join(cmd)} failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def growth(sizes: list[int], values: list[float]) -> str:
    """The log-log slope of ``values`` over ``sizes``: 0 flat, 1 linear, 2 quadratic."""
    slope = np.polyfit(np.log(sizes), np.log(np.maximum(values, 1e-12)), 1)[0]
    return f"N^{slope:.2f}"


def print_costs(rows: list[dict], args: argparse.Namespace) -> None:
    sizes = [r["n"] for r in rows]
    print(
        "| N | K | env agent-steps/s with resets (UAVs flying/step) | step ms | reset ms "
        "(resets) | state ms | allocation ms (calls) | batch x N = rows | update ms "
        "| train agent-steps/s | peak RSS MB |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['n']} | {r['k']} | {r['env_per_s']:,.0f} ({r['flying']:.1f}) | "
            f"{r['step_ms']:.2f} | {r['reset_ms']:.0f} ({r['resets']}) | "
            f"{r['state_ms']:.3f} | {r['alloc_ms']:.3f} ({r['alloc_calls']}) | "
            f"{r['batch']} x {r['n']} = {r['rows']} | {r['update_ms']:.2f} | "
            f"{r['train_per_s']:,.0f} | {r['rss_mb']:,.0f} |"
        )
    slopes = {
        "env time per agent-step": [1 / r["env_per_s"] for r in rows],
        "env time per env step": [r["flying"] / r["env_per_s"] for r in rows],
        "step time per UAV flying": [r["step_ms"] / r["flying"] for r in rows],
        "reset": [r["reset_ms"] for r in rows],
        "state": [r["state_ms"] for r in rows],
        "allocation": [r["alloc_ms"] for r in rows],
        "update": [r["update_ms"] for r in rows],
        "train time per agent-step": [1 / r["train_per_s"] for r in rows],
        "peak RSS": [r["rss_mb"] for r in rows],
    }
    if len(set(sizes)) < 2:
        return  # a slope needs two sizes
    parts = ", ".join(f"{name} {growth(sizes, values)}" for name, values in slopes.items())
    print(f"\ngrowth over N (log-log slope: N^0 flat, N^1 linear): {parts}")


def print_quality(rows: list[dict], args: argparse.Namespace) -> None:
    print(
        f"\ntime to quality: the first validation ({args.quality_every:,} env steps apart, 20 "
        f"plants) with >= 95 % of the points inspected and <= 2 % of the flights crashed, "
        f"within {args.quality_steps:,} env steps; policy: plain argmax\n"
    )
    print("| N | K | env steps | wall s | best validation: inspected, crashed | run wall s |")
    print("|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        q, best = r["quality"], r["best"]
        steps = "not reached" if q["env_steps"] is None else f"{q['env_steps']:,}"
        wall = "–" if q["wall_seconds"] is None else f"{q['wall_seconds']:,.0f}"
        print(
            f"| {r['n']} | {POINTS_PER_UAV * r['n']} | {steps} | {wall} | "
            f"{best['success_rate']:.1%}, {best['crashed_rate']:.1%} | {r['wall']:,.0f} |"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sizes", type=int, nargs="*", default=list(SIZES), help="none: only time to quality"
    )
    parser.add_argument("--quick", action="store_true", help="fewer steps per N")
    parser.add_argument("--joint", action="store_true", help="batch and buffer as written")
    parser.add_argument("--quality", action="store_true", help="and time to quality")
    parser.add_argument("--quality-sizes", type=int, nargs="+", default=list(QUALITY_SIZES))
    parser.add_argument("--quality-steps", type=int, default=60_000)
    parser.add_argument("--quality-every", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=1000, help="of the quality runs")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)  # a child: one N's costs
    parser.add_argument("--one-quality", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    env_steps, loop_steps, updates = (300, 160, 30) if args.quick else (1500, 800, 100)
    if args.one is not None:
        print(json.dumps(measure_one(args.one, env_steps, loop_steps, updates, args.joint)))
        return 0
    if args.one_quality is not None:
        row = quality_one(args.one_quality, args.quality_steps, args.quality_every, args.seed)
        print(json.dumps(row))
        return 0

    from machine import machine_line

    load_before = os.getloadavg()
    flags = ["--quick"] if args.quick else []
    flags += ["--joint"] if args.joint else []
    rows = []
    for n in args.sizes:
        rows.append(in_child("--one", n, *flags))
        print(f"  N={n}: done", file=sys.stderr, flush=True)
    quality = []
    if args.quality:
        for n in args.quality_sizes:
            options = {
                "--quality-steps": args.quality_steps,
                "--quality-every": args.quality_every,
                "--seed": args.seed,
            }
            flat = [str(x) for pair in options.items() for x in pair]
            quality.append(in_child("--one-quality", n, *flat))
            print(f"  quality N={n}: done", file=sys.stderr, flush=True)
    print(f"machine: {machine_line(f'torch {torch.__version__}, 1 thread')}")
    print(f"load average (1, 5, 15 min) before: {', '.join(f'{x:.2f}' for x in load_before)}")
    if rows:
        replay = "as written (joint steps)" if args.joint else "scaled to about 264 UAV rows"
        print(
            f"plant: {SCENARIO.relative_to(ROOT)}, uavs.count = N, targets.count = 4 N, no "
            f"curriculum; settings: the scenario's, batch and buffer {replay}; measured: "
            f"{env_steps} env steps alone, {loop_steps} of the loop, {updates} updates\n"
        )
        print_costs(rows, args)
    if quality:
        print_quality(quality, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
