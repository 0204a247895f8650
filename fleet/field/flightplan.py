"""Flight plans: one plant flown by a run's greedy policy, turned into checked waypoint routes.

``fleet plan`` flies the run's greedy policy on one plant, exactly as ``fleet eval`` does (the
run's :meth:`fleet.runs.LoadedRun.policy` through the one rollout, :class:`fleet.collect.
Collector`), and keeps every UAV's flown positions, commanded moves and where it inspected
each point (:func:`fly_plant`). :func:`plan_fleet` then turns each flight into a route:

1. **Smooth**: the flown path is string-pulled (:func:`fleet.field.smoothing.smooth_route`):
   a run of flown positions becomes one leg wherever the capsule the UAV sweeps along it
   (``uavs.radius`` plus the margin) passes FCL against every structure, stays that far above
   the ground, and passes every structure on the side the flight did. Each inspection point
   stays a waypoint, with its hold (``geo.inspection_hold``).
2. **Land**: the final descent is swept like any leg
   (:func:`fleet.field.landing.safe_landing`); where the column below the end is not clear,
   the route flies on to the nearest clear spot and lands there (or flies back home).
3. **Fence**: every altitude is checked against ``geo.max_altitude`` and the world's top
   (:mod:`fleet.field.geofence`).

The route of today's planner, for comparison (``before`` in the report): :func:`plan_route`,
which merges runs of one commanded move (and near-straight stretches within a tolerance),
checks every leg the same way and splits a failing one back at the flown position farthest
from it.

Positions are the flown ones, wind drift included: every waypoint is a place the simulated UAV
was, and every leg between two is checked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fleet.collect import Collector, EpisodeRecord
from fleet.envs import InspectionEnv
from fleet.envs.scenario import Scenario
from fleet.envs.shapes import Obstacle
from fleet.field import geofence, landing
from fleet.field.smoothing import smooth_route
from fleet.field.sweep import Structures, segments_hit
from fleet.policy import Policy

__all__ = [
    "DEFAULT_MARGIN_M",
    "PlanFailure",
    "PlantFlight",
    "UavFlight",
    "UavPlan",
    "fly_plant",
    "merged_turns",
    "plan_fleet",
    "plan_route",
    "segments_hit",
]

#: the default margin (metres) added to the UAV's radius when the segments are checked
DEFAULT_MARGIN_M = 0.1
#: consecutive waypoints closer than this (cells) are one
_SAME = 1e-6


@dataclass
class UavFlight:
    """One UAV's simulated flight: ``positions`` (T + 1, 3) cells (start first), the ``actions``
    it was commanded (T), how it ended, the energy it used and the points it inspected;
    ``inspections``: the position index where it inspected each, in order, and ``points``
    the index of each point (into the plant's targets)."""

    agent: str
    positions: np.ndarray
    actions: list[int]
    outcome: str
    crash: str | None
    energy: float
    inspected: int
    inspections: list[int] = field(default_factory=list)
    points: list[int] = field(default_factory=list)


@dataclass
class PlantFlight:
    """One plant (episode ``seed`` of ``scenario``) as the fleet flew it; ``wind_kmh``: the
    episode's reference wind (3,) km/h (``env.scene()``'s), for the report's battery."""

    seed: int
    scenario: Scenario
    obstacles: list[Obstacle]
    targets: np.ndarray
    uavs: list[UavFlight]
    record: EpisodeRecord | None
    wind_kmh: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class _Recorder:
    """The :class:`fleet.collect.Watcher` of :func:`fly_plant`."""

    seed: int
    flight: PlantFlight | None = None
    actions: list[list[int]] = field(default_factory=list)
    inspected: list[int] = field(default_factory=list)
    inspections: list[list[int]] = field(default_factory=list)

    def started(self, e: int, k: int, env: InspectionEnv, obs: Any, infos: dict) -> None:
        self.actions = [[] for _ in env.possible_agents]
        self.inspected = [0] * len(env.possible_agents)
        self.inspections = [[] for _ in env.possible_agents]

    def stepped(self, e: int, env: InspectionEnv, actions: list[int], obs: Any, infos: dict):
        for i, agent in enumerate(env.possible_agents):
            if agent in infos:  # one action per cell flown, as the path (a macro-move: k)
                self.actions[i].extend([int(actions[i])] * infos[agent]["cells"])
                count = int(infos[agent]["inspected"])
                if count > self.inspected[i]:  # a point inspected: the macro-move stopped here
                    self.inspections[i].append(len(self.actions[i]))
                self.inspected[i] = count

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
                inspections=self.inspections[i],
                points=[_nearest(env.targets, paths[i][t]) for t in self.inspections[i]],
            )
            for i, agent in enumerate(env.possible_agents)
        ]
        layout = env.layout
        wind = np.asarray(env.scene()["wind_kmh"], dtype=float)
        self.flight = PlantFlight(
            self.seed, env.scenario, list(layout.obstacles), env.targets, uavs, record, wind
        )


def _nearest(targets: np.ndarray, p: np.ndarray) -> int:
    return int(np.argmin(np.linalg.norm(np.asarray(targets) - p, axis=1)))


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
    ``waypoints`` (K, 3) from the start (the take-off's end) to where the landing descent
    starts. Per waypoint: ``dwell`` (seconds held there to inspect a point; 0 elsewhere) and
    ``holds`` (seconds of the 4D deconfliction's hold there, a ``NAV_LOITER_TIME``);
    ``takeoff_delay``: seconds on the ground before the take-off (a ``NAV_DELAY``).
    ``landing``: how it lands (:mod:`fleet.field.landing`: in place, clear spot, home; ``rtl``
    with ``geo.finish: rtl``). ``before``: today's merged route's (waypoints, length in cells,
    segments split back) and ``flown``: the flown positions (T + 1, 3), for the report."""

    agent: str
    home: np.ndarray
    waypoints: np.ndarray
    dwell: list[float]
    energy_fraction: float
    inspected: int
    landing: str = landing.IN_PLACE
    holds: list[float] = field(default_factory=list)
    takeoff_delay: float = 0.0
    before: tuple[int, float, int] = (0, 0.0, 0)
    flown: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    points: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.holds:
            self.holds = [0.0] * len(self.waypoints)

    @property
    def turns(self) -> int:
        """The NAV_WAYPOINT items: every waypoint after the start."""
        return len(self.waypoints) - 1

    @property
    def lands(self) -> bool:
        return self.landing != "rtl"

    def legs_cells(self) -> float:
        """The waypoint legs' length, start to the descent's top."""
        return float(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1).sum())

    def length_cells(self) -> float:
        """The route's length: the take-off climb, the waypoint legs, and the landing descent
        (none with ``rtl``: the autopilot's own way home)."""
        climb = self.waypoints[0, 2] - self.home[2]
        descent = self.waypoints[-1, 2] if self.lands else 0.0
        return float(climb + self.legs_cells() + descent)

    def path(self) -> np.ndarray:
        """Every point the mission flies through, ``(K + 2, 3)`` cells: home, the waypoints,
        the ground below the last (with a landing)."""
        tail = [self.waypoints[-1] * np.array([1.0, 1.0, 0.0])] if self.lands else []
        return np.vstack([self.home[None], self.waypoints, *tail])


@dataclass
class PlanFailure:
    """A UAV that gets no plan, and why (one line)."""

    agent: str
    reason: str


def _why_not(uav: UavFlight) -> str | None:
    """Why a flight gets no plan, or None: it did not reach its points (a spare that landed
    has one, ending where it landed)."""
    if uav.outcome in ("reached", "landed"):
        return None
    why = f"crashed ({uav.crash})" if uav.outcome == "crashed" else uav.outcome
    if uav.outcome == "battery":
        why = "battery empty"
    return f"its greedy flight did not end: {why}"


def _trim_descent(positions: np.ndarray) -> np.ndarray:
    """The flown positions without a final straight-down descent (the landing, which the plan
    sweeps itself): the last position kept is the column's top."""
    n = len(positions)
    while n >= 2:
        a, b = positions[n - 2], positions[n - 1]
        if np.abs(a[:2] - b[:2]).max() > 1e-9 or b[2] >= a[2]:
            break
        n -= 1
    return positions[:n]


def plan_fleet(
    flight: PlantFlight, margin_cells: float, tolerance_cells: float = 0.0
) -> tuple[list[UavPlan], list[PlanFailure]]:
    """Every UAV's plan of ``flight`` (see the module), with ``margin_cells`` added to the UAV
    radius in every check, or why it has none: its flight did not end well (crashed,
    battery, timeout), its take-off column or a flown step fails the check with the margin,
    or it flies above ``geo.max_altitude``. ``tolerance_cells``: the merge tolerance of the
    ``before`` route (:func:`plan_route`)."""
    scn = flight.scenario
    radius = scn.uavs.radius + margin_cells
    structures = Structures(flight.obstacles)
    plans: list[UavPlan] = []
    failures: list[PlanFailure] = []
    for uav in flight.uavs:
        result = _plan_uav(uav, flight, radius, tolerance_cells, structures)
        (plans if isinstance(result, UavPlan) else failures).append(result)
    return plans, failures


def _plan_uav(
    uav: UavFlight,
    flight: PlantFlight,
    radius: float,
    tolerance: float,
    structures: Structures,
) -> UavPlan | PlanFailure:
    scn = flight.scenario
    why = _why_not(uav)
    if why is not None:
        return PlanFailure(uav.agent, why)
    start = uav.positions[0]
    home = np.array([start[0], start[1], 0.0])
    if segments_hit(home[None], start[None], flight.obstacles, radius, ground=False)[0]:
        return PlanFailure(
            uav.agent,
            "its take-off column from home to its start comes within the margin of a "
            "structure; a smaller --margin may pass",
        )
    positions = _trim_descent(np.asarray(uav.positions, dtype=float))
    actions = (list(uav.actions) + [-1] * len(positions))[: len(positions) - 1]
    before = plan_route(positions, actions, flight.obstacles, radius, tolerance)
    keep = [t for t in uav.inspections if t < len(positions)]
    smooth = smooth_route(positions, keep, flight.obstacles, radius, structures)
    if smooth.unsafe:
        t = smooth.unsafe[0]
        where = ", ".join(f"{v:.2f}" for v in positions[t])
        return PlanFailure(
            uav.agent,
            f"its flown step {t} from ({where}) comes within the margin of a structure "
            f"or the ground ({len(smooth.unsafe)} such step(s)); a smaller --margin may pass",
        )
    route = positions[smooth.waypoints]
    dwell_s = scn.geo.inspection_hold if scn.geo is not None else 0.0
    kept = set(keep)
    dwell = [dwell_s if w in kept and k > 0 else 0.0 for k, w in enumerate(smooth.waypoints)]
    kind = "rtl"
    if scn.geo is None or scn.geo.finish == "land":
        land = landing.safe_landing(route, flight.obstacles, radius, scn.world.bounds)
        kind = land.kind
        route = np.vstack([route, land.detour])
        dwell += [0.0] * len(land.detour)
    before_len = float(np.linalg.norm(np.diff(positions[before.waypoints], axis=0), axis=1).sum())
    plan = UavPlan(
        agent=uav.agent,
        home=home,
        waypoints=route,
        dwell=dwell,
        energy_fraction=uav.energy / scn.battery.capacity,
        inspected=uav.inspected,
        landing=kind,
        before=(len(before.waypoints) - 1, before_len, before.splits),
        flown=positions,
        points=list(uav.points),
    )
    if scn.geo is not None:
        high = geofence.too_high(plan.waypoints, scn)
        if high is not None:
            return PlanFailure(uav.agent, high)
    return plan
