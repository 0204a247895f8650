"""``fleet train``: DQN on the plant, with curriculum, checkpoints and a run folder.

Setup reads in order: settings → seed → env copies → learner → run folder → logger; then
:meth:`Trainer.run` loops act → step → n-step → replay → updates, one batched forward pass for
every UAV of every env copy per step.

The learner is a :class:`~fleet.algorithms.DQNLearner` (``shared``, ``independent``) or a
:class:`~fleet.algorithms.MixerLearner` (``vdn``, ``qmix``: the same acting, one replay entry
per team window, the team reward the sum of the UAVs' rewards). For QMIX the env copies also
give their global state (``state()``) before and after each step; for the others it is never
computed.

The run folder::

    config.json         run id, resolved scenario + settings + versions (resume reads this,
                        not YAML)
    metrics.jsonl       one line per finished episode
    checkpoint.pt       latest checkpoint (atomic: temp file + rename; torch.load weights_only):
                        the run's whole state, so --resume continues it bitwise; the run id
    model.pt            the greedy Q-network's weights, dims and settings (vdn / qmix: the
                        agent network; the mixer only learns, it does not act)
    summary.json        budget, time, greedy evaluation on unseen seeds
    learning_curve.png  score per episode, moving average, success rate
    paths.png           greedy flights through the plant
    tb/                 TensorBoard scalars (when tensorboard is installed)
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import random
import sys
import time
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fleet.algorithms import DQNLearner, MixerLearner
from fleet.algorithms.config import MIXER_LEARNERS
from fleet.algorithms.mixing import mixer_needs_state
from fleet.collect import Collector, EpisodeRecord, describe_rates, flight_rates
from fleet.envs import N_ACTIONS
from fleet.envs.outcomes import success_name
from fleet.envs.scenario import Scenario, ScenarioError, scenario_from_dict
from fleet.errors import RunError
from fleet.evaluate import EvalResult, evaluate, train_seed, valid_seed
from fleet.policy import GreedyRule, Policy, action_mask, greedy_policy
from fleet.settings import TrainSettings

logging.getLogger("torchrl").setLevel(logging.WARNING)
#: the ``format`` of checkpoint.pt and model.pt (files fleet wrote, loaded weights_only)
CHECKPOINT_FORMAT = 1
#: what a checkpoint holds: 2 = everything the run's future depends on (exact resume, with the
#: run's id); 1 (no ``resume`` key) = without the envs' episodes in progress, the n-step windows
#: or the run id: such a run resumes, but its episodes in progress restart
RESUME_FORMAT = 2
#: what each rate of summary.json is a rate of (written into it)
RATE_DEFINITIONS = {
    "<outcome>_rate (reached, crashed, battery, timeout)": "fraction of the UAV flights that "
    "ended so (a flight: one UAV in one episode; in shared mode 'reached' means the fleet "
    "inspected every point while the UAV flew)",
    "crash_<cause>_rate": "fraction of the UAV flights that crashed by that cause (they sum to "
    "crashed_rate)",
    "success_rate": "common mode: fraction of the flights that reached the target; shared "
    "mode: fraction of the points inspected, per episode",
    "targets_inspected": "points inspected per episode (of the scenario's count)",
    "inspected_rate": "fraction of the points inspected, per episode",
    "mean_return": "return per UAV; mean_return_sum: the fleet's sum (the paper's score)",
}


# ---------------------------------------------------------------------- run folder
def default_run_dir(scenario: Scenario, settings: TrainSettings, root: Path = Path("runs")) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return root / f"{scenario.name}__{settings.learner}__{settings.seed}__{stamp}"


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def atomic_torch_save(obj: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(obj, tmp)
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


#: the files of a run folder written through a temp file (``atomic_write_bytes`` / ``_save``)
_ATOMIC_FILES = ("checkpoint.pt", "model.pt", "config.json", "summary.json", "metrics.jsonl")


def _remove_stale_temp_files(folder: Path) -> None:
    """Delete the temp files that killed atomic writes left behind (``.<name>.tmp<pid>``)."""
    for name in _ATOMIC_FILES:
        for tmp in folder.glob(f".{name}.tmp*"):
            tmp.unlink(missing_ok=True)


def load_saved(path: Path, what: str, missing: str | None = None) -> dict[str, Any]:
    """A ``checkpoint.pt`` or ``model.pt`` fleet wrote (``what``: "checkpoint" / "model"),
    loaded weights_only onto the CPU; :class:`RunError` (one line, ``missing`` when there is no
    such file) when it cannot be read or is no fleet file of :data:`CHECKPOINT_FORMAT`."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise RunError(missing or f"{path}: no such file") from None
    except Exception as exc:  # a truncated or foreign file: say so in one line
        raise RunError(f"{path}: unreadable {what} ({type(exc).__name__})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise RunError(f"{path}: not a fleet {what} (format {CHECKPOINT_FORMAT})")
    return state


@dataclass
class MetricsLog:
    """``metrics.jsonl``: one JSON line per episode, flushed as written."""

    path: Path

    def truncate(self, episodes: int) -> None:
        """Keep exactly the first ``episodes`` complete lines (after a resume)."""
        lines = self.read()[:episodes]
        if len(lines) < episodes:
            raise RunError(
                f"{self.path}: holds {len(lines)} episodes, checkpoint expects {episodes}"
            )
        atomic_write_bytes(self.path, "".join(json.dumps(m) + "\n" for m in lines).encode())

    def read(self) -> list[dict[str, Any]]:
        if not self.path.exists():
            return []
        out = []
        for line in self.path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                break  # a line cut by a kill: it and anything after it are dropped
        return out

    def open(self) -> None:
        self._fh = open(self.path, "a", buffering=1)  # noqa: SIM115 - kept open for the run

    def sync(self) -> None:
        """Put the rows written so far on disk (before a checkpoint that counts them)."""
        if getattr(self, "_fh", None):
            self._fh.flush()
            os.fsync(self._fh.fileno())

    def write(self, row: dict[str, Any]) -> None:
        self._fh.write(json.dumps(row) + "\n")

    def close(self) -> None:
        if getattr(self, "_fh", None):
            self._fh.close()
            self._fh = None


# ---------------------------------------------------------------------- curriculum
@dataclass
class CurriculumTracker:
    """The run's progress through the scenario's curriculum (whose schema is
    :class:`fleet.envs.scenario.Curriculum`): promote to the next stage when the success rate
    over ``window`` episodes (all in the current stage) reaches the stage's ``promote_at``."""

    scenario: Scenario
    enabled: bool
    stage: int | None = None
    history: deque = field(default_factory=deque)

    def __post_init__(self) -> None:
        if self.enabled and self.scenario.curriculum.stages and self.stage is None:
            self.stage = 0
        self.window = self.scenario.curriculum.window
        self.history = deque(self.history, maxlen=self.window)

    @property
    def name(self) -> str:
        if self.stage is None:
            return "-"
        return self.scenario.curriculum.stages[self.stage].name

    def record(self, success: float) -> bool:
        """Add one episode's success; True when this promotes to the next stage."""
        if self.stage is None:
            return False
        self.history.append(success)
        stages = self.scenario.curriculum.stages
        if self.stage + 1 >= len(stages) or len(self.history) < self.window:
            return False
        if np.mean(self.history) >= stages[self.stage].promote_at:
            self.stage += 1
            self.history.clear()
            return True
        return False

    def state(self) -> dict[str, Any]:
        return {
            "stage": -1 if self.stage is None else self.stage,
            "history": [float(x) for x in self.history],
        }


# ---------------------------------------------------------------------- stats
@dataclass
class WindowStats:
    """Moving-window rates for the progress bar and the logs."""

    window: int
    records: deque = field(default_factory=deque)

    def __post_init__(self) -> None:
        self.records = deque(self.records, maxlen=self.window)

    def add(self, rec: EpisodeRecord) -> None:
        self.records.append(rec)

    def rates(self) -> dict[str, float]:
        return flight_rates(list(self.records))


# ---------------------------------------------------------------------- progress
class Progress:
    """A live progress bar on a terminal, a line every few seconds elsewhere (logs, CI)."""

    def __init__(self, total: int, unit: str, quiet: bool = False) -> None:
        self.total, self.unit, self.quiet = total, unit, quiet
        self._last = 0.0
        self._bar = None
        if not quiet and sys.stdout.isatty():
            from rich.progress import BarColumn, TextColumn, TimeElapsedColumn
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(
                TextColumn("[bold]train"),
                BarColumn(),
                TextColumn("{task.percentage:>3.0f}%"),
                TimeElapsedColumn(),
                TextColumn("{task.fields[info]}"),
                refresh_per_second=4,
            )
            self._task = self._bar.add_task("train", total=total, info="")
            self._bar.start()

    def update(self, done: int, info: str) -> None:
        if self.quiet:
            return
        if self._bar is not None:
            self._bar.update(self._task, completed=min(done, self.total), info=info)
            return
        now = time.monotonic()
        if now - self._last >= 10.0:
            self._last = now
            print(f"[{100 * min(done, self.total) / self.total:5.1f}%] {info}", flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


# ---------------------------------------------------------------------- trainer
def time_to_quality(
    validations: list[dict[str, Any]], success: float, crashed: float
) -> dict[str, Any]:
    """The env steps and wall seconds of the first of ``validations`` (rows of ``env_steps``,
    ``wall_seconds``, ``success_rate``, ``crashed_rate``, in order) with a success rate of at
    least ``success`` and a crash rate of at most ``crashed``; None for both when none was."""
    bar = {"success_at_least": success, "crashed_at_most": crashed}
    for row in validations:
        if row["success_rate"] >= success and row["crashed_rate"] <= crashed:
            return {**bar, "env_steps": row["env_steps"], "wall_seconds": row["wall_seconds"]}
    return {**bar, "env_steps": None, "wall_seconds": None}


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
        self._validate(resume)
        self._seed()
        self._make_envs()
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

    def _seed(self) -> None:
        torch.set_num_threads(self.settings.threads)
        # anything drawn outside the learner's and the envs' own generators (a plugin, a
        # library): seeded, and kept in the checkpoints
        torch.manual_seed(self.settings.seed)
        random.seed(self.settings.seed)
        np.random.seed(self.settings.seed % 2**32)

    def _make_envs(self) -> None:
        s = self.settings
        self.curriculum = CurriculumTracker(self.scenario, s.curriculum)
        seeds = [train_seed(s.seed, e) for e in range(s.n_envs)]
        with_state = s.learner in MIXER_LEARNERS and mixer_needs_state(s.learner)
        self.collector = Collector(
            self.scenario, seeds, stage=self.curriculum.stage, with_state=with_state
        )

    def _make_learner(self) -> None:
        c, cfg = self.collector, self.settings.dqn_config()
        mask = action_mask(self.scenario, c.envs[0].obs_slices)
        common = {"device": self.settings.device, "seed": self.settings.seed, "action_mask": mask}
        if cfg.learner in MIXER_LEARNERS:
            self.learner = MixerLearner(
                c.obs_dim,
                N_ACTIONS,
                c.n_agents,
                c.state_dim,
                cfg,
                mixer=cfg.learner,
                mixing_embed_dim=cfg.mixing_embed_dim,
                shared=cfg.mixer_shared,
                **common,
            )
        else:
            self.learner = DQNLearner(c.obs_dim, N_ACTIONS, c.n_agents, cfg, **common)
        if getattr(self.learner, "needs_state", False) != c.with_state:
            raise RuntimeError(
                f"learner {cfg.learner}: the env copies keep the global state "
                f"({c.with_state}) where the learner reads it"
            )
        self.accumulator = self.learner.make_accumulator(c.n_envs)

    def _make_run_folder(self, resume: bool) -> None:
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunError(f"{self.out}: cannot make the run folder ({exc.strerror})") from None
        _remove_stale_temp_files(self.out)
        self.metrics = MetricsLog(self.out / "metrics.jsonl")
        self.episodes = 0
        self.elapsed_before = 0.0
        self.best: dict[str, Any] = {"score": None, "env_steps": None, "rates": None, "qnet": None}
        self._next_validation = self.settings.validate_every
        self._validated_at: int | None = None  # env steps of the last validation
        self.validations: list[dict[str, Any]] = []  # one row per validation, in order
        self._last_update: dict[str, float] = {}  # metrics of the last gradient step
        self.stats = WindowStats(self.settings.window)
        if resume and not (self.out / "checkpoint.pt").exists():
            resume = False  # killed before its first checkpoint: nothing to lose, start afresh
        if resume:
            self._resume()
        else:
            self.run_id = uuid.uuid4().hex  # os.urandom: draws from none of the run's RNGs
            self._write_config()  # first: a folder without it is no run, a fresh start is fine
            self.metrics.path.write_text("")
            self.collector.reset_all()
            self._t0 = time.monotonic()
            self._checkpoint()  # from now on the run can always be resumed
        self.metrics.open()

    def _make_logger(self) -> None:
        self.tb = None
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard is optional
            return
        self.tb = SummaryWriter(str(self.out / "tb"))

    def _write_config(self) -> None:
        import fleet

        config = {
            "run_id": self.run_id,  # each checkpoint carries it: one of another run is refused
            "scenario": self.scenario.model_dump(mode="json", exclude={"source"}),
            "scenario_file": self.scenario.source,
            "settings": self.settings.model_dump(mode="json"),
            "dqn": self.settings.dqn_config().to_dict(),
            "learner": self.settings.learner,
            "versions": {
                "fleet": fleet.__version__,
                "torch": torch.__version__,
                "numpy": np.__version__,
                "python": sys.version.split()[0],
            },
        }
        atomic_write_bytes(self.out / "config.json", json.dumps(config, indent=2).encode())

    # ------------------------------------------------------------------ checkpoints
    def _checkpoint(self) -> None:
        """Save everything the run's future depends on, so a resume from here is the run that
        was not stopped. Taken between two iterations of the loop (any of them: its content
        does not depend on when, and taking it changes nothing), so no transition, episode or
        update is half done; ``elapsed`` is the only wall-clock value in it."""
        self.metrics.sync()  # the rows it counts are on disk before it is
        state = {
            "format": CHECKPOINT_FORMAT,
            "resume": RESUME_FORMAT,
            "run_id": self.run_id,
            "learner": self.learner.state_dict(include_buffer=self.settings.checkpoint_buffer),
            "accumulator": self.accumulator.state_dict(),
            "episodes": self.episodes,
            "elapsed": self.elapsed,
            "curriculum": self.curriculum.state(),
            "stats": [r.state() for r in self.stats.records],
            # big ints do not pass weights_only loading: the env copies' state as JSON text
            "collector": json.dumps(self.collector.state()),
            "best": {
                "score": self.best["score"],
                "env_steps": self.best["env_steps"],
                "rates": json.dumps(self.best["rates"]),
                "qnet": self.best["qnet"],
            },
            "next_validation": self._next_validation,
            "validated_at": -1 if self._validated_at is None else self._validated_at,
            "validations": json.dumps(self.validations),
            "last_update": dict(self._last_update),
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else [],
            "numpy_rng": json.dumps(_numpy_global_state()),
            "python_rng": json.dumps(random.getstate()),
        }
        atomic_torch_save(state, self.out / "checkpoint.pt")
        self._last_checkpoint = time.monotonic()

    def _resume(self) -> None:
        """Restore the last checkpoint: the run then goes on exactly as the run that was not
        stopped (resume format 2). Its identity is checked before anything is changed."""
        path = self.out / "checkpoint.pt"
        state = load_saved(path, "checkpoint", missing=f"{path}: no checkpoint in this run folder")
        version = state.get("resume", 1)
        if version not in (1, RESUME_FORMAT):
            raise RunError(
                f"{path}: written by a newer fleet (resume format {version}, this "
                f"one reads {RESUME_FORMAT})"
            )
        self.run_id = self._config_run_id()
        if state.get("run_id") != self.run_id:
            raise RunError(
                f"{path}: belongs to another run (run id {state.get('run_id')}, "
                f"this folder's config.json: {self.run_id}); resume the folder it "
                "came from, or move it away"
            )
        try:
            self._restore(state, exact=version == RESUME_FORMAT)
        except (KeyError, ValueError, TypeError, RuntimeError) as exc:
            raise RunError(f"{path}: does not fit this run ({type(exc).__name__}: {exc})") from None
        # the rows after the checkpoint go: the resumed run writes them again, the same
        self.metrics.truncate(self.episodes)
        if version != RESUME_FORMAT and not self.quiet:
            print(
                f"{path}: written by an older fleet; the episodes in progress restart (the "
                "run goes on, not exactly as it would have)",
                flush=True,
            )
        elif "buffer" not in state["learner"] and not self.quiet:
            print(
                f"{path}: holds no replay buffer (checkpoint_buffer: false); it fills again "
                "(the run goes on, not exactly as it would have)",
                flush=True,
            )

    def _restore(self, state: dict[str, Any], exact: bool) -> None:
        self.learner.load_state_dict(state["learner"])
        if exact:
            self.accumulator.load_state_dict(state["accumulator"])
        self.episodes = int(state["episodes"])
        self.elapsed_before = float(state["elapsed"])
        cur = state["curriculum"]
        self.curriculum.stage = None if cur["stage"] < 0 else int(cur["stage"])
        self.curriculum.history.extend(cur["history"])
        self.collector.set_stage(self.curriculum.stage)
        for row in state["stats"]:
            self.stats.add(EpisodeRecord(**row) if exact else EpisodeRecord.from_json(row))
        best = state["best"]
        self.best = {**best, "rates": json.loads(best["rates"])}
        self._next_validation = int(state["next_validation"])
        if not exact:  # a checkpoint of fleet before resume format 2
            self.collector.restore(json.loads(state["env_rng"]))
            torch.set_rng_state(state["torch_rng"])
            return
        self.collector.load_state(json.loads(state["collector"]))
        self._validated_at = None if state["validated_at"] < 0 else int(state["validated_at"])
        self.validations = json.loads(state.get("validations", "[]"))  # older checkpoints: none
        self._last_update = dict(state["last_update"])
        _set_numpy_global_state(json.loads(state["numpy_rng"]))
        random.setstate(_tuples(json.loads(state["python_rng"])))
        if state["cuda_rng"]:
            torch.cuda.set_rng_state_all(state["cuda_rng"])
        torch.set_rng_state(state["torch_rng"])  # last: nothing above may draw after it

    def _config_run_id(self) -> str | None:
        """The run id in this folder's config.json (None for runs of fleet before ids)."""
        try:
            return json.loads((self.out / "config.json").read_text()).get("run_id")
        except (OSError, json.JSONDecodeError, AttributeError):
            raise RunError(f"{self.out / 'config.json'}: unreadable") from None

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
        self._t0 = time.monotonic()
        self._last_checkpoint = time.monotonic()
        _, total, unit = self._progress_done()
        bar = Progress(total, unit, quiet=self.quiet)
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
        learner.add(self.accumulator.step(obs, actions, rew, next_obs, term, trunc, mask, *states))
        due = learner.record_env_steps(col.n_envs)
        if self.settings.epsilon_unit == "episodes":
            learner.exploration.set_frames(self.episodes + len(self._finished))
        out = None
        for _ in range(due):
            out = learner.update()
        return out

    # ------------------------------------------------------------------ validation
    def _validation_due(self) -> bool:
        every = self.settings.validate_every
        final = self.curriculum.stage in (None, self.scenario.n_stages - 1)
        return bool(every) and final and self.learner.env_steps >= self._next_validation

    def _validate_policy(self) -> None:
        """Greedy episodes on validation seeds; keep the Q-network that does best."""
        s = self.settings
        self._validated_at = self.learner.env_steps
        while self._next_validation <= self.learner.env_steps:
            self._next_validation += s.validate_every
        with self._model_weights():
            rates = evaluate(
                self._greedy(tie_breaks=s.validate_tie_breaks),
                self.scenario.final,
                s.validate_episodes,
                s.seed,
                n_envs=s.n_envs,
                seed_of=valid_seed,
            ).rates()
            state = self.learner.qnet.state_dict()
            weights = {k: v.detach().cpu().clone() for k, v in state.items()}
        score = rates["success_rate"] - rates["crashed_rate"]  # a crash costs twice
        improved = self.best["score"] is None or score >= self.best["score"]
        self.validations.append(
            {
                "env_steps": self.learner.env_steps,
                "wall_seconds": round(self.elapsed, 1),
                "success_rate": rates["success_rate"],
                "crashed_rate": rates["crashed_rate"],
            }
        )
        if improved:
            self.best = {
                "score": score,
                "env_steps": self.learner.env_steps,
                "rates": rates,
                "qnet": weights,
            }
        if self.tb is not None:
            self.tb.add_scalar("validation/success", rates["success_rate"], self.learner.env_steps)
            self.tb.add_scalar("validation/crashed", rates["crashed_rate"], self.learner.env_steps)
        if not self.quiet:
            mark = "  (best so far)" if improved else ""
            what = success_name(self.scenario.final.targets.mode)
            print(
                f"validation{self._validation_kind()} at {self.learner.env_steps} steps: {what} "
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
        if self.tb is not None:
            self.tb.add_scalar("episode/return_sum", row["return_sum"], self.episodes)
            self.tb.add_scalar("episode/success", rec.success, self.episodes)
            self.tb.add_scalar("train/epsilon", self.learner.epsilon, self.episodes)
            self.tb.add_scalar("train/stage", rec.stage, self.episodes)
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
        r = self.stats.rates()
        stages = self.scenario.n_stages if self.curriculum.stage is not None else 0
        stage = f"{self.curriculum.stage + 1}/{stages} {self.curriculum.name}" if stages else "-"
        return (
            f"ep {self.episodes}  {rate:,.0f} agent-steps/s  ε {self.learner.epsilon:.3f}  "
            f"{describe_rates(r, self.scenario, decimals=0)}  "
            f"score {r['mean_return_sum']:.1f}  stage {stage}"
        )

    # ------------------------------------------------------------------ end
    def _finish(self, last_update: dict[str, float]) -> dict[str, Any]:
        self.metrics.close()
        if self.settings.validate_every and self._validation_due_at_end():
            self._validate_policy()  # the last weights compete too
        if self.best["qnet"] is not None:  # the checkpoint keeps the last weights for resuming
            self.learner.qnet.load_state_dict(self.best["qnet"])
        self._save_model()
        result = self._evaluate()
        summary = self._summary(result, last_update)
        atomic_write_bytes(self.out / "summary.json", json.dumps(summary, indent=2).encode())
        self._plots(result)
        if self.tb is not None:
            self.tb.close()
        return summary

    def _model_weights(self) -> contextlib.AbstractContextManager[Any]:
        """The weights that validate (``training.model_weights``): the online Q-network's, or
        in this context its target network's."""
        if self.settings.model_weights == "target":
            return self.learner.target_weights()
        return contextlib.nullcontext()

    def _validation_due_at_end(self) -> bool:
        final = self.curriculum.stage in (None, self.scenario.n_stages - 1)
        return final and self._validated_at != self.learner.env_steps

    def _save_model(self) -> None:
        c = self.collector
        atomic_torch_save(
            {
                "format": CHECKPOINT_FORMAT,
                "qnet": self.learner.qnet.state_dict(),
                "dims": {"obs_dim": c.obs_dim, "n_actions": N_ACTIONS, "n_agents": c.n_agents},
                "dqn": self.settings.dqn_config().to_dict(),
            },
            self.out / "model.pt",
        )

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
        from fleet.plots import flight_grid, learning_curve

        s = self.settings
        title = f"{self.scenario.name} — {s.learner} Q-network — seed {s.seed}"
        rows = self.metrics.read()
        if rows:
            learning_curve(rows, self.out / "learning_curve.png", title, window=s.window)
        flights = [
            (ep.scene, ep.paths, f"seed {ep.seed}: {', '.join(ep.record.outcomes)}")
            for ep in result.episodes
            if ep.paths
        ]
        flight_grid(flights, self.out / "paths.png", f"greedy flights — {title}")


def _numpy_global_state() -> dict[str, Any]:
    """numpy's global generator (``np.random.*``) as JSON-able data."""
    state = np.random.get_state(legacy=False)
    return {**state, "state": {**state["state"], "key": state["state"]["key"].tolist()}}


def _set_numpy_global_state(state: dict[str, Any]) -> None:
    key = np.asarray(state["state"]["key"], dtype=np.uint32)
    np.random.set_state({**state, "state": {**state["state"], "key": key}})


def _tuples(value: Any) -> Any:
    """JSON lists back into the nested tuples of ``random.getstate()``."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def load_run_config(run_dir: Path) -> tuple[Scenario, dict[str, Any]]:
    """The scenario and settings a run was started with (from its config.json)."""
    path = Path(run_dir) / "config.json"
    try:
        config = json.loads(path.read_text())
    except (FileNotFoundError, NotADirectoryError):
        raise RunError(f"{run_dir}: not a run folder (no config.json)") from None
    except json.JSONDecodeError:
        raise RunError(f"{path}: unreadable (not JSON)") from None
    try:
        scenario = scenario_from_dict(config["scenario"], source=str(path))
    except (KeyError, ScenarioError) as exc:
        raise RunError(f"{path}: bad scenario ({exc})") from None
    return scenario, config["settings"]
