"""Flight plans: one plant flown by a run's greedy policy, turned into checked waypoint routes.

``fleet plan`` flies the run's greedy policy on one plant, exactly as ``fleet eval`` does (the
run's :meth:`fleet.runs.LoadedRun.policy` through the one rollout, :class:`fleet.collect.
Collector`), and keeps every UAV's flown positions and commanded moves (:func:`fly_plant`).
:func:`plan_route` then turns a flight into waypoints:

1. **Merge**: a run of equal commanded moves is one straight leg, flown from the position
   where it starts to the position where it ends (a waypoint at every turn).
2. **Check**: every segment between consecutive waypoints is tested with FCL
   (:class:`fleet.envs.collision.CollisionWorld`, the env's own swept-sphere check) as the
   capsule that the UAV's sphere, ``uavs.radius`` plus the margin, sweeps along it, against
   the plant's obstacles; and it must stay that far above the ground.
3. **Split back**: a segment that fails and covers more than one flown step is split at the
   flown position farthest from it, and both halves are checked again; each split is counted.
   A single flown step that fails (the margin is wider than the berth the UAV kept) leaves
   the UAV without a plan.

Positions are the flown ones, wind drift included: the waypoints are where the simulated UAV
was, and an autopilot holding its track between them flies the checked segments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fleet.collect import Collector, EpisodeRecord
from fleet.envs import InspectionEnv
from fleet.envs.collision import CollisionWorld
from fleet.envs.scenario import Scenario
from fleet.envs.shapes import Obstacle
from fleet.policy import Policy

#: the default margin (metres) added to the UAV's radius when the segments are checked
DEFAULT_MARGIN_M = 0.1
#: consecutive waypoints closer than this (cells) are one
_SAME = 1e-6


@dataclass
class UavFlight:
    """One UAV's simulated flight: ``positions`` (T + 1, 3) cells (start first), the ``actions``
    it was commanded (T), how it ended, the energy it used and the points it inspected."""

    agent: str
    positions: np.ndarray
    actions: list[int]
    outcome: str
    crash: str | None
    energy: float
    inspected: int


@dataclass
class PlantFlight:
    """One plant (episode ``seed`` of ``scenario``) as the fleet flew it."""

    seed: int
    scenario: Scenario
    obstacles: list[Obstacle]
    targets: np.ndarray
    uavs: list[UavFlight]
    record: EpisodeRecord


@dataclass
class _Recorder:
    """The :class:`fleet.collect.Watcher` of :func:`fly_plant`."""

    seed: int
    flight: PlantFlight | None = None
    actions: list[list[int]] = field(default_factory=list)
    inspected: list[int] = field(default_factory=list)

    def started(self, e: int, k: int, env: InspectionEnv, obs: Any, infos: dict) -> None:
        self.actions = [[] for _ in env.possible_agents]
        self.inspected = [0] * len(env.possible_agents)

    def stepped(self, e: int, env: InspectionEnv, actions: list[int], obs: Any, infos: dict):
        for i, agent in enumerate(env.possible_agents):
            if agent in infos:  # one action per cell flown, as the path (a macro-move: k)
                self.actions[i].extend([int(actions[i])] * infos[agent]["cells"])
                self.inspected[i] = int(infos[agent]["inspected"])

    def ended(self, e: int, env: InspectionEnv, record: EpisodeRecord) -> None:
        paths = env.paths()
        uavs = [
            UavFlight(
                agent=agent,
                positions=paths[i],
                actions=self.actions[i],
                outcome=record.outcomes[i],
                crash=record.crashes[i],
                energy=float(record.energy[i]),
                inspected=self.inspected[i],
            )
            for i, agent in enumerate(env.possible_agents)
        ]
        layout = env.layout
        self.flight = PlantFlight(
            self.seed, env.scenario, list(layout.obstacles), env.targets, uavs, record
        )


def fly_plant(policy: Policy, scenario: Scenario, seed: int) -> PlantFlight:
    """Fly one episode of ``scenario`` reset with ``seed`` with ``policy`` (the rollout of
    ``fleet eval``, one env copy) and keep every UAV's flight."""
    recorder = _Recorder(seed)
    Collector.for_episodes(scenario, [seed], 1, watcher=recorder).play(policy)
    assert recorder.flight is not None
    return recorder.flight


# ---------------------------------------------------------------------- the route
def merged_turns(positions: np.ndarray, actions: list[int], tolerance: float) -> list[int]:
    """Indices into the flown positions ``(T + 1, 3)`` of the merged legs' waypoints: the
    start, then each leg as long as every flown position along it lies within ``tolerance``
    cells of the straight line from the leg's start to its end (0: only runs of the same
    commanded move, which the wind's drift bends a little, are merged), the end."""
    positions = np.asarray(positions, dtype=float)
    n = len(actions)
    turns = [0]
    i = 0
    while i < n:
        j, same = i + 1, True  # the leg i -> j; same: one commanded move all along it
        while j < n:
            same = same and actions[j] == actions[i]
            if not (same or _deviation(positions, i, j + 1) <= tolerance):
                break
            j += 1
        turns.append(j)
        i = j
    return turns


def _deviation(positions: np.ndarray, i: int, j: int) -> float:
    """The farthest a flown position strictly between ``i`` and ``j`` lies from the chord."""
    return float(_offsets(positions, i, j).max()) if j - i >= 2 else 0.0


def segments_hit(
    a: np.ndarray, b: np.ndarray, obstacles: list[Obstacle], radius: float, ground: bool = True
) -> np.ndarray:
    """``(M,)`` bool: the capsule of ``radius`` from ``a[m]`` to ``b[m]`` (``(M, 3)`` cells)
    touches an obstacle (FCL) or, with ``ground``, comes within ``radius`` of the ground."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    low = np.minimum(a[:, 2], b[:, 2]) < radius  # a straight segment is lowest at an end
    low &= ground
    if not obstacles or not len(a):
        return low
    world = CollisionWorld(obstacles, len(a), radius)
    world.sweep(a, b, np.ones(len(a), dtype=bool))
    return world.hits_obstacles() | low


@dataclass
class Route:
    """A checked route: ``waypoints`` index the flown positions; ``splits``: segments that the
    merge made unsafe, split back; ``unsafe``: the flown steps ``t -> t + 1`` that fail the
    check even unmerged (then there is no plan)."""

    waypoints: list[int]
    splits: int
    unsafe: list[int]


def _offsets(positions: np.ndarray, i: int, j: int) -> np.ndarray:
    """Distances of the flown positions strictly between ``i`` and ``j`` from the chord."""
    a, b = positions[i], positions[j]
    inner = positions[i + 1 : j]
    d = b - a
    length2 = float(d @ d)
    if length2 < 1e-18:
        return np.linalg.norm(inner - a, axis=1)
    s = np.clip((inner - a) @ d / length2, 0.0, 1.0)
    return np.linalg.norm(inner - (a + s[:, None] * d), axis=1)


def _farthest(positions: np.ndarray, i: int, j: int) -> int:
    """The flown position strictly between ``i`` and ``j`` farthest from the chord i -> j."""
    return i + 1 + int(np.argmax(_offsets(positions, i, j)))


def plan_route(
    positions: np.ndarray,
    actions: list[int],
    obstacles: list[Obstacle],
    radius: float,
    tolerance: float = 0.0,
) -> Route:
    """The merged, checked and split-back route of one flight (see the module): ``radius`` is
    the UAV's radius plus the margin, ``tolerance`` the merge's (:func:`merged_turns`), cells."""
    positions = np.asarray(positions, dtype=float)
    points = merged_turns(positions, actions, tolerance)
    splits = 0
    while True:
        a, b = positions[points[:-1]], positions[points[1:]]
        hit = segments_hit(a, b, obstacles, radius)
        wide = [k for k in np.flatnonzero(hit).tolist() if points[k + 1] - points[k] > 1]
        if not wide:
            unsafe = [points[k] for k in np.flatnonzero(hit).tolist()]
            break
        for k in reversed(wide):  # from the back, so that the indices before stay valid
            points.insert(k + 1, _farthest(positions, points[k], points[k + 1]))
            splits += 1
    kept = [points[0]]
    for p in points[1:]:
        if np.linalg.norm(positions[p] - positions[kept[-1]]) > _SAME or p == points[-1]:
            kept.append(p)
    return Route(kept, splits, unsafe)


# ---------------------------------------------------------------------- a UAV's plan
@dataclass
class UavPlan:
    """What ``fleet plan`` writes for one UAV, in cells: ``home`` (the ground below its start),
    ``waypoints`` (K, 3) from the start (the take-off's end) to the flight's end."""

    agent: str
    home: np.ndarray
    waypoints: np.ndarray
    splits: int
    energy_fraction: float
    inspected: int

    @property
    def turns(self) -> int:
        """The NAV_WAYPOINT items: every waypoint after the start."""
        return len(self.waypoints) - 1

    def length_cells(self) -> float:
        """The route's length: the take-off climb, then the waypoint legs."""
        legs = np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1).sum()
        return float(self.waypoints[0, 2] - self.home[2] + legs)


@dataclass
class PlanFailure:
    """A UAV that gets no plan, and why (one line)."""

    agent: str
    reason: str


def plan_fleet(
    flight: PlantFlight, margin_cells: float, tolerance_cells: float = 0.0
) -> tuple[list[UavPlan], list[PlanFailure]]:
    """Every UAV's plan of ``flight`` with ``margin_cells`` added to the UAV radius and legs
    merged within ``tolerance_cells`` (:func:`plan_route`), or why it has none: its flight
    did not reach its points (crashed, battery, timeout; a spare that landed has one, ending
    where it landed), or a flown step fails the check
    with the margin."""
    scn = flight.scenario
    radius = scn.uavs.radius + margin_cells
    plans: list[UavPlan] = []
    failures: list[PlanFailure] = []
    for uav in flight.uavs:
        if uav.outcome not in ("reached", "landed"):  # a landed spare's plan lands where it did
            why = f"crashed ({uav.crash})" if uav.outcome == "crashed" else uav.outcome
            if uav.outcome == "battery":
                why = "battery empty"
            failures.append(PlanFailure(uav.agent, f"its greedy flight did not end: {why}"))
            continue
        start = uav.positions[0]
        home = np.array([start[0], start[1], 0.0])
        climb = segments_hit(home[None], start[None], flight.obstacles, radius, ground=False)
        if climb[0]:
            failures.append(
                PlanFailure(
                    uav.agent,
                    "its take-off column from home to its start comes within the margin of a "
                    "structure; a smaller --margin may pass",
                )
            )
            continue
        route = plan_route(uav.positions, uav.actions, flight.obstacles, radius, tolerance_cells)
        if route.unsafe:
            t = route.unsafe[0]
            where = ", ".join(f"{v:.2f}" for v in uav.positions[t])
            failures.append(
                PlanFailure(
                    uav.agent,
                    f"its flown step {t} from ({where}) comes within the margin of a structure "
                    f"or the ground ({len(route.unsafe)} such step(s)); a smaller --margin "
                    "may pass",
                )
            )
            continue
        plans.append(
            UavPlan(
                agent=uav.agent,
                home=home,
                waypoints=uav.positions[route.waypoints],
                splits=route.splits,
                energy_fraction=uav.energy / scn.battery.capacity,
                inspected=uav.inspected,
            )
        )
    return plans, failures
