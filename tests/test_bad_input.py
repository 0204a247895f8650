"""A corpus of nasty inputs: each is one clear line and exit code 2 from ``fleet scenarios
validate``, ``fleet train`` and ``fleet settings``, through the same checks, before anything is
allocated.

Every case is ``tests/data/train_tiny.yaml`` with one fault. ``fleet train`` never trains here:
:class:`fleet.train.Trainer` is replaced by one that fails the test, so a fault that slips
through validation is a failure, not a training run.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from conftest import fails_with_one_line

from fleet.cli import main
from fleet.envs import InspectionEnv
from fleet.envs.scenario import MAX_GRID_CELLS, load_scenario
from fleet.envs.yaml_safe import MAX_DEPTH, YamlError, load_yaml

DATA = Path(__file__).resolve().parent / "data"
TINY_TEXT = (DATA / "train_tiny.yaml").read_text()


def _sub(old: str, new: str) -> str:
    assert old in TINY_TEXT, old
    return TINY_TEXT.replace(old, new, 1)


def _bomb(use: str) -> str:
    """A "billion laughs": 9 levels of 9 aliases each (9**10 strings expanded) under ``use``."""
    lines = ['l0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]" for i in range(1, 10)]
    return "\n".join(lines) + f"\n{use}\n"


STAGE = "curriculum: {stages: [{name: easy, overrides: %s}, {name: full}]}\n"

#: case -> (file text, words the one line must hold: the key first)
CASES: dict[str, tuple[str, tuple[str, ...]]] = {
    # numbers: finite, in range, integers that are integers
    "wind_speed_inf": (_sub("speed_kmh: 5.0", "speed_kmh: .inf"), ("wind.speed_kmh", "finite")),
    "wind_speed_bool": (_sub("speed_kmh: 5.0", "speed_kmh: true"), ("wind.speed_kmh",)),
    "wind_speed_beyond_any_gale": (
        _sub("speed_kmh: 5.0", "speed_kmh: 5000"),
        ("wind.speed_kmh", "500"),
    ),
    "bounds_inf": (
        _sub("bounds: [30, 30, 12]", "bounds: [30, .inf, 12]"),
        ("world.bounds[1]", "finite"),
    ),
    "bounds_nan": (
        _sub("bounds: [30, 30, 12]", "bounds: [30, .nan, 12]"),
        ("world.bounds[1]", "finite"),
    ),
    "bounds_too_many_cells": (
        _sub("bounds: [30, 30, 12]", "bounds: [100000, 100000, 1000]"),
        ("world.bounds", f"{MAX_GRID_CELLS:,}"),
    ),
    "reward_inf": (TINY_TEXT + "rewards: {reach: .inf}\n", ("rewards.reach", "finite")),
    "reward_huge": (TINY_TEXT + "rewards: {crash: -1.0e+300}\n", ("rewards.crash",)),
    "max_steps_1e30": (_sub("max_steps: 30", "max_steps: 1e30"), ("episode.max_steps", "integer")),
    "max_steps_1e15_float": (
        _sub("max_steps: 30", "max_steps: 1.0e+15"),
        ("episode.max_steps", "integer"),
    ),
    "max_steps_float": (_sub("max_steps: 30", "max_steps: 30.0"), ("episode.max_steps", "integer")),
    "max_steps_too_many": (
        _sub("max_steps: 30", "max_steps: 2000000"),
        ("episode.max_steps", "1000000"),
    ),
    "footprint_negative": (
        _sub("footprint: [2, 4]", "footprint: [-4, 2]"),
        ("obstacles.random[0].footprint[0]", "greater than 0"),
    ),
    "building_count_huge": (
        _sub("count: [1, 2]", "count: [1, 1000000000]"),
        ("obstacles.random[0].count[1]",),
    ),
    "box_negative_size": (
        _sub(
            "obstacles:\n",
            "obstacles:\n  fixed: [{shape: box, center: [15, 15, 2], size: [-1, 2, 2]}]\n",
        ),
        ("obstacles.fixed[0].size[0]", "greater than 0"),
    ),
    "obstacle_beyond_any_plant": (
        _sub(
            "obstacles:\n",
            "obstacles:\n  fixed: [{shape: box, center: [1.0e+300, 15, 2], size: [1, 2, 2]}]\n",
        ),
        ("obstacles.fixed[0].center[0]", "within"),
    ),
    "uav_count_true": (_sub("count: 1\n", "count: true\n"), ("uavs.count", "true or false")),
    "uav_count_float": (_sub("count: 1\n", "count: 1.0\n"), ("uavs.count", "integer")),
    "collisions_not_a_bool": (
        _sub("count: 1\n", "count: 1\n  mutual_collisions: 1\n"),
        ("uavs.mutual_collisions",),
    ),
    # the training: section, checked by validate as train checks it
    "steps_negative": (_sub("n_envs: 2", "n_envs: 2\n  steps: -5"), ("training.steps",)),
    "n_envs_zero": (_sub("n_envs: 2", "n_envs: 0"), ("training.n_envs",)),
    "checkpoint_seconds_negative": (
        _sub("checkpoint_seconds: 0.5", "checkpoint_seconds: -1"),
        ("training.checkpoint_seconds",),
    ),
    "checkpoint_seconds_inf": (
        _sub("checkpoint_seconds: 0.5", "checkpoint_seconds: .inf"),
        ("training.checkpoint_seconds", "finite"),
    ),
    "dqn_unknown_key": (
        _sub("learning_starts: 64", "learning_startz: 64"),
        ("training.dqn.learning_startz", "unknown key"),
    ),
    "dqn_hidden_too_wide": (
        _sub("hidden: [32, 32]", "hidden: [1000000000]"),
        ("training.dqn.hidden",),
    ),
    "dqn_mixing_embed_dim_zero": (
        _sub("learning_starts: 64", "learning_starts: 64, mixing_embed_dim: 0"),
        ("training.dqn.mixing_embed_dim", "must be an integer >= 1, got 0"),
    ),
    "dqn_mixing_embed_dim_huge": (
        _sub("learning_starts: 64", "learning_starts: 64, mixing_embed_dim: 1000000000"),
        ("training.dqn.mixing_embed_dim", "<= 1024"),
    ),
    "training_seed_beyond_32_bits": (
        _sub("n_envs: 2", "n_envs: 2\n  seed: 18446744073709551616"),
        ("training.seed", "4294967295"),
    ),
    "training_bool_as_int": (_sub("n_envs: 2", "n_envs: true"), ("training.n_envs",)),
    # YAML: duplicate keys, aliases, nesting, encoding
    "duplicate_top_key": (
        TINY_TEXT + "episode: {max_steps: 40}\n",
        ("episode", "duplicate key", "line 36", "line 28"),
    ),
    "duplicate_nested_key": (
        _sub("speed_kmh: 5.0", "speed_kmh: 5.0\n  speed_kmh: 9.0"),
        ("wind.speed_kmh", "duplicate key", "line 25"),
    ),
    "alias_bomb_under_name": (_bomb("name: *l9"), ("aliases are expanded",)),
    "alias_bomb_under_bounds": (_bomb("world: {bounds: *l9}"), ("aliases are expanded",)),
    "recursive_alias": (TINY_TEXT + "rewards: &r {idle: [*r]}\n", ("rewards.idle", "alias")),
    "deep_brackets": (
        TINY_TEXT + "layout: {params: {x: " + "[" * 5000 + "]" * 5000 + "}}\n",
        (f"nested deeper than {MAX_DEPTH}",),
    ),
    # curriculum stages
    "stage_changes_uav_count": (
        TINY_TEXT + STAGE % "{uavs: {count: 3}}",
        ("curriculum.stages[0].overrides.uavs.count", "easy", "number of UAVs"),
    ),
    "stage_overrides_training": (
        TINY_TEXT + STAGE % "{training: {n_envs: 4}}",
        ("curriculum.stages[0].overrides.training", "not overridable"),
    ),
    "stage_with_bad_number": (
        TINY_TEXT + STAGE % "{wind: {speed_kmh: .nan}}",
        ("curriculum.stages[0].overrides.wind.speed_kmh", "finite"),
    ),
    # messages that used to mislead
    "min_start_distance_impossible": (
        _sub("min_start_distance: 8.0", "min_start_distance: 80.0"),
        ("targets.min_start_distance", "at most"),
    ),
}


@pytest.fixture(autouse=True)
def _no_training(monkeypatch):
    """``fleet train`` fails the test if it gets as far as building a trainer."""

    class Refused:
        def __init__(self, *args, **kwargs) -> None:
            raise AssertionError("fleet train accepted the input and started training")

    monkeypatch.setattr("fleet.train.Trainer", Refused)


def _write(tmp_path: Path, name: str, text: str | bytes) -> Path:
    path = tmp_path / f"{name}.yaml"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def validate_fails_with_one_line(path: Path, capsys, *needles: str) -> str:
    """``fleet scenarios validate path`` prints one error line (stdout) and exits with 2."""
    code = main(["scenarios", "validate", str(path)])
    out, err = capsys.readouterr()
    assert code == 2, f"exit code {code}, output: {out!r}"
    assert err == "" and "Traceback" not in out
    lines = out.splitlines()
    assert len(lines) == 1, f"expected one line, got {lines!r}"
    assert lines[0].startswith(f"{path}: "), lines[0]
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"
    return lines[0]


def _train_argv(path: Path, tmp_path: Path) -> list[str]:
    return ["train", str(path), "--quiet", "--out", str(tmp_path / "run")]


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_file_is_one_line_from_validate_and_train(tmp_path, capsys, case):
    text, words = CASES[case]
    path = _write(tmp_path, case, text)
    t0 = time.monotonic()
    line = validate_fails_with_one_line(path, capsys, *words)
    assert line.count("(got ") <= 1, line
    train = fails_with_one_line(_train_argv(path, tmp_path), capsys, str(path), *words)
    assert train == f"fleet train: error: {line}"  # the same check, the same words
    settings = fails_with_one_line(["settings", str(path)], capsys, str(path), *words)
    assert settings == f"fleet settings: error: {line}"  # fleet settings checks as train does
    assert time.monotonic() - t0 < 20  # bounded: no alias expansion, no 36 TiB grid
    assert not (tmp_path / "run").exists()


def test_non_utf8_file(tmp_path, capsys):
    path = _write(
        tmp_path, "latin1", TINY_TEXT.replace("light wind", "vent léger").encode("latin-1")
    )
    validate_fails_with_one_line(path, capsys, "not UTF-8", "0xe9", "line 3")
    fails_with_one_line(_train_argv(path, tmp_path), capsys, str(path), "not UTF-8")


def test_nan_bounds_are_not_blamed_on_the_start_region(tmp_path, capsys):
    path = _write(tmp_path, "nan", _sub("bounds: [30, 30, 12]", "bounds: [.nan, .nan, .nan]"))
    main(["scenarios", "validate", str(path)])
    out = capsys.readouterr().out
    assert "outside the world" not in out
    assert {line.split(": ")[1] for line in out.splitlines()} == {
        "world.bounds[0]",
        "world.bounds[1]",
        "world.bounds[2]",
    }


def test_got_is_printed_once(tmp_path, capsys):
    path = _write(tmp_path, "reversed", _sub("footprint: [2, 4]", "footprint: [4, 2]"))
    line = validate_fails_with_one_line(path, capsys, "random[0].footprint", "low <= high")
    assert line.count("(got ") == 1, line


def test_impossible_min_start_distance_is_not_blamed_on_clearance(tmp_path, capsys):
    path = _write(tmp_path, "far", _sub("min_start_distance: 8.0", "min_start_distance: 80.0"))
    line = validate_fails_with_one_line(path, capsys, "targets.min_start_distance")
    assert "clearance" not in line


def test_validate_prints_every_error_of_scenario_and_training_at_once(tmp_path, capsys):
    text = (
        _sub("max_steps: 30", "max_steps: 0")
        .replace("n_envs: 2", "n_envs: 0")
        .replace("learning_starts: 64", "learning_startz: 64, gamma: 2, lr: -1")
    )
    path = _write(tmp_path, "many", text)
    assert main(["scenarios", "validate", str(path)]) == 2
    keys = [line.split(": ")[1] for line in capsys.readouterr().out.splitlines()]
    assert keys == [
        "episode.max_steps",
        "training.n_envs",
        "training.dqn.learning_startz",
        "training.dqn.gamma",
        "training.dqn.lr",
    ]
    fails_with_one_line(_train_argv(path, tmp_path), capsys, "episode.max_steps")


# ---------------------------------------------------------------- legal input
def test_legal_edge_cases_are_accepted(tmp_path, capsys):
    """A linear Q-network (``hidden: []``, documented), exponents without a dot (YAML 1.2
    floats), a merge key overriding what it brought in, anchors used a few times."""
    text = (
        _sub("hidden: [32, 32]", "hidden: []")
        .replace("checkpoint_seconds: 0.5", "checkpoint_seconds: 5e-1")
        .replace(
            "start: {low: [2, 2, 2], high: [8, 28, 6]}",
            "start: &box {low: [2, 2, 2], high: [8, 28, 6]}",
        )
    )
    text += "rewards: {<<: &r {reach: 400, crash: -400}, reach: 450}\nsensing: {neighbors: 0}\n"
    path = _write(tmp_path, "legal", text)
    assert main(["scenarios", "validate", str(path)]) == 0, capsys.readouterr().out
    scn = load_scenario(path)
    assert (scn.rewards.reach, scn.rewards.crash) == (450.0, -400.0)
    assert scn.training["dqn"]["hidden"] == [] and scn.training["checkpoint_seconds"] == 0.5


def test_a_large_world_within_the_limit_is_legal(tmp_path):
    path = _write(tmp_path, "big", _sub("bounds: [30, 30, 12]", "bounds: [1024, 1024, 16]"))
    assert load_scenario(path).world.bounds == (1024.0, 1024.0, 16.0)  # 2**24 cells exactly


def test_yaml_loader_limits_directly():
    assert load_yaml("a: &x [1, 2]\nb: *x\nc: *x\n") == {"a": [1, 2], "b": [1, 2], "c": [1, 2]}
    assert load_yaml("a: 1e3\nb: '1e3'\n") == {"a": 1000.0, "b": "1e3"}
    deepest = "a: " + "[" * (MAX_DEPTH - 1) + "]" * (MAX_DEPTH - 1)  # + the top mapping
    assert load_yaml(deepest) is not None
    with pytest.raises(YamlError, match=f"nested deeper than {MAX_DEPTH} levels at line 1"):
        load_yaml("a: " + "[" * MAX_DEPTH + "]" * MAX_DEPTH)


# ---------------------------------------------------------------- options
@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["train", str(DATA / "train_tiny.yaml"), "--seed", str(2**64)], ("--seed", "at most")),
        (["scenarios", "validate", str(DATA / "train_tiny.yaml"), "--seed", "-1"], ("--seed",)),
        (["scenarios", "show", str(DATA / "train_tiny.yaml"), "--seed", str(2**70)], ("--seed",)),
        (["settings", str(DATA / "train_tiny.yaml"), "--seed", str(2**64)], ("--seed", "at most")),
    ],
    ids=[
        "train-seed-beyond-64-bits",
        "validate-negative-seed",
        "show-huge-seed",
        "settings-seed-beyond-64-bits",
    ],
)
def test_seed_options_are_bounded(capsys, argv, words):
    fails_with_one_line(argv, capsys, *words)


def test_eval_export_to_a_place_that_cannot_be_written(tmp_path, capsys):
    """Refused before the run is even read (so before any episode is flown)."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    run = str(tmp_path / "no_run")
    fails_with_one_line(
        ["eval", run, "--export", str(a_file / "traj.json")],
        capsys,
        "--export",
        "is a file, not a folder",
    )
    fails_with_one_line(["eval", run, "--export", str(tmp_path)], capsys, "--export", "is a folder")
    fails_with_one_line(["eval", run, "--out", str(a_file)], capsys, "--out", "is a file")
    fails_with_one_line(
        ["eval", run, "--export", str(tmp_path / "new" / "traj.json")], capsys, "not a run"
    )  # a missing folder is legal: it is made


# ---------------------------------------------------------------- env API misuse
def test_actions_for_agents_that_do_not_exist():
    env = InspectionEnv(DATA / "train_tiny.yaml")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"'uav_7'.*not agents of this env.*uav_0"):
        env.step({"uav_0": 13, "uav_7": 13})
    with pytest.raises(ValueError, match="not agents"):
        env.step({0: 13})
    env.step({"uav_0": 13})  # the env goes on
    assert env.agents == ["uav_0"]
