"""The ``fleet`` command line. Every user error is one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import types
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from fleet.algorithms.config import LearnerKind  # no torch: the names only
from fleet.envs.outcomes import success_name
from fleet.envs.scenario import Scenario, ScenarioError, load_scenario
from fleet.settings import TrainSettings, out_of_bounds, setting_problem

EXIT_USAGE = 2


class CliError(Exception):
    """A problem with what the user asked for; printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors: one line, exit 2
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _whole_number(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def int_at_least(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse ``type``: a whole number >= ``minimum`` (and <= ``maximum``), else a
    one-line usage error."""

    def parse(text: str) -> int:
        value = _whole_number(text)
        problem = out_of_bounds(value, minimum, maximum)
        if problem:
            raise argparse.ArgumentTypeError(problem)
        return value

    return parse


# ---------------------------------------------------------------------- options from settings
def _base(annotation: Any) -> Any:
    """The type under ``X | None`` and ``Annotated[X, ...]``."""
    if get_origin(annotation) in (Union, types.UnionType):
        (annotation,) = [a for a in get_args(annotation) if a is not type(None)]
    return get_args(annotation)[0] if get_origin(annotation) is Annotated else annotation


def _is_switch(info: FieldInfo) -> bool:
    return _base(info.annotation) is bool


def option_name(model: type[BaseModel], name: str, rename: Mapping[str, str] | None = None) -> str:
    """The option that sets the field ``name`` of ``model``: ``--n-envs`` for ``n_envs``,
    ``--no-curriculum`` for a switch that is on by default, or ``rename[name]``."""
    if rename and name in rename:
        return rename[name]
    info, dashed = model.model_fields[name], name.replace("_", "-")
    return f"--no-{dashed}" if _is_switch(info) and info.default else f"--{dashed}"


def setting_type(model: type[BaseModel], name: str) -> Callable[[str], Any]:
    """An argparse ``type``: the text as the field ``name`` of ``model``, checked by that field;
    a bad value is a one-line usage error worded as the same value's in a scenario file."""
    base = _base(model.model_fields[name].annotation)
    convert = {int: _whole_number, float: _number}.get(base, str)

    def parse(text: str) -> Any:
        value = convert(text)
        problem = setting_problem(model, name, value)
        if problem:
            raise argparse.ArgumentTypeError(problem)
        return value

    return parse


def _summary(info: FieldInfo) -> str:
    """The first paragraph of a field's description, as plain text for argparse."""
    text = (info.description or "").split("\n\n")[0].replace("``", "")
    return re.sub(r"\s+", " ", text).strip().replace("%", "%%")


def _shown(value: Any) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def _help(info: FieldInfo, key: str | None) -> str:
    """The help of an option: the field's summary, what giving the option does to a switch, and
    the default: ``key``'s value in the scenario, else the field's, where ``key`` is given."""
    default = _shown(info.default) if info.default is not None else None
    if key:
        default = f"the scenario's {key}" + (f", else {default}" if default else "")
    off = " This option turns it off." if _is_switch(info) and info.default else ""
    return f"{_summary(info)}{off}" + (f" (default: {default})" if default else "")


def add_setting_options(
    parser: argparse.ArgumentParser,
    model: type[BaseModel],
    names: Sequence[str],
    *,
    scenario_key: str | None = None,
    rename: Mapping[str, str] | None = None,
) -> None:
    """Add to ``parser`` an option per field of ``model`` in ``names`` (see
    :func:`option_name`): type, choices, check, default and help all from the field.

    With ``scenario_key`` (``"training"``), an option not given is None, so the scenario's
    ``training:`` value (else the field's default) stands; without it, the field's default.
    A renamed option stores at its own name (``--eval-episodes``: ``eval_episodes``)."""
    for name in names:
        info, option = model.model_fields[name], option_name(model, name, rename)
        renamed = rename is not None and name in rename
        kwargs: dict[str, Any] = {
            "dest": option.removeprefix("--").replace("-", "_") if renamed else name,
            "default": None if scenario_key else info.default,
            "help": _help(info, f"{scenario_key}.{name}" if scenario_key else None),
        }
        if _is_switch(info):
            parser.add_argument(
                option, action="store_false" if info.default else "store_true", **kwargs
            )
            continue
        base = _base(info.annotation)
        choices = get_args(base) if get_origin(base) is Literal else None
        parser.add_argument(option, type=setting_type(model, name), choices=choices, **kwargs)


# ---------------------------------------------------------------------- fleet train
positive_int = int_at_least(1)
seed_int = setting_type(TrainSettings, "seed")
#: every learner, in the order of ``LearnerKind``
LEARNERS: tuple[str, ...] = get_args(LearnerKind)
#: the settings that ``fleet train`` options set (fields of ``TrainSettings``)
TRAIN_OPTIONS = (
    "learner",
    "seed",
    "steps",
    "episodes",
    "n_envs",
    "device",
    "eval_episodes",
    "curriculum",
)
#: those a resumed run keeps as it began (a budget, the device and the evaluation may change)
FIXED_ON_RESUME = ("learner", "seed", "n_envs", "curriculum")


def _add_train(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train DQN UAVs on a scenario",
        description="Train a fleet with DQN (shared or independent Q-networks) or VDN / QMIX "
        "on SCENARIO. Settings come from the scenario's training: section; "
        "options given here win.",
    )
    p.add_argument(
        "scenario",
        nargs="?",
        help="scenario YAML file or shipped scenario name (not needed with --resume)",
    )
    add_setting_options(p, TrainSettings, TRAIN_OPTIONS, scenario_key="training")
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
    print(f"run folder: {out}  (summary.json, metrics.jsonl, learning_curve.png, paths.png)")


def eval_line(ev: dict, scenario: Scenario) -> str:
    """The final evaluation in words, each rate saying what it is a rate of."""
    from fleet.collect import describe_rates  # torch: only once a run has finished

    line = f"{describe_rates(ev, scenario)}, mean return {ev['mean_return']:.1f}"
    if scenario.n_agents > 1:
        line += f" per UAV, score (fleet sum) {ev['mean_return_sum']:.1f}"
    return line


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="fleet",
        description="Teach fleets of inspection drones to fly power "
        "plants by reinforcement learning.",
    )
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
        print(
            "fleet: interrupted (the last checkpoint is kept; continue with --resume)",
            file=sys.stderr,
        )
        return 130
    except BrokenPipeError:  # `fleet scenarios list | head`: the reader left; not an error
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that the exit's flush writes nowhere
        return 0


def _json(obj) -> str:
    return json.dumps(obj, indent=2)


if __name__ == "__main__":
    sys.exit(main())
