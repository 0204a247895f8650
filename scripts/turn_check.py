"""Does the plain argmax turn where holding its last move would return more? A Monte Carlo check
of one step of policy improvement at the greedy flight's turns.

    python scripts/turn_check.py RUN [--plants 12] [--every 3] [--gamma 0.95] [--scenario FILE]

``RUN`` is a run folder or ``pretrained:NAME`` of a one-UAV scenario. The plain argmax flies each
of the first ``--plants`` evaluation plants of the run's seed. At every ``--every``-th decision
where it changes its commanded move (and its last move is allowed), the episode is replayed from
the same seed and moves (the env is deterministic given both, wind and gusts included), and two
flights are flown to the end:

- the argmax's turn, then the argmax;
- the last move held for one more cell, then the argmax
  (with `flight.macro_cells` above 1: one more macro-move).

It prints how often the turn happens, how often holding returns more (discounted by ``--gamma``,
unscaled reward units), the median difference, and the network's own median Q-gap between the
two moves in the same units (Q divided by the run's ``reward_scale``). A network that ranks its
near-ties right holds where holding is better; where it does not, an action-gap operator only
widens the error (docs/results/2026-12-25-where-the-turns-come-from.md).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from fleet.algorithms.qnet import MASKED_Q
from fleet.envs import InspectionEnv
from fleet.envs.kinematics import action_of
from fleet.envs.scenario import ScenarioError, load_scenario
from fleet.errors import RunError
from fleet.evaluate import eval_seed
from fleet.pretrained import resolve_run_arg
from fleet.runs import LoadedRun, load_run


@dataclass
class TurnSample:
    """One turn of the argmax: the two flights' discounted returns and the network's Q-gap."""

    return_turn: float
    return_hold: float
    q_gap: float  # Q(turn) - Q(hold), reward units

    @property
    def hold_better(self) -> bool:
        return self.return_hold > self.return_turn


class Replayer:
    """The run's env and argmax, replaying episodes of one plant from their seed."""

    def __init__(self, run: LoadedRun, scenario_file: Path | None, gamma: float) -> None:
        scenario = load_scenario(scenario_file) if scenario_file else run.scenario
        if scenario.n_agents != 1:
            raise RunError(f"one UAV only, the scenario has {scenario.n_agents}")
        self.env = InspectionEnv(scenario.final)
        self.last_move = self.env.obs_slices.slices["last_move"]
        self.policy = run.policy()
        self.gamma = gamma
        self.scale = float(run.settings.get("dqn", {}).get("reward_scale", 1.0))

    def q(self, obs: np.ndarray) -> np.ndarray:
        """The masked Q-values (A,) of one observation."""
        x = torch.from_numpy(obs[None, None].astype(np.float32))
        with torch.no_grad():
            return self.policy.qnet.q_values(x, self.policy.module.blocked(x))[0, 0].numpy()

    def held(self, obs: np.ndarray) -> int:
        return action_of(tuple(round(float(v)) for v in obs[self.last_move]))

    def greedy_flight(self, seed: int) -> tuple[list[tuple[list[int], int, int, float]], int]:
        """The argmax's flight on ``seed``: for each turn, (moves before it, the turn, the held
        move, Q(turn) - Q(hold) in reward units); and the number of decisions."""
        obs, _ = self.env.reset(seed=seed)
        agent = self.env.agents[0]
        moves: list[int] = []
        turns = []
        while self.env.agents:
            q = self.q(obs[agent])
            best, hold = int(q.argmax()), self.held(obs[agent])
            if moves and best != hold and q[hold] > MASKED_Q:
                turns.append((list(moves), best, hold, float(q[best] - q[hold]) / self.scale))
            obs, _, term, trunc, _ = self.env.step({agent: best})
            moves.append(best)
            if term[agent] or trunc[agent]:
                break
        return turns, len(moves)

    def discounted_return(self, seed: int, prefix: list[int], first: int) -> float:
        """Replay ``prefix`` on ``seed``, fly ``first``, then the argmax to the end."""
        obs, _ = self.env.reset(seed=seed)
        agent = self.env.agents[0]
        for move in prefix:
            obs, *_ = self.env.step({agent: move})
        total, discount, move = 0.0, 1.0, first
        while self.env.agents:
            obs, reward, term, trunc, _ = self.env.step({agent: move})
            total += discount * float(reward[agent])
            discount *= self.gamma
            if term[agent] or trunc[agent]:
                break
            move = int(self.q(obs[agent]).argmax())
        return total


def check(
    replayer: Replayer, seed: int, plants: int, every: int
) -> tuple[list[TurnSample], int, int]:
    """The sampled turns of the first ``plants`` evaluation plants, the turns and decisions."""
    samples, n_turns, n_decisions = [], 0, 0
    for k in range(plants):
        plant = eval_seed(seed, k)
        turns, decisions = replayer.greedy_flight(plant)
        n_turns += len(turns)
        n_decisions += decisions
        for prefix, turn, hold, gap in turns[::every]:
            samples.append(
                TurnSample(
                    replayer.discounted_return(plant, prefix, turn),
                    replayer.discounted_return(plant, prefix, hold),
                    gap,
                )
            )
    return samples, n_turns, n_decisions


def table(samples: list[TurnSample], n_turns: int, n_decisions: int) -> str:
    diff = np.array([s.return_turn - s.return_hold for s in samples])
    gaps = np.array([s.q_gap for s in samples])
    share = f"{n_turns / max(n_decisions, 1):.0%}"
    rows = [
        ("decisions where the argmax turns", f"{share} ({n_turns} of {n_decisions})"),
        ("sampled turns", f"{len(samples)}"),
        ("holding returns more", f"{np.mean([s.hold_better for s in samples]):.0%}"),
        ("return(turn) − return(hold), median", f"{np.median(diff):+.2f}"),
        ("the network's Q(turn) − Q(hold), median", f"{np.median(gaps):+.2f}"),
    ]
    lines = ["| measure | value |", "|---|---:|"] + [f"| {a} | {b} |" for a, b in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a run folder or pretrained:NAME (one UAV)")
    parser.add_argument("--plants", type=int, default=12, help="evaluation plants flown")
    parser.add_argument("--every", type=int, default=3, help="sample every k-th turn")
    parser.add_argument("--gamma", type=float, default=0.95, help="discount of the returns")
    parser.add_argument("--scenario", type=Path, help="fly this scenario instead of the run's")
    args = parser.parse_args(argv)
    try:
        run_dir, _ = resolve_run_arg(args.run)
        run = load_run(run_dir)
        replayer = Replayer(run, args.scenario, args.gamma)
    except (RunError, ScenarioError) as exc:
        print(f"turn_check: {exc}", file=sys.stderr)
        return 2
    samples, n_turns, n_decisions = check(replayer, run.seed, args.plants, max(1, args.every))
    if not samples:
        print("turn_check: the argmax never turned on these plants")
        return 0
    print(f"{args.run}: plain argmax, {args.plants} evaluation plants, γ {args.gamma}")
    print(table(samples, n_turns, n_decisions))
    return 0


if __name__ == "__main__":
    sys.exit(main())
