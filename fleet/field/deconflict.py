"""The missions in time (4D): a time profile per UAV, the separation of every pair, holds.

**The profile** (:func:`profile`) is the mission as an autopilot flies it, from a common
take-off time 0: on the ground until its take-off delay, a vertical climb to the start at
``geo.climb_rate``, then every leg in a straight line at one speed, taking the longest of its
length at ``geo.cruise_speed``, its rise at ``geo.climb_rate`` and its fall at
``geo.descent_rate``; a hold at each waypoint (the inspection hold plus any deconfliction
hold); the landing descent at ``geo.descent_rate``. No accelerations: positions are piecewise
linear in time. A UAV is *airborne* from its take-off to its touch-down; one on the ground
(before its take-off, after its landing) is in no pair's check.

**The check** (:func:`closest`, :func:`first_conflict`) is exact for such profiles: between
consecutive breakpoints of two profiles both move linearly, so their distance's minimum on
each interval is found in closed form. Two airborne UAVs must stay ``geo.separation`` metres
apart at every moment.

**The rule** (:func:`deconflict`): the UAVs are taken in order (``uav_0`` first). Each keeps
the profiles of those before it fixed and resolves its own earliest conflict with any of them
by a hold *before* the conflict: at its last waypoint left before the conflict (a
``MAV_CMD_NAV_LOITER_TIME`` there), else at an earlier waypoint, else on the ground (a
``MAV_CMD_NAV_DELAY`` before its take-off: a staggered take-off). The hold is the fewest whole
seconds after which the mission is conflict-free at least up to where the conflict was. This
repeats until the UAV has no conflict. Where no hold within ``geo.max_hold`` seconds (all its
holds together) resolves one, the conflict is returned: ``fleet plan`` names the UAVs, the
place and the time, and exits 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fleet.envs.geo import Geo
from fleet.envs.scenario import Scenario
from fleet.field.flightplan import UavPlan

#: extra metres over twice the UAV's radius in the default ``geo.separation``
SEPARATION_EXTRA_M = 2.0
_EPS = 1e-9
_MAX_ROUNDS = 200


def separation_m(scenario: Scenario) -> float:
    """``geo.separation``, or its default: 2 x ``uavs.radius`` (metres) + 2 m."""
    geo = scenario.geo
    assert geo is not None
    if geo.separation is not None:
        return float(geo.separation)
    return 2.0 * scenario.uavs.radius * geo.metres_per_cell + SEPARATION_EXTRA_M


@dataclass
class Profile:
    """A mission in time: positions ``p`` ``(K, 3)`` metres at times ``t`` ``(K,)`` seconds
    (non-decreasing), linear between; airborne from ``t[0]`` to ``t[-1]``. ``leave[k]``: when
    the UAV leaves waypoint ``k`` (``-1``: the ground, its take-off time)."""

    agent: str
    t: np.ndarray
    p: np.ndarray
    leave: dict[int, float]

    def at(self, times: np.ndarray) -> np.ndarray:
        """Positions ``(M, 3)`` at ``times`` (clamped to the profile's span)."""
        return np.stack([np.interp(times, self.t, self.p[:, a]) for a in range(3)], axis=1)


def leg_time(d: np.ndarray, geo: Geo) -> float:
    """Seconds of a straight leg ``d`` (3,) metres (see the module)."""
    length = float(np.linalg.norm(d))
    up, down = max(float(d[2]), 0.0), max(-float(d[2]), 0.0)
    return max(length / geo.cruise_speed, up / geo.climb_rate, down / geo.descent_rate)


def profile(plan: UavPlan, geo: Geo) -> Profile:
    """The time profile of ``plan`` (see the module)."""
    mpc = geo.metres_per_cell
    points = plan.path() * mpc  # home, the waypoints, the touch-down (with a landing)
    t, times, pos, leave = plan.takeoff_delay, [], [], {-1: plan.takeoff_delay}
    times.append(t)
    pos.append(points[0])
    for k in range(len(plan.waypoints)):
        t += leg_time(points[k + 1] - points[k], geo)
        times.append(t)
        pos.append(points[k + 1])
        stay = plan.dwell[k] + plan.holds[k]
        if stay > 0:
            t += stay
            times.append(t)
            pos.append(points[k + 1])
        leave[k] = t
    if plan.lands:
        t += leg_time(points[-1] - points[-2], geo)
        times.append(t)
        pos.append(points[-1])
    return Profile(plan.agent, np.array(times), np.array(pos), leave)


@dataclass(frozen=True)
class Encounter:
    """Two UAVs at one moment: ``distance`` metres apart at ``time`` seconds, around
    ``place`` (3,) metres (their midpoint, grid frame)."""

    a: str
    b: str
    distance: float
    time: float
    place: tuple[float, float, float]


def _relative(p: Profile, q: Profile):
    """Breakpoints ``T`` where both are airborne, and ``p - q`` at them (None: never both)."""
    lo, hi = max(p.t[0], q.t[0]), min(p.t[-1], q.t[-1])
    if hi < lo:
        return None
    inner = np.concatenate([p.t, q.t])
    times = np.unique(np.concatenate([[lo, hi], inner[(inner > lo) & (inner < hi)]]))
    return times, p.at(times) - q.at(times)


def closest(p: Profile, q: Profile) -> Encounter | None:
    """The smallest distance of ``p`` and ``q`` while both are airborne (None: never both)."""
    rel = _relative(p, q)
    if rel is None:
        return None
    times, r = rel
    if len(times) == 1:
        d, s, i = float(np.linalg.norm(r[0])), 0.0, 0
    else:
        r0, dr = r[:-1], np.diff(r, axis=0)
        dd = np.einsum("ij,ij->i", dr, dr)
        s_all = np.clip(-np.einsum("ij,ij->i", r0, dr) / np.maximum(dd, _EPS), 0.0, 1.0)
        dist = np.linalg.norm(r0 + s_all[:, None] * dr, axis=1)
        i = int(np.argmin(dist))
        d, s = float(dist[i]), float(s_all[i])
    t = float(times[i] + s * (times[min(i + 1, len(times) - 1)] - times[i]))
    return _encounter(p, q, d, t)


def _encounter(p: Profile, q: Profile, d: float, t: float) -> Encounter:
    mid = (p.at(np.array([t]))[0] + q.at(np.array([t]))[0]) / 2
    return Encounter(p.agent, q.agent, d, t, (float(mid[0]), float(mid[1]), float(mid[2])))


def first_conflict(p: Profile, q: Profile, separation: float) -> Encounter | None:
    """The first moment ``p`` and ``q`` come closer than ``separation`` metres while both are
    airborne (None: never)."""
    rel = _relative(p, q)
    if rel is None:
        return None
    times, r = rel
    if len(times) == 1:
        d = float(np.linalg.norm(r[0]))
        return _encounter(p, q, d, float(times[0])) if d < separation - _EPS else None
    r0, dr = r[:-1], np.diff(r, axis=0)
    a = np.einsum("ij,ij->i", dr, dr)
    b = 2 * np.einsum("ij,ij->i", r0, dr)
    c = np.einsum("ij,ij->i", r0, r0) - separation**2
    s_min = np.clip(-b / np.maximum(2 * a, _EPS), 0.0, 1.0)
    low = a * s_min**2 + b * s_min + c < -_EPS
    if not low.any():
        return None
    i = int(np.argmax(low))
    if c[i] < -_EPS:
        s = 0.0
    else:  # the earlier root of a s² + b s + c = 0, in [0, s_min]
        s = (-b[i] - math.sqrt(max(b[i] ** 2 - 4 * a[i] * c[i], 0.0))) / (2 * a[i])
        s = min(max(s, 0.0), 1.0)
    t = float(times[i] + s * (times[i + 1] - times[i]))
    return _encounter(p, q, float(np.linalg.norm(r0[i] + s * dr[i])), t)


def _earliest(p: Profile, fixed: list[Profile], separation: float) -> Encounter | None:
    found = [c for q in fixed if (c := first_conflict(p, q, separation)) is not None]
    return min(found, key=lambda c: c.time) if found else None


@dataclass
class Deconfliction:
    """What :func:`deconflict` did: the plans it cleared (holds written into them), their
    profiles, and the conflicts it could not resolve (one per UAV left out, its ``a``; ``b``
    the UAV it met)."""

    plans: list[UavPlan]
    profiles: list[Profile]
    unresolved: list[Encounter]


def deconflict(plans: list[UavPlan], scenario: Scenario) -> Deconfliction:
    """Resolve every conflict by the module's rule; a UAV whose conflict no hold resolves is
    left out (its plans would not be safe to fly beside the others)."""
    geo = scenario.geo
    assert geo is not None
    separation = separation_m(scenario)
    kept: list[UavPlan] = []
    fixed: list[Profile] = []
    unresolved: list[Encounter] = []
    for plan in plans:
        conflict = _resolve(plan, fixed, geo, separation)
        if conflict is not None:
            unresolved.append(conflict)
            continue
        kept.append(plan)
        fixed.append(profile(plan, geo))
    return Deconfliction(kept, fixed, unresolved)


def _held(plan: UavPlan) -> float:
    return plan.takeoff_delay + sum(plan.holds)


def _resolve(plan: UavPlan, fixed: list[Profile], geo: Geo, separation: float) -> Encounter | None:
    """Add holds to ``plan`` until it has no conflict with ``fixed``; the conflict that no
    hold resolves, or None."""
    for _ in range(_MAX_ROUNDS):
        conflict = _earliest(profile(plan, geo), fixed, separation)
        if conflict is None:
            return None
        if not _hold_before(plan, conflict, fixed, geo, separation):
            return conflict
    return _earliest(profile(plan, geo), fixed, separation)


def _hold_before(
    plan: UavPlan, conflict: Encounter, fixed: list[Profile], geo: Geo, separation: float
) -> bool:
    """Add the hold that clears ``conflict`` (see the module's rule); whether one did."""
    leave = profile(plan, geo).leave
    places = sorted((k for k, t in leave.items() if t <= conflict.time + _EPS), reverse=True)
    budget = math.floor(geo.max_hold - _held(plan) + _EPS)
    for k in places:
        for seconds in range(1, budget + 1):
            _add_hold(plan, k, seconds)
            after = _earliest(profile(plan, geo), fixed, separation)
            if after is None or after.time > conflict.time + seconds + _EPS:
                return True
            _add_hold(plan, k, -seconds)
    return False


def _add_hold(plan: UavPlan, k: int, seconds: float) -> None:
    """Hold ``seconds`` more at waypoint ``k`` (``-1``: on the ground before the take-off)."""
    if k < 0:
        plan.takeoff_delay += seconds
    else:
        plan.holds[k] += seconds


def min_separations(profiles: list[Profile]) -> dict[str, Encounter | None]:
    """Each UAV's closest encounter with any other, while both are airborne."""
    best: dict[str, Encounter | None] = {p.agent: None for p in profiles}
    for i, p in enumerate(profiles):
        for q in profiles[i + 1 :]:
            e = closest(p, q)
            if e is None:
                continue
            for agent in (p.agent, q.agent):
                if best[agent] is None or e.distance < best[agent].distance:
                    best[agent] = e
    return best
