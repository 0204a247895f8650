"""Greedy evaluation on seeds never used in training.

Training env copy ``e`` of a run with seed ``s`` draws its layouts from one generator seeded
``train_seed(s, e)``; evaluation episode ``k`` is reset with ``eval_seed(s, k)``, a range that
training never uses, so every evaluation episode is a plant the policy has not seen, and each
can be replayed alone from its seed.

Besides outcomes, every UAV's flight is measured (:class:`FlightStats`): path length (cells
flown, wind drift included), turns (changes of commanded direction), and its *first leg* (the
flight up to its first inspection: in ``common`` mode the whole flight to the target). With
``oracle=True`` each first leg is set beside the oracle's shortest, fewest-turn flight from the
same start to the nearest target (:mod:`fleet.oracle`), and beside its flight to the point the UAV
inspected first (the *point* ratios: with shared points the fleet's assignment may send a UAV to
another point than its nearest, which the first ratios count against the flight).
:meth:`EvalResult.metrics` gives every number with a 95 % bootstrap confidence interval over
episodes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fleet.collect import Collector, EpisodeRecord, flight_rates
from fleet.envs import CRASH_KINDS, OUTCOMES, InspectionEnv
from fleet.envs.scenario import Scenario
from fleet.oracle import count_turns
from fleet.policy import Policy

EVAL_SEED_BASE = 1_000_000_007
VALID_SEED_BASE = 2_000_000_011
#: crash cause -> the ``crash_<name>_rate`` metric that counts it (ground and out of bounds
#: together: both are flying out of the plant's box)
CRASH_METRIC = {kind: "ground" if kind == "out_of_bounds" else kind for kind in CRASH_KINDS[1:]}


def train_seed(seed: int, copy: int) -> int:
    return seed * 1000 + copy


def valid_seed(seed: int, episode: int) -> int:
    return VALID_SEED_BASE + seed * 100_000 + episode


def eval_seed(seed: int, episode: int) -> int:
    return EVAL_SEED_BASE + seed * 100_000 + episode


@dataclass
class FlightStats:
    """One UAV's flight in one evaluation episode."""

    length: float
    """Cells flown: sum of the distances between consecutive positions (drift included)."""
    turns: int
    """Changes of commanded direction (consecutive actions that differ; the first is free)."""
    first_leg_steps: int | None = None
    """Steps until its first inspection (common mode: reaching the target); None: none."""
    first_leg_length: float | None = None
    first_leg_turns: int | None = None
    oracle_length: float | None = None
    """Length of the oracle's shortest flight from the same start to the nearest target."""
    oracle_turns: int | None = None
    point_oracle_length: float | None = None
    """Length of the oracle's shortest flight from the same start to the point this UAV
    inspected first (the nearest target's flight where that is the point)."""
    point_oracle_turns: int | None = None

    def to_json(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        for key in ("length", "first_leg_length", "oracle_length", "point_oracle_length"):
            if out[key] is not None:
                out[key] = round(out[key], 4)
        return out


@dataclass
class EvalEpisode:
    seed: int
    record: EpisodeRecord
    paths: list[np.ndarray]
    scene: dict[str, Any]
    flights: list[FlightStats] = field(default_factory=list)
    actions: list[list[int]] = field(default_factory=list)
    """Each UAV's actions step by step (kept with ``paths``)."""
    assigned: list[list[int]] = field(default_factory=list)
    """Each UAV's assigned target index at each of its positions (kept with ``paths``)."""


@dataclass
class Metric:
    """A value with its 95 % bootstrap confidence interval (None where undefined)."""

    value: float | None
    low: float | None = None
    high: float | None = None

    def to_json(self) -> dict[str, float | None]:
        return {"value": self.value, "low": self.low, "high": self.high}


def bootstrap_ratio(
    num: np.ndarray, den: np.ndarray, n_boot: int = 2000, level: float = 0.95, seed: int = 0
) -> Metric:
    """``sum(num) / sum(den)`` with a percentile bootstrap interval, resampling the units
    (episodes, or seeds) with replacement. Undefined (None) when ``sum(den)`` is 0."""
    num, den = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    if len(num) == 0 or den.sum() <= 0:
        return Metric(None)
    value = float(num.sum() / den.sum())
    if len(num) == 1:
        return Metric(value, value, value)
    idx = np.random.default_rng(seed).integers(0, len(num), size=(n_boot, len(num)))
    d = den[idx].sum(axis=1)
    ok = d > 0
    ratios = num[idx].sum(axis=1)[ok] / d[ok]
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(ratios, [tail, 100 - tail])
    return Metric(value, float(lo), float(hi))


def bootstrap_mean(
    values: np.ndarray, n_boot: int = 2000, level: float = 0.95, seed: int = 0
) -> Metric:
    """Mean of ``values`` with a percentile bootstrap interval (None entries are dropped)."""
    vals = np.array([v for v in values if v is not None], dtype=float)
    return bootstrap_ratio(vals, np.ones(len(vals)), n_boot, level, seed)


#: metric name -> what it means; every one is a ratio of per-episode sums (see ``_sums``)
METRICS: dict[str, str] = {
    "reached_rate": "reached (per UAV flight)",
    "crashed_rate": "crashed (per UAV flight)",
    "crash_obstacle_rate": "crashed: into an obstacle",
    "crash_uav_rate": "crashed: UAV–UAV",
    "crash_ground_rate": "crashed: ground / out of bounds",
    "crash_landing_rate": "crashed: a spare's descent blocked, no clear spot (spares: land)",
    "battery_rate": "empty battery",
    "timeout_rate": "timeout",
    "landed_rate": "landed (a spare, targets.spares: land)",
    "targets_inspected": "targets inspected per episode",
    "inspected_rate": "targets inspected (fraction of the points)",
    "mean_return": "return per UAV",
    "path_length": "path length per UAV (cells)",
    "turns": "turns per UAV",
    "energy": "energy used per UAV",
    "first_leg_length": "first leg: length (cells)",
    "oracle_length": "oracle: shortest length (cells)",
    "length_ratio": "first leg / oracle: length",
    "first_leg_turns": "first leg: turns",
    "oracle_turns": "oracle: fewest turns",
    "turns_ratio": "first leg / oracle: turns",
    "point_length_ratio": "first leg / oracle to the same point: length",
    "point_turns_ratio": "first leg / oracle to the same point: turns",
}


@dataclass
class EvalResult:
    episodes: list[EvalEpisode] = field(default_factory=list)

    def rates(self) -> dict[str, float]:
        """:func:`fleet.collect.flight_rates` of the episodes, and the mean steps and energy."""
        recs = [ep.record for ep in self.episodes]
        out = flight_rates(recs)
        out["mean_steps"] = float(np.mean([r.steps for r in recs])) if recs else 0.0
        out["mean_energy"] = float(np.mean([np.mean(r.energy) for r in recs])) if recs else 0.0
        out["episodes"] = len(recs)
        return out

    def _sums(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per-episode numerators and denominators of every metric in :data:`METRICS`."""
        rows: dict[str, tuple[list[float], list[float]]] = {k: ([], []) for k in METRICS}

        def add(key: str, num: float, den: float) -> None:
            rows[key][0].append(num)
            rows[key][1].append(den)

        for ep in self.episodes:
            rec, n = ep.record, len(ep.record.outcomes)
            for kind in OUTCOMES:
                add(f"{kind}_rate", sum(o == kind for o in rec.outcomes), n)
            for name in dict.fromkeys(CRASH_METRIC.values()):
                add(f"crash_{name}_rate", sum(CRASH_METRIC.get(c) == name for c in rec.crashes), n)
            add("targets_inspected", rec.inspected, 1)
            add("inspected_rate", rec.inspected, rec.targets)
            add("mean_return", sum(rec.returns), n)
            add("energy", sum(rec.energy), n)
            fl = ep.flights
            add("path_length", sum(f.length for f in fl), len(fl))
            add("turns", sum(f.turns for f in fl), len(fl))
            legs = [f for f in fl if f.first_leg_length is not None]
            add("first_leg_length", sum(f.first_leg_length for f in legs), len(legs))
            add("first_leg_turns", sum(f.first_leg_turns for f in legs), len(legs))
            compared = [f for f in legs if f.oracle_length is not None]
            add("oracle_length", sum(f.oracle_length for f in compared), len(compared))
            add("oracle_turns", sum(f.oracle_turns for f in compared), len(compared))
            for prefix in ("", "point_"):  # to the nearest target, to the point flown to
                flown = [f for f in legs if getattr(f, f"{prefix}oracle_length") is not None]
                for what in ("length", "turns"):
                    add(
                        f"{prefix}{what}_ratio",
                        sum(getattr(f, f"first_leg_{what}") for f in flown),
                        sum(getattr(f, f"{prefix}oracle_{what}") for f in flown),
                    )
        return {k: (np.array(a), np.array(b)) for k, (a, b) in rows.items()}

    def metrics(self, n_boot: int = 2000, seed: int = 0) -> dict[str, Metric]:
        """Every metric of :data:`METRICS` with a 95 % bootstrap interval over episodes.

        Rates are per UAV; the ratios to the oracle are ratios of sums over the first legs the
        oracle was run for (undefined, None, when it was not run or when no leg was flown).
        """
        return {
            k: bootstrap_ratio(num, den, n_boot, seed=seed)
            for k, (num, den) in self._sums().items()
        }


def evaluate(
    policy: Policy,
    scenario: Scenario,
    episodes: int,
    seed: int,
    n_envs: int = 8,
    keep: int = 0,
    oracle: bool = False,
    seed_of: Callable[[int, int], int] | None = None,
) -> EvalResult:
    """Run ``episodes`` greedy episodes of ``scenario`` (batched over ``n_envs`` copies of the
    rollout, :class:`fleet.collect.Collector`).

    ``keep``: how many of the first episodes keep their paths, actions and scene (for plots and
    export). ``oracle``: also find the oracle's flight for every UAV that inspected a target.
    ``seed_of(seed, k)``: the reset seed of episode ``k`` (default :func:`eval_seed`; training
    validates on :func:`valid_seed`, a range disjoint from both training and evaluation).
    """
    seed_of = seed_of or eval_seed
    seeds = [seed_of(seed, k) for k in range(episodes)]
    flights = _FlightLog(seeds, keep, oracle)
    Collector.for_episodes(scenario, seeds, n_envs, watcher=flights).play(policy)
    return EvalResult([flights.episodes[k] for k in sorted(flights.episodes)])


@dataclass
class _Flying:
    """One episode in progress: each UAV's actions, step of its first inspection and (kept
    episodes) assigned point at each of its positions."""

    k: int
    actions: list[list[int]]
    first_leg: list[int | None]
    assigned: list[list[int]]
    steps: int = 0


@dataclass
class _FlightLog:
    """The :class:`fleet.collect.Watcher` of :func:`evaluate`: what each episode adds to its
    record (:class:`EvalEpisode`)."""

    seeds: list[int]
    keep: int
    oracle: bool
    episodes: dict[int, EvalEpisode] = field(default_factory=dict)
    _flying: dict[int, _Flying] = field(default_factory=dict)
    _row: dict[str, int] = field(default_factory=dict)  # agent name -> UAV index

    def started(
        self, e: int, k: int, env: InspectionEnv, obs: np.ndarray, infos: dict[str, dict]
    ) -> None:
        self._row = {a: i for i, a in enumerate(env.possible_agents)}
        n = len(self._row)
        # who flies to which point, kept (like paths) for the first ``keep`` episodes only
        assigned = [[g] for g in env.assignment.tolist()] if k < self.keep else []
        self._flying[e] = _Flying(k, [[] for _ in range(n)], [None] * n, assigned)

    def stepped(
        self,
        e: int,
        env: InspectionEnv,
        actions: list[int],
        obs: np.ndarray,
        infos: dict[str, dict],
    ) -> None:
        fl = self._flying[e]
        cells = next(iter(infos.values()))["cells"] if infos else 1  # a macro-move: several
        fl.steps += cells
        assigned = env.assignment.tolist() if fl.assigned else None
        for a, info in infos.items():
            i = self._row[a]
            fl.actions[i].extend([actions[i]] * cells)  # one action per cell, as the path
            if assigned is not None:
                fl.assigned[i].extend([assigned[i]] * cells)
            if fl.first_leg[i] is None and info["inspected"] > 0:
                fl.first_leg[i] = fl.steps

    def ended(self, e: int, env: InspectionEnv, record: EpisodeRecord) -> None:
        fl = self._flying.pop(e)
        self.episodes[fl.k] = _finish(
            env, fl, record, self.seeds[fl.k], fl.k < self.keep, self.oracle
        )


def _finish(
    env: InspectionEnv,
    fl: _Flying,
    record: EpisodeRecord,
    seed: int,
    keep_paths: bool,
    oracle: bool,
) -> EvalEpisode:
    """The :class:`EvalEpisode` of the episode ``env`` has just finished."""
    paths = env.paths()
    flights = [
        flight_stats(p, a, f) for p, a, f in zip(paths, fl.actions, fl.first_leg, strict=True)
    ]
    if oracle:
        _add_oracle(env, paths, flights)
    return EvalEpisode(
        seed=seed,
        record=record,
        paths=paths if keep_paths else [],
        scene=env.scene() if keep_paths else {},
        flights=flights,
        actions=[list(a) for a in fl.actions] if keep_paths else [],
        assigned=fl.assigned,
    )


def flight_stats(path: np.ndarray, actions: list[int], first_leg: int | None) -> FlightStats:
    """Length, turns and first leg of one UAV's flight: positions (T + 1, 3), T actions."""
    path = np.asarray(path, dtype=float)
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    stats = FlightStats(length=float(steps.sum()), turns=count_turns(np.asarray(actions)))
    if first_leg is not None:
        stats.first_leg_steps = first_leg
        stats.first_leg_length = float(steps[:first_leg].sum())
        stats.first_leg_turns = count_turns(np.asarray(actions[:first_leg]))
    return stats


def _add_oracle(env: InspectionEnv, paths: list[np.ndarray], flights: list[FlightStats]) -> None:
    """The oracle's flights for every UAV that flew a first leg (from its start): to the
    nearest target, and to the point it inspected first."""
    from fleet.oracle import Oracle

    scn, layout = env.scenario, env.layout
    oracle = Oracle(
        layout.obstacles,
        scn.world.bounds,
        scn.uavs.radius,
        scn.uavs.step,
        layout.targets,
        scn.targets.radius,
    )
    for start, path, fl in zip(layout.starts, paths, flights, strict=True):
        if fl.first_leg_steps is None:
            continue
        best = oracle.flight(start)
        if best is None:
            continue
        fl.oracle_length, fl.oracle_turns = best.length, best.turns
        point = first_point(path, fl.first_leg_steps, oracle.targets)
        own = best if point == best.target else oracle.flight(start, point)
        if own is not None:
            fl.point_oracle_length, fl.point_oracle_turns = own.length, own.turns


def first_point(path: np.ndarray, first_leg: int, targets: np.ndarray) -> int:
    """The point a UAV inspected first: the nearest target to where it was when it did (an
    inspection stops every move, a macro-move's too, at its cell)."""
    where = np.asarray(path, dtype=float)[first_leg]
    return int(np.argmin(np.linalg.norm(targets - where, axis=1)))
