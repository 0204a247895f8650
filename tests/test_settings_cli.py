"""``fleet settings SCENARIO``: every setting a run would use, each with its value and source.

Scenarios are ``tests/data/train_tiny.yaml`` with a section or two changed, so each source
(``default``, ``scenario``, ``stage N``, ``command line``) is known from the file itself.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
import yaml
from conftest import fails_with_one_line

from fleet.cli import build_parser, main
from fleet.settings import LEGACY_RULE_KEYS, EvalSettings, GreedyRule, TrainSettings

DATA = Path(__file__).resolve().parent / "data"
TINY = DATA / "train_tiny.yaml"


def _write(tmp_path: Path, **changes) -> Path:
    data = yaml.safe_load(TINY.read_text())
    data.update(changes)
    path = tmp_path / "scn.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _rows(argv: list[str], capsys) -> dict[str, dict]:
    """``fleet settings ARGV --json``: key -> row."""
    assert main(["settings", *argv, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rows = {row["key"]: row for row in doc["settings"]}
    assert len(rows) == len(doc["settings"]), "a key listed twice"
    return rows


def test_each_value_says_where_it_came_from(capsys):
    rows = _rows([str(TINY)], capsys)
    # written in the file
    assert rows["training.n_envs"] == {
        "section": "training",
        "key": "training.n_envs",
        "value": 2,
        "source": "scenario",
        "default": TrainSettings.model_fields["n_envs"].default,
    }
    assert (rows["training.dqn.hidden"]["value"], rows["training.dqn.hidden"]["source"]) == (
        [32, 32],
        "scenario",
    )
    assert (rows["wind.speed_kmh"]["value"], rows["wind.speed_kmh"]["source"]) == (5.0, "scenario")
    assert rows["obstacles.random[0].count"]["value"] == [1, 2]
    # untouched: the code's default
    assert (rows["training.seed"]["value"], rows["training.seed"]["source"]) == (0, "default")
    assert rows["training.dqn.gamma"]["source"] == "default"
    assert rows["wind.shear_exponent"]["source"] == "default"
    assert rows["battery.capacity"]["source"] == "default"
    # a nested default the file leaves alone (a generator's yaw) is the code's too
    assert rows["obstacles.random[0].yaw"]["source"] == "default"


def test_an_option_on_the_command_line_says_so(capsys):
    rows = _rows([str(TINY), "--seed", "3", "--no-curriculum"], capsys)
    assert (rows["training.seed"]["value"], rows["training.seed"]["source"]) == (3, "command line")
    assert rows["training.curriculum"]["value"] is False
    assert rows["training.curriculum"]["source"] == "command line"
    assert rows["training.n_envs"]["source"] == "scenario"  # the file's value still stands


def test_a_budget_on_the_command_line_replaces_the_files(tmp_path, capsys):
    path = _write(tmp_path, training={"steps": 500})
    rows = _rows([str(path), "--episodes", "7"], capsys)
    assert (rows["training.episodes"]["value"], rows["training.episodes"]["source"]) == (
        7,
        "command line",
    )
    assert (rows["training.steps"]["value"], rows["training.steps"]["source"]) == (
        None,
        "command line",
    )


def test_a_curriculum_stage_that_overrides_a_key_shows_its_value(tmp_path, capsys):
    curriculum = {
        "stages": [
            {
                "name": "calm",
                "overrides": {"wind": {"speed_kmh": 1.0}, "obstacles": {"random": []}},
            },
            {"name": "full", "overrides": {}},
        ]
    }
    path = _write(tmp_path, curriculum=curriculum)
    rows = _rows([str(path)], capsys)
    wind = rows["wind.speed_kmh"]
    assert (wind["value"], wind["source"]) == (5.0, "scenario")
    assert wind["stages"] == [{"stage": 0, "name": "calm", "value": 1.0}]
    assert "stages" not in rows["wind.shear_exponent"]  # no stage touches it
    # the stage empties the file's list of generators: its keys are not there at that stage
    assert rows["obstacles.random[0].count"]["stages"] == [
        {"stage": 0, "name": "calm", "absent": True}
    ]
    assert rows["curriculum.stages[0].name"]["value"] == "calm"
    assert not any("overrides" in key for key in rows)

    assert main(["settings", str(path)]) == 0
    table = capsys.readouterr().out.splitlines()
    at = next(i for i, line in enumerate(table) if line.split()[:1] == ["speed_kmh"])
    assert table[at].split()[1:3] == ["5.0", "scenario"]
    assert table[at + 1].split() == ["stage", "0", "(calm)", "1.0", "stage", "0"]


def test_a_stage_that_adds_what_the_file_lacks(tmp_path, capsys):
    """The file has no random obstacles; a stage adds a generator: rows of its own."""
    generator = {"kind": "buildings", "count": [1, 1], "footprint": [2, 3], "height": [4, 5]}
    curriculum = {"stages": [{"name": "one", "overrides": {"obstacles": {"random": [generator]}}}]}
    path = _write(tmp_path, obstacles={"random": []}, curriculum=curriculum)
    rows = _rows([str(path)], capsys)
    assert rows["obstacles.random"]["value"] == []
    assert rows["obstacles.random"]["stages"] == [{"stage": 0, "name": "one", "absent": True}]
    count = rows["obstacles.random[0].count"]
    assert count["absent"] and "value" not in count
    assert count["stages"] == [{"stage": 0, "name": "one", "value": [1, 1]}]
    assert main(["settings", str(path)]) == 0
    assert "random[0].count" in capsys.readouterr().out


def test_every_setting_is_listed(capsys):
    rows = _rows([str(TINY)], capsys)
    keys = set(rows)
    for name in TrainSettings.model_fields:
        nested = [k for k in keys if k.startswith(f"training.{name}.")]
        assert f"training.{name}" in keys or nested, f"training.{name} missing"
    dqn = TrainSettings.model_fields["dqn"].annotation.model_fields
    refused = {"learner", *LEGACY_RULE_KEYS}
    assert {f"training.dqn.{n}" for n in dqn if n not in refused} <= keys
    assert not {f"training.dqn.{n}" for n in refused} & keys
    assert {f"training.greedy.{n}" for n in GreedyRule.names()} <= keys
    assert {f"eval.{n}" for n in EvalSettings.model_fields} <= keys
    for section in ("world", "uavs", "targets", "wind", "battery", "rewards", "episode"):
        assert any(k.startswith(f"{section}.") for k in keys), section
    assert {"sensing.ray_range", "wind.gusts.sigma_kmh", "uavs.start.low"} <= keys
    assert all(row["source"] in {"default", "scenario", "command line"} for row in rows.values())


def test_the_table_marks_values_that_differ_from_the_code_and_says_why(capsys):
    assert main(["settings", str(TINY)]) == 0
    out = capsys.readouterr().out
    lines: dict[str, str] = {}  # the first row of each name: the training section's
    for line in out.splitlines():
        if line.startswith("  "):
            lines.setdefault(line.split()[0], line)
    default = TrainSettings.model_fields["n_envs"].default
    assert lines["n_envs"].split()[1:] == ["2", "scenario", "code", "default:", str(default)]
    assert "code default" not in lines["seed"]
    assert "fleet_inspection and paper_fleet15" in " ".join(out.split())  # why not the defaults
    for header in ("training", "training.dqn", "eval", "world", "wind"):
        assert header in out.splitlines(), header


def test_a_shipped_scenario_by_name(capsys):
    rows = _rows(["single_uav", "--learner", "independent"], capsys)
    assert (rows["training.learner"]["value"], rows["training.learner"]["source"]) == (
        "independent",
        "command line",
    )
    assert rows["training.dqn.gamma"]["source"] == "scenario"


@pytest.mark.parametrize(
    ("training", "argv", "words"),
    [
        ({"bogus": 1}, [], ("training.bogus", "unknown")),
        ({"dqn": {"gama": 0.9}}, [], ("training.dqn.gama",)),
        ({}, ["--seed", "-1"], ("--seed", "at least 0")),
        ({}, ["--learner", "central"], ("--learner",)),
    ],
    ids=["unknown-key", "unknown-dqn-key", "negative-seed", "unknown-learner"],
)
def test_a_bad_scenario_or_option_is_one_line(tmp_path, capsys, training, argv, words):
    path = _write(tmp_path, training=training)
    fails_with_one_line(["settings", str(path), *argv], capsys, *words)


def test_a_missing_scenario_is_one_line(tmp_path, capsys):
    fails_with_one_line(["settings", str(tmp_path / "nowhere.yaml")], capsys, "nowhere.yaml")


# ---------------------------------------------------------------------- train and settings agree
#: ``fleet train``'s options that say where the run goes, not how it trains; and settings' own
RUN_FOLDER_OPTIONS = {"--out", "--resume", "--quiet"}
SETTINGS_OWN = {"--json"}
#: values tried on every option that takes one: words, signs, fractions, NaN, huge numbers,
#: devices this machine lacks or torch does not know
BAD_VALUES = ["", "x", "-1", "0", "1.5", "nan", "inf", "1e99", "2**40", "99999999999"]
BAD_VALUES += ["true", "tpu", "cuda", "cuda:7", "cpu:x", "mps", "shared ", "qmix\n"]


def _options(command: str) -> dict[str, argparse.Action]:
    """Option string -> its argparse action, of ``fleet COMMAND``."""
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    parser = sub.choices[command]
    return {s: a for a in parser._actions for s in a.option_strings if s not in ("-h", "--help")}


def _outcome(argv: list[str], capsys) -> tuple[int, str]:
    """Exit code and stderr of ``fleet ARGV`` (argparse's errors exit from inside)."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.splitlines()) <= 1, err
    return int(code or 0), err.strip()


def test_settings_takes_every_option_of_train():
    train, settings = _options("train"), _options("settings")
    assert set(train) - RUN_FOLDER_OPTIONS == set(settings) - SETTINGS_OWN
    for name in set(train) - RUN_FOLDER_OPTIONS:
        a, b = train[name], settings[name]
        assert (a.dest, a.choices, a.nargs, a.default) == (b.dest, b.choices, b.nargs, b.default)


def _agree(argv: list[str], blocked: Path, capsys) -> None:
    """``fleet train ARGV`` and ``fleet settings ARGV``: both refuse with the same line, or both
    accept (train then stops at its run folder, which cannot be made: nothing is trained)."""
    code, line = _outcome(["train", *argv, "--out", str(blocked / "run"), "--quiet"], capsys)
    accepted = code == 2 and "cannot make the run folder" in line
    s_code, s_line = _outcome(["settings", *argv], capsys)
    if accepted:
        assert s_code == 0, f"train takes {argv}, settings refuses it: {s_line}"
    else:
        assert code == 2 and line.startswith("fleet train: error: "), (argv, code, line)
        assert s_code == 2, f"train refuses {argv} ({line}), settings takes it"
        assert s_line == line.replace("fleet train", "fleet settings", 1)
    capsys.readouterr()


@pytest.mark.parametrize(
    "option",
    sorted(o for o, a in _options("train").items() if o not in RUN_FOLDER_OPTIONS and a.nargs != 0),
)
def test_a_value_train_refuses_settings_refuses_with_the_same_line(option, tmp_path, capsys):
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    for value in BAD_VALUES:
        _agree([str(TINY), option, value], blocked, capsys)


@pytest.mark.parametrize(
    "training",
    [{"device": "tpu"}, {"device": "cuda:3"}, {"n_envs": 0}, {"seed": -1}, {"learner": "ppo"}],
)
def test_a_files_value_train_refuses_settings_refuses_alike(training, tmp_path, capsys):
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    _agree([str(_write(tmp_path, training=training))], blocked, capsys)
    _agree([str(tmp_path / "nowhere.yaml")], blocked, capsys)
