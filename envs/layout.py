"""Episode layouts that are always solvable.

:func:`generate_layout` draws the obstacles of an episode (the fixed ones plus those of the
scenario's layout generator: the built-in ``random`` draws the ``obstacles.random`` generators,
plugins are described in :mod:`fleet.envs.plugins`), rasterises their clearance on the unit grid,
and places starts and targets:

- starts and targets sit at cell centres with at least the required clearance;
- every start and every target lies in one connected component of the *certified free*
  grid: cells whose centre is at least ``radius + 1/2`` from every obstacle and at least
  ``radius`` inside the world. Every point of the straight segment between two face-adjacent
  cell centres is within 1/2 of one of them, so moving between certified cells keeps the UAV's
  whole sphere clear: the component is a real collision-free path (made of the UAV's own axis
  moves), found by connected-component labelling (a grid search) at generation.

Targets come from ``targets.points``, else from the generator's candidate targets when it
proposes some, else from ``targets.region``. If no such layout is found in ``max_tries`` draws,
:class:`LayoutError` says why.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from . import geometry as geo
from .geometry import ClearanceGrid, Obstacle
from .schema import Scenario, ScenarioError

HALF_CELL = 0.5
_CANDIDATES = 4096  # random candidate cells drawn per placement


@dataclass(frozen=True)
class LayoutResult:
    """What a layout generator returns for one episode draw (the built-in ``random``, or a
    plugin's: see :mod:`fleet.envs.plugins`).

    ``obstacles``: the episode's obstacles beyond ``obstacles.fixed``
    (:class:`fleet.envs.geometry.Obstacle`; build them with ``geometry.box``,
    ``cylinder_from_base``, ``capsule``, ``sphere`` or ``mesh``). ``targets``: optional candidate
    target points (M, 3) in cells (an array or nested lists, checked and converted), or None to
    draw targets from ``targets.region``.
    """

    obstacles: list[Obstacle] = field(default_factory=list)
    targets: np.ndarray | None = None


class LayoutError(ScenarioError):
    """No solvable layout could be generated for a scenario."""


@dataclass
class Layout:
    obstacles: list[Obstacle]
    grid: ClearanceGrid
    starts: np.ndarray  # (N, 3)
    targets: np.ndarray  # (K, 3)
    free: np.ndarray  # (X, Y, Z) bool, certified-free cells
    component: np.ndarray  # (X, Y, Z) int32 labels of ``free``


# ---------------------------------------------------------------- obstacles
def _uniform(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])


def _count(rng: np.random.Generator, r: tuple[int, int]) -> int:
    return int(rng.integers(r[0], r[1] + 1))


def _xy(rng: np.random.Generator, region) -> np.ndarray:
    return (
        rng.uniform(region.low, region.high)
        if region.high != region.low
        else np.array(region.low, dtype=float)
    )


def fixed_obstacles(scn: Scenario) -> list[Obstacle]:
    """The obstacles of ``obstacles.fixed`` (each built by its shape class)."""
    return [geo.obstacle_from_spec(spec) for spec in scn.obstacles.fixed]


def random_layout(scn: Scenario, rng: np.random.Generator) -> LayoutResult:
    """The built-in layout ``random``: the ``obstacles.random`` generators, targets from
    ``targets.region``."""
    return LayoutResult(random_obstacles(scn, rng))


def random_obstacles(scn: Scenario, rng: np.random.Generator) -> list[Obstacle]:
    out: list[Obstacle] = []
    for gen in scn.obstacles.random:
        for _ in range(_count(rng, gen.count)):
            if gen.kind == "buildings":
                x, y = _xy(rng, gen.region)
                lx, ly = _uniform(rng, gen.footprint), _uniform(rng, gen.footprint)
                h = _uniform(rng, gen.height)
                out.append(geo.box((x, y, h / 2), (lx, ly, h), _uniform(rng, gen.yaw)))
            elif gen.kind == "chimneys":
                x, y = _xy(rng, gen.region)
                h = _uniform(rng, gen.height)
                out.append(geo.cylinder_from_base((x, y, 0.0), _uniform(rng, gen.radius), h))
            else:
                out.extend(_power_line(gen, rng))
    return out


def _power_line(gen, rng: np.random.Generator) -> list[Obstacle]:
    a = _xy(rng, gen.region)
    theta = rng.uniform(0, 2 * np.pi)
    b = a + _uniform(rng, gen.span) * np.array([np.cos(theta), np.sin(theta)])
    b = np.clip(b, gen.region.low, gen.region.high)
    h = _uniform(rng, gen.line_height)
    towers = [
        geo.cylinder_from_base((*p, 0.0), gen.tower_radius, h + 1.0, kind="tower") for p in (a, b)
    ]
    line = geo.capsule((*a, h), (*b, h), gen.line_radius)
    return [*towers, line]


# ---------------------------------------------------------------- free space
def certified_free(grid: ClearanceGrid, bounds, radius: float) -> np.ndarray:
    """Cells whose centre keeps the UAV's sphere (and the path to a certified neighbour) clear."""
    free = grid.dist >= radius + HALF_CELL
    for axis, extent in enumerate(bounds):
        centres = np.arange(free.shape[axis]) + 0.5
        ok = (centres >= radius) & (centres <= extent - radius)
        shape = [1, 1, 1]
        shape[axis] = -1
        free &= ok.reshape(shape)
    return free


def _cells_in(region, shape, rng: np.random.Generator) -> np.ndarray:
    """Candidate cells (M, 3) whose centres lie inside ``region``: all of them when few,
    else a random sample of :data:`_CANDIDATES`."""
    lo, hi = [], []
    for a, b, n in zip(region.low, region.high, shape, strict=True):
        i0 = max(int(np.ceil(a - 0.5)), 0)
        i1 = min(int(np.floor(b - 0.5)), n - 1)
        if i1 < i0:  # a region thinner than a cell: take the nearest cell
            i0 = i1 = int(np.clip(np.floor(a), 0, n - 1))
        lo.append(i0)
        hi.append(i1)
    lo_a, hi_a = np.array(lo), np.array(hi)
    if np.prod(hi_a - lo_a + 1) <= _CANDIDATES:
        axes = [np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)]
        return np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    return rng.integers(lo_a, hi_a + 1, size=(_CANDIDATES, 3))  # repeats are harmless


def _pick_separated(cands: np.ndarray, n: int, sep: float, rng) -> np.ndarray | None:
    """``n`` of ``cands`` (M, 3) in random order, pairwise at least ``sep`` apart."""
    chosen: list[np.ndarray] = []
    sep2 = sep * sep
    for c in cands[rng.permutation(len(cands))]:
        if all(float((c - o) @ (c - o)) >= sep2 for o in chosen):
            chosen.append(c)
            if len(chosen) == n:
                return np.array(chosen, dtype=float)
    return None


def _candidate_cells(points: np.ndarray, shape) -> np.ndarray:
    """The distinct cells (M, 3) holding ``points`` (M, 3) inside the grid."""
    cells = np.floor(points).astype(int)
    cells = cells[np.all((cells >= 0) & (cells < np.asarray(shape)), axis=1)]
    return np.unique(cells, axis=0)


def _place(
    scn: Scenario,
    grid: ClearanceGrid,
    free: np.ndarray,
    labels: np.ndarray,
    rng,
    candidates: np.ndarray | None = None,
):
    u, t = scn.uavs, scn.targets
    if u.positions is not None:
        starts = np.array(u.positions, dtype=float)
    else:
        cells = _cells_in(u.start, free.shape, rng)
        cells = cells[free[tuple(cells.T)]]
        starts = _pick_separated(cells + 0.5, u.count, u.separation, rng)
        if starts is None:
            return None, "no room for the UAVs in uavs.start"
    start_cells = np.floor(starts).astype(int)
    start_labels = labels[tuple(start_cells.T)]
    if np.any(start_labels == 0):
        return None, "a start is not in free space"
    comp = start_labels[0]
    if np.any(start_labels != comp):
        return None, "the starts are not connected"
    if t.points is not None:
        targets = np.array(t.points, dtype=float)
        cells = np.floor(targets).astype(int)
        if np.any(labels[tuple(cells.T)] != comp):
            return None, "a fixed target cannot be reached from the starts"
        return (starts, targets), ""
    if candidates is not None:
        cells = _candidate_cells(candidates, free.shape)
        if len(cells) == 0:
            return None, "no candidate target of the layout lies inside the world"
    else:
        cells = _cells_in(t.region, free.shape, rng)
    clear = grid.dist[tuple(cells.T)]
    ok = (labels[tuple(cells.T)] == comp) & (clear >= t.clearance)
    if t.near_structures is not None:
        ok &= clear <= t.clearance + t.near_structures
    pts = cells[ok] + 0.5
    if t.min_start_distance > 0 and len(pts):
        d = np.linalg.norm(pts[:, None, :] - starts[None, :, :], axis=2).min(axis=1)
        pts = pts[d >= t.min_start_distance]
        if not len(pts):
            return None, (
                "no reachable target cell with the required clearance is "
                "targets.min_start_distance from the starts"
            )
    targets = _pick_separated(pts, t.count, 2.0 * t.radius, rng)
    if targets is None:
        where = "among the layout's candidates" if candidates is not None else "in targets.region"
        return None, f"no reachable target cells with the required clearance {where}"
    return (starts, targets), ""


def grid_cap(scn: Scenario) -> float:
    """How far the clearance grid must see (cells): enough for every check made on it."""
    t = scn.targets
    blocked = scn.uavs.radius + HALF_CELL + scn.sensing.occupancy_margin  # OccupancySensor
    need = max(t.clearance + (t.near_structures or 0.0), blocked + 0.5)
    return float(need + 1.0)


LayoutFn = Callable[[np.random.Generator], LayoutResult]


def generate_layout(
    scn: Scenario, rng: np.random.Generator, generator: LayoutFn | None = None, max_tries: int = 100
) -> Layout:
    """A solvable layout for one episode (see module docstring). ``generator(rng)`` draws the
    episode's own obstacles (and candidate targets); default: the built-in ``random`` layout
    (the env passes the scenario's resolved one, :func:`fleet.envs.plugins.resolve_layout`)."""
    if generator is None:
        generator = lambda r: random_layout(scn, r)  # noqa: E731
    fixed = fixed_obstacles(scn)
    cap = grid_cap(scn)
    reason = ""
    for _ in range(max_tries):
        drawn = generator(rng)
        obstacles = fixed + list(drawn.obstacles)
        grid = geo.rasterise(obstacles, scn.world.bounds, cap)
        free = certified_free(grid, scn.world.bounds, scn.uavs.radius)
        labels, _ = ndimage.label(free)  # face connectivity
        placed, reason = _place(scn, grid, free, labels, rng, drawn.targets)
        if placed is not None:
            starts, targets = placed
            return Layout(obstacles, grid, starts, targets, free, labels)
        if (
            scn.layout.plugin == "random"
            and not scn.obstacles.random
            and scn.uavs.positions is not None
        ):
            break  # nothing random left to redraw
    raise LayoutError(scn.source, "obstacles", f"no solvable layout in {max_tries} tries: {reason}")
