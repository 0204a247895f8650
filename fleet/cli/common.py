"""What every ``fleet`` command shares: the error it raises, the exit code of a usage error,
the option builders that make an option from a setting's definition, and shared printing.

The command modules (``train``, ``runs``, ``scenarios``, ``settings``) import this module and
the layers below the CLI, never each other nor the package (:mod:`fleet.cli`, which imports
them all to build the parser).
"""

from __future__ import annotations

import argparse
import os
import re
import types
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from fleet.algorithms.config import LearnerKind  # no torch: the names only
from fleet.envs.scenario import Scenario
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
    """The first paragraph of a field's description, as plain text."""
    text = (info.description or "").split("\n\n")[0].replace("``", "")
    return re.sub(r"\s+", " ", text).strip()


#: what the ``--no-X`` option of a switch that is on by default does, where the setting's own
#: description (which says what the setting does when on) cannot be turned around in words
SWITCH_OFF_HELP = {"curriculum": "fly the scenario as written, no curriculum stages"}
#: ``; false = X`` in a switch's summary: what the setting's false means
_FALSE_MEANS = re.compile(r"[;,.]?\s*false\s*[=:]\s*(?P<off>[^.;]*)\.?\s*$")


def switch_off_help(name: str, info: FieldInfo) -> str:
    """What ``--no-NAME`` does, read forwards: the field's own ``off`` text (its
    ``json_schema_extra``), else :data:`SWITCH_OFF_HELP`, else "do not" and the summary."""
    extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
    if isinstance(extra.get("off"), str):
        return str(extra["off"])
    if name in SWITCH_OFF_HELP:
        return SWITCH_OFF_HELP[name]
    summary = _summary(info)
    found = _FALSE_MEANS.search(summary)
    main = summary[: found.start()] if found else summary.rstrip(".")
    text = f"do not {main[:1].lower()}{main[1:]}"
    return f"{text}: {found['off'].strip()}" if found and found["off"].strip() else text


def shown(value: Any) -> str:
    """A setting's value as a scenario file writes it (``true``, ``null``, ``[256, 256]``)."""
    if isinstance(value, bool):
        return str(value).lower()
    if value is None:
        return "null"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(shown(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {shown(v)}" for k, v in value.items()) + "}"
    return str(value)


def _help(name: str, info: FieldInfo, key: str | None) -> str:
    """The help of an option: what giving it does (a switch's ``--no-X`` turns it off), and the
    default: ``key``'s value in the scenario, else the field's, where ``key`` is given."""
    switch = _is_switch(info)
    if info.default is None:
        default = None
    else:
        default = ("on" if info.default else "off") if switch else shown(info.default)
    if key:
        default = f"the scenario's {key}" + (f", else {default}" if default else "")
    text = switch_off_help(name, info) if switch and info.default else _summary(info)
    return text.replace("%", "%%") + (f" (default: {default})" if default else "")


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
            "help": _help(name, info, f"{scenario_key}.{name}" if scenario_key else None),
        }
        if _is_switch(info):
            parser.add_argument(
                option, action="store_false" if info.default else "store_true", **kwargs
            )
            continue
        base = _base(info.annotation)
        choices = get_args(base) if get_origin(base) is Literal else None
        parser.add_argument(option, type=setting_type(model, name), choices=choices, **kwargs)


# ---------------------------------------------------------------------- shared options
positive_int = int_at_least(1)
seed_int = setting_type(TrainSettings, "seed")
#: every learner, in the order of ``LearnerKind``
LEARNERS: tuple[str, ...] = get_args(LearnerKind)
#: the settings that ``fleet train`` options set (fields of ``TrainSettings``); ``fleet
#: settings`` takes the same options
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


def add_train_options(parser: argparse.ArgumentParser) -> None:
    """The options of ``fleet train`` that set a training setting (:data:`TRAIN_OPTIONS`); one
    not given is None, so the scenario's ``training:`` value stands."""
    add_setting_options(parser, TrainSettings, TRAIN_OPTIONS, scenario_key="training")


def train_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The training settings the command line gives (None: not given)."""
    return {k: getattr(args, k) for k in TRAIN_OPTIONS}


# ---------------------------------------------------------------------- shared printing
def eval_line(ev: dict, scenario: Scenario) -> str:
    """The final evaluation in words, each rate saying what it is a rate of."""
    from fleet.collect import describe_rates  # torch: only once a run has finished

    line = f"{describe_rates(ev, scenario)}, mean return {ev['mean_return']:.1f}"
    if scenario.n_agents > 1:
        line += f" per UAV, score (fleet sum) {ev['mean_return_sum']:.1f}"
    return line


def check_writable(path: Path, option: str, folder: bool) -> None:
    """Refuse, before any episode is flown, a ``path`` that cannot be written: a folder (or,
    for ``folder``, a file) already there, or a nearest existing folder above it that is a
    file or not writable (missing folders are made when the results are written)."""
    if path.exists():
        if path.is_dir() != folder:
            raise CliError(f"{option} {path}: is a {'file' if folder else 'folder'}")
        above = path if folder else path.parent
    else:
        above = path.parent
        while not above.exists() and above != above.parent:
            above = above.parent
    if not above.is_dir():
        raise CliError(f"{option} {path}: {above} is a file, not a folder")
    if not os.access(above, os.W_OK | os.X_OK):
        raise CliError(f"{option} {path}: cannot write in {above} (permission denied)")
