"""The ``fleet`` command line. Every user error is one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import get_args

from fleet.algorithms.config import LearnerKind  # no torch: the names only
from fleet.envs.scenario import MAX_SEED, Scenario, ScenarioError, load_scenario

EXIT_USAGE = 2


class CliError(Exception):
    """A problem with what the user asked for; printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors: one line, exit 2
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def int_at_least(minimum: int, maximum: int | None = None):
    """An argparse ``type``: a whole number >= ``minimum`` (and <= ``maximum``), else a
    one-line usage error."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"must be at most {maximum}, got {value}")
        return value

    return parse


positive_int = int_at_least(1)
seed_int = int_at_least(0, MAX_SEED)
#: every learner, in the order of ``LearnerKind``
LEARNERS: tuple[str, ...] = get_args(LearnerKind)


def _add_train(sub) -> None:
    p = sub.add_parser(
        "train", help="train DQN UAVs on a scenario",
        description="Train a fleet with DQN (shared or independent Q-networks) or VDN / QMIX "
                    "on SCENARIO. Settings come from the scenario's training: section; "
                    "options given here win.")
    p.add_argument("scenario", nargs="?", help="scenario YAML file (not needed with --resume)")
    p.add_argument("--learner", choices=LEARNERS,
                   help="one Q-network for all UAVs (shared), one per UAV (independent), or "
                        "value decomposition of the team reward through a VDN sum (vdn) or a "
                        "QMIX mix on the global state (qmix); default: shared")
    p.add_argument("--seed", type=seed_int, help="seed of networks, exploration, replay and "
                                                 "layouts (default 0)")
    p.add_argument("--steps", type=positive_int, help="budget: env steps summed over the env "
                                                       "copies")
    p.add_argument("--episodes", type=positive_int, help="budget: finished episodes")
    p.add_argument("--n-envs", type=positive_int, dest="n_envs",
                   help="env copies stepped together (default 8)")
    p.add_argument("--out", type=Path, help="run folder (default runs/<scenario>__<learner>__"
                                            "<seed>__<time>)")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR",
                   help="continue a run from its last checkpoint (a budget given here extends it)")
    p.add_argument("--device", help="torch device of the learner: cpu, cuda, cuda:1 (default cpu)")
    p.add_argument("--eval-episodes", type=int, dest="eval_episodes",
                   help="greedy episodes on unseen seeds at the end (default 100)")
    p.add_argument("--no-curriculum", action="store_false", dest="curriculum", default=None,
                   help="train on the scenario as written, without its curriculum stages")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    from fleet.settings import resolve_settings
    from fleet.train import Trainer, default_run_dir, load_run_config

    overrides = {k: getattr(args, k) for k in ("learner", "seed", "steps", "episodes", "n_envs",
                                               "device", "eval_episodes", "curriculum")}
    if args.resume:
        if args.scenario:
            raise CliError("give either SCENARIO or --resume RUN_DIR, not both")
        scenario, saved = load_run_config(args.resume)
        fixed = {
            "learner": "--learner",
            "seed": "--seed",
            "n_envs": "--n-envs",
            "curriculum": "--no-curriculum",
        }
        changed = [k for k in fixed if overrides[k] is not None and overrides[k] != saved.get(k)]
        if changed:
            raise CliError(f"{fixed[changed[0]]} cannot change when resuming")
        budget = {k: overrides[k] for k in ("steps", "episodes", "device", "eval_episodes")}
        settings = resolve_settings(scenario.model_copy(update={"training": saved}), budget)
        out = args.resume
    else:
        if not args.scenario:
            raise CliError("a SCENARIO file is required (or --resume RUN_DIR)")
        scenario = load_scenario(args.scenario)
        settings = resolve_settings(scenario, overrides)
        out = args.out or default_run_dir(scenario, settings)
    if not args.quiet:
        print(f"fleet train: {scenario.name} ({scenario.n_agents} UAV"
              f"{'s' if scenario.n_agents > 1 else ''}), learner {settings.learner}, "
              f"seed {settings.seed} -> {out}", flush=True)
    trainer = Trainer(scenario, settings, out, resume=bool(args.resume), quiet=args.quiet)
    summary = trainer.run()
    if not args.quiet:
        _print_summary(summary, out, scenario)
    return 0


def _print_summary(summary: dict, out: Path, scenario: Scenario) -> None:
    ev = summary["eval"]
    print(f"done: {summary['episodes']} episodes, {summary['env_steps']} env steps in "
          f"{summary['wall_seconds']:.0f} s")
    if ev.get("episodes"):
        print(f"greedy evaluation on {ev['episodes']} unseen plants: {eval_line(ev, scenario)}")
    print(f"run folder: {out}  (summary.json, metrics.jsonl, learning_curve.png, paths.png)")


def eval_line(ev: dict, scenario: Scenario) -> str:
    """The final evaluation in words, each rate saying what it is a rate of."""
    from fleet.collect import describe_rates  # torch: only once a run has finished

    line = f"{describe_rates(ev, scenario)}, mean return {ev['mean_return']:.1f}"
    if scenario.n_agents > 1:
        line += f" per UAV, score (fleet sum) {ev['mean_return_sum']:.1f}"
    return line


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fleet", description="Teach fleets of inspection drones to fly power "
                                               "plants by reinforcement learning.")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _add_train(sub)
    __import__("fleet.cli_runs", fromlist=["add_run_parsers"]).add_run_parsers(sub)
    __import__("fleet.cli_scenarios", fromlist=["add_scenarios_parser"]).add_scenarios_parser(sub)
    return parser


def _version() -> str:
    import fleet

    return f"fleet {fleet.__version__}"


def main(argv: Sequence[str] | None = None) -> int:
    from fleet.errors import RunError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except (CliError, ScenarioError, RunError) as exc:
        print(f"fleet {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("fleet: interrupted (the last checkpoint is kept; continue with --resume)",
              file=sys.stderr)
        return 130


def _json(obj) -> str:
    return json.dumps(obj, indent=2)


if __name__ == "__main__":
    sys.exit(main())
