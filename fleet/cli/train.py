"""``fleet train``: train a fleet on a scenario (or resume a run) and print what came of it.

Registered in :func:`fleet.cli.build_parser` by :func:`add_train_parser`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from fleet.cli.common import (
    TRAIN_OPTIONS,
    CliError,
    add_train_options,
    eval_line,
    option_name,
)
from fleet.envs.outcomes import success_name
from fleet.envs.scenario import Scenario, load_scenario
from fleet.settings import TrainSettings

#: those of ``TRAIN_OPTIONS`` that a resumed run keeps as it began (a budget, the device and the
#: evaluation may change)
FIXED_ON_RESUME = ("learner", "seed", "n_envs", "curriculum")


def add_train_parser(sub) -> None:
    """Add ``train`` to the ``fleet`` sub-command parsers."""
    p = sub.add_parser(
        "train",
        help="train DQN UAVs on a scenario",
        description="Train a fleet with DQN (shared or independent Q-networks) or VDN / QMIX "
        "on SCENARIO. Settings come from the scenario's training: section; "
        "options given here win (fleet settings SCENARIO prints them all).",
    )
    p.add_argument(
        "scenario",
        nargs="?",
        help="scenario YAML file or shipped scenario name (not needed with --resume)",
    )
    add_train_options(p)
    p.add_argument(
        "--out", type=Path, help="run folder (default runs/<scenario>__<learner>__<seed>__<time>)"
    )
    p.add_argument(
        "--resume",
        type=Path,
        metavar="RUN_DIR",
        help="continue a run from its last checkpoint (a budget given here extends it)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    from fleet.run_io import default_run_dir, load_run_config
    from fleet.settings import resolve_settings
    from fleet.train import Trainer, seed_everything

    overrides = {k: getattr(args, k) for k in TRAIN_OPTIONS}
    if args.resume:
        if args.scenario:
            raise CliError("give either SCENARIO or --resume RUN_DIR, not both")
        scenario, saved = load_run_config(args.resume)
        changed = [
            k for k in FIXED_ON_RESUME if overrides[k] is not None and overrides[k] != saved.get(k)
        ]
        if changed:
            raise CliError(f"{option_name(TrainSettings, changed[0])} cannot change when resuming")
        budget = {k: v for k, v in overrides.items() if k not in FIXED_ON_RESUME}
        settings = resolve_settings(scenario.model_copy(update={"training": saved}), budget)
        out = args.resume
    else:
        if not args.scenario:
            raise CliError("a SCENARIO file is required (or --resume RUN_DIR)")
        scenario = load_scenario(args.scenario)
        settings = resolve_settings(scenario, overrides)
        out = args.out or default_run_dir(scenario, settings)
    if not args.quiet:
        print(
            f"fleet train: {scenario.name} ({scenario.n_agents} UAV"
            f"{'s' if scenario.n_agents > 1 else ''}), learner {settings.learner}, "
            f"seed {settings.seed} -> {out}",
            flush=True,
        )
    seed_everything(settings.seed)  # a resumed run then takes its checkpoint's RNG states
    trainer = Trainer(scenario, settings, out, resume=bool(args.resume), quiet=args.quiet)
    summary = trainer.run()
    if not args.quiet:
        _print_summary(summary, out, scenario)
    return 0


def _print_summary(summary: dict, out: Path, scenario: Scenario) -> None:
    ev = summary["eval"] or {}
    print(
        f"done: {summary['episodes']} episodes, {summary['env_steps']} env steps in "
        f"{summary['wall_seconds']:.0f} s"
    )
    q = summary.get("time_to_quality")
    if q and summary.get("validations"):
        what = success_name(scenario.final.targets.mode)
        bar = f"{q['success_at_least']:.0%} {what}, ≤ {q['crashed_at_most']:.0%} crashed"
        when = (
            f"first at {q['env_steps']:,} env steps, {q['wall_seconds']:.0f} s"
            if q["env_steps"] is not None
            else "not reached in any validation"
        )
        print(f"time to quality (validation ≥ {bar}): {when}")
    if ev.get("episodes"):
        print(f"greedy evaluation on {ev['episodes']} unseen plants: {eval_line(ev, scenario)}")
    files = "summary.json, metrics.jsonl, learning_curve.png, paths.png, view.html"
    print(f"run folder: {out}  ({files})")
