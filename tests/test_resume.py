"""Exact resume: a run killed again and again (once inside a checkpoint write) and resumed each
time is bitwise the run that was never stopped; checkpoints carry the run's identity.

The runs are tiny (``tests/data/train_tiny.yaml`` with validation, evaluation, 3-step returns
and hard target updates switched on, so each piece of state a resume must restore is used). The
QMIX runs play ``tests/data/runs_tiny.yaml`` (two UAVs, three shared points): team windows with
the env copies' global state, the mixer and its target.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml
from conftest import fails_with_one_line

from fleet.algorithms import NStepAccumulator, TeamNStepAccumulator
from fleet.cli import main
from fleet.collect import Collector
from fleet.envs import N_ACTIONS, InspectionEnv
from fleet.envs.scenario import load_scenario, scenario_from_dict

DATA = Path(__file__).resolve().parent / "data"
TINY = DATA / "train_tiny.yaml"
TWO_UAVS = DATA / "runs_tiny.yaml"
#: (scenario, learner) of the kill-and-resume tests: the shared DQN, and QMIX (the mixer reads
#: the global state: the most state a resume must restore)
RUNS = pytest.mark.parametrize(
    ("base", "learner"), [(TINY, "shared"), (TWO_UAVS, "qmix")], ids=["shared", "qmix"]
)
CURRICULUM = DATA / "train_curriculum.yaml"
STEPS = 1800

#: ``fleet train`` in a child process; with STALL_AT_STEPS set, the first checkpoint write of at
#: least that many env steps writes half its temp file, says so in STALL_MARKER and sleeps (to
#: be killed there, inside the real atomic write: before the rename)
DRIVER = r"""
import io, os, pathlib, sys, time
import torch
stall_at = int(os.environ.get("STALL_AT_STEPS", "0"))
if stall_at:
    real_save = torch.save
    def save(obj, f, *args, **kwargs):
        name = pathlib.Path(f).name
        if (name.startswith(".checkpoint.pt.tmp")
                and obj["learner"]["counters"]["env_steps"] >= stall_at):
            buf = io.BytesIO()
            real_save(obj, buf, *args, **kwargs)
            data = buf.getvalue()
            with open(f, "wb") as fh:
                fh.write(data[: len(data) // 2])
            marker = pathlib.Path(os.environ["STALL_MARKER"])  # the test polls for it:
            marker.with_suffix(".part").write_text(str(f))  # whole or absent, never empty
            os.replace(marker.with_suffix(".part"), marker)
            time.sleep(600)
        return real_save(obj, f, *args, **kwargs)
    torch.save = save
from fleet.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _scenario(tmp_path: Path, name: str = "scenario", base: Path = TINY, **training: Any) -> Path:
    """``base`` (train_tiny) with every piece of training state in use (and ``training``
    merged in)."""
    data = yaml.safe_load(base.read_text())
    train = data["training"]
    train.update(validate_every=700, validate_episodes=3, eval_episodes=3, **training)
    train["dqn"] = {
        **train["dqn"],
        "n_step": 3,
        "target_update": "hard",
        "target_every": 7,
        "buffer_size": 1500,
    }  # the buffer wraps: its write position matters
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _train_100(out: Path) -> int:
    """A 100-step run of the tiny scenario into ``out``, in this process."""
    args = ["train", str(TINY), "--steps", "100", "--eval-episodes", "0", "--quiet"]
    return main([*args, "--out", str(out)])


def _env(**extra: str) -> dict[str, str]:
    return {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "MPLBACKEND": "Agg",
        **extra,
    }


def _complete_rows(path: Path) -> list[dict]:
    rows = []
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                break
    return rows


def _ckpt(out: Path) -> dict:
    return torch.load(out / "checkpoint.pt", map_location="cpu", weights_only=True)


def _ckpt_steps(out: Path) -> int:
    return int(_ckpt(out)["learner"]["counters"]["env_steps"])


def _mtime(path: Path) -> int:
    return path.stat().st_mtime_ns if path.exists() else 0


def _rows(out: Path) -> list[dict]:
    """metrics.jsonl without its wall-clock field; every line must be JSON."""
    lines = (out / "metrics.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(line).items() if k != "time"} for line in lines]


def _summary(out: Path) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    summary.pop("wall_seconds")
    summary["time_to_quality"].pop("wall_seconds")
    for row in summary["validations"]:
        row.pop("wall_seconds")
    return summary


def _assert_same(a: Any, b: Any, where: str = "") -> None:
    """Nested dicts / lists / tensors / numbers equal bitwise."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype, where
        assert torch.equal(a, b), f"{where}: tensors differ"
    elif isinstance(a, dict):
        assert isinstance(b, dict), f"{where}: a dict against {type(b).__name__}"
        assert a.keys() == b.keys(), f"{where}: keys {sorted(a)} against {sorted(b)}"
        for key in a:
            _assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list | tuple):
        assert isinstance(b, list | tuple), f"{where}: a list against {type(b).__name__}"
        assert len(a) == len(b), f"{where}: lengths {len(a)} against {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _assert_same_run(whole: Path, other: Path) -> None:
    rows_whole, rows_other = _rows(whole), _rows(other)
    first = next(
        (i for i, (a, b) in enumerate(zip(rows_whole, rows_other, strict=False)) if a != b), None
    )
    assert first is None, f"row {first}: {rows_whole[first]} != {rows_other[first]}"
    assert len(rows_other) == len(rows_whole)
    assert _summary(other) == _summary(whole)
    _assert_same(
        torch.load(whole / "model.pt", weights_only=True),
        torch.load(other / "model.pt", weights_only=True),
        "model.pt",
    )
    a, b = _ckpt(whole), _ckpt(other)  # the whole final state: weights, Adam, replay, envs, RNGs
    for key in ("elapsed", "run_id"):
        a.pop(key), b.pop(key)
    for ckpt in (a, b):  # the validations' wall-clock field differs, as "elapsed" does
        rows = json.loads(ckpt.pop("validations"))
        ckpt["validations"] = [{k: v for k, v in r.items() if k != "wall_seconds"} for r in rows]
    _assert_same(a, b, "checkpoint")


def _stray_temp_files(out: Path) -> list[str]:
    return sorted(p.name for p in out.iterdir() if ".tmp" in p.name)


class _Child:
    """A real ``fleet train`` process in its own session, SIGKILLed by the test."""

    def __init__(self, argv: list[str], **env: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", DRIVER, *argv],
            env=_env(**env),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )

    def wait_for(self, condition, what: str, timeout: float = 180.0) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode()[-2000:]
                pytest.fail(f"the run ended (rc {self.proc.returncode}) before {what}: {err}")
            assert time.monotonic() < deadline, f"no {what} after {timeout} s"
            time.sleep(0.02)

    def kill(self) -> None:
        os.kill(self.proc.pid, signal.SIGKILL)
        assert self.proc.wait(timeout=60) == -signal.SIGKILL

    def finish(self) -> None:
        _, err = self.proc.communicate(timeout=300)
        assert self.proc.returncode == 0, err.decode()[-2000:]


@pytest.mark.slow
@RUNS
def test_a_run_killed_again_and_again_resumes_bitwise(tmp_path, base, learner):
    """Four SIGKILLs of a real run (between checkpoints with rows written after the last one,
    inside a checkpoint write, right after a resume's first checkpoint, and late), a resume
    after each: metrics.jsonl, summary.json, model.pt and the final checkpoint equal those of
    a run that was never stopped, bit for bit."""
    scenario = _scenario(tmp_path, base=base, learner=learner, checkpoint_seconds=0.3)
    whole, out = tmp_path / "whole", tmp_path / "killed"
    budget = ["--steps", str(STEPS), "--quiet"]
    # the run that is never stopped checkpoints only at its start and end: when checkpoints
    # are taken does not matter either
    rare = _scenario(tmp_path, "rare", base=base, learner=learner, checkpoint_seconds=1e6)
    assert main(["train", str(rare), *budget, "--out", str(whole)]) == 0
    assert json.loads((whole / "summary.json").read_text())["learner"] == learner

    checkpoint, metrics = out / "checkpoint.pt", out / "metrics.jsonl"
    fresh = ["train", str(scenario), *budget, "--out", str(out)]
    resume = ["train", "--resume", str(out), "--quiet"]

    # 1: between two checkpoints, with episodes in metrics.jsonl the checkpoint does not count
    child = _Child(fresh)
    child.wait_for(lambda: checkpoint.exists() and len(_complete_rows(metrics)) >= 4, "4 episodes")
    child.wait_for(
        lambda: len(_complete_rows(metrics)) > _ckpt(out)["episodes"] > 0, "rows after a checkpoint"
    )
    child.kill()
    at_kill = _ckpt_steps(out)

    # 2: inside a checkpoint write, half its temp file written
    marker = tmp_path / "stalled"
    stall_at = at_kill + 300
    child = _Child(resume, STALL_AT_STEPS=str(stall_at), STALL_MARKER=str(marker))
    child.wait_for(marker.exists, "stalled checkpoint write")
    temp = Path(marker.read_text())
    assert temp.exists() and temp.parent == out and temp.name.startswith(".checkpoint.pt.tmp")
    child.kill()
    assert _ckpt_steps(out) < stall_at  # the half-written one never replaced it
    assert temp.exists()

    # 3: right after the resume's first checkpoint
    before = _mtime(checkpoint)
    child = _Child(resume)
    child.wait_for(lambda: _mtime(checkpoint) != before, "checkpoint after resuming")
    child.kill()
    assert not temp.exists()  # the resume removed the killed write's temp file

    # 4: late in the run, at least one checkpoint after the resume
    before, late = _mtime(checkpoint), STEPS - 500
    child = _Child(resume)
    child.wait_for(
        lambda: _mtime(checkpoint) != before and _ckpt_steps(out) >= late,
        f"a checkpoint at {late} steps",
    )
    child.kill()
    assert _ckpt_steps(out) < STEPS

    child = _Child(resume)
    child.finish()
    assert _stray_temp_files(out) == []
    _assert_same_run(whole, out)


@pytest.mark.slow
@RUNS
def test_checkpoints_at_every_iteration_change_nothing(tmp_path, base, learner):
    """A checkpoint's content does not depend on when it is taken, and taking one does not
    change the run: one per loop iteration gives the run of one at the start and the end."""
    runs = {}
    for name, seconds in (("rare", 1e6), ("every", 1e-9)):
        scenario = _scenario(tmp_path, name, base=base, learner=learner, checkpoint_seconds=seconds)
        runs[name] = tmp_path / name
        assert (
            main(["train", str(scenario), "--steps", "300", "--quiet", "--out", str(runs[name])])
            == 0
        )
    _assert_same_run(runs["rare"], runs["every"])


@pytest.mark.slow
def test_a_resume_from_any_checkpoint_is_the_same_run(tmp_path, monkeypatch):
    """Checkpoints copied aside at several points of one run with a checkpoint every iteration
    (the third: just after the curriculum's promotion, with the env copies on the first stage
    and the second one pending), each resumed: all give the run that was never stopped."""
    from fleet.train import Trainer

    copies_at = (3, 40, 120)  # the checkpoints copied aside, by count (1: before any step)

    scenario = tmp_path / "curriculum.yaml"
    data = yaml.safe_load(CURRICULUM.read_text())
    data["training"].update(validate_every=150, validate_episodes=2, eval_episodes=2)
    data["training"]["dqn"] = {**data["training"].get("dqn", {}), "n_step": 2}
    scenario.write_text(yaml.safe_dump(data))
    whole, run = tmp_path / "whole", tmp_path / "run"
    budget = ["--steps", "300", "--quiet"]
    assert main(["train", str(scenario), *budget, "--out", str(whole)]) == 0

    taken = []
    original = Trainer._checkpoint

    def copy_aside(self) -> None:
        original(self)
        taken.append(self.learner.env_steps)
        if len(taken) in copies_at:
            shutil.copytree(self.out, tmp_path / f"at{len(taken):03d}", ignore=lambda *_: ["tb"])

    monkeypatch.setattr(Trainer, "_checkpoint", copy_aside)
    data["training"]["checkpoint_seconds"] = 1e-9
    scenario.write_text(yaml.safe_dump(data))
    assert main(["train", str(scenario), *budget, "--out", str(run)]) == 0
    monkeypatch.setattr(Trainer, "_checkpoint", original)
    copies = sorted(tmp_path.glob("at*"))
    assert len(copies) == len(copies_at)
    assert {r["stage"] for r in _rows(whole)} == {0, 1}
    envs = json.loads(_ckpt(copies[0])["collector"])
    assert (envs["stage"], envs["next_stage"]) == ([0, 0], 1)  # promoted, not yet played
    for copy in copies:
        assert main(["train", "--resume", str(copy), "--quiet"]) == 0
        _assert_same_run(whole, copy)


@pytest.mark.slow
def test_a_checkpoint_of_another_run_is_refused_in_one_line(tmp_path, capsys):
    mine, other = tmp_path / "mine", tmp_path / "other"
    for out in (mine, other):
        assert _train_100(out) == 0
    rows = (mine / "metrics.jsonl").read_text()
    shutil.copy(other / "checkpoint.pt", mine / "checkpoint.pt")
    capsys.readouterr()
    fails_with_one_line(
        ["train", "--resume", str(mine), "--steps", "200"],
        capsys,
        "checkpoint.pt",
        "belongs to another run",
    )
    assert (mine / "metrics.jsonl").read_text() == rows  # nothing of this run was dropped
    ids = {json.loads((p / "config.json").read_text())["run_id"] for p in (mine, other)}
    assert len(ids) == 2


def test_a_checkpoint_of_resume_format_1_is_refused_in_one_line(tmp_path, capsys):
    """A checkpoint of fleet before exact resume (no ``resume`` key) is refused in one line,
    and nothing of the run is changed."""
    out = tmp_path / "run"
    assert _train_100(out) == 0
    state = _ckpt(out)
    del state["resume"]
    torch.save(state, out / "checkpoint.pt")
    rows = (out / "metrics.jsonl").read_text()
    capsys.readouterr()
    fails_with_one_line(
        ["train", "--resume", str(out), "--steps", "200"],
        capsys,
        "checkpoint.pt",
        "resume format 1",
    )
    assert (out / "metrics.jsonl").read_text() == rows


# ---------------------------------------------------------------------- the pieces
def test_collector_state_replays_episodes_in_progress_across_a_stage_change():
    """Collector.state() / load_state(): fresh copies continue bitwise, including a copy whose
    episode in progress is on the stage before the one the others play next."""
    data = load_scenario(TINY).model_dump(exclude={"source"})
    data["curriculum"] = {
        "window": 4,
        "stages": [
            {"name": "calm", "promote_at": 0.5, "overrides": {"wind": {"speed_kmh": 0.0}}},
            {"name": "plant", "promote_at": 1.0, "overrides": {}},
        ],
    }
    scn = scenario_from_dict(data, source="<tiny with stages>")
    rng = np.random.default_rng(3)
    a = Collector(scn, [11, 12, 13], stage=0)
    a.reset_all()
    moves = lambda: rng.integers(0, N_ACTIONS, size=(3, a.n_agents))  # noqa: E731
    for t in range(14):
        a.step(moves())
        if t == 11:
            a.set_stage(1)  # copies in flight finish their stage-0 episodes
    state = json.loads(json.dumps(a.state()))  # as a checkpoint stores it
    assert state["next_stage"] == 1 and 0 in state["stage"]
    assert any(state["actions"])  # episodes in progress to replay
    b = Collector(scn, [11, 12, 13], stage=1)
    b.load_state(state)
    assert np.array_equal(a.obs, b.obs) and np.array_equal(a.mask, b.mask)
    assert json.dumps(b.state()) == json.dumps(a.state())
    stages = set()
    for _ in range(120):
        actions = moves()
        out_a, out_b = a.step(actions), b.step(actions)
        for x, y in zip(out_a[:6], out_b[:6], strict=True):
            assert np.array_equal(x, y)
        assert [r.to_json() for r in out_a[6]] == [r.to_json() for r in out_b[6]]
        assert [r.returns for r in out_a[6]] == [r.returns for r in out_b[6]]  # unrounded
        stages |= {r.stage for r in out_a[6]}
    assert stages == {0, 1}


def test_nstep_state_round_trip():
    acc, copy = (NStepAccumulator(2, 3, 4, 3, 0.9) for _ in range(2))

    def step(target, t):
        r = np.random.default_rng(t)
        done = r.random((2, 3)) < 0.2
        return target.step(
            r.normal(size=(2, 3, 4)),
            r.integers(0, N_ACTIONS, (2, 3)),
            r.normal(size=(2, 3)),
            r.normal(size=(2, 3, 4)),
            done,
            np.zeros((2, 3), bool),
            np.ones((2, 3), bool),
        )

    for t in range(5):
        step(acc, t)
    copy.load_state_dict(
        {k: v.clone() if isinstance(v, torch.Tensor) else v for k, v in acc.state_dict().items()}
    )
    for t in range(5, 12):
        a, b = step(acc, t), step(copy, t)
        for field in ("obs", "action", "reward", "next_obs", "discount", "steps", "mask"):
            assert torch.equal(getattr(a, field), getattr(b, field))
    with pytest.raises(ValueError, match="n-step state"):
        NStepAccumulator(2, 3, 4, 2, 0.9).load_state_dict(acc.state_dict())


def test_collector_global_state_is_each_copys_state_and_is_replayed_on_resume():
    """``with_state``: ``step_states`` is ``(state, next_state)`` of every copy, ``next_state``
    the final state of a copy whose episode ended (before its reset), ``global_state`` the
    state after the step (a reset copy: its new episode's); ``load_state`` rebuilds it
    bitwise. Without ``with_state`` none is kept."""
    scn = load_scenario(TWO_UAVS)
    n = scn.n_agents
    flying = slice(10 * n, 11 * n)  # the state's flying flags (InspectionEnv.state)
    plain = Collector(scn, [1])
    plain.reset_all()
    plain.step(np.zeros((1, n), dtype=int))
    assert plain.global_state is None and plain.step_states is None
    rng = np.random.default_rng(5)
    a = Collector(scn, [21, 22, 23], with_state=True)
    a.reset_all()
    moves = lambda: rng.integers(0, N_ACTIONS, size=(3, n))  # noqa: E731
    assert a.global_state.shape == (3, InspectionEnv(scn).state_space.shape[0])
    ended = 0
    for _ in range(40):
        before = np.stack([env.state() for env in a.envs])
        *_, finished = a.step(moves())
        state, next_state = a.step_states
        assert np.array_equal(state, before)
        after = np.stack([env.state() for env in a.envs])
        assert np.array_equal(a.global_state, after)
        reset = [not actions for actions in a._actions]  # no action since its reset
        assert sum(reset) == len(finished)
        ended += len(finished)
        for e in range(3):
            if reset[e]:  # the final state: no UAV flies; the new episode: all do
                assert not next_state[e, flying].any() and after[e, flying].all()
            else:
                assert np.array_equal(next_state[e], after[e])
    assert ended > 0
    b = Collector(scn, [21, 22, 23], with_state=True)
    b.load_state(json.loads(json.dumps(a.state())))
    assert np.array_equal(a.global_state, b.global_state)
    for _ in range(40):
        actions = moves()
        a.step(actions), b.step(actions)
        for x, y in zip(a.step_states, b.step_states, strict=True):
            assert np.array_equal(x, y)


@pytest.mark.parametrize("state_dim", [4, 0], ids=["qmix", "vdn"])
def test_team_nstep_state_round_trip(state_dim):
    """The team windows (with the global state at both ends, or none for VDN) continue
    exactly after ``state_dict`` / ``load_state_dict``."""
    acc, copy = (TeamNStepAccumulator(2, 3, 4, state_dim, 3, 0.9) for _ in range(2))

    def step(target, t):
        r = np.random.default_rng(t)
        done = r.random((2, 3)) < 0.2
        states = (r.normal(size=(2, state_dim)), r.normal(size=(2, state_dim)))
        return target.step(
            r.normal(size=(2, 3, 4)),
            r.integers(0, N_ACTIONS, (2, 3)),
            r.normal(size=(2, 3)),
            r.normal(size=(2, 3, 4)),
            done,
            np.zeros((2, 3), bool),
            np.ones((2, 3), bool),
            *(states if state_dim else ()),
        )

    for t in range(5):
        step(acc, t)
    saved = torch.load(_saved(acc.state_dict()), weights_only=True)  # as a checkpoint does
    copy.load_state_dict(saved)
    emitted = 0
    for t in range(5, 12):
        a, b = step(acc, t), step(copy, t)
        emitted += len(a)
        assert torch.equal(a.state, b.state) and torch.equal(a.next_state, b.next_state)
        assert a.state.shape == (len(a), state_dim)
        for field in ("obs", "action", "reward", "next_obs", "discount", "steps", "mask"):
            assert torch.equal(getattr(a.agents, field), getattr(b.agents, field))
    assert emitted > 0


def _saved(obj: Any):
    import io

    buf = io.BytesIO()
    torch.save(obj, buf)
    buf.seek(0)
    return buf
