"""Environment throughput: agent-steps per second of ``InspectionEnv`` with random actions.

A benchmark, not a test: it prints a markdown table and never fails on time.

Plant: ``scenarios/fleet_inspection.yaml`` with ``uavs.count`` set to N, for N = 1, 4, 16, 64.
The same plant serves every N so that the per-agent cost is comparable across N: the start
region is enlarged (x 5..20, z 2..10, separation 3) so that 64 UAVs fit, and the targets stay
the file's 12 shared points (K = 12 for every N), so any growth of the per-agent cost comes from
the fleet size (neighbours, UAV-UAV contacts), not from more targets. Everything in the env runs,
FCL collision and clearance queries included.

Actions are uniform random (seeded), one per flying agent; an agent-step is one agent acting in
one ``env.step``. "step only" times ``env.step`` alone; "incl. reset" adds the time of the
``env.reset`` calls (a new solvable layout each episode) that the rollout needed. Random
flights end fast (crashes), so "UAVs flying per step" is well below N at N >= 16: the table
reports it, because the fixed cost of a step weighs more when fewer UAVs share it.

When ``mpe2`` is installed, MPE2's ``simple_spread_v3`` (discrete actions, ``max_cycles``
large) is timed the same way at the same N, as a peer.

Usage::

    python benchmarks/env_step.py            # about 4 s per N and env
    python benchmarks/env_step.py --quick    # about 0.5 s per N and env
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "fleet_inspection.yaml"
SIZES = (1, 4, 16, 64)
TARGETS = {1: 10_000, 16: 50_000}  # agent-steps/s, env.step only
START_REGION = {"low": [5.0, 5.0, 2.0], "high": [20.0, 95.0, 10.0]}
SEPARATION = 3.0


@dataclass
class Timing:
    agent_steps: int
    step_s: float
    reset_s: float
    resets: int
    steps: int = 0

    @property
    def flying(self) -> float:
        """Mean number of agents acting per ``env.step`` (random flights end early)."""
        return self.agent_steps / max(self.steps, 1)

    @property
    def per_s(self) -> float:
        return self.agent_steps / self.step_s

    @property
    def per_s_with_reset(self) -> float:
        return self.agent_steps / (self.step_s + self.reset_s)

    @property
    def us_per_agent_step(self) -> float:
        return 1e6 * self.step_s / self.agent_steps


def fleet_env(n: int):
    from fleet.envs import InspectionEnv
    from fleet.envs.scenario import load_scenario, scenario_from_dict

    base = load_scenario(SCENARIO)
    data = base.model_dump(exclude={"source"})
    data["uavs"].update(count=n, start=START_REGION, separation=SEPARATION, positions=None)
    return InspectionEnv(scenario_from_dict(data, source=f"{SCENARIO.name} (N={n})"))


def mpe_env(n: int):
    from mpe2 import simple_spread_v3

    return simple_spread_v3.parallel_env(N=n, max_cycles=10**9, continuous_actions=False)


def time_rollout(make: Callable[[], object], budget_s: float, seed: int = 0) -> Timing:
    """Random-action rollout until ``budget_s`` seconds were spent inside ``env.step``."""
    env = make()
    rng = np.random.default_rng(seed)
    n_actions = env.action_space(env.possible_agents[0]).n
    agent_steps, step_s, reset_s, resets, steps = 0, 0.0, 0.0, 0, 0
    clock = time.perf_counter
    t0 = clock()
    env.reset(seed=seed)
    reset_s += clock() - t0
    resets += 1
    while step_s < budget_s:
        if not env.agents:
            t0 = clock()
            env.reset()
            reset_s += clock() - t0
            resets += 1
        actions = {
            a: int(a_)
            for a, a_ in zip(env.agents, rng.integers(n_actions, size=len(env.agents)), strict=True)
        }
        t0 = clock()
        env.step(actions)
        step_s += clock() - t0
        agent_steps += len(actions)
        steps += 1
    env.close()
    return Timing(agent_steps, step_s, reset_s, resets, steps)


def machine() -> str:
    from importlib.metadata import version

    import pettingzoo
    from machine import machine_line

    return machine_line(f"python-fcl {version('python-fcl')}, pettingzoo {pettingzoo.__version__}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short run (about 0.5 s per cell)")
    parser.add_argument(
        "--budget",
        type=float,
        default=None,
        help="seconds of env.step per N and env (default 4, quick 0.5)",
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    args = parser.parse_args(argv)
    budget = args.budget if args.budget is not None else (0.5 if args.quick else 4.0)

    try:
        import mpe2  # noqa: F401

        have_mpe = True
    except ImportError:
        have_mpe = False

    print(f"machine: {machine()}")
    print(
        f"plant: {SCENARIO.relative_to(ROOT)} with uavs.count = N, uavs.start = "
        f"{START_REGION['low']}..{START_REGION['high']}, separation {SEPARATION}; "
        f"targets: 12 shared for every N (K = 12); random obstacles as in the file; FCL on"
    )
    print(f"random uniform actions (seed 0); {budget:g} s of env.step per cell\n", flush=True)

    rows = []
    for n in args.sizes:
        fleet = time_rollout(lambda n=n: fleet_env(n), budget)
        mpe = time_rollout(lambda n=n: mpe_env(n), budget) if have_mpe else None
        rows.append((n, fleet, mpe))
        print(
            f"  N={n:>3}: {fleet.per_s:,.0f} agent-steps/s over {fleet.agent_steps:,} "
            f"agent-steps, {fleet.resets} episodes",
            file=sys.stderr,
            flush=True,
        )

    print()
    print(
        "| N | fleet agent-steps/s (step only) | fleet incl. reset | µs/agent-step "
        "| UAVs flying per step | mpe2 simple_spread agent-steps/s | target (step only) |"
    )
    print("|---:|---:|---:|---:|---:|---:|:---|")
    for n, fleet, mpe in rows:
        target = TARGETS.get(n)
        mark = (
            ""
            if target is None
            else (f"≥{target:,}: {'met' if fleet.per_s >= target else 'NOT met'}")
        )
        mpe_cell = f"{mpe.per_s:,.0f}" if mpe else "(mpe2 not installed)"
        print(
            f"| {n} | {fleet.per_s:,.0f} | {fleet.per_s_with_reset:,.0f} | "
            f"{fleet.us_per_agent_step:.1f} | {fleet.flying:.1f} | {mpe_cell} | {mark} |"
        )
    print(
        "\nfleet episodes per N (random actions end flights fast, so resets are frequent): "
        + ", ".join(
            f"N={n}: {f.resets} resets, {1e3 * f.reset_s / f.resets:.1f} ms each"
            for n, f, _ in rows
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
