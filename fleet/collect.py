"""The one rollout of fleet: E copies of the PettingZoo env stepped together, all agents batched.

:class:`Collector` resets the copies, steps them with a policy's actions and records every
finished episode (:func:`episode_record`, the one builder of :class:`EpisodeRecord`). Training
collects with it (each copy keeps its own generator; kill-proof resume replays its episodes in
progress), and so do validation, evaluation and trajectory export (:func:`fleet.evaluate.evaluate`)
and ``fleet render`` (:func:`fleet.animate.fly`): they play a fixed list of episode seeds
(``episode_seeds``) and record what they need beyond the episode record through a
:class:`Watcher`. The policies they play are ``(E, N, D) -> (E, N)`` callables
(:data:`fleet.policy.Policy`; the greedy one: :class:`fleet.policy.GreedyPolicy`).

TorchRL's ``PettingZooWrapper`` costs 0.66 ms a step with one agent and 2.5 ms with 16 (measured
on a toy env whose own step takes 4–43 µs; a minimal native ``EnvBase`` took 0.2–0.26 ms), many
times the env itself. So collection talks to :class:`fleet.envs.InspectionEnv` directly and turns
its per-agent dicts into ``(E, N, D)`` arrays for one batched forward pass.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from fleet.envs import CRASH_KINDS, OUTCOMES, InspectionEnv, crash_name, outcome_name
from fleet.envs.scenario import Scenario
from fleet.policy import Policy


@dataclass
class EpisodeRecord:
    """What one finished episode of one env copy reports (one line of metrics.jsonl); built by
    :func:`episode_record`."""

    returns: list[float]
    outcomes: list[str]
    crashes: list[str | None]
    energy: list[float]
    inspected: int
    targets: int
    steps: int
    stage: int

    @property
    def success(self) -> float:
        """Fraction of UAVs that reached the target (common mode) / of targets inspected
        (shared mode)."""
        if self.targets > 1:
            return self.inspected / self.targets
        return float(np.mean([o in ("reached", "landed") for o in self.outcomes]))

    def to_json(self) -> dict[str, Any]:
        return {
            "return": [round(r, 4) for r in self.returns],
            "return_sum": round(float(sum(self.returns)), 4),
            "outcome": self.outcomes,
            "crash": self.crashes,
            "energy": [round(e, 3) for e in self.energy],
            "inspected": self.inspected,
            "targets": self.targets,
            "success": round(self.success, 4),
            "steps": self.steps,
            "stage": self.stage,
        }

    @classmethod
    def from_json(cls, row: dict[str, Any]) -> EpisodeRecord:
        """A record back from its :meth:`to_json` row (rounded; checkpoints of resume format 1)."""
        return cls(
            returns=row["return"],
            outcomes=row["outcome"],
            crashes=row["crash"],
            energy=row["energy"],
            inspected=row["inspected"],
            targets=row["targets"],
            steps=row["steps"],
            stage=row["stage"],
        )

    def state(self) -> dict[str, Any]:
        """The record exactly (unrounded; plain Python types, for weights_only loading):
        ``EpisodeRecord(**record.state())`` is ``record``."""
        row = dataclasses.asdict(self)
        for key in ("returns", "energy"):
            row[key] = [float(x) for x in row[key]]
        for key in ("inspected", "targets", "steps", "stage"):
            row[key] = int(row[key])
        return row


def episode_record(env: InspectionEnv, returns: np.ndarray, steps: int) -> EpisodeRecord:
    """The record of the episode ``env`` has just finished: each UAV's ``returns`` (N,) summed
    over its ``steps`` env steps, and from the env how each flight ended (a flight still on
    at the end is a timeout), the energy used and the points inspected."""
    infos = [env.agent_info(a) for a in env.possible_agents]
    return EpisodeRecord(
        returns=returns.tolist(),
        outcomes=[outcome_name(i["outcome"]) or "timeout" for i in infos],
        crashes=[crash_name(i["crash"]) for i in infos],
        energy=[i["energy"] for i in infos],
        inspected=int(env.inspected.sum()),
        targets=len(env.targets),
        steps=steps,
        stage=env.stage or 0,
    )


def flight_rates(records: Sequence[EpisodeRecord]) -> dict[str, float]:
    """Rates over finished episodes: how the UAV flights ended (``<outcome>_rate`` and
    ``crash_<cause>_rate``, fractions of the flights), ``success_rate``, points inspected per
    episode (``targets_inspected``) and as a fraction (``inspected_rate``), and the return per
    UAV (``mean_return``) and summed over the fleet (``mean_return_sum``)."""
    outcomes = [o for r in records for o in r.outcomes]
    crashes = [c for r in records for c in r.crashes if c]
    n = max(len(outcomes), 1)
    out = {f"{k}_rate": sum(o == k for o in outcomes) / n for k in OUTCOMES}
    for kind in CRASH_KINDS[1:]:
        out[f"crash_{kind}_rate"] = sum(c == kind for c in crashes) / n
    mean = lambda values: float(np.mean(values)) if records else 0.0  # noqa: E731
    out["success_rate"] = mean([r.success for r in records])
    out["targets_inspected"] = mean([r.inspected for r in records])
    out["inspected_rate"] = mean([r.inspected / r.targets for r in records])
    out["mean_return"] = mean([np.mean(r.returns) for r in records])
    out["mean_return_sum"] = mean([sum(r.returns) for r in records])
    return out


def describe_rates(rates: dict[str, float], scenario: Scenario, decimals: int = 1) -> str:
    """:func:`flight_rates` in words, each rate saying what it is a rate of: the points
    inspected per episode (shared mode), then how the UAV flights ended."""
    scn = scenario.final

    def pct(value: float) -> str:
        return f"{100 * value:.{decimals}f}%"

    causes = [f"obstacle {pct(rates['crash_obstacle_rate'])}"]
    if scn.n_agents > 1 and scn.uavs.mutual_collisions:
        causes.append(f"UAV–UAV {pct(rates['crash_uav_rate'])}")
    out = rates["crash_ground_rate"] + rates["crash_out_of_bounds_rate"]
    causes.append(f"ground/out {pct(out)}")
    if scn.targets.spares == "land":
        causes.append(f"landing {pct(rates.get('crash_landing_rate', 0.0))}")  # older: none
    line = (
        f"{'UAV flights' if scn.n_agents > 1 else 'flights'}: "
        f"reached {pct(rates['reached_rate'])}, crashed {pct(rates['crashed_rate'])} "
        f"({', '.join(causes)}), battery {pct(rates['battery_rate'])}, "
        f"timeout {pct(rates['timeout_rate'])}"
    )
    if scn.targets.spares == "land":
        line += f", landed {pct(rates.get('landed_rate', 0.0))}"  # older summaries: none
    if scn.targets.mode == "shared":
        line = (
            f"points inspected {rates['targets_inspected']:.1f}/{scn.targets.count} "
            f"({pct(rates['inspected_rate'])}); {line}"
        )
    return line


class Watcher(Protocol):
    """What a rollout records beyond the :class:`EpisodeRecord` (evaluation: each UAV's actions
    and first leg; render: every step's positions). :class:`Collector` calls it for env copy
    ``e`` right after each reset and step of it, ``obs`` being that copy's ``(N, D)``
    observation rows then (finished UAVs keep their last ones) and ``infos`` what the env
    returned (after a step: the UAVs that acted in it)."""

    def started(
        self, e: int, k: int, env: InspectionEnv, obs: np.ndarray, infos: dict[str, dict]
    ) -> None:
        """Copy ``e`` was reset for episode ``k`` (the index into ``episode_seeds``)."""

    def stepped(
        self,
        e: int,
        env: InspectionEnv,
        actions: list[int],
        obs: np.ndarray,
        infos: dict[str, dict],
    ) -> None:
        """Copy ``e`` took one step; ``actions``: its row of actions (per UAV, in agent order;
        only those of the UAVs in ``infos`` were flown)."""

    def ended(self, e: int, env: InspectionEnv, record: EpisodeRecord) -> None:
        """Copy ``e``'s episode ended (``env`` not reset yet: paths and scene are there)."""


@dataclass
class _Running:
    returns: np.ndarray
    steps: int = 0


@dataclass
class Collector:
    """E env copies of one scenario stepped together: the one rollout (see the module).

    Training: env copy ``e`` is seeded ``seeds[e]`` at its first reset and keeps its own RNG
    afterwards. With ``episode_seeds`` (evaluation, validation, render; see
    :meth:`for_episodes`) each reset of a copy takes the next of these seeds instead, in order,
    and a copy left without one idles; :meth:`play` flies them all with a policy.

    With ``with_state`` (a learner whose mixer reads the env's global state: QMIX) it also
    keeps ``global_state`` ``(E, S)``, each copy's ``env.state()`` after its last reset or
    step, and each :meth:`step` leaves the states it went from and to in ``step_states``.
    Without it no ``state()`` is computed."""

    scenario: Scenario
    seeds: list[int]
    stage: int | None = None
    with_state: bool = False
    episode_seeds: Sequence[int] | None = None
    watcher: Watcher | None = None
    envs: list[InspectionEnv] = field(init=False)

    @classmethod
    def for_episodes(
        cls,
        scenario: Scenario,
        episode_seeds: Sequence[int],
        n_envs: int,
        watcher: Watcher | None = None,
    ) -> Collector:
        """Copies (at most ``n_envs``, one per episode) that play the episodes reset with
        ``episode_seeds``, episode ``k`` from ``episode_seeds[k]``, at the scenario's own stage."""
        n = max(1, min(n_envs, len(episode_seeds)))
        return cls(
            scenario, list(episode_seeds[:n]), episode_seeds=list(episode_seeds), watcher=watcher
        )

    def __post_init__(self) -> None:
        self.envs = [InspectionEnv(self.scenario, stage=self.stage) for _ in self.seeds]
        env = self.envs[0]
        self.agents = env.possible_agents
        self._row = {a: i for i, a in enumerate(self.agents)}  # agent name -> row of the arrays
        self.n_envs, self.n_agents = len(self.envs), len(self.agents)
        self.obs_dim = env.obs_slices.dim
        self.obs = np.zeros((self.n_envs, self.n_agents, self.obs_dim), dtype=np.float32)
        self.mask = np.zeros((self.n_envs, self.n_agents), dtype=bool)
        #: cells each copy's last step flew (``flight.macro_cells`` > 1: up to that many)
        self.cells = np.ones(self.n_envs, dtype=np.int64)
        #: ``flight.asynchronous``: each UAV flies its own macro-moves; ``decides`` (E, N): the
        #: UAVs whose next action is read (always all of them otherwise)
        self.asynchronous = env.asynchronous
        self.decides = np.ones((self.n_envs, self.n_agents), dtype=bool)
        self.state_dim = int(env.state_space.shape[0])
        self.global_state: np.ndarray | None = None
        #: ``(state, next_state)`` of the last :meth:`step` (``with_state`` only)
        self.step_states: tuple[np.ndarray, np.ndarray] | None = None
        if self.with_state:
            self.global_state = np.zeros((self.n_envs, self.state_dim), dtype=np.float32)
        self._running = [_Running(np.zeros(self.n_agents)) for _ in self.envs]
        self._rng_at_reset: list[dict] = [{} for _ in self.envs]
        self._stage_at_reset: list[int | None] = [self.stage] * self.n_envs
        # each copy's actions since its last reset: with its RNG state and stage at that reset,
        # they replay its episode in progress exactly (see state() / load_state())
        self._actions: list[list[list[int]]] = [[] for _ in self.envs]
        self._seeded = [False] * self.n_envs
        #: the episode each copy plays: its index among the episodes this collector started
        #: (with ``episode_seeds``: into them); None: idle, no episode left to play
        self.episode: list[int | None] = [None] * self.n_envs
        self._started = 0

    @property
    def playing(self) -> bool:
        """Whether some copy still plays an episode (always, once reset, without
        ``episode_seeds``)."""
        return any(k is not None for k in self.episode)

    def play(self, policy: Policy) -> None:
        """Reset every copy, then step them with ``policy``'s actions for their observations
        until every episode of ``episode_seeds`` is played (the watcher records them)."""
        if self.episode_seeds is None:
            raise ValueError("Collector.play: without episode_seeds the episodes never run out")
        self.reset_all()
        while self.playing:
            self.step(policy(self.obs))

    # ------------------------------------------------------------------ reset
    def reset_all(self) -> None:
        for e in range(self.n_envs):
            self._reset(e)

    def _reset(self, e: int) -> None:
        env = self.envs[e]
        if not self._seed(e):
            return
        self._rng_at_reset[e] = env.rng_state  # to replay this episode on resume
        obs, infos = env.reset()
        self._stage_at_reset[e] = env.stage
        self._actions[e] = []
        self.obs[e] = 0.0
        for i, a in enumerate(self.agents):
            self.obs[e, i] = obs[a]
        self.mask[e] = True
        self.decides[e] = True
        if self.global_state is not None:
            self.global_state[e] = env.state()
        self._running[e] = _Running(np.zeros(self.n_agents))
        self.episode[e], self._started = self._started, self._started + 1
        if self.watcher is not None:
            self.watcher.started(e, self.episode[e], env, self.obs[e], infos)

    def _seed(self, e: int) -> bool:
        """Seed copy ``e``'s generator where its next reset needs it: the same generator
        ``reset(seed=...)`` would make. False (and the copy idles): no episode left."""
        if self.episode_seeds is None:
            if self._seeded[e]:
                return True
            seed = self.seeds[e]
        elif self._started < len(self.episode_seeds):
            seed = self.episode_seeds[self._started]
        else:
            self.episode[e] = None
            return False
        self.envs[e].rng_state = np.random.default_rng(seed).bit_generator.state
        self._seeded[e] = True
        return True

    def set_stage(self, stage: int | None) -> None:
        """Curriculum: play ``stage`` from each copy's next episode on."""
        self.stage = stage
        for env in self.envs:
            env.set_stage(stage)

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray):
        """Step every copy with ``actions`` (E, N); finished UAVs' (and idle copies') actions
        are ignored, and so are those of the UAVs that do not decide (``flight.asynchronous``):
        ``actions`` is changed in place to the moves flown.

        Returns ``(obs, reward, next_obs, terminated, truncated, mask, finished)`` where
        ``obs``/``mask`` are those the actions were chosen from, ``next_obs`` the observations
        after the step (final ones for copies whose episode ended), and ``finished`` a list of
        :class:`EpisodeRecord` for the episodes that ended. Ended copies are reset, so
        ``self.obs``/``self.mask`` already hold the next episode's first observations. With
        ``with_state``, ``step_states`` is ``(state, next_state)`` alike: the global states the
        actions were chosen in and those after the step (final ones, before any reset).
        """
        obs, mask = self.obs.copy(), self.mask.copy()
        state = None if self.global_state is None else self.global_state.copy()
        shape = (self.n_envs, self.n_agents)
        reward, term, trunc = np.zeros(shape), np.zeros(shape, bool), np.zeros(shape, bool)
        finished: list[EpisodeRecord] = []
        ended: list[int] = []
        acts = actions.tolist()
        for e, env in enumerate(self.envs):
            if self.episode[e] is None:
                continue
            info = self._step_copy(e, acts[e], reward[e], term[e], trunc[e])
            if self.watcher is not None:
                self.watcher.stepped(e, env, acts[e], self.obs[e], info)
            if not env.agents:
                finished.append(self._record(e))
                ended.append(e)
        if self.asynchronous:
            actions[:] = acts
        next_obs = self.obs.copy()
        if state is not None:
            self.step_states = (state, self.global_state.copy())
        for e in ended:
            self._reset(e)
        return obs, reward, next_obs, term, trunc, mask, finished

    def _step_copy(
        self, e: int, act: list[int], reward: np.ndarray, term: np.ndarray, trunc: np.ndarray
    ) -> dict[str, dict]:
        """Step copy ``e`` with its row of actions ``act``; fill its rows of ``reward``,
        ``term``, ``trunc``, ``self.obs``, ``self.mask``, ``self.global_state`` (``with_state``)
        and its running totals; return the env's infos. :meth:`step` and the replay of
        :meth:`load_state` both step through here, so a replayed episode is bitwise the one
        played, its global state included."""
        env = self.envs[e]
        if self.asynchronous:  # the moves flown: a UAV that does not decide flies its own on
            act[:] = env.flown(act)
        self._actions[e].append(act)
        index = {a: self._row[a] for a in env.agents}
        o, r, te, tr, info = env.step({a: act[i] for a, i in index.items()})
        for a, i in index.items():
            self.obs[e, i] = o[a]
            reward[i], term[i], trunc[i] = r[a], te[a], tr[a]
            self.decides[e, i] = info[a]["decides"]
        cells = self.cells[e] = info[next(iter(index))]["cells"]
        run = self._running[e]
        run.returns += reward
        run.steps += cells  # physics steps: cells
        self.mask[e] = False
        for a in env.agents:
            self.mask[e, self._row[a]] = True
        if self.global_state is not None:
            self.global_state[e] = env.state()
        return info

    def _record(self, e: int) -> EpisodeRecord:
        """Copy ``e``'s finished episode (told to the watcher, before the copy is reset)."""
        run = self._running[e]
        record = episode_record(self.envs[e], run.returns, run.steps)
        if self.watcher is not None:
            self.watcher.ended(e, self.envs[e], record)
        return record

    # ------------------------------------------------------------------ resume
    def state(self) -> dict[str, Any]:
        """Everything that fixes the copies' future, as plain JSON-able data: per copy, its RNG
        state and curriculum stage at the start of its episode in progress and the actions it
        took since (an env is a function of these), the stage it plays next, and whether it
        was seeded yet."""
        return {
            "rng": [dict(s) for s in self._rng_at_reset],
            "stage": list(self._stage_at_reset),
            "actions": [list(a) for a in self._actions],
            "next_stage": self.stage,
            "seeded": list(self._seeded),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state` output into fresh copies: each copy's episode in progress is
        reset from its saved RNG state and stage and replayed action by action, so the envs,
        ``obs``, ``mask``, ``global_state`` and the running returns are bitwise what they were
        (``step_states`` is not restored: :meth:`step` sets it before anything reads it)."""
        if len(state["rng"]) != self.n_envs:
            raise ValueError(
                f"collector state of {len(state['rng'])} env copies, this run has {self.n_envs}"
            )
        self.stage = state["next_stage"]
        shape = (self.n_agents,)
        for e, env in enumerate(self.envs):
            if not state["seeded"][e]:  # never reset: nothing to replay
                self._seeded[e] = False
                env.set_stage(self.stage)
                continue
            env.set_stage(state["stage"][e])
            env.rng_state = state["rng"][e]
            self._seeded[e] = True
            self._reset(e)
            for act in state["actions"][e]:
                if not env.agents:
                    raise ValueError(
                        f"env copy {e}: its saved episode ends before its actions "
                        "do (another scenario or env version?)"
                    )
                self._step_copy(
                    e, act, np.zeros(shape), np.zeros(shape, bool), np.zeros(shape, bool)
                )
            if not env.agents:
                raise ValueError(
                    f"env copy {e}: its saved episode in progress has ended "
                    "(another scenario or env version?)"
                )
            if self.stage != env.stage:
                env.set_stage(self.stage)  # from its next episode on, as when it was saved
