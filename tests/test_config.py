"""One source for every setting: ``DQNConfig``'s fields (the learner's), ``TrainSettings`` and
``EvalSettings`` (the rest). The ``training.dqn:`` model and the command line's options are made
from them, so each setting has one name, default, check and help, and a bad value is worded the
same from a file and from the command line.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import get_args

import pytest
import yaml
from conftest import fails_with_one_line
from pydantic import ValidationError

from fleet.algorithms import DQNConfig
from fleet.algorithms.config import LearnerKind
from fleet.cli import LEARNERS, TRAIN_OPTIONS, build_parser, option_name
from fleet.cli.common import switch_off_help
from fleet.cli.runs import COMPARE_BUDGET, COMPARE_EVAL, COMPARE_RENAME, EVAL_OPTIONS
from fleet.settings import (
    LEGACY_RULE_KEYS,
    DQNSettings,
    EvalSettings,
    GreedyRule,
    GreedySettings,
    TrainSettings,
    problem,
    setting_problem,
    settings_errors,
)

DATA = Path(__file__).resolve().parent / "data"
TINY = DATA / "train_tiny.yaml"


def _subparser(command: str) -> argparse.ArgumentParser:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[command]


def _options(command: str) -> dict[str, argparse.Action]:
    """``fleet command``'s options by their flag (``--n-envs``)."""
    return {
        flag: a
        for a in _subparser(command)._actions
        for flag in a.option_strings
        if flag.startswith("--") and flag != "--help"
    }


def _dqn_problems(dqn: dict) -> list[tuple[str, str]]:
    with pytest.raises(ValidationError) as info:
        TrainSettings(dqn=dqn)
    return [problem(e) for e in info.value.errors()]


# ---------------------------------------------------------------------- one definition
def test_the_dqn_model_is_made_of_dqnconfigs_fields():
    fields = dataclasses.fields(DQNConfig)
    # and the greedy rule's old keys, refused with their new names (training.greedy)
    assert list(DQNSettings.model_fields) == [f.name for f in fields] + list(LEGACY_RULE_KEYS)
    for f in fields:
        model = DQNSettings.model_fields[f.name]
        assert model.description == f.metadata["help"]
        assert model.default == (None if f.name == "learner" else f.default)
    learner = TrainSettings.model_fields["learner"]
    assert (learner.default, learner.description) == (DQNConfig.learner, fields[0].metadata["help"])
    assert get_args(learner.annotation) == get_args(LearnerKind) == LEARNERS


def test_the_greedy_model_is_made_of_the_rules_fields():
    """``training.greedy`` and the ``fleet eval`` options are the fields of GreedyRule: the
    same names, defaults (None for an option: the run's own), bounds and help."""
    fields = dataclasses.fields(GreedyRule)
    assert list(GreedySettings.model_fields) == [f.name for f in fields] == list(GreedyRule.names())
    for f in fields:
        model, option = GreedySettings.model_fields[f.name], EvalSettings.model_fields[f.name]
        assert model.default == f.default and option.default is None
        assert model.description == f.metadata["help"]
        assert option.description.startswith(f.metadata["help"])
        assert f.name.endswith({"Q": "_q", "deg": "_deg", "cells": "_cells"}[f.metadata["unit"]])
        for value, ok in ((f.metadata["le"], True), (f.metadata["le"] + 1, False), (-0.1, False)):
            assert (setting_problem(GreedySettings, f.name, value) is None) == ok
    assert TrainSettings(greedy={"hold_q": 0.5}).greedy_rule() == GreedyRule(hold_q=0.5)


def test_defaults_reach_the_learner_unchanged():
    assert TrainSettings().dqn_config() == DQNConfig()
    settings = TrainSettings(learner="qmix", dqn={"hidden": [32], "lr": 1, "grad_clip": None})
    cfg = settings.dqn_config()
    assert cfg == DQNConfig(learner="qmix", hidden=(32,), lr=1, grad_clip=None)
    assert type(cfg.lr) is int  # as written: no conversion on the way
    # the run's config.json keeps dqn: as written, not every default
    assert settings.model_dump(mode="json")["dqn"] == {"hidden": [32], "lr": 1, "grad_clip": None}
    assert TrainSettings().model_dump(mode="json")["dqn"] == {}


#: command -> (model, the fields it has options for, their renamed options)
EXPOSED = [
    ("train", TrainSettings, TRAIN_OPTIONS, {}),
    ("compare", TrainSettings, COMPARE_BUDGET, {}),
    ("compare", EvalSettings, COMPARE_EVAL, COMPARE_RENAME),
    ("eval", EvalSettings, EVAL_OPTIONS, {}),
]


@pytest.mark.parametrize(
    ("command", "model", "names", "rename"),
    EXPOSED,
    ids=["train", "compare-budget", "compare-eval", "eval"],
)
def test_every_setting_has_one_option_with_the_fields_default(command, model, names, rename):
    """Each field a command exposes has exactly one option there; its default (None where the
    scenario's value stands, else the field's) and its help come from the field."""
    options = _options(command)
    layered = model is TrainSettings
    for name in names:
        info, flag = model.model_fields[name], option_name(model, name, rename)
        action = options[flag]
        assert [a for a in options.values() if a.dest == action.dest] == [action], flag
        assert action.default == (None if layered else info.default), flag
        switch = isinstance(info.default, bool)
        if info.default is not None:
            shown = ("on" if info.default else "off") if switch else info.default
            assert action.help.endswith(f"{shown})"), (flag, action.help)
        if switch and flag.startswith("--no-"):
            assert switch_off_help(name, info) in action.help, (flag, action.help)
        else:
            assert info.description.split(".")[0].replace("``", "") in action.help
        assert (f"training.{name}" in action.help) == layered


def test_no_option_of_a_setting_is_written_by_hand():
    """Every ``fleet train`` option that stores a training setting is generated from it."""
    dests = {a.dest for a in _options("train").values()}
    assert dests & set(TrainSettings.model_fields) == set(TRAIN_OPTIONS)
    assert dests & set(EvalSettings.model_fields) <= set(TRAIN_OPTIONS)


def test_help_shows_the_defaults_of_the_definitions(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "training.n_envs, else 8)" in text
    assert "training.eval_episodes, else 100)" in text
    assert "training.learner, else shared)" in text
    with pytest.raises(SystemExit):
        build_parser().parse_args(["compare", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default shared,independent)" in text and "default 3" in text
    assert "(default: 200)" in text


# ---------------------------------------------------------------------- the same check
@pytest.mark.parametrize(
    ("option", "key", "value", "words"),
    [
        ("--n-envs", "n_envs", 0, "must be at least 1, got 0"),
        ("--n-envs", "n_envs", 2000, "must be at most 1024, got 2000"),
        ("--steps", "steps", 0, "must be at least 1, got 0"),
        ("--episodes", "episodes", -3, "must be at least 1, got -3"),
        ("--seed", "seed", 2**64, "must be at most 4294967295"),
        ("--eval-episodes", "eval_episodes", -1, "must be at least 0, got -1"),
        ("--learner", "learner", "central", "'qmix' (got 'central')"),
    ],
)
def test_a_bad_value_is_worded_the_same_from_the_file_and_the_command_line(
    tmp_path, capsys, option, key, value, words
):
    cli = fails_with_one_line(["train", str(TINY), option, str(value)], capsys, option, words)
    data = yaml.safe_load(TINY.read_text())
    data["training"][key] = value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    from_file = fails_with_one_line(["train", str(path)], capsys, f"training.{key}", words)
    assert cli.split(f"argument {option}: ")[1] == from_file.split(f"training.{key}: ")[1]
    assert main_validate(path, capsys).endswith(f"training.{key}: {cli.split(': ', 3)[3]}")


def main_validate(path: Path, capsys) -> str:
    """The one error line of ``fleet scenarios validate path``."""
    from fleet.cli import main

    assert main(["scenarios", "validate", str(path)]) == 2
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_compare_and_eval_check_their_settings_as_train_does(capsys):
    fails_with_one_line(
        ["compare", str(TINY), "--n-envs", "2000"],
        capsys,
        "--n-envs",
        "must be at most 1024, got 2000",
    )
    fails_with_one_line(
        ["compare", str(TINY), "--eval-episodes", "0"],
        capsys,
        "--eval-episodes",
        "must be at least 1, got 0",
    )
    fails_with_one_line(
        ["eval", "nowhere", "--episodes", "0"], capsys, "--episodes", "must be at least 1, got 0"
    )
    fails_with_one_line(
        ["eval", "nowhere", "--seed", "-1"], capsys, "--seed", "must be at least 0, got -1"
    )


# ---------------------------------------------------------------------- the dqn: checks
@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("n_step", 0),
        ("gamma", 0.0),
        ("gamma", 1.5),
        ("lr", -1e-3),
        ("lr", float("inf")),
        ("tau", 0.0),
        ("batch_size", 0),
        ("buffer_size", 8),  # smaller than batch_size
        ("learning_starts", -1),
        ("train_every", 0),
        ("updates_per_step", 0),
        ("target_every", 0),
        ("grad_clip", 0.0),
        ("eps_start", 1.2),
        ("eps_end", 0.5),  # above eps_start below
        ("eps_anneal_steps", -5),
        ("reward_scale", 0.0),
        ("mask_teammates", 11.0),
        ("mask_teammates", True),
        ("hold", -0.01),
        ("hold", 11.0),
        ("loss", "l1"),
        ("target_update", "polyak"),
        ("hidden", [64, 0]),
        ("hidden", [8] * 17),
        ("hidden", "64"),
        ("double_dqn", 1),
        ("dueling", "yes"),
        ("agent_id", None),
        ("n_step", 2.5),
        ("n_step", True),
        ("mixing_embed_dim", 1025),
        ("learner", "shared"),  # set at the top of training:
    ],
)
def test_dqn_rejects_bad_values_naming_the_field(field, value):
    dqn = {field: value, **({"eps_start": 0.1} if field == "eps_end" else {})}
    (key, text), *_ = _dqn_problems(dqn)
    assert key == f"dqn.{field}" and "\n" not in text


@pytest.mark.parametrize(
    ("dqn", "expected"),
    [
        ({"gamma": 1.5}, "must be a number in (0.0, 1.0], got 1.5"),
        ({"lr": -1}, "must be a number in (0.0, inf), got -1"),
        ({"mask_teammates": -1.0}, "must be a number in [0.0, 10.0], got -1.0"),
        ({"eps_start": 0.1, "eps_end": 0.5}, "must be a number in [0.0, eps_start (0.1)], got 0.5"),
        ({"buffer_size": 8}, "must be an integer >= batch_size (256), got 8"),
        ({"mixing_embed_dim": 0}, "must be an integer >= 1, got 0"),
        ({"mixing_embed_dim": 8.5}, "must be an integer >= 1, got 8.5"),
        ({"mixing_embed_dim": 4096}, "must be an integer <= 1024, got 4096"),
        ({"mask_blocked": "yes"}, "must be true or false"),
        ({"loss": "l1"}, "must be one of ['huber', 'l2'], got 'l1'"),
        ({"learner": "vdn"}, "set 'learner' at the top of training:, not in dqn:"),
        ({"n_stepz": 3}, "unknown key"),
    ],
)
def test_dqn_problems_in_words(dqn, expected):
    assert _dqn_problems(dqn)[0][1] == expected


def test_legal_dqn_edges_are_accepted():
    for dqn in (
        {"hidden": []},
        {"grad_clip": None},
        {"eps_start": 0.2, "eps_end": 0.2},
        {"buffer_size": 256, "batch_size": 256},
        {"gamma": 1},
        {"eps_anneal_steps": 0},
        {"mixing_embed_dim": 1024},
        {"hidden": [16_384] * 16},
    ):
        TrainSettings(dqn=dqn).dqn_config()


def test_a_bad_batch_size_does_not_also_blame_buffer_size():
    assert [key for key, _ in _dqn_problems({"batch_size": 0, "buffer_size": 8})] == [
        "dqn.batch_size"
    ]


def test_validate_lists_the_dqn_errors_after_the_others_unknown_keys_first():
    training = {"n_envs": 0, "n_envz": 1, "dqn": {"gamma": 2, "learning_startz": 1, "lr": -1}}
    keys = [err.key for err in settings_errors(training, "f.yaml")]
    assert keys == [
        "training.n_envs",
        "training.n_envz",
        "training.dqn.learning_startz",
        "training.dqn.gamma",
        "training.dqn.lr",
    ]
    assert str(settings_errors({"dqn": 5}, "f.yaml")[0]) == (
        "f.yaml: training.dqn: Input should be a valid dictionary (got 5)"
    )
