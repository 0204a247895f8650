"""``fleet`` on the command line: a smoke run on a tiny budget, the help, and bad input.

Every bad input must end in one line on stderr and exit code 2, never a traceback. Runs use
``tests/data/train_tiny.yaml`` (a 30 x 30 x 12 plant, 30-step episodes, 2 env copies, a
32-32 Q-network), so a 300-step run takes a few seconds.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import pytest
import torch
import yaml
from conftest import SCENARIO_DIR, fails_with_one_line

from fleet.cli import main
from fleet.envs.scenario import load_scenario

DATA = Path(__file__).resolve().parent / "data"
TINY = DATA / "train_tiny.yaml"
RUN_FILES = (
    "config.json",
    "metrics.jsonl",
    "checkpoint.pt",
    "model.pt",
    "summary.json",
    "learning_curve.png",
    "paths.png",
)
OPTIONS = ("--learner", "--seed", "--steps", "--episodes", "--out", "--resume", "--device")
OUTCOMES = {"reached", "crashed", "battery", "timeout"}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _env() -> dict[str, str]:
    """Environment of a child ``fleet``: one torch/BLAS thread, headless matplotlib."""
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def _argv(scenario: Path | None, options: str = "", out: Path | None = None) -> list[str]:
    """``fleet train`` arguments: ``scenario``, the space-separated ``options``, ``--out out``."""
    argv = ["train", *([str(scenario)] if scenario else []), *options.split()]
    return argv + (["--out", str(out)] if out else [])


def _fleet_script() -> str:
    """The installed ``fleet`` console script next to this interpreter."""
    script = Path(sys.executable).with_name("fleet")
    if not script.exists():
        pytest.skip("the fleet console script is not installed next to the interpreter")
    return str(script)


def _write_scenario(path: Path, **changes) -> Path:
    """``train_tiny.yaml`` with top-level sections replaced by ``changes``, written to ``path``."""
    data = yaml.safe_load(TINY.read_text())
    data.update(changes)
    path.write_text(yaml.safe_dump(data))
    return path


def _check_run_folder(out: Path, learner: str, steps: int, n_uavs: int = 1) -> None:
    """Everything a finished run leaves behind is there and readable."""
    for name in RUN_FILES:
        assert (out / name).is_file(), f"{name} missing from the run folder"

    config = json.loads((out / "config.json").read_text())
    assert config["learner"] == learner
    assert config["settings"]["learner"] == learner
    assert config["settings"]["steps"] == steps
    assert config["scenario"]["name"] == "train_tiny"

    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert lines, "no episode finished in the run"
    rows = [json.loads(line) for line in lines]  # every line is one valid JSON object
    assert [r["episode"] for r in rows] == list(range(1, len(rows) + 1))
    for r in rows:
        assert len(r["return"]) == n_uavs and len(r["energy"]) == n_uavs
        assert len(r["outcome"]) == n_uavs and len(r["crash"]) == n_uavs
        assert r["return_sum"] == pytest.approx(sum(r["return"]), abs=1e-3)
        assert set(r["outcome"]) <= OUTCOMES
        assert 1 <= r["steps"] <= 30  # episode.max_steps
        assert all(e >= 0 for e in r["energy"])
        assert r["stage"] == 0
        assert 0.0 <= r["epsilon"] <= 1.0
    env_steps = [r["env_steps"] for r in rows]
    assert env_steps == sorted(env_steps)

    ckpt = torch.load(out / "checkpoint.pt", map_location="cpu", weights_only=True)
    assert ckpt["episodes"] == len(rows)
    assert ckpt["learner"]["counters"]["env_steps"] == steps
    model = torch.load(out / "model.pt", map_location="cpu", weights_only=True)
    assert model["dims"]["n_agents"] == n_uavs and model["dims"]["n_actions"] == 27
    assert model["qnet"], "model.pt holds no weights"

    summary = json.loads((out / "summary.json").read_text())
    assert summary["learner"] == learner
    assert summary["env_steps"] == steps
    assert summary["episodes"] == len(rows)
    assert summary["gradient_steps"] > 0  # learning_starts 64 < 300 steps
    ev = summary["eval"]
    assert ev["episodes"] == 4  # training.eval_episodes
    rates = [ev[f"{k}_rate"] for k in ("reached", "crashed", "battery", "timeout")]
    assert all(0.0 <= r <= 1.0 for r in rates)
    assert sum(rates) == pytest.approx(1.0)

    for name in ("learning_curve.png", "paths.png"):
        raw = (out / name).read_bytes()
        assert raw[:8] == PNG_MAGIC, f"{name} is not a PNG"
        assert len(raw) > 10_000, f"{name} is suspiciously small ({len(raw)} bytes)"
        height, width = matplotlib.image.imread(out / name).shape[:2]
        assert height >= 200 and width >= 200


# ---------------------------------------------------------------------- smoke runs
@pytest.mark.slow
def test_train_smoke_in_process(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_argv(TINY, "--steps 300", out)) == 0
    _check_run_folder(out, "shared", 300)
    printed = capsys.readouterr()
    assert "greedy evaluation on 4 unseen plants" in printed.out
    assert printed.err == ""


@pytest.mark.slow
def test_train_smoke_subprocess_independent_fleet(tmp_path):
    """``python -m fleet.cli`` in a fresh interpreter: 3 UAVs, one Q-network each."""
    scenario = _write_scenario(
        tmp_path / "train_tiny.yaml",
        uavs={"count": 3, "start": {"low": [2, 2, 2], "high": [8, 28, 6]}},
    )
    out = tmp_path / "run"
    argv = _argv(scenario, "--steps 300 --learner independent --quiet", out)
    proc = subprocess.run(
        [sys.executable, "-m", "fleet.cli", *argv],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and proc.stderr == ""  # --quiet
    _check_run_folder(out, "independent", 300, n_uavs=3)
    qnet = torch.load(out / "model.pt", weights_only=True)["qnet"]
    assert any(w.ndim >= 2 and w.shape[0] == 3 for w in qnet.values()), (
        "independent learner: expected parameters stacked over the 3 UAVs"
    )


def test_default_run_name_carries_scenario_learner_and_seed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    options = "--steps 100 --learner independent --seed 3 --eval-episodes 0 --quiet"
    assert main(_argv(TINY, options)) == 0
    runs = list((tmp_path / "runs").iterdir())
    assert len(runs) == 1
    assert re.fullmatch(r"train_tiny__independent__3__\d{8}-\d{6}", runs[0].name), runs[0].name
    summary = json.loads((runs[0] / "summary.json").read_text())
    assert (summary["learner"], summary["seed"]) == ("independent", 3)


# ---------------------------------------------------------------------- help
def test_top_level_help_from_the_console_script():
    proc = subprocess.run(
        [_fleet_script(), "--help"], capture_output=True, text=True, env=_env(), timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert "train" in proc.stdout
    assert proc.stderr == ""


def test_train_help_lists_every_option(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for option in (*OPTIONS, "--no-curriculum", "--n-envs", "--quiet"):
        assert option in text, f"{option} missing from `fleet train --help`"


def test_top_level_help_in_process(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "train" in capsys.readouterr().out


def test_no_curriculum_help_says_what_the_flag_does(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert (
        "--no-curriculum fly the scenario as written, no curriculum stages "
        "(default: the scenario's training.curriculum, else on)"
    ) in text


def _switch_helps() -> dict[str, str]:
    """``fleet COMMAND --no-X`` -> its help, for every such option of every command."""
    from fleet.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return {
        f"{command} {flag}": action.help
        for command, parser in sub.choices.items()
        for action in parser._actions
        for flag in action.option_strings
        if flag.startswith("--no-")
    }


def test_every_no_flag_reads_forwards():
    """A ``--no-X`` option says what giving it does, not what X does when on."""
    helps = _switch_helps()
    assert {"train --no-curriculum", "eval --no-oracle", "compare --no-oracle"} <= set(helps)
    for flag, text in helps.items():
        assert "turns it off" not in text, (flag, text)
        assert text.endswith("on)"), (flag, text)  # the setting is on unless the flag is given
    assert helps["eval --no-oracle"].startswith("do not set the flights against the oracle")


def test_the_cli_package_imports_no_command_from_another():
    """The command modules import the common module, never each other nor the package."""
    import ast

    package = Path(__file__).resolve().parents[1] / "fleet" / "cli"
    commands = {p.stem for p in package.glob("*.py")} - {"__init__", "__main__", "common"}
    assert {"train", "runs", "scenarios", "settings"} <= commands
    for name in commands:
        tree = ast.parse((package / f"{name}.py").read_text())
        imported = {
            node.module
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and node.module
        } | {a.name for node in ast.walk(tree) if isinstance(node, ast.Import) for a in node.names}
        cli = {m for m in imported if m == "fleet.cli" or m.startswith("fleet.cli.")}
        assert cli <= {"fleet.cli.common"}, (name, cli)
        assert "__import__" not in (package / f"{name}.py").read_text(), name


# ---------------------------------------------------------------------- bad input
def test_unknown_learner(tmp_path, capsys):
    line = fails_with_one_line(
        _argv(TINY, "--learner foo", tmp_path / "r"), capsys, "--learner", "foo"
    )
    assert all(name in line for name in ("shared", "independent", "vdn", "qmix"))
    assert not (tmp_path / "r").exists()


def test_learner_names_come_from_one_place():
    """``--learner``, ``fleet compare --learners`` and the settings take the names of
    ``LearnerKind``; the command line imports no torch to offer them."""
    from typing import get_args

    from fleet.algorithms.config import LearnerKind
    from fleet.cli import LEARNERS
    from fleet.settings import Learner, TrainSettings

    assert LEARNERS == get_args(LearnerKind) == get_args(Learner)
    assert LEARNERS == ("shared", "independent", "vdn", "qmix")
    assert {TrainSettings(learner=name).learner for name in LEARNERS} == set(LEARNERS)
    code = "import sys, fleet.cli; print('torch' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=_env(), check=True
    ).stdout
    assert out.strip() == "False"


@pytest.mark.parametrize("budget", ["--steps 0", "--episodes 0", "--steps -5", "--steps many"])
def test_budget_must_be_positive(tmp_path, capsys, budget):
    fails_with_one_line(_argv(TINY, budget, tmp_path / "r"), capsys, budget.split()[0])
    assert not (tmp_path / "r").exists()


def test_scenario_with_unknown_key(tmp_path, capsys):
    path = _write_scenario(
        tmp_path / "bad.yaml",
        uavs={"count": 1, "colour": "red", "start": {"low": [2, 2, 2], "high": [8, 28, 6]}},
    )
    argv = _argv(path, out=tmp_path / "r")
    fails_with_one_line(argv, capsys, str(path), "uavs.colour", "unknown key")
    assert not (tmp_path / "r").exists()


def test_scenario_with_bad_value(tmp_path, capsys):
    path = _write_scenario(tmp_path / "bad.yaml", episode={"max_steps": 0})
    fails_with_one_line(["train", str(path)], capsys, str(path), "episode.max_steps")


@pytest.mark.parametrize(
    ("training", "key"),
    [
        ({"dqn": {"hidden": [32], "learning_startz": 64}}, "training.dqn.learning_startz"),
        ({"dqn": {"gamma": 1.5}}, "training.dqn.gamma"),
        ({"dqn": {"learner": "shared"}}, "training.dqn.learner"),
        ({"n_envz": 2}, "training.n_envz"),
        ({"n_envs": 0}, "training.n_envs"),
        ({"dqn": {"mask_blocked": "yes"}}, "training.dqn.mask_blocked: must be true or false"),
        (
            {"learner": "qmix", "dqn": {"mixing_embed_dim": 0}},
            "training.dqn.mixing_embed_dim: must be an integer >= 1, got 0",
        ),
        (
            {"dqn": {"mixing_embed_dim": 4096}},
            "training.dqn.mixing_embed_dim: must be an integer <= 1024, got 4096",
        ),
        (
            {"dqn": {"mixing_embed_dim": 8.5}},
            "training.dqn.mixing_embed_dim: must be an integer >= 1, got 8.5",
        ),
        (
            {"learner": "vdn", "dqn": {"mixer_shared": "no"}},
            "training.dqn.mixer_shared: must be true or false",
        ),
        ({"learner": "qmx"}, "training.learner"),
    ],
    ids=[
        "unknown-dqn-key",
        "dqn-out-of-range",
        "dqn-learner",
        "unknown-key",
        "bad-value",
        "dqn-not-a-bool",
        "mixing-embed-dim-zero",
        "mixing-embed-dim-too-wide",
        "mixing-embed-dim-float",
        "mixer-shared-not-a-bool",
        "unknown-learner-in-file",
    ],
)
def test_scenario_with_bad_training_key(tmp_path, capsys, training, key):
    path = _write_scenario(tmp_path / "bad.yaml", training=training)
    fails_with_one_line(_argv(path, out=tmp_path / "r"), capsys, str(path), key)
    assert not (tmp_path / "r").exists()


def test_seed_must_not_be_negative(tmp_path, capsys):
    fails_with_one_line(_argv(TINY, "--seed -1", tmp_path / "r"), capsys, "seed")
    assert not (tmp_path / "r").exists()


def test_out_that_is_a_file(tmp_path, capsys):
    path = tmp_path / "afile"
    path.write_text("x")
    fails_with_one_line(_argv(TINY, "--steps 10", path), capsys, str(path))
    assert path.read_text() == "x"


def test_missing_scenario_file(tmp_path, capsys):
    missing = tmp_path / "nowhere.yaml"
    fails_with_one_line(["train", str(missing)], capsys, str(missing))


def test_scenario_or_resume_required(capsys):
    fails_with_one_line(["train"], capsys, "SCENARIO")


def _tiny_run(out: Path) -> Path:
    """A finished 20-step run in ``out`` (no evaluation), to resume or collide with."""
    assert main(_argv(TINY, "--steps 20 --eval-episodes 0 --quiet", out)) == 0
    return out


def test_resume_of_unreadable_checkpoint(tmp_path, capsys):
    run = _tiny_run(tmp_path / "run")
    (run / "checkpoint.pt").write_bytes(os.urandom(64) + b"\x00garbage\xff" * 10)
    fails_with_one_line(["train", "--resume", str(run)], capsys, "checkpoint.pt", "unreadable")


def test_resume_of_a_folder_that_is_not_a_run(tmp_path, capsys):
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "notes.txt").write_text("not a run")
    fails_with_one_line(["train", "--resume", str(plain)], capsys, str(plain), "not a run")
    fails_with_one_line(["train", "--resume", str(tmp_path / "absent")], capsys, "not a run")
    fails_with_one_line(["train", "--resume", str(plain / "notes.txt")], capsys, "not a run")


def test_resume_with_a_scenario_or_a_changed_learner(tmp_path, capsys):
    run = _tiny_run(tmp_path / "run")
    fails_with_one_line(["train", str(TINY), "--resume", str(run)], capsys, "--resume")
    argv = _argv(None, f"--resume {run} --learner independent")
    fails_with_one_line(argv, capsys, "--learner", "resum")


def test_out_folder_that_already_holds_a_run(tmp_path, capsys):
    run = _tiny_run(tmp_path / "run")
    before = (run / "metrics.jsonl").read_bytes()
    fails_with_one_line(_argv(TINY, "--steps 20", run), capsys, str(run), "--resume")
    assert (run / "metrics.jsonl").read_bytes() == before  # the old run is untouched


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
def test_device_cuda_without_cuda(tmp_path, capsys):
    out = tmp_path / "r"
    argv = _argv(TINY, "--steps 20 --device cuda", out)
    fails_with_one_line(argv, capsys, "--device cuda", "CUDA")
    assert not out.exists()


def test_device_that_torch_does_not_know(tmp_path, capsys):
    out = tmp_path / "r"
    fails_with_one_line(_argv(TINY, "--steps 20 --device tpu", out), capsys, "--device", "'tpu'")
    assert not out.exists()


@pytest.mark.slow
def test_bad_input_in_a_subprocess_has_no_traceback(tmp_path):
    """The same guarantee through a real interpreter and the console script."""
    proc = subprocess.run(
        [_fleet_script(), "train", str(tmp_path / "nowhere.yaml")],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.splitlines()) == 1
    assert "nowhere.yaml" in proc.stderr


def test_final_line_says_what_each_rate_is_a_rate_of():
    from fleet.cli import eval_line

    ev = {
        "reached_rate": 0.9,
        "crashed_rate": 0.08,
        "crash_obstacle_rate": 0.05,
        "crash_uav_rate": 0.02,
        "crash_ground_rate": 0.005,
        "crash_out_of_bounds_rate": 0.005,
        "battery_rate": 0.02,
        "timeout_rate": 0.0,
        "mean_return": 1900.0,
        "mean_return_sum": 7600.0,
        "targets_inspected": 11.0,
        "inspected_rate": 11 / 12,
    }
    fleet = load_scenario(SCENARIO_DIR / "fleet_inspection.yaml")
    line = eval_line(ev, fleet)
    assert line.startswith("points inspected 11.0/12 (91.7%); UAV flights: reached 90.0%")
    # fleet_inspection's spares land: a blocked descent is a cause of its own (older summaries:
    # none, 0.0%)
    assert "crashed 8.0% (obstacle 5.0%, UAV–UAV 2.0%, ground/out 1.0%, landing 0.0%)" in line
    assert "landing 1.0%" in eval_line({**ev, "crash_landing_rate": 0.01}, fleet)
    assert "score (fleet sum) 7600.0" in line
    assert "landed 0.0%" in line  # fleet_inspection's spares land; a summary without the rate
    assert "landed 3.0%" in eval_line({**ev, "landed_rate": 0.03}, fleet)
    single = eval_line(ev, load_scenario(SCENARIO_DIR / "single_uav.yaml"))
    assert single.startswith(
        "flights: reached 90.0%, crashed 8.0% (obstacle 5.0%, ground/out 1.0%)"
    )
    assert "landed" not in single and "landing" not in single
    assert "points" not in single and "UAV–UAV" not in single


@pytest.mark.slow
def test_output_piped_into_a_reader_that_leaves_is_no_error():
    """``fleet scenarios list | head -1``: the pipe closes early; exit 0, no traceback."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "fleet.cli", "scenarios", "list"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=_env(),
        bufsize=0,
    )
    proc.stdout.close()  # the reader left before the first line
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0 and b"Traceback" not in err, err.decode()


# ---------------------------------------------------------------------- pretrained:NAME
#: a pretrained model shipped with fleet (fleet/pretrained/), the fastest to fly
PRETRAINED = "single_uav"


def test_eval_of_a_pretrained_model_writes_under_runs_not_into_the_package(
    tmp_path, monkeypatch, capsys
):
    from fleet.pretrained import pretrained_run

    shipped = pretrained_run(PRETRAINED)
    before = sorted(p.name for p in shipped.rglob("*"))
    monkeypatch.chdir(tmp_path)
    argv = ["eval", f"pretrained:{PRETRAINED}", "--episodes", "2", "--n-envs", "1", "--no-oracle"]
    assert main(argv) == 0
    out = tmp_path / "runs" / f"pretrained__{PRETRAINED}" / "eval"
    assert (out / "table.md").is_file(), capsys.readouterr().out
    assert f"pretrained:{PRETRAINED}" in capsys.readouterr().out
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["run"] == f"pretrained:{PRETRAINED}"
    assert sorted(p.name for p in shipped.rglob("*")) == before  # nothing written there


def test_render_of_a_pretrained_model_writes_under_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["render", f"pretrained:{PRETRAINED}", "--max-frames", "3", "--dpi", "30", "--quiet"]
    assert main(argv) == 0
    gif = tmp_path / "runs" / f"pretrained__{PRETRAINED}" / "flight.gif"
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")


@pytest.mark.parametrize("command", ["eval", "render"])
def test_an_unknown_pretrained_model_is_one_line(tmp_path, monkeypatch, capsys, command):
    monkeypatch.chdir(tmp_path)
    fails_with_one_line([command, "pretrained:no_such_model"], capsys, "no_such_model")
    assert not (tmp_path / "runs").exists()
