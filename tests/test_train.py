"""Training runs end to end: determinism, resume after a kill, curriculum, CUDA, learning.

Runs use the tiny plants in ``tests/data/``: ``train_tiny.yaml`` (30 x 30 x 12, two small
buildings, 30-step episodes, checkpoints every 0.5 s), ``train_curriculum.yaml`` (a first stage
any move wins) and ``train_easy.yaml`` (empty, calm, target about 6 cells away).
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from fleet.cli import main
from fleet.envs import N_ACTIONS
from fleet.envs.scenario import load_scenario
from fleet.evaluate import evaluate
from fleet.progress import CurriculumTracker, MetricsLog
from fleet.run_io import RunError, atomic_torch_save
from fleet.selection import time_to_quality

DATA = Path(__file__).resolve().parent / "data"
TINY = DATA / "train_tiny.yaml"
CURRICULUM = DATA / "train_curriculum.yaml"
EASY = DATA / "train_easy.yaml"


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def _argv(scenario: Path | None, options: str, out: Path | None = None) -> list[str]:
    """``fleet train`` arguments: ``scenario``, the space-separated ``options``, ``--out out``."""
    argv = ["train", *([str(scenario)] if scenario else []), *options.split()]
    return argv + (["--out", str(out)] if out else [])


def _train(scenario: Path | None, options: str, out: Path | None = None) -> None:
    assert main([*_argv(scenario, options, out), "--quiet"]) == 0


def _rows(out: Path) -> list[dict]:
    """Every line of metrics.jsonl; each must be valid JSON."""
    return [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]


def _complete_rows(path: Path) -> int:
    """Lines of a metrics file being written that are complete JSON (the last may be cut)."""
    n = 0
    for line in path.read_text().splitlines():
        try:
            json.loads(line)
        except json.JSONDecodeError:
            break
        n += 1
    return n


def _rows_prefix(path: Path, n: int) -> list[dict]:
    """The first ``n`` lines of a metrics file, each valid JSON."""
    rows = [json.loads(line) for line in path.read_text().splitlines()[:n]]
    assert len(rows) == n
    return rows


def _without_time(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "time"} for r in rows]


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _load_checkpoint(out: Path) -> dict:
    return torch.load(out / "checkpoint.pt", map_location="cpu", weights_only=True)


def _assert_numbered(rows: list[dict]) -> None:
    episodes = [r["episode"] for r in rows]
    assert episodes == list(range(1, len(rows) + 1)), f"gaps or duplicates: {episodes}"


# ---------------------------------------------------------------------- determinism
@pytest.mark.slow
def test_same_seed_gives_identical_metrics(tmp_path):
    runs = {}
    for name, seed in (("a", "5"), ("b", "5"), ("c", "6")):
        _train(TINY, f"--steps 300 --seed {seed} --eval-episodes 0", tmp_path / name)
        runs[name] = _without_time(_rows(tmp_path / name))
    assert len(runs["a"]) >= 5
    assert runs["a"] == runs["b"]
    assert runs["a"] != runs["c"]
    a, b = _load_checkpoint(tmp_path / "a"), _load_checkpoint(tmp_path / "b")
    for key, value in a["learner"]["qnet"].items():
        assert torch.equal(value, b["learner"]["qnet"][key]), f"weights {key} differ"


def test_episode_budget(tmp_path):
    out = tmp_path / "run"
    _train(TINY, "--episodes 5 --eval-episodes 0", out)
    rows = _rows(out)
    _assert_numbered(rows)
    # the run stops in the first env step at which the 5th episode ends; with 2 env copies
    # both can end in that step
    assert 5 <= len(rows) <= 6
    assert _summary(out)["episodes"] == len(rows)


# ---------------------------------------------------------------------- resume
@pytest.mark.slow
def test_resume_after_sigkill(tmp_path):
    """Kill a real run between two checkpoints, resume it, and find one clean history."""
    out, steps = tmp_path / "run", 2000
    cmd = [
        sys.executable,
        "-m",
        "fleet.cli",
        *_argv(TINY, f"--steps {steps} --eval-episodes 0 --quiet", out),
    ]
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    checkpoint, metrics = out / "checkpoint.pt", out / "metrics.jsonl"
    loads = 0
    try:
        deadline = time.monotonic() + 240
        while True:
            if proc.poll() is not None:
                pytest.fail(
                    f"the run ended (rc {proc.returncode}) before it could be killed: "
                    f"{proc.stderr.read().decode()[-2000:]}"
                )
            assert time.monotonic() < deadline, "no checkpoint after 240 s"
            if checkpoint.exists():
                saved = _load_checkpoint(out)  # atomic writes: it loads whenever it exists
                loads += 1
                if saved["episodes"] >= 1 and _complete_rows(metrics) > saved["episodes"]:
                    break  # metrics.jsonl holds episodes the checkpoint does not know about
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert loads >= 1

    at_kill = _load_checkpoint(out)  # still loads after the kill
    known = at_kill["episodes"]
    assert at_kill["learner"]["counters"]["env_steps"] < steps
    before = _rows_prefix(metrics, known)

    _train(None, f"--resume {out}")

    rows = _rows(out)  # every line valid JSON, including the one the kill may have cut
    _assert_numbered(rows)
    assert len(rows) > known
    assert _without_time(rows[:known]) == _without_time(before)  # history up to the checkpoint
    assert rows[-1]["env_steps"] <= steps
    summary = _summary(out)
    assert summary["env_steps"] == steps
    assert summary["episodes"] == len(rows)
    final = _load_checkpoint(out)
    assert final["episodes"] == len(rows)
    assert final["learner"]["counters"]["env_steps"] == steps
    # temp files of the atomic writes: only one the killed process was writing may be left
    killed = f"tmp{proc.pid}"
    stray = [p.name for p in out.iterdir() if "tmp" in p.name and not p.name.endswith(killed)]
    assert stray == []


@pytest.mark.slow
def test_resume_of_a_run_killed_before_its_first_checkpoint_starts_it_afresh(tmp_path):
    """A kill after config.json and before the first checkpoint: --resume runs the whole
    budget from the start, and gives what an uninterrupted run gives."""
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    _train(TINY, "--steps 300 --eval-episodes 0", whole)
    _train(TINY, "--steps 300 --eval-episodes 0", killed)
    (killed / "checkpoint.pt").unlink()  # what a kill in the first second leaves
    (killed / "summary.json").unlink()
    (killed / "metrics.jsonl").write_text('{"episode": 1, "env_st')
    _train(None, f"--resume {killed} --steps 300")
    assert _without_time(_rows(killed)) == _without_time(_rows(whole))
    assert _summary(killed)["env_steps"] == 300


@pytest.mark.slow
def test_resume_removes_the_temp_files_of_killed_writes(tmp_path):
    out = tmp_path / "run"
    _train(TINY, "--steps 100 --eval-episodes 0", out)
    stale = [out / ".checkpoint.pt.tmp4242", out / ".metrics.jsonl.tmp7"]
    for path in stale:
        path.write_bytes(b"half a write")
    keep = out / "notes.txt"  # not fleet's: left alone
    keep.write_text("mine")
    _train(None, f"--resume {out} --steps 200")
    assert not any(p.exists() for p in stale)
    assert keep.read_text() == "mine"
    assert _summary(out)["env_steps"] == 200


@pytest.mark.slow
def test_resume_after_finish_extends_the_budget(tmp_path):
    out = tmp_path / "run"
    _train(TINY, "--steps 300 --eval-episodes 0", out)
    first, first_rows = _summary(out), _rows(out)
    assert first["env_steps"] == 300

    _train(None, f"--resume {out} --steps 600")

    rows, summary = _rows(out), _summary(out)
    _assert_numbered(rows)
    assert _without_time(rows[: len(first_rows)]) == _without_time(first_rows)
    assert len(rows) > len(first_rows)
    assert rows[len(first_rows)]["env_steps"] > 300  # counters continue, not restart
    env_steps = [r["env_steps"] for r in rows]
    assert env_steps == sorted(env_steps)
    assert summary["env_steps"] == 600
    assert summary["episodes"] == len(rows)
    assert summary["gradient_steps"] > first["gradient_steps"]
    assert summary["epsilon"] < first["epsilon"]  # exploration keeps annealing
    assert summary["wall_seconds"] >= first["wall_seconds"]
    config = json.loads((out / "config.json").read_text())
    assert config["settings"]["seed"] == 0 and config["learner"] == "shared"


@pytest.mark.slow
def test_resume_of_a_finished_run_without_budget_does_nothing_more(tmp_path):
    out = tmp_path / "run"
    _train(TINY, "--steps 100 --eval-episodes 0", out)
    rows = _rows(out)
    _train(None, f"--resume {out}")
    assert _without_time(_rows(out)) == _without_time(rows)
    assert _summary(out)["env_steps"] == 100


# ---------------------------------------------------------------------- pieces of the loop
def test_metrics_log_truncate_drops_a_cut_line(tmp_path):
    log = MetricsLog(tmp_path / "metrics.jsonl")
    log.path.write_text('{"episode": 1}\n{"episode": 2}\n{"episode": 3}\n{"epis')
    assert [r["episode"] for r in log.read()] == [1, 2, 3]
    log.truncate(2)
    assert log.path.read_text() == '{"episode": 1}\n{"episode": 2}\n'
    with pytest.raises(RunError, match="holds 2 episodes"):
        log.truncate(3)


def test_atomic_save_leaves_only_the_file(tmp_path):
    atomic_torch_save({"format": 1, "x": torch.arange(3)}, tmp_path / "checkpoint.pt")
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert torch.equal(state["x"], torch.arange(3))


def test_curriculum_promotes_on_a_full_window():
    scn = load_scenario(CURRICULUM)  # window 4, stage 0 promote_at 0.5
    cur = CurriculumTracker(scn, enabled=True)
    assert (cur.stage, cur.name) == (0, "giant-target")
    assert [cur.record(s) for s in (0.0, 1.0, 0.0)] == [False, False, False]  # window not full
    assert cur.record(1.0)  # 2 of 4 = 0.5
    assert (cur.stage, cur.name) == (1, "plant")
    assert not any(cur.record(1.0) for _ in range(10))  # the last stage is final
    assert CurriculumTracker(scn, enabled=False).stage is None


# ---------------------------------------------------------------------- curriculum
@pytest.mark.slow
def test_curriculum_promotes_and_logs_the_stage(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_argv(CURRICULUM, "--steps 200 --eval-episodes 0", out)) == 0
    rows = _rows(out)
    stages = [r["stage"] for r in rows]
    assert stages[0] == 0 and stages[-1] == 1
    assert stages == sorted(stages)
    first_promoted = stages.index(1)
    # stage 0 is won by any first move: the window (4 episodes) fills with successes
    assert all(r["outcome"] == ["reached"] for r in rows[:4])
    assert first_promoted <= 4 + 2  # copies already flying finish stage-0 episodes
    assert _summary(out)["final_stage"] == 1
    printed = capsys.readouterr().out
    assert "curriculum: episode 4 -> stage 1 (plant)" in printed
    saved = _load_checkpoint(out)
    assert saved["curriculum"]["stage"] == 1


@pytest.mark.slow
def test_no_curriculum_plays_the_scenario_as_written(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_argv(CURRICULUM, "--steps 200 --eval-episodes 0 --no-curriculum", out)) == 0
    rows = _rows(out)
    assert {r["stage"] for r in rows} == {0}
    # the scenario as written has a 1.5-cell target 6+ cells away: not reached in one move
    assert all(r["steps"] > 1 for r in rows)
    assert _summary(out)["final_stage"] is None
    assert "curriculum:" not in capsys.readouterr().out
    assert json.loads((out / "config.json").read_text())["settings"]["curriculum"] is False


@pytest.mark.slow
def test_a_run_not_evaluated_has_no_evaluation_in_its_summary(tmp_path, capsys):
    """--eval-episodes 0 (what `fleet compare` asks for; it evaluates into eval/ itself): the
    summary says "not evaluated", not an evaluation of zeros that reads as 0 % reached."""
    out = tmp_path / "run"
    assert main(_argv(TINY, "--steps 100 --eval-episodes 0", out)) == 0
    assert _summary(out)["eval"] is None
    printed = capsys.readouterr().out
    assert "done: " in printed and "greedy evaluation" not in printed
    assert main(_argv(TINY, "--steps 100 --eval-episodes 2 --quiet", tmp_path / "evaluated")) == 0
    assert _summary(tmp_path / "evaluated")["eval"]["episodes"] == 2


# ---------------------------------------------------------------------- devices
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize(
    ("scenario", "learner"),
    [(TINY, "shared"), (DATA / "train_fleet.yaml", "qmix")],
    ids=["shared", "qmix"],
)
def test_train_on_cuda(tmp_path, scenario, learner):
    out = tmp_path / "run"
    _train(scenario, f"--learner {learner} --steps 300 --device cuda --eval-episodes 2", out)
    summary = _summary(out)
    assert summary["env_steps"] == 300 and summary["learner"] == learner
    assert summary["gradient_steps"] > 0
    assert summary["eval"]["episodes"] == 2
    assert json.loads((out / "config.json").read_text())["settings"]["device"] == "cuda"
    assert _load_checkpoint(out)["learner"]["counters"]["env_steps"] == 300
    _assert_numbered(_rows(out))
    assert main(["eval", str(out), "--episodes", "2", "--quiet"]) == 0  # model.pt: on the CPU


# ---------------------------------------------------------------------- learning
@pytest.mark.slow
def test_learns_a_trivially_easy_plant(tmp_path):
    """A short run's greedy policy reaches a target 6 cells away; a random one hardly does."""
    scn = load_scenario(EASY)
    episodes = 50  # training.eval_episodes, on the same unseen seeds as the run's evaluation
    rng = np.random.default_rng(0)
    random_policy = lambda obs: rng.integers(0, N_ACTIONS, size=obs.shape[:2])  # noqa: E731
    baseline = evaluate(random_policy, scn, episodes, seed=0).rates()["reached_rate"]

    out = tmp_path / "run"
    _train(EASY, "--steps 2500", out)
    trained = _summary(out)["eval"]
    assert trained["episodes"] == episodes
    assert baseline <= 0.3, f"the plant is not hard for a random policy ({baseline:.0%})"
    assert trained["reached_rate"] >= 0.8, (
        f"greedy reached {trained['reached_rate']:.0%}, random {baseline:.0%}"
    )
    assert trained["reached_rate"] >= baseline + 0.5


@pytest.mark.slow
def test_validation_picks_the_model(tmp_path: Path):
    """With validations during training, model.pt holds the Q-network that validated best
    (not simply the last weights), and summary.json says which one it is."""
    from fleet.envs.scenario import scenario_from_dict
    from fleet.settings import resolve_settings
    from fleet.train import Trainer

    base = load_scenario(TINY)
    data = base.model_dump(exclude={"source"})
    data["training"] = {**data["training"], "validate_every": 100, "validate_episodes": 4}
    scenario = scenario_from_dict(data, source=str(TINY))
    settings = resolve_settings(scenario, {"steps": 600})
    trainer = Trainer(scenario, settings, tmp_path / "run", quiet=True)
    scores: list[tuple[float, int]] = []
    original = trainer._validate_policy

    validated_at: list[int] = []

    def spy() -> None:
        original()
        scores.append((trainer.best["score"], trainer.best["env_steps"]))
        validated_at.append(trainer.learner.env_steps)

    trainer._validate_policy = spy
    summary = trainer.run()
    assert len(scores) >= 5  # every 100 steps from 100 to 600, and once at the end at most
    assert len(set(validated_at)) == len(validated_at)  # the same weights are never validated twice
    best_steps = summary["model"]["env_steps"]
    assert best_steps == scores[-1][1] and summary["model"]["validation"] is not None
    model = torch.load(tmp_path / "run" / "model.pt", weights_only=True)
    for key, value in trainer.best["qnet"].items():
        assert torch.equal(model["qnet"][key], value)
    checkpoint = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert checkpoint["best"]["env_steps"] == best_steps  # a resumed run keeps the choice
    rows = summary["validations"]  # every validation, in order, as time to quality reads them
    assert [r["env_steps"] for r in rows] == validated_at
    assert summary["model"]["validation"]["success_rate"] in [r["success_rate"] for r in rows]
    assert all(b["wall_seconds"] >= a["wall_seconds"] for a, b in itertools.pairwise(rows))
    assert json.loads(checkpoint["validations"]) == rows


@pytest.mark.slow
def test_model_weights_target_validates_and_keeps_the_target_network(tmp_path: Path):
    """``model_weights: target``: each validation flies the target network (a Polyak average of
    the online one) and model.pt holds its weights; the online weights are untouched."""
    from fleet.envs.scenario import scenario_from_dict
    from fleet.settings import resolve_settings
    from fleet.train import Trainer

    base = load_scenario(TINY)
    data = base.model_dump(exclude={"source"})
    training = {"validate_every": 200, "validate_episodes": 2, "model_weights": "target"}
    data["training"] = {**data["training"], **training}
    scenario = scenario_from_dict(data, source=str(TINY))
    trainer = Trainer(scenario, resolve_settings(scenario, {"steps": 400}), tmp_path / "run")
    trainer.quiet = True
    seen: list[tuple[dict, dict]] = []  # (target, online) weights at each validation
    original = trainer._validate_policy

    def spy() -> None:
        with trainer.learner.target_weights():
            target = {k: v.clone() for k, v in trainer.learner.qnet.state_dict().items()}
        online = {k: v.clone() for k, v in trainer.learner.qnet.state_dict().items()}
        original()
        after = trainer.learner.qnet.state_dict()
        assert all(torch.equal(after[k], v) for k, v in online.items())  # online weights back
        seen.append((target, online))

    trainer._validate_policy = spy
    summary = trainer.run()
    index = [r["env_steps"] for r in summary["validations"]].index(summary["model"]["env_steps"])
    target, online = seen[index]
    model = torch.load(tmp_path / "run" / "model.pt", weights_only=True)["qnet"]
    assert all(torch.equal(model[k], v) for k, v in target.items())
    assert not all(torch.equal(target[k], v) for k, v in online.items())  # it is another net


def test_time_to_quality_is_the_first_validation_at_the_bar():
    rows = [
        {"env_steps": 10, "wall_seconds": 1.0, "success_rate": 0.97, "crashed_rate": 0.03},
        {"env_steps": 20, "wall_seconds": 2.0, "success_rate": 0.94, "crashed_rate": 0.0},
        {"env_steps": 30, "wall_seconds": 3.0, "success_rate": 0.95, "crashed_rate": 0.02},
        {"env_steps": 40, "wall_seconds": 4.0, "success_rate": 0.99, "crashed_rate": 0.0},
    ]
    q = time_to_quality(rows, success=0.95, crashed=0.02)
    assert (q["env_steps"], q["wall_seconds"]) == (30, 3.0)  # the bar is inclusive
    assert q["success_at_least"] == 0.95 and q["crashed_at_most"] == 0.02
    never = time_to_quality(rows, success=1.0, crashed=0.0)
    assert never["env_steps"] is None and never["wall_seconds"] is None
    assert time_to_quality([], 0.5, 0.5)["env_steps"] is None


@pytest.mark.slow
@pytest.mark.parametrize("learner", ["shared", "vdn"])
def test_a_tiny_fleet_learns_to_share_its_points(tmp_path, learner):
    """Two UAVs, two shared points (matched one each): a short run's greedy fleet inspects
    most points and crashes less than a random fleet, which inspects few. The fleet's task:
    the episode is won (every flight 'reached') only once both points are inspected, so it
    needs both UAVs (each point's bonus is paid to the UAV that inspects it; the game in
    test_mixing.py is the one where a UAV is paid only through the team). VDN learns it from
    the team reward in the same budget (measured, seeds 0-2: 100%, 100%, 92% of the points
    inspected; QMIX needs more here: 6% at 3,000 steps, 81% at 8,000 on seed 0)."""
    fleet = DATA / "train_fleet.yaml"
    scn = load_scenario(fleet)
    rng = np.random.default_rng(0)
    random_policy = lambda obs: rng.integers(0, N_ACTIONS, size=obs.shape[:2])  # noqa: E731
    baseline = evaluate(random_policy, scn, 40, seed=0).rates()

    out = tmp_path / "run"
    _train(fleet, f"--steps 3000 --learner {learner}", out)
    trained = _summary(out)["eval"]
    assert trained["episodes"] == 40
    assert baseline["inspected_rate"] <= 0.3, baseline
    assert trained["inspected_rate"] >= 0.8, (trained, baseline)
    assert trained["inspected_rate"] >= baseline["inspected_rate"] + 0.5
    assert trained["crashed_rate"] <= max(baseline["crashed_rate"], 0.05), (trained, baseline)
    assert trained["targets_inspected"] == pytest.approx(2 * trained["inspected_rate"])
    rows = _rows(out)
    assert all(r["targets"] == 2 for r in rows)
    first, last = rows[:50], rows[-50:]
    assert np.mean([r["success"] for r in last]) > np.mean([r["success"] for r in first])


# ---------------------------------------------------------------------- VDN and QMIX
@pytest.mark.slow
@pytest.mark.parametrize(
    ("learner", "dqn"),
    [("vdn", {}), ("qmix", {}), ("qmix", {"mixer_shared": False, "n_step": 2})],
    ids=["vdn", "qmix", "qmix-one-net-per-uav"],
)
def test_value_decomposition_learners_train_checkpoint_and_evaluate(tmp_path, learner, dqn):
    """``fleet train --learner vdn|qmix`` on the tiny two-UAV fleet: a mixer checkpoint (the
    global state in QMIX's replay only), a model.pt that ``fleet eval`` rebuilds as the agent
    network it was (shared, or one per UAV), and the same greedy flights there as in the
    run's own final evaluation."""
    import yaml

    from fleet.runs import load_run

    data = yaml.safe_load((DATA / "train_fleet.yaml").read_text())
    data["training"]["dqn"].update(dqn)
    scenario = tmp_path / "fleet.yaml"
    scenario.write_text(yaml.safe_dump(data))
    out = tmp_path / "run"
    _train(scenario, f"--learner {learner} --steps 400 --eval-episodes 4", out)
    summary = _summary(out)
    assert summary["learner"] == learner and summary["env_steps"] == 400
    assert summary["gradient_steps"] > 0 and "q_tot" in summary["last_update"]
    assert (out / "learning_curve.png").is_file() and (out / "paths.png").is_file()
    saved = _load_checkpoint(out)["learner"]
    assert saved["format"] == "fleet.mixer/1" and saved["mixer_spec"]["mixer"] == learner
    assert any(k.startswith("state") for k in saved["buffer"]["data"]) == (learner == "qmix")
    model = torch.load(out / "model.pt", weights_only=True)
    assert "mixer" not in model and model["dqn"]["learner"] == learner
    run = load_run(out)
    assert run.qnet.shared == dqn.get("mixer_shared", True)
    for key, value in model["qnet"].items():
        assert torch.equal(run.qnet.state_dict()[key], value)
    assert main(["eval", str(out), "--episodes", "4", "--n-envs", "4", "--quiet"]) == 0
    evaluated = json.loads((out / "eval" / "metrics.json").read_text())
    assert evaluated["episodes"] == 4
    for key in ("success_rate", "crashed_rate", "mean_return_sum"):
        assert evaluated["rates"][key] == pytest.approx(summary["eval"][key]), key


# ---------------------------------------------------------------------- the Trainer's parts
def test_the_learner_registry_covers_exactly_learner_kind():
    """Every name ``--learner`` offers (``LearnerKind``) has a registry entry, and no other."""
    from typing import get_args

    from fleet.algorithms.config import LearnerKind
    from fleet.learners import LEARNERS

    assert set(LEARNERS) == set(get_args(LearnerKind))
    assert [name for name, spec in LEARNERS.items() if spec.needs_state] == ["qmix"]


@pytest.mark.parametrize("learner", ["shared", "independent", "vdn", "qmix"])
def test_each_registered_learner_acts_for_the_fleet(learner):
    """The registry's learner for each name is sized by the env copies: greedy actions
    ``(E, N)`` in range for their observations, and it reads the global state exactly where its
    entry says so."""
    from fleet.collect import Collector
    from fleet.learners import LEARNERS, EnvInfo, make_learner
    from fleet.settings import resolve_settings

    scenario = load_scenario(DATA / "train_fleet.yaml")
    settings = resolve_settings(scenario, {"learner": learner})
    collector = Collector(scenario, [0, 1], with_state=LEARNERS[learner].needs_state)
    collector.reset_all()
    learner_ = make_learner(scenario, settings, EnvInfo.of(scenario, collector))
    actions = learner_.act(torch.from_numpy(collector.obs), explore=False)
    assert actions.shape == (2, scenario.n_agents)
    assert int(actions.min()) >= 0 and int(actions.max()) < N_ACTIONS
    assert getattr(learner_, "needs_state", False) == LEARNERS[learner].needs_state
    assert learner_.cfg.learner == learner


@pytest.mark.slow
def test_importing_fleet_train_leaves_the_log_levels_alone():
    """``import fleet.train`` changes no logger's level (torchrl's included: it is quieted only
    while a run trains)."""
    code = (
        "import logging, torchrl; "
        "before = {n: logging.getLogger(n).level for n in ('torchrl', '')}; "
        "import fleet.train; "
        "after = {n: logging.getLogger(n).level for n in ('torchrl', '')}; "
        "assert before == after, (before, after); print(before['torchrl'])"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env())
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().isdigit()


def test_torchrl_is_quiet_while_a_run_trains_and_as_it_was_after(tmp_path):
    import logging

    from fleet.progress import torchrl_warnings_only
    from fleet.settings import resolve_settings
    from fleet.train import Trainer

    logger = logging.getLogger("torchrl")
    before = logger.level
    try:
        logger.setLevel(logging.INFO)
        with torchrl_warnings_only():
            assert logger.level == logging.WARNING
        assert logger.level == logging.INFO
        logger.setLevel(logging.ERROR)
        with torchrl_warnings_only():
            assert logger.level == logging.ERROR  # never made louder
        logger.setLevel(logging.INFO)
        scenario = load_scenario(TINY)
        settings = resolve_settings(scenario, {"steps": 60, "eval_episodes": 0})
        Trainer(scenario, settings, tmp_path / "run", quiet=True).run()
        assert logger.level == logging.INFO
    finally:
        logger.setLevel(before)


def test_a_trainer_leaves_the_global_rngs_alone(tmp_path):
    """Building a Trainer neither seeds nor draws from torch's, numpy's or Python's global RNG:
    the run's entry point seeds them (``seed_everything``)."""
    import random

    from fleet.settings import resolve_settings
    from fleet.train import Trainer

    torch.manual_seed(1234)
    random.seed(1234)
    np.random.seed(1234)
    before = (torch.get_rng_state(), random.getstate(), np.random.get_state()[1].copy())
    scenario = load_scenario(TINY)
    Trainer(scenario, resolve_settings(scenario, {"steps": 60}), tmp_path / "run", quiet=True)
    assert torch.equal(torch.get_rng_state(), before[0])
    assert random.getstate() == before[1]
    assert np.array_equal(np.random.get_state()[1], before[2])


@pytest.mark.slow
def test_train_is_fleet_train_without_the_command_line(tmp_path):
    """``fleet.train.train`` seeds and trains: the same episodes and model as ``fleet train``."""
    from fleet.settings import resolve_settings
    from fleet.train import train

    _train(TINY, "--steps 200 --eval-episodes 2", tmp_path / "cli")
    scenario = load_scenario(TINY)
    settings = resolve_settings(scenario, {"steps": 200, "eval_episodes": 2})
    torch.manual_seed(99)  # whatever the process drew before, the run is the same
    summary = train(scenario, settings, tmp_path / "api")
    assert summary["env_steps"] == 200
    assert _without_time(_rows(tmp_path / "api")) == _without_time(_rows(tmp_path / "cli"))
    model = {p: torch.load(tmp_path / p / "model.pt", weights_only=True) for p in ("cli", "api")}
    assert all(torch.equal(model["api"]["qnet"][k], v) for k, v in model["cli"]["qnet"].items())
    assert summary["eval"] == _summary(tmp_path / "cli")["eval"]
