"""The pre-flight report of ``fleet plan``: printed, and written as ``report.json``.

Per UAV: the mission's length, waypoints and mission items, its flight time (the 4D profile,
:mod:`fleet.field.deconflict`), the battery it uses against the capacity, its smallest
clearance and separation, and the holds the deconfliction added; the route before smoothing
(today's merged route) and the oracle's route through the same points in the same order.

**Battery** (:func:`route_energy`): the env's battery model
(:func:`fleet.envs.battery.step_energy`) along the mission, in the episode's mean wind (the
scenario's wind model at each position, without gusts). One env step is the time to fly
``uavs.step`` cells at ``geo.cruise_speed``. A leg is cut into pieces of at most one step's
length; each piece pays the distance terms of its displacement in the wind at its start, and
the hover terms (``hover``, ``wind_hover``) for its duration in steps. A hold pays the hover
terms for its duration. On a straight leg of whole steps at cruise speed, this is the env's
own energy, step for step.

**Clearance**: FCL's distance from every leg (take-off climb and landing descent included) to
the nearest structure, metres from the UAV's centre; the plan's check asks at least
``uavs.radius`` + margin.

**Oracle** (:func:`oracle_route`): :mod:`fleet.oracle`'s shortest lattice flight from the
start into each point's radius, point after point in the plan's order, then to the flown
route's end (its last node within half a cell's diagonal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fleet.envs.battery import step_energy
from fleet.envs.plugins import resolve_wind
from fleet.envs.scenario import Scenario
from fleet.envs.wind import PowerLawWind
from fleet.field.deconflict import (
    Deconfliction,
    Encounter,
    leg_time,
    min_separations,
    separation_m,
)
from fleet.field.flightplan import PlantFlight, UavPlan
from fleet.field.mission import Mission
from fleet.field.sweep import Structures
from fleet.oracle import Lattice, shortest_flight


class MeanWind:
    """The episode's wind without gusts: ``wind(positions (M, 3) cells) -> (M, 3) km/h``."""

    def __init__(self, scenario: Scenario, reference_kmh: np.ndarray) -> None:
        self.model = resolve_wind(scenario).model
        if isinstance(self.model, PowerLawWind):
            self.state: Any = np.asarray(reference_kmh, dtype=float)
        else:  # a model's own episode state (a field has none to draw)
            self.state = self.model.reset(np.random.default_rng(0))

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        return np.asarray(self.model(np.asarray(positions, float), 0, self.state), dtype=float)


def step_seconds(scenario: Scenario) -> float:
    """Seconds of one env step: ``uavs.step`` cells at ``geo.cruise_speed``."""
    assert scenario.geo is not None
    return scenario.uavs.step * scenario.geo.metres_per_cell / scenario.geo.cruise_speed


def leg_energy(
    a: np.ndarray, b: np.ndarray, seconds: float, scenario: Scenario, wind: MeanWind
) -> float:
    """Energy of the straight leg ``a -> b`` (cells) flown in ``seconds`` (see the module)."""
    step = scenario.uavs.step
    d = np.asarray(b, float) - np.asarray(a, float)
    length = float(np.linalg.norm(d))
    n = max(1, math.ceil(length / step - 1e-9))
    starts = np.asarray(a, float) + np.arange(n)[:, None] * (d / n)
    w = wind(starts)
    moving = step_energy(np.repeat((d / n)[None], n, 0), w, scenario.battery)
    still = step_energy(np.zeros((n, 3)), w, scenario.battery)  # hover + wind_hover
    steps = seconds / step_seconds(scenario) / n
    return float((moving - still).sum() + (still * steps).sum())


def hold_energy(p: np.ndarray, seconds: float, scenario: Scenario, wind: MeanWind) -> float:
    """Energy of holding at ``p`` (cells) for ``seconds``."""
    still = step_energy(np.zeros((1, 3)), wind(np.asarray(p, float)[None]), scenario.battery)
    return float(still[0] * seconds / step_seconds(scenario))


def route_energy(plan: UavPlan, scenario: Scenario, wind: MeanWind) -> float:
    """The energy of ``plan``'s whole mission: take-off, legs, holds, landing descent."""
    geo = scenario.geo
    assert geo is not None
    path, mpc = plan.path(), geo.metres_per_cell
    total = 0.0
    for k in range(len(path) - 1):
        seconds = leg_time((path[k + 1] - path[k]) * mpc, geo)
        total += leg_energy(path[k], path[k + 1], seconds, scenario, wind)
        if 1 <= k + 1 <= len(plan.waypoints):
            stay = plan.dwell[k] + plan.holds[k]
            if stay > 0:
                total += hold_energy(path[k + 1], stay, scenario, wind)
    return total


def oracle_route(plan: UavPlan, flight: PlantFlight) -> float | None:
    """Length (cells) of the oracle's route from the plan's start through its points in order
    to the flown route's end (None where the oracle finds no flight)."""
    scn = flight.scenario
    start, end = plan.flown[0], plan.flown[-1]
    lattice = Lattice(flight.obstacles, scn.world.bounds, scn.uavs.radius, scn.uavs.step, start)
    legs = [(flight.targets[j][None], scn.targets.radius) for j in plan.points]
    legs.append((end[None], math.sqrt(3) / 2 * scn.uavs.step + 1e-6))
    here, total = start, 0.0
    for targets, radius in legs:
        path = shortest_flight(lattice, here, targets, radius)
        lattice._goals.clear()  # one heuristic per leg: do not keep a station's worth of each
        if path is None:
            return None
        total += path.length
        here = path.positions[-1]
    return total


@dataclass
class UavReport:
    """One UAV's line of the report (metres, seconds, fractions)."""

    agent: str
    length_m: float
    waypoints: int
    mission_items: int
    flight_time_s: float
    battery: float
    battery_simulated: float
    clearance_m: float
    lowest_m: float
    separation_m: float | None
    closest_to: str | None
    holds_s: float
    takeoff_delay_s: float
    landing: str
    before_waypoints: int
    before_length_m: float
    route_m: float
    oracle_m: float | None


def uav_report(
    plan: UavPlan,
    mission: Mission,
    flight: PlantFlight,
    done: Deconfliction,
    closest: dict[str, Encounter | None],
    structures: Structures,
    wind: MeanWind,
    with_oracle: bool = True,
) -> UavReport:
    """The report's line of ``plan`` (its mission, the fleet's deconfliction and closest
    encounters)."""
    scn = flight.scenario
    geo = scn.geo
    assert geo is not None
    mpc = geo.metres_per_cell
    prof = next(p for p in done.profiles if p.agent == plan.agent)
    close = closest.get(plan.agent)
    clearance, _ = structures.route_clearance(plan.path())
    other = None if close is None else (close.b if close.a == plan.agent else close.a)
    oracle = oracle_route(plan, flight) if with_oracle else None
    return UavReport(
        agent=plan.agent,
        length_m=plan.length_cells() * mpc,
        waypoints=plan.turns,
        mission_items=len(mission.items),
        flight_time_s=float(prof.t[-1] - prof.t[0]),
        battery=route_energy(plan, scn, wind) / scn.battery.capacity,
        battery_simulated=plan.energy_fraction,
        clearance_m=clearance * mpc,
        lowest_m=float(plan.waypoints[:, 2].min() * mpc),
        separation_m=None if close is None else close.distance,
        closest_to=other,
        holds_s=float(sum(plan.holds)),
        takeoff_delay_s=float(plan.takeoff_delay),
        landing=plan.landing,
        before_waypoints=plan.before[0],
        before_length_m=plan.before[1] * mpc,
        route_m=plan.legs_cells() * mpc,
        oracle_m=None if oracle is None else oracle * mpc,
    )


def preflight(
    flight: PlantFlight,
    done: Deconfliction,
    missions: dict[str, Mission],
    margin_m: float,
    with_oracle: bool = True,
) -> dict[str, Any]:
    """The report (JSON-ready): the fleet's requirements, one line per planned UAV, totals."""
    scn = flight.scenario
    assert scn.geo is not None
    structures = Structures(flight.obstacles)
    wind = MeanWind(scn, flight.wind_kmh)
    closest = min_separations(done.profiles)
    rows = [
        uav_report(p, missions[p.agent], flight, done, closest, structures, wind, with_oracle)
        for p in done.plans
    ]
    return {
        "scenario": scn.name,
        "seed": flight.seed,
        "required": {
            "clearance_m": (scn.uavs.radius * scn.geo.metres_per_cell) + margin_m,
            "separation_m": separation_m(scn),
            "max_altitude_m": scn.geo.max_altitude,
        },
        "wind_kmh": [float(v) for v in flight.wind_kmh],
        "uavs": [vars(r) for r in rows],
        "total": _totals(rows),
        "unresolved": [vars(e) for e in done.unresolved],
    }


def _totals(rows: list[UavReport]) -> dict[str, Any]:
    oracle = [r.oracle_m for r in rows]
    seps = [r.separation_m for r in rows if r.separation_m is not None]
    return {
        "length_m": sum(r.length_m for r in rows),
        "route_m": sum(r.route_m for r in rows),
        "before_length_m": sum(r.before_length_m for r in rows),
        "oracle_m": None if None in oracle or not rows else sum(oracle),  # type: ignore[arg-type]
        "waypoints": sum(r.waypoints for r in rows),
        "before_waypoints": sum(r.before_waypoints for r in rows),
        "mission_items": sum(r.mission_items for r in rows),
        "clearance_m": min((r.clearance_m for r in rows), default=None),
        "separation_m": min(seps, default=None),
        "holds_s": sum(r.holds_s + r.takeoff_delay_s for r in rows),
    }


def _f(v: float | None, fmt: str = ".1f") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isinf(v)) else format(v, fmt)


def report_table(report: dict[str, Any]) -> str:
    """The report as a Markdown table, one line per UAV, then the fleet's."""
    req = report["required"]
    lines = [
        f"pre-flight report: clearance >= {req['clearance_m']:.2f} m (radius + margin), "
        f"separation >= {req['separation_m']:.2f} m, altitude <= {req['max_altitude_m']:g} m",
        "",
        "| UAV | metres | waypoints | items | flight s | battery | clearance m | separation m "
        "| holds s | landing | before: waypoints, metres | route m | oracle m |",
        "|:---|---:|---:|---:|---:|---:|---:|---:|---:|:---|---:|---:|---:|",
    ]
    for r in report["uavs"]:
        sep = _f(r["separation_m"], ".2f")
        if r["closest_to"]:
            sep += f" ({r['closest_to']})"
        lines.append(
            f"| {r['agent']} | {r['length_m']:.1f} | {r['waypoints']} | {r['mission_items']} | "
            f"{r['flight_time_s']:.0f} | {100 * r['battery']:.1f}% | {r['clearance_m']:.2f} | "
            f"{sep} | {r['holds_s'] + r['takeoff_delay_s']:.0f} | {r['landing']} | "
            f"{r['before_waypoints']}, {r['before_length_m']:.1f} | {r['route_m']:.1f} | "
            f"{_f(r['oracle_m'])} |"
        )
    t = report["total"]
    lines.append(
        f"| fleet | {t['length_m']:.1f} | {t['waypoints']} | {t['mission_items']} | | | "
        f"{_f(t['clearance_m'], '.2f')} | {_f(t['separation_m'], '.2f')} | {t['holds_s']:.0f} | "
        f"| {t['before_waypoints']}, {t['before_length_m']:.1f} | {t['route_m']:.1f} | "
        f"{_f(t['oracle_m'])} |"
    )
    return "\n".join(lines)
