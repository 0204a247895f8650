"""``fleet train``: DQN on the plant, with curriculum, checkpoints and a run folder.

:class:`Trainer` orchestrates the parts. Its setup reads in order: validate → task (the
curriculum and the env copies) → learner (from :data:`fleet.learners.LEARNERS`, sized by the env
copies, with its n-step accumulator) → run folder (:mod:`fleet.run_io`, :mod:`fleet.checkpoint`)
→ logger (:mod:`fleet.progress`). Then :meth:`Trainer.run` loops act → step → n-step → replay →
updates, one batched forward pass for every UAV of every env copy per step, validating on the
way (:mod:`fleet.selection`). For QMIX the env copies also give their global state (``state()``)
before and after each step; for the others it is never computed.

A Trainer leaves the process's global RNGs alone: the run's entry point seeds them first
(:func:`seed_everything`; :func:`train` does both).

What a run folder holds: :mod:`fleet.run_io`.
"""

from __future__ import annotations

import json
import random
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fleet import checkpoint, progress, run_io
from fleet.algorithms import MacroAccumulator
from fleet.collect import Collector, EpisodeRecord
from fleet.envs import N_ACTIONS
from fleet.envs.outcomes import success_name
from fleet.envs.scenario import Scenario
from fleet.errors import RunError
from fleet.evaluate import EvalResult, evaluate, train_seed
from fleet.learners import LEARNERS, EnvInfo, make_learner
from fleet.policy import GreedyRule, Policy, greedy_policy
from fleet.run_io import RATE_DEFINITIONS
from fleet.selection import ModelSelection, time_to_quality, validate, validation_weights
from fleet.settings import TrainSettings


def seed_everything(seed: int) -> None:
    """Seed the process's global RNGs (torch, Python's ``random``, numpy's ``np.random``) for a
    run, so what is drawn outside the learner's and the envs' own generators (a plugin, a
    library) is the run's too; checkpoints keep them. A run's entry point calls it before it
    builds the :class:`Trainer`; a resumed run then takes the checkpoint's RNG states."""
    torch.manual_seed(seed)
    random.seed(seed)
    np.random.seed(seed % 2**32)


def train(
    scenario: Scenario,
    settings: TrainSettings,
    out: Path | None = None,
    resume: bool = False,
    quiet: bool = True,
) -> dict[str, Any]:
    """Seed, train one run into ``out`` (default: :func:`fleet.run_io.default_run_dir`) and
    return its summary: ``fleet train`` without the command line."""
    seed_everything(settings.seed)
    out = run_io.default_run_dir(scenario, settings) if out is None else out
    return Trainer(scenario, settings, out, resume=resume, quiet=quiet).run()


class Trainer:
    """One training run of one (scenario, learner, seed)."""

    def __init__(
        self,
        scenario: Scenario,
        settings: TrainSettings,
        out: Path,
        resume: bool = False,
        quiet: bool = False,
    ) -> None:
        self.scenario, self.settings, self.out = scenario, settings, Path(out)
        self.quiet = quiet
        with progress.torchrl_warnings_only():
            self._validate(resume)
            self._make_task()
            self._make_learner()
            self._make_run_folder(resume)
            self._make_logger()

    # ------------------------------------------------------------------ setup
    def _validate(self, resume: bool) -> None:
        if not resume and any((self.out / f).exists() for f in ("checkpoint.pt", "config.json")):
            raise RunError(
                f"{self.out}: already holds a run; use --resume {self.out} or another --out"
            )
        try:
            dev = torch.device(self.settings.device)
        except RuntimeError:
            raise RunError(
                f"--device {self.settings.device}: not a torch device (cpu, cuda, cuda:1)"
            ) from None
        if dev.type == "cuda" and not torch.cuda.is_available():
            raise RunError(f"--device {self.settings.device}: CUDA is not available here")

    def _make_task(self) -> None:
        """The curriculum and the env copies (keeping the global state if the learner reads it)."""
        s = self.settings
        self.curriculum = progress.CurriculumTracker(self.scenario, s.curriculum)
        seeds = [train_seed(s.seed, e) for e in range(s.n_envs)]
        with_state = LEARNERS[s.learner].needs_state
        self.collector = Collector(
            self.scenario, seeds, stage=self.curriculum.stage, with_state=with_state
        )

    def _make_learner(self) -> None:
        """The learner, sized by the env copies, and its n-step accumulator."""
        torch.set_num_threads(self.settings.threads)  # a setting of the run, not a seed
        info = EnvInfo.of(self.scenario, self.collector)
        self.learner = make_learner(self.scenario, self.settings, info)
        if self.collector.asynchronous:  # each UAV's own macro transitions
            self.accumulator = MacroAccumulator(
                self.collector.n_envs, info.n_agents, info.obs_dim, self.learner.cfg.gamma
            )
        else:
            self.accumulator = self.learner.make_accumulator(self.collector.n_envs)

    def _make_run_folder(self, resume: bool) -> None:
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunError(f"{self.out}: cannot make the run folder ({exc.strerror})") from None
        run_io.remove_stale_temp_files(self.out)
        self.metrics = progress.MetricsLog(self.out / "metrics.jsonl")
        self.episodes = 0
        self.elapsed_before = 0.0
        self.selection = ModelSelection(self.settings.validate_every)
        self._last_update: dict[str, float] = {}  # metrics of the last gradient step
        self.stats = progress.WindowStats(self.settings.window)
        if resume and not (self.out / "checkpoint.pt").exists():
            resume = False  # killed before its first checkpoint: nothing to lose, start afresh
        if resume:
            self._resume()
        else:
            self.run_id = uuid.uuid4().hex  # os.urandom: draws from none of the run's RNGs
            # first: a folder without it is no run, a fresh start is fine
            run_io.write_config(self.out, self.run_id, self.scenario, self.settings)
            self.metrics.path.write_text("")
            self.collector.reset_all()
            self._t0 = time.monotonic()
            self._checkpoint()  # from now on the run can always be resumed
        self.metrics.open()

    def _make_logger(self) -> None:
        self.tb = progress.Scalars(self.out / "tb")

    @property
    def best(self) -> dict[str, Any]:
        """The best validation so far: score, env_steps, rates and the Q-network's weights."""
        return self.selection.best

    @property
    def validations(self) -> list[dict[str, Any]]:
        return self.selection.validations

    # ------------------------------------------------------------------ checkpoints
    def _checkpoint(self) -> None:
        """Save everything the run's future depends on, so a resume from here is the run that
        was not stopped. Taken between two iterations of the loop (any of them: its content
        does not depend on when, and taking it changes nothing), so no transition, episode or
        update is half done; ``elapsed`` is the only wall-clock value in it."""
        self.metrics.sync()  # the rows it counts are on disk before it is
        parts = {
            "learner": self.learner.state_dict(include_buffer=self.settings.checkpoint_buffer),
            "accumulator": self.accumulator.state_dict(),
            "episodes": self.episodes,
            "elapsed": self.elapsed,
            "curriculum": self.curriculum.state(),
            "stats": [r.state() for r in self.stats.records],
            # big ints do not pass weights_only loading: the env copies' state as JSON text
            "collector": json.dumps(self.collector.state()),
            **self.selection.state(),
            "last_update": dict(self._last_update),
        }
        checkpoint.write(self.out, self.run_id, parts)
        self._last_checkpoint = time.monotonic()

    def _resume(self) -> None:
        """Restore the last checkpoint: the run then goes on exactly as the run that was not
        stopped. Its identity is checked before anything is changed."""
        state, self.run_id = checkpoint.read(self.out)
        path = self.out / "checkpoint.pt"
        try:
            self._restore(state)
        except (KeyError, ValueError, TypeError, RuntimeError) as exc:
            raise RunError(f"{path}: does not fit this run ({type(exc).__name__}: {exc})") from None
        # the rows after the checkpoint go: the resumed run writes them again, the same
        self.metrics.truncate(self.episodes)
        if "buffer" not in state["learner"] and not self.quiet:
            print(
                f"{path}: holds no replay buffer (checkpoint_buffer: false); it fills again "
                "(the run goes on, not exactly as it would have)",
                flush=True,
            )

    def _restore(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.accumulator.load_state_dict(state["accumulator"])
        self.episodes = int(state["episodes"])
        self.elapsed_before = float(state["elapsed"])
        self.curriculum.load_state(state["curriculum"])
        self.collector.set_stage(self.curriculum.stage)
        for row in state["stats"]:
            self.stats.add(EpisodeRecord(**row))
        self.selection.load_state(state)
        self.collector.load_state(json.loads(state["collector"]))
        self._last_update = dict(state["last_update"])
        checkpoint.restore_global_rngs(state)  # last: nothing above may draw after it

    # ------------------------------------------------------------------ loop
    @property
    def elapsed(self) -> float:
        return self.elapsed_before + time.monotonic() - self._t0

    def _budget_left(self) -> bool:
        s = self.settings
        steps, eps = s.budget_steps, s.episodes
        if steps is not None and self.learner.env_steps >= steps:
            return False
        return not (eps is not None and self.episodes >= eps)

    def _progress_done(self) -> tuple[int, int, str]:
        s = self.settings
        if s.budget_steps is not None:
            return self.learner.env_steps, s.budget_steps, "steps"
        return self.episodes, int(s.episodes or 1), "episodes"

    def run(self, on_episode: Callable[[int], None] | None = None) -> dict[str, Any]:
        """Train until the budget is spent; returns the summary (also in summary.json)."""
        with progress.torchrl_warnings_only():  # the replay storage's INFO line on first add
            return self._run(on_episode)

    def _run(self, on_episode: Callable[[int], None] | None) -> dict[str, Any]:
        self._t0 = time.monotonic()
        self._last_checkpoint = time.monotonic()
        _, total, unit = self._progress_done()
        bar = progress.Progress(total, unit, quiet=self.quiet)
        agent_steps, t_rate, rate = 0, time.monotonic(), 0.0
        try:
            while self._budget_left():
                agent_steps += int(self.collector.mask.sum())
                self._last_update = self._iteration() or self._last_update
                for rec in self._finished:
                    self._on_episode(rec)
                    if on_episode:
                        on_episode(self.episodes)
                now = time.monotonic()
                if now - t_rate >= 2.0:
                    rate, agent_steps, t_rate = agent_steps / (now - t_rate), 0, now
                    bar.update(self._progress_done()[0], self._status(rate))
                if self._validation_due():
                    self._validate_policy()
                if now - self._last_checkpoint >= self.settings.checkpoint_seconds:
                    self._checkpoint()
        finally:
            bar.close()
        self._checkpoint()
        return self._finish(self._last_update)

    def _iteration(self) -> dict[str, float] | None:
        learner, col = self.learner, self.collector
        actions = learner.act(torch.from_numpy(col.obs), explore=True).cpu().numpy()
        obs, rew, next_obs, term, trunc, mask, self._finished = col.step(actions)
        states = col.step_states or ()  # (state, next_state) where the learner reads them
        acc, cells = self.accumulator, col.cells  # cells flown per copy (macro-moves: γ^cells)
        if col.asynchronous:
            learner.add(acc.step(obs, actions, rew, next_obs, term, trunc, mask, col.decides))
        else:
            learner.add(
                acc.step(obs, actions, rew, next_obs, term, trunc, mask, *states, cells=cells)
            )
        due = learner.record_env_steps(col.n_envs)
        if self.settings.epsilon_unit == "episodes":
            learner.exploration.set_frames(self.episodes + len(self._finished))
        out = None
        for _ in range(due):
            out = learner.update()
        return out

    # ------------------------------------------------------------------ validation
    def _validation_due(self) -> bool:
        return self.selection.due(self.learner.env_steps, self.curriculum.final)

    def _validate_policy(self) -> None:
        """Greedy episodes on validation seeds; keep the Q-network that does best."""
        steps = self.learner.env_steps
        self.selection.start(steps)
        with validation_weights(self.learner, self.settings.model_weights):
            policy = self._greedy(tie_breaks=self.settings.validate_tie_breaks)
            rates, weights = validate(policy, self.learner.qnet, self.scenario, self.settings)
        improved = self.selection.record(steps, round(self.elapsed, 1), rates, weights)
        self.tb.validation(steps, rates)
        if not self.quiet:
            mark = "  (best so far)" if improved else ""
            what = success_name(self.scenario.final.targets.mode)
            print(
                f"validation{self._validation_kind()} at {steps} steps: {what} "
                f"{rates['success_rate']:.0%}, flights crashed {rates['crashed_rate']:.0%}"
                f"{mark}",
                flush=True,
            )

    def _on_episode(self, rec: EpisodeRecord) -> None:
        self.episodes += 1
        self.stats.add(rec)
        row = {
            "episode": self.episodes,
            "env_steps": self.learner.env_steps,
            "epsilon": round(self.learner.epsilon, 5),
            "time": round(self.elapsed, 2),
            **rec.to_json(),
        }
        self.metrics.write(row)
        self.tb.episode(self.episodes, rec, row, self.learner.epsilon)
        playing = rec.stage == (self.curriculum.stage or 0)  # not a copy still on an old stage
        if playing and self.curriculum.record(rec.success):
            self.collector.set_stage(self.curriculum.stage)
            if not self.quiet:
                print(
                    f"curriculum: episode {self.episodes} -> stage {self.curriculum.stage} "
                    f"({self.curriculum.name})",
                    flush=True,
                )

    def _status(self, rate: float) -> str:
        return progress.status_line(
            self.episodes, rate, self.learner.epsilon, self.stats, self.curriculum, self.scenario
        )

    # ------------------------------------------------------------------ end
    def _finish(self, last_update: dict[str, float]) -> dict[str, Any]:
        self.metrics.close()
        if self.selection.due_at_end(self.learner.env_steps, self.curriculum.final):
            self._validate_policy()  # the last weights compete too
        if self.best["qnet"] is not None:  # the checkpoint keeps the last weights for resuming
            self.learner.qnet.load_state_dict(self.best["qnet"])
        self._save_model()
        result = self._evaluate()
        summary = self._summary(result, last_update)
        run_io.atomic_write_bytes(self.out / "summary.json", json.dumps(summary, indent=2).encode())
        self._plots(result)
        self.tb.close()
        return summary

    def _save_model(self) -> None:
        c = self.collector
        dims = {"obs_dim": c.obs_dim, "n_actions": N_ACTIONS, "n_agents": c.n_agents}
        qnet, dqn = self.learner.qnet.state_dict(), self.settings.dqn_config().to_dict()
        run_io.save_model(self.out, qnet, dims, dqn)

    def _validation_kind(self) -> str:
        """`` (plain argmax)`` where the validations leave out the run's tie-breaks, else ""."""
        tied = not self.settings.greedy_rule().is_plain
        return " (plain argmax)" if tied and not self.settings.validate_tie_breaks else ""

    def _greedy(self, tie_breaks: bool = True) -> Policy:
        """The learner's Q-network, greedy (:func:`fleet.policy.greedy_policy`), with the
        tie-breaks of ``greedy:`` unless ``tie_breaks`` is false (the plain argmax)."""
        rule = self.settings.greedy_rule() if tie_breaks else GreedyRule()
        slices = self.collector.envs[0].obs_slices
        return greedy_policy(self.learner.qnet, self.scenario, slices, rule, self.learner.device)

    def _evaluate(self) -> EvalResult:
        n = self.settings.eval_episodes
        if n == 0:
            return EvalResult()
        return evaluate(
            self._greedy(),
            self.scenario.final,
            n,
            self.settings.seed,
            n_envs=self.settings.n_envs,
            keep=4,
        )

    def _summary(self, result: EvalResult, last_update: dict[str, float]) -> dict[str, Any]:
        s = self.settings
        return {
            "scenario": self.scenario.name,
            "learner": s.learner,
            "seed": s.seed,
            "episodes": self.episodes,
            "env_steps": self.learner.env_steps,
            "gradient_steps": self.learner.grad_steps,
            "wall_seconds": round(self.elapsed, 1),
            "final_stage": self.curriculum.stage,
            "epsilon": self.learner.epsilon,
            "model": {
                "env_steps": self.best["env_steps"],
                "validation": self.best["rates"],
                "chosen_by": f"best greedy validation{self._validation_kind()} (success - crashes)"
                if self.best["env_steps"] is not None
                else "last weights",
            },
            "validations": self.validations,
            "time_to_quality": time_to_quality(
                self.validations, s.quality_success, s.quality_crashed
            ),
            "train_window": self.stats.rates(),
            "last_update": last_update,
            # None when the run was not evaluated (eval_episodes 0: `fleet compare` evaluates
            # it itself, into eval/): never a table of zeros that reads as 0 % reached
            "eval": {"scenario_stage": "final", **result.rates()} if result.episodes else None,
            "policy": s.greedy_rule().label(),  # the greedy policy that flew "eval"
            "greedy_rule": s.greedy_rule().to_json(),
            "definitions": RATE_DEFINITIONS,
        }

    def _plots(self, result: EvalResult) -> None:
        s = self.settings
        title = f"{self.scenario.name} — {s.learner} Q-network — seed {s.seed}"
        progress.write_plots(self.out, title, self.metrics.read(), result, s.window)
