"""Training throughput: agent-steps/s of ``fleet train``'s loop against what its parts allow.

A benchmark, not a test: it prints a markdown table and never fails on time.

Plant: ``scenarios/single_uav.yaml`` with ``uavs.count`` set to N, for N = 1, 4, 16, the start
region enlarged (x 5..30, y 5..95, z 2..10, separation 3) so that 16 UAVs fit, no curriculum
(the plant as written: 8..16 random buildings, 30 km/h wind with gusts).

Learners: ``shared`` at every N, ``vdn`` and ``qmix`` (one agent network, trained through
TorchRL's ``VDNMixer`` / ``QMixer`` and ``QMixerLoss`` on team windows) at N >= 2 (a team of one
UAV is plain DQN). For each (learner, N) three numbers:

- **train**: the real loop, :class:`fleet.train.Trainer` (``quiet=True``), timed over a fixed
  number of env steps once the buffer holds ``learning_starts`` transitions, so every iteration
  runs its gradient steps: act (one batched forward pass) -> E env steps -> n-step -> replay ->
  updates -> metrics. An agent-step is one UAV acting in one env step.
- **limit**: the same E env copies stepped alone with random actions (``InspectionEnv.step``
  plus the resets the rollout needs; its time per agent-step, times the UAVs flying per env
  step in the training window), plus ``learner.update()`` timed alone on the filled buffer
  times the updates due per env step (``updates_per_step / train_every``). For ``qmix`` the env
  alone also computes ``env.state()`` after every step and reset: the global state its mixer
  reads is env output, as the observations are (its cost is in the ``state ms`` column; the
  other learners never compute it). What the loop would do if acting, replay and bookkeeping
  were free.
- **ratio** = train / limit, i.e. the time env and updates need per env step over the time the
  loop took (target >= 80%).

Settings are the trainer's defaults (``TrainSettings`` and ``DQNConfig``) unless given here.

Usage::

    python benchmarks/train_throughput.py            # 1600 measured env steps per (learner, N)
    python benchmarks/train_throughput.py --quick    # 320
    python benchmarks/train_throughput.py --learners vdn qmix --sizes 4 16
    python benchmarks/train_throughput.py --learners shared --sizes 1 --action-gap pal  # its cost
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "single_uav.yaml"
SIZES = (1, 4, 16)
LEARNERS = ("shared", "vdn", "qmix")
MIXERS = ("vdn", "qmix")
START_REGION = {"low": [5.0, 5.0, 2.0], "high": [30.0, 95.0, 10.0]}
SEPARATION = 3.0
TARGET_RATIO = 0.8


@dataclass
class LoopTiming:
    """The training loop over the measured window."""

    env_steps: int
    agent_steps: int
    seconds: float
    grad_steps: int

    @property
    def per_s(self) -> float:
        return self.agent_steps / self.seconds


@dataclass
class EnvTiming:
    """E env copies stepped alone with random actions, resets included."""

    env_steps: int
    agent_steps: int
    seconds: float
    resets: int
    state_seconds: float = 0.0  # of the env.state() calls (QMIX), included in seconds


def plant(n: int):
    from fleet.envs.scenario import load_scenario, scenario_from_dict

    data = load_scenario(SCENARIO).model_dump(exclude={"source"})
    data["uavs"].update(count=n, start=START_REGION, separation=SEPARATION, positions=None)
    data["curriculum"] = {"window": 100, "stages": []}
    return scenario_from_dict(data, source=f"{SCENARIO.name} (N={n})")


def file_training() -> dict:
    """The shipped scenario's own training settings: what `fleet train` runs by default."""
    from fleet.envs.scenario import load_scenario

    return dict(load_scenario(SCENARIO).training)


def make_settings(args: argparse.Namespace, steps: int, learner: str):
    from fleet.settings import TrainSettings

    dqn = {
        k: v
        for k, v in (
            ("hidden", args.hidden),
            ("batch_size", args.batch_size),
            ("train_every", args.train_every),
            ("learning_starts", args.learning_starts),
            ("action_gap", args.action_gap),
        )
        if v is not None
    }
    base = file_training()
    n_envs = args.n_envs if args.n_envs is not None else base.get("n_envs", 8)
    return TrainSettings(
        learner=learner,
        steps=steps,
        curriculum=False,
        eval_episodes=0,
        seed=0,
        checkpoint_seconds=1e9,
        checkpoint_buffer=False,
        dqn={**base.get("dqn", {}), **dqn},
        n_envs=n_envs,
    )


def time_training(scenario, settings_for: Callable[[int], Any], measure: int):
    """Run the real Trainer on ``settings_for(steps)`` (a ``TrainSettings`` for a budget of
    ``steps`` env steps); time the iterations that run gradient steps."""
    from fleet.train import Trainer

    probe = settings_for(1)
    cfg = probe.dqn_config()
    # enough env steps to fill the buffer to learning_starts, then the measured window
    steps = cfg.learning_starts + 2 * probe.n_envs + measure
    settings = settings_for(steps)
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(scenario, settings, Path(tmp) / "run", quiet=True)
        marks: list[tuple[float, int]] = []  # (time, agent steps) at each collector.step
        step = trainer.collector.step

        def timed_step(actions):
            if trainer.learner.grad_steps > 0:  # updates are running: inside the window
                marks.append((time.perf_counter(), int(trainer.collector.mask.sum())))
            return step(actions)

        trainer.collector.step = timed_step
        trainer.run()
        n = min(len(marks) - 1, measure // trainer.collector.n_envs)
        window = marks[-n - 1 :]
        loop = LoopTiming(
            env_steps=n * trainer.collector.n_envs,
            agent_steps=sum(a for _, a in window[:-1]),
            seconds=window[-1][0] - window[0][0],
            grad_steps=trainer.learner.grad_steps,
        )
        return trainer, settings, loop


def time_updates(learner, count: int) -> float:
    """Seconds per ``learner.update()`` on the learner's filled buffer."""
    for _ in range(5):
        learner.update()
    t0 = time.perf_counter()
    for _ in range(count):
        learner.update()
    return (time.perf_counter() - t0) / count


def time_envs(
    scenario, n_envs: int, env_steps: int, warm: int, seed: int = 0, with_state: bool = False
) -> EnvTiming:
    """E copies (seeded like the trainer's) stepped alone, random actions, resets included;
    ``with_state``: and ``env.state()`` after every step and reset, as QMIX's collector does.

    The first ``warm`` env steps are not timed, so that, as in the training window, episodes
    are at every stage of their flight (right after a reset, every UAV is still flying).
    """
    from fleet.envs import InspectionEnv
    from fleet.evaluate import train_seed

    envs = [InspectionEnv(scenario) for _ in range(n_envs)]
    rng = np.random.default_rng(seed)
    clock = time.perf_counter
    seconds, agent_steps, done, resets, state_s = 0.0, 0, -warm, 0, 0.0
    for e, env in enumerate(envs):
        env.reset(seed=train_seed(seed, e))
    while done < env_steps:
        for env in envs:
            if done == 0:  # the timed window starts
                seconds, agent_steps, resets, state_s = 0.0, 0, 0, 0.0
            acts = rng.integers(27, size=len(env.agents)).tolist()
            actions = dict(zip(env.agents, acts, strict=True))
            t0 = clock()
            env.step(actions)
            if with_state:
                t1 = clock()
                env.state()
                state_s += clock() - t1
            if not env.agents:
                env.reset()
                resets += 1
                if with_state:
                    t1 = clock()
                    env.state()
                    state_s += clock() - t1
            seconds += clock() - t0
            agent_steps += len(actions)
            done += 1
    return EnvTiming(done, agent_steps, seconds, resets, state_s)


def machine() -> str:
    from machine import machine_line

    return machine_line(f"torch {torch.__version__} with {torch.get_num_threads()} thread(s)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="320 measured env steps per N")
    parser.add_argument("--steps", type=int, help="measured env steps per N (default 1600)")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    parser.add_argument(
        "--learners",
        nargs="+",
        default=list(LEARNERS),
        choices=("shared", "independent", *MIXERS),
        help="learners to time (vdn and qmix only at N >= 2)",
    )
    parser.add_argument("--n-envs", type=int, dest="n_envs", help="env copies (default: trainer's)")
    parser.add_argument("--batch-size", type=int, dest="batch_size")
    parser.add_argument("--hidden", type=int, nargs="+")
    parser.add_argument("--train-every", type=int, dest="train_every")
    parser.add_argument("--learning-starts", type=int, dest="learning_starts")
    parser.add_argument("--updates", type=int, help="updates timed alone (default 200, quick 50)")
    parser.add_argument(
        "--action-gap",
        dest="action_gap",
        choices=("none", "al", "pal"),
        help="dqn.action_gap (default: the scenario's)",
    )
    args = parser.parse_args(argv)
    measure = args.steps or (320 if args.quick else 1600)
    n_updates = args.updates or (50 if args.quick else 200)
    torch.set_num_threads(1)  # what the trainer does; the updates timed alone run the same way

    load_before = os.getloadavg()
    rows = []
    for learner in args.learners:
        for n in args.sizes:
            if learner in MIXERS and n < 2:
                continue  # a team of one: plain DQN
            scenario = plant(n)
            trainer, settings, loop = time_training(
                scenario, partial(make_settings, args, learner=learner), measure
            )
            cfg = settings.dqn_config()
            upd_s = time_updates(trainer.learner, n_updates)
            env = time_envs(
                scenario,
                settings.n_envs,
                loop.env_steps,
                warm=cfg.learning_starts,
                with_state=trainer.collector.with_state,
            )
            per_env_step = cfg.updates_per_step / cfg.train_every
            # the env's cost grows with the UAVs flying: charge it per agent-step, for as many
            # agent-steps per env step as the training window had
            flying = loop.agent_steps / loop.env_steps
            limit_s = env.seconds / env.agent_steps * flying + per_env_step * upd_s
            limit = flying / limit_s
            rows.append((learner, n, settings, cfg, loop, env, upd_s, per_env_step, limit))
            print(
                f"  {learner} N={n:>2}: train {loop.per_s:,.0f} agent-steps/s over "
                f"{loop.env_steps} env steps, limit {limit:,.0f}",
                file=sys.stderr,
                flush=True,
            )
    load_after = os.getloadavg()

    first = rows[0]
    s, cfg = first[2], first[3]
    print(f"machine: {machine()}")
    print(f"load average (1, 5, 15 min): {_load(load_before)} before, {_load(load_after)} after")
    print(
        f"plant: {SCENARIO.relative_to(ROOT)} with uavs.count = N, uavs.start = "
        f"{START_REGION['low']}..{START_REGION['high']}, separation {SEPARATION}, no "
        "curriculum"
    )
    print(
        f"settings: n_envs {s.n_envs}, train_every {cfg.train_every}, updates_per_step "
        f"{cfg.updates_per_step}, batch_size {cfg.batch_size}, hidden {list(cfg.hidden)}, "
        f"learning_starts {cfg.learning_starts}, n_step {cfg.n_step}, torch threads "
        f"{s.threads}, qmix mixing_embed_dim {cfg.mixing_embed_dim}, action_gap "
        f"{cfg.action_gap}"
    )
    print(
        f"measured: {measure} env steps of the loop after learning_starts, the same number "
        f"of env steps alone, {n_updates} updates alone\n"
    )
    print(
        "| learner | N | train agent-steps/s | env alone ms/env-step* | of it state ms "
        "| update ms | updates/env-step | limit agent-steps/s | ratio "
        "| loop ms/env-step (env + updates + rest) | UAVs flying/env-step (train, alone) |"
    )
    print("|:---|---:|---:|---:|---:|---:|---:|---:|---:|:---|:---|")
    for learner, n, _s, _cfg, loop, env, upd_s, per_env_step, limit in rows:
        ratio = loop.per_s / limit
        per_step = loop.agent_steps / loop.env_steps / env.agent_steps  # alone -> training
        env_ms = 1e3 * env.seconds * per_step
        state_ms = 1e3 * env.state_seconds * per_step
        upd_ms = 1e3 * upd_s * per_env_step
        loop_ms = 1e3 * loop.seconds / loop.env_steps
        mark = "met" if ratio >= TARGET_RATIO else "NOT met"
        print(
            f"| {learner} | {n} | {loop.per_s:,.0f} | {env_ms:.2f} | "
            f"{state_ms:.2f} | {1e3 * upd_s:.2f} | "
            f"{per_env_step:g} | {limit:,.0f} | {ratio:.0%} ({mark}) | {loop_ms:.2f} = "
            f"{env_ms:.2f} + {upd_ms:.2f} + {loop_ms - env_ms - upd_ms:.2f} | "
            f"{loop.agent_steps / loop.env_steps:.2f}, {env.agent_steps / env.env_steps:.2f} |"
        )
    print(
        "\n*env alone: its time per agent-step times the UAVs flying per env step in training; "
        "for qmix with env.state() after each step and reset ('of it state ms')."
    )
    print(
        f"target: ratio >= {TARGET_RATIO:.0%}. 'rest' is what the loop spends beyond the env "
        "and the updates (acting, n-step, replay writes, metrics); on a busy machine it "
        "also absorbs noise, and can be negative.",
        flush=True,
    )
    return 0


def _load(load: tuple[float, float, float]) -> str:
    return ", ".join(f"{x:.2f}" for x in load)


if __name__ == "__main__":
    raise SystemExit(main())
