"""How a flight ends: the outcome and crash vocabulary, and the ending rules, on plain arrays.

Each UAV's flight ends once, with one *outcome* (``infos[agent]["outcome"]``, a code; 0 while
flying):

- ``reached``: ``common`` mode: the UAV came within ``targets.radius`` of the target;
  ``shared`` mode: the fleet inspected every target (each UAV still flying then reaches);
- ``crashed``: with a *crash kind* (``infos[agent]["crash"]``), first match wins: ``ground``
  (below the floor), ``out_of_bounds`` (outside the world's box), ``uav`` (touching another
  UAV's swept volume, with ``uavs.mutual_collisions``), ``obstacle``, and ``landing``: a spare
  (``targets.spares: land``) whose descent is blocked by a structure below it and that has no
  clear spot to fly to (see below);
- ``battery``: the battery is empty;
- ``timeout``: the step ``episode.max_steps`` was played;
- ``landed``: ``targets.spares: land``: a spare (no point left for it) landed, a success. It
  lands only where its descent is clear (the capsule its sphere sweeps straight down to the
  ground, checked with FCL): above a roof it flies on to the nearest spot whose column is clear
  and lands there (it lands as soon as the column below it is clear); with no such spot in
  reach its flight ends as a ``landing`` crash.

The others but timeout *terminate* the agent, a timeout *truncates* it (:func:`terminated`,
:func:`truncated`). The episode is over for an agent when its flight ends, and for everyone
when every flight has ended (in ``shared`` mode that is at the latest when every target is
inspected).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .collision import CollisionWorld

OUTCOMES = ("reached", "crashed", "battery", "timeout", "landed")
OUTCOME_CODE = {name: i + 1 for i, name in enumerate(OUTCOMES)}  # 0 = still flying
CRASH_KINDS = ("", "obstacle", "uav", "ground", "out_of_bounds", "landing")
CRASH_CODE = {name: i for i, name in enumerate(CRASH_KINDS) if name}  # 0 = no crash
FLYING, NO_CRASH = 0, 0
REACHED, CRASHED, EMPTY, TIMEOUT, LANDED = (OUTCOME_CODE[k] for k in OUTCOMES)
#: the outcomes that count as a successful flight
SUCCESSES = (REACHED, LANDED)


def outcome_name(code: int) -> str | None:
    """``infos[agent]["outcome"]`` as a word: reached, crashed, battery, timeout, landed
    (None: flying)."""
    return OUTCOMES[code - 1] if code else None


def crash_name(code: int) -> str | None:
    """``infos[agent]["crash"]`` as a word: obstacle, uav, ground, out_of_bounds, landing (None:
    none)."""
    return CRASH_KINDS[code] or None


def success_name(targets_mode: str) -> str:
    """What a success rate counts: the points inspected (``shared`` targets, the fleet covers
    them) or the flights that reached their target."""
    return "points inspected" if targets_mode == "shared" else "flights reached"


def terminated(code: int) -> bool:
    """Whether a flight with outcome ``code`` is terminated: it ended, and not by timeout."""
    return code != FLYING and code != TIMEOUT


def truncated(code: int) -> bool:
    """Whether a flight with outcome ``code`` is truncated: it ended by timeout."""
    return code == TIMEOUT


def crashes(
    old: np.ndarray,
    new: np.ndarray,
    acting: np.ndarray,
    everyone: bool,
    low: np.ndarray,
    high: np.ndarray,
    world: CollisionWorld,
    mutual: bool,
) -> tuple[np.ndarray | None, bool]:
    """(N,) crash code per UAV of the moves ``old`` -> ``new`` (N, 3) of the ``acting`` UAVs
    (None when no UAV crashed), and whether every acting UAV is still inside the world.

    ``everyone``: every UAV acts; ``low`` (0-d) and ``high`` (3,): the box the UAVs' centres
    must stay in; ``world``: the episode's collision checks; ``mutual``:
    ``uavs.mutual_collisions``. Kinds as in the module docstring, first match wins.
    """
    kind = None
    outside = (new < low) | (new > high)
    if not everyone:  # finished UAVs stay where they ended, maybe outside
        outside = outside & acting[:, None]
    inside = not outside.any()  # one reduction on the common path
    if not inside:
        kind = np.zeros(len(new), dtype=np.int64)
        kind[outside.any(axis=1)] = CRASH_CODE["out_of_bounds"]
        kind[acting & (new[:, 2] < low)] = CRASH_CODE["ground"]
    if not world.sweep(old, new, acting, inside=inside):
        return kind, inside  # nothing can touch: only the world's bounds can end a flight
    if kind is None:
        kind = np.zeros(len(new), dtype=np.int64)
    if mutual and len(new) > 1:
        kind[acting & (kind == NO_CRASH) & world.hits_uavs()] = CRASH_CODE["uav"]
    kind[acting & (kind == NO_CRASH) & world.hits_obstacles()] = CRASH_CODE["obstacle"]
    return (kind if kind.any() else None), inside


def arrivals(
    dist2: np.ndarray,
    reach2: np.ndarray,
    flying: np.ndarray,
    all_fly: bool,
    common: bool,
    inspected: np.ndarray,
    inspected_by: np.ndarray,
    outcome: np.ndarray,
) -> list[int] | None:
    """The targets the ``flying`` UAVs (N,) reach this step; ``dist2`` (N, K): squared distances
    to the targets, ``reach2``: ``targets.radius`` squared, ``all_fly``: every UAV flies.

    Marks the targets reached ``inspected`` (K,), counts them in ``inspected_by`` (N,) and, in
    ``common`` mode, sets the outcome (N,) of each UAV within reach to reached. Returns the UAV
    paid for each target reached, one entry per target (``common`` mode: every UAV within
    reach of the one target; ``shared`` mode: a target not yet inspected goes to its nearest
    flying UAV), or None when no flying UAV is within reach of any target.
    """
    within = dist2 <= reach2
    if not all_fly:
        within &= flying[:, None]
    if not within.any():
        return None
    if common:
        hit = within[:, 0]
        inspected_by[hit] += 1
        inspected[0] = True
        outcome[hit] = REACHED
        return hit.nonzero()[0].tolist()
    d2 = np.where(flying[:, None], dist2, np.inf)
    paid = []
    for k in (~inspected & within.any(axis=0)).nonzero()[0].tolist():
        i = int(d2[:, k].argmin())  # the nearest UAV gets it first
        inspected[k] = True
        inspected_by[i] += 1
        paid.append(i)
    return paid


def flights_end(
    outcome: np.ndarray,
    crash: np.ndarray,
    acting: np.ndarray,
    crash_now: np.ndarray,
    empty: np.ndarray,
    all_inspected: bool,
    timed_out: bool,
) -> np.ndarray:
    """Set the ``outcome`` and ``crash`` codes (N,) of the ``acting`` UAVs whose flight ends
    this step; (N,) bool of those UAVs. ``crash_now`` (N,): crash codes of this step's moves;
    ``empty`` (N,): empty batteries; ``all_inspected``: ``shared`` mode and every target is
    inspected; ``timed_out``: the step limit is reached. An outcome set earlier in the step
    (``common`` mode's reached) stands; then crashed, reached, battery, timeout in that order.
    """
    open_ = acting & (outcome == FLYING)
    outcome[open_ & (crash_now != NO_CRASH)] = CRASHED
    crash[open_] = crash_now[open_]
    if all_inspected:
        outcome[acting & (outcome == FLYING)] = REACHED
    outcome[acting & (outcome == FLYING) & empty] = EMPTY
    if timed_out:
        outcome[acting & (outcome == FLYING)] = TIMEOUT
    return acting & (outcome != FLYING)
