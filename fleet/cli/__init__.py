"""The ``fleet`` command line. Every user error is one line on stderr and exit code 2.

One module per command group, each adding its parser to the sub-commands built here:
:mod:`fleet.cli.train` (``fleet train``), :mod:`fleet.cli.runs` (``eval``, ``compare``,
``render``), :mod:`fleet.cli.scenarios` (``fleet scenarios``) and :mod:`fleet.cli.settings`
(``fleet settings``). They share :mod:`fleet.cli.common` (the error, the option builders,
shared printing) and import neither each other nor this package.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from fleet.cli.common import (
    EXIT_USAGE,
    LEARNERS,
    TRAIN_OPTIONS,
    CliError,
    _Parser,
    add_setting_options,
    eval_line,
    int_at_least,
    option_name,
    setting_type,
)
from fleet.cli.field import add_field_parsers
from fleet.cli.runs import add_run_parsers
from fleet.cli.scenarios import add_scenarios_parser
from fleet.cli.settings import add_settings_parser
from fleet.cli.train import add_train_parser
from fleet.cli.view import add_view_parser
from fleet.envs.scenario import ScenarioError
from fleet.errors import RunError

__all__ = [
    "EXIT_USAGE",
    "LEARNERS",
    "TRAIN_OPTIONS",
    "CliError",
    "add_setting_options",
    "build_parser",
    "eval_line",
    "int_at_least",
    "main",
    "option_name",
    "setting_type",
]


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="fleet",
        description="Teach fleets of inspection drones to fly power "
        "plants by reinforcement learning.",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    add_train_parser(sub)
    add_run_parsers(sub)
    add_scenarios_parser(sub)
    add_settings_parser(sub)
    add_field_parsers(sub)
    add_view_parser(sub)
    return parser


def _version() -> str:
    import fleet

    return f"fleet {fleet.__version__}"


def main(argv: Sequence[str] | None = None) -> int:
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
