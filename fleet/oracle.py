"""The oracle: the shortest collision-free flight a UAV could make, by A* on its move lattice.

A UAV at ``p`` moves to ``p + step · (dx, dy, dz)`` with ``(dx, dy, dz) ∈ {-1, 0, 1}³ \\ 0``
(the 26 moves of ``uavs.step``). Without wind every position it can reach lies on the lattice
``start + step · Z³``; the oracle searches that lattice:

- a **node** is usable when the UAV's sphere there is clear: the clearance of the node (distance
  to the nearest obstacle, the same signed distances as the env's clearance grid
  ``layout.grid.dist``; at ``step: 1`` the lattice *is* the grid's cell centres) is at least
  ``uavs.radius``, and the node lies at least ``radius`` inside the world (ground included);
- a **move** of length ``L`` is usable when both end nodes have clearance ``>= radius + L / 2``
  (every point of the segment is within ``L / 2`` of an end, and clearance is 1-Lipschitz), or
  else, when both ends are usable, when FCL finds the swept capsule clear: the env's own
  collision test (:class:`fleet.envs.collision.CollisionWorld`);
- the **goal** is every node within ``targets.radius`` of a target (where the env counts it as
  reached); with several targets, the nearest by flight length;
- the **cost** of a move is its length; the heuristic is the octile-3D distance to the nearest
  target minus the largest octile distance from that target to one of its goal nodes (a
  lower bound of any lattice path: admissible and consistent).

Among the shortest flights the oracle reports one with the **fewest turns** (changes of move
direction): the search closes every node on any shortest flight, and a pass over that
shortest-path graph counts turns exactly. Other UAVs and wind are ignored: this is the
physical limit of one UAV flying alone in calm air.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fleet.envs import ACTION_OFFSETS, HOVER
from fleet.envs.collision import CollisionWorld
from fleet.envs.geometry import Obstacle, obstacle_from_dict

MOVES = np.delete(ACTION_OFFSETS, HOVER, axis=0).astype(np.int64)  # (26, 3)
_NORMS = np.linalg.norm(MOVES, axis=1)  # 1, √2 or √3
_CLASS = np.rint(_NORMS**2).astype(int)  # 1 axis, 2 face diagonal, 3 body diagonal
_EPS = 1e-7
_INSIDE = 1e-9  # tolerance of "at least radius inside the world"


@dataclass
class OraclePath:
    """One shortest flight: positions (T + 1, 3) from the start into a target's radius."""

    positions: np.ndarray
    length: float
    turns: int
    target: int
    expanded: int
    step: float = 1.0

    @property
    def moves(self) -> np.ndarray:
        """(T, 3) move offsets in {-1, 0, 1}³."""
        return np.rint(np.diff(self.positions, axis=0) / self.step).astype(int)


def count_turns(moves: np.ndarray) -> int:
    """Changes of direction in a sequence of moves or actions (T, ...) (the first is free)."""
    moves = np.asarray(moves)
    if len(moves) < 2:
        return 0
    change = moves[1:] != moves[:-1]
    if change.ndim > 1:
        change = change.any(axis=tuple(range(1, change.ndim)))
    return int(change.sum())


class Lattice:
    """The nodes ``origin + step · (i, j, k)`` inside the world, their clearance and the moves
    between them, flattened with a blocked one-node border so that neighbours need no bounds
    checks."""

    def __init__(
        self,
        obstacles: Sequence[Obstacle],
        bounds: Sequence[float],
        radius: float,
        step: float,
        origin: np.ndarray,
    ) -> None:
        self.obstacles, self.radius, self.step = list(obstacles), float(radius), float(step)
        self.bounds = np.asarray(bounds, dtype=float)
        origin = np.asarray(origin, dtype=float)
        lo = np.ceil((radius - _INSIDE - origin) / step).astype(int)
        hi = np.floor((self.bounds - radius + _INSIDE - origin) / step).astype(int)
        self.first = lo  # lattice index of node (0, 0, 0) relative to the origin
        self.axes = [origin[a] + step * np.arange(lo[a], hi[a] + 1) for a in range(3)]
        self.shape = tuple(len(x) for x in self.axes)
        self.clearance = self._clearance()
        padded = tuple(n + 2 for n in self.shape)
        self.padded = padded
        self.strides = (padded[1] * padded[2], padded[2], 1)
        self.offsets = (MOVES @ np.array(self.strides)).tolist()
        self.lengths = (_NORMS * step).tolist()
        # level of a node: 0 unusable, 1 usable, 1 + c when every move of class c is cheaply clear
        level = np.zeros(padded, dtype=np.uint8)
        inner = level[1:-1, 1:-1, 1:-1]
        c = self.clearance
        inner[c >= radius] = 1
        for cls in (1, 2, 3):
            inner[c >= radius + step * math.sqrt(cls) / 2] = 1 + cls
        self.level = bytes(level.ravel())
        self._fcl: CollisionWorld | None = None
        self._edge_cache: dict[tuple[int, int], bool] = {}
        self._goals: dict[tuple, tuple[list, list]] = {}

    # -------------------------------------------------------------- geometry
    def _clearance(self) -> np.ndarray:
        """Distance from every node to the nearest obstacle, capped where nothing is near."""
        cap = self.radius + self.step + 1.0
        dist = np.full(self.shape, cap, dtype=np.float64)
        for ob in self.obstacles:
            lo, hi = ob.aabb()
            win = [np.searchsorted(x, [lo[a] - cap, hi[a] + cap]) for a, x in enumerate(self.axes)]
            if any(i1 <= i0 for i0, i1 in win):
                continue
            axes = [x[i0:i1] for x, (i0, i1) in zip(self.axes, win, strict=True)]
            sd = ob.grid_signed_distance(*axes, cap=cap)
            view = dist[win[0][0] : win[0][1], win[1][0] : win[1][1], win[2][0] : win[2][1]]
            np.minimum(view, sd, out=view)
        return dist

    def index(self, p: np.ndarray) -> int | None:
        """Flat index of the node at position ``p`` (3,), None when it is not a node."""
        ijk = np.rint([(p[a] - self.axes[a][0]) / self.step for a in range(3)]).astype(int)
        if np.any(ijk < 0) or np.any(ijk >= self.shape):
            return None
        if np.abs(self.position_of_ijk(ijk) - p).max() > 1e-6:
            return None
        return int(((ijk + 1) * self.strides).sum())

    def position_of_ijk(self, ijk: np.ndarray) -> np.ndarray:
        return np.array([self.axes[a][ijk[a]] for a in range(3)])

    def position(self, flat: int) -> np.ndarray:
        i, rem = divmod(flat, self.strides[0])
        j, k = divmod(rem, self.strides[1])
        return self.position_of_ijk(np.array([i - 1, j - 1, k - 1]))

    def edge_clear(self, u: int, d: int) -> bool:
        """Whether move ``d`` from node ``u`` is collision-free (both ends usable)."""
        v = u + self.offsets[d]
        lu, lv = self.level[u], self.level[v]
        if not lu or not lv:
            return False
        cls = int(_CLASS[d])
        if lu > cls and lv > cls:
            return True
        key = (u, d)
        hit = self._edge_cache.get(key)
        if hit is None:
            if self._fcl is None:
                self._fcl = CollisionWorld(self.obstacles, 1, self.radius)
            a, b = self.position(u), self.position(v)
            self._fcl.sweep(a[None], b[None], np.array([True]))
            hit = bool(self._fcl.hits_obstacles()[0])
            self._edge_cache[key] = hit
        return not hit

    # -------------------------------------------------------------- goals
    def goals(self, targets: np.ndarray, target_radius: float) -> tuple[list, Heuristic]:
        """Goal mark per flat node (target index + 1, 0 = none) and the heuristic per flat
        node (cached: every UAV of a layout shares them)."""
        targets = np.asarray(targets, dtype=float).reshape(-1, 3)
        key = (targets.tobytes(), float(target_radius))
        if key not in self._goals:
            self._goals[key] = self._make_goals(targets, target_radius)
        return self._goals[key]

    def _make_goals(self, targets: np.ndarray, target_radius: float) -> tuple[list, Heuristic]:
        goal = np.zeros(self.padded, dtype=np.int16)
        inner_goal = goal[1:-1, 1:-1, 1:-1]
        usable = np.frombuffer(self.level, dtype=np.uint8).reshape(self.padded)[1:-1, 1:-1, 1:-1]
        rho = np.zeros(len(targets))
        for k, t in enumerate(targets):
            # only the nodes within target_radius of t on every axis can be goal nodes
            win = [
                np.nonzero(np.abs(x - t[a]) <= target_radius)[0] for a, x in enumerate(self.axes)
            ]
            if any(len(w) == 0 for w in win):
                continue
            cut = tuple(slice(w[0], w[-1] + 1) for w in win)
            ax, ay, az = _offsets([x[c] for x, c in zip(self.axes, cut, strict=True)], t)
            near = (ax**2 + ay**2 + az**2 <= target_radius**2) & (usable[cut] > 0)
            marks = inner_goal[cut]
            marks[near & (marks == 0)] = k + 1
            if near.any():
                rho[k] = float(_octile(ax, ay, az)[near].max())
        return goal.ravel().tolist(), Heuristic(self, targets, rho)


def _offsets(axes: Sequence[np.ndarray], t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per-axis distances |x - t| of a window of nodes, shaped to broadcast to (..., X, Y, Z)
    (``t`` (3,) or (K, 3), then (K, X, Y, Z)) without an (X, Y, Z, 3) array."""
    t = np.asarray(t, dtype=float)
    lead = t.shape[:-1]
    return tuple(
        np.abs(
            x.reshape([-1 if b == a else 1 for b in range(3)]) - t[..., a].reshape((*lead, 1, 1, 1))
        )
        for a, x in enumerate(axes)
    )


def _octile(ax: np.ndarray, ay: np.ndarray, az: np.ndarray) -> np.ndarray:
    """Octile-3D distance from per-axis distances: √3 per body diagonal, √2 per face diagonal,
    1 per axis move."""
    hi = np.maximum(np.maximum(ax, ay), az)
    lo = np.minimum(np.minimum(ax, ay), az)
    return (math.sqrt(3) - math.sqrt(2)) * lo + (math.sqrt(2) - 1) * (ax + ay + az - hi - lo) + hi


class Heuristic:
    """The A* heuristic per flat node: the octile-3D distance to the nearest target, less that
    target's farthest goal node (``rho``), never below 0.

    It is computed when A* first asks for a node, for a block of ``BLOCK`` × ``BLOCK`` columns
    at a time, with the same float operations as over the whole lattice: a search touches a
    corridor, not the 1.6 million nodes of a 200 × 200 × 40 station."""

    BLOCK = 4

    def __init__(self, lattice: Lattice, targets: np.ndarray, rho: np.ndarray) -> None:
        self.lattice, self.targets = lattice, np.asarray(targets, dtype=float).reshape(-1, 3)
        self.rho = np.asarray(rho, dtype=float).reshape(-1, 1, 1, 1)
        self.values: list[float | None] = [None] * int(np.prod(lattice.padded))

    def __getitem__(self, flat: int) -> float:
        value = self.values[flat]
        if value is None:
            self._fill(flat)
            value = self.values[flat]
        return value

    def _fill(self, flat: int) -> None:
        lat = self.lattice
        i, rem = divmod(flat, lat.strides[0])
        j, k = divmod(rem, lat.strides[1])
        nx, ny, nz = lat.shape
        if not (1 <= i <= nx and 1 <= j <= ny and 1 <= k <= nz):  # the blocked border
            self.values[flat] = 0.0
            return
        b = self.BLOCK
        xs = slice((i - 1) // b * b, min(((i - 1) // b + 1) * b, nx))
        ys = slice((j - 1) // b * b, min(((j - 1) // b + 1) * b, ny))
        window = [lat.axes[0][xs], lat.axes[1][ys], lat.axes[2]]
        if not len(self.targets):
            h = np.full((len(window[0]), len(window[1]), nz), np.inf)
        else:
            h = np.maximum(_octile(*_offsets(window, self.targets)) - self.rho, 0.0).min(axis=0)
        columns = h.reshape(-1, nz).tolist()
        for n, (x, y) in enumerate(np.ndindex(len(window[0]), len(window[1]))):
            base = (xs.start + x + 1) * lat.strides[0] + (ys.start + y + 1) * lat.strides[1] + 1
            self.values[base : base + nz] = columns[n]


def shortest_flight(
    lattice: Lattice, start: np.ndarray, targets: np.ndarray, target_radius: float
) -> OraclePath | None:
    """The shortest, then fewest-turn, flight from ``start`` into the radius of the nearest
    target (None when no target can be reached)."""
    s = lattice.index(np.asarray(start, dtype=float))
    if s is None or not lattice.level[s]:
        return None
    goal, h = lattice.goals(targets, target_radius)
    if goal[s]:
        return OraclePath(np.asarray(start, float)[None], 0.0, 0, goal[s] - 1, 0, lattice.step)
    g, closed, ends, expanded = _astar(lattice, s, goal, h)
    if not ends:
        return None
    return _fewest_turns(lattice, s, goal, g, closed, ends, expanded)


def _astar(lat: Lattice, s: int, goal: list, h: Heuristic):
    """A* from ``s``; closes every node with f <= f* (all nodes of all shortest flights)."""
    inf = math.inf
    size = len(goal)
    g = [inf] * size
    closed = bytearray(size)
    level, offsets, lengths = lat.level, lat.offsets, lat.lengths
    moves = [(d, offsets[d], lengths[d], int(_CLASS[d])) for d in range(len(offsets))]
    edge_clear = lat.edge_clear
    g[s] = 0.0
    heap = [(h[s], 0.0, s)]
    fstar, expanded, ends = inf, 0, []
    push, pop = heapq.heappush, heapq.heappop
    while heap:
        f, _, u = pop(heap)
        if f > fstar + _EPS:
            break
        if closed[u]:
            continue
        closed[u] = 1
        expanded += 1
        if goal[u]:  # the flight ends on entering a target's radius
            if fstar == inf:
                fstar = g[u]
            if abs(g[u] - fstar) < _EPS:
                ends.append(u)
            continue
        gu, lu = g[u], level[u]
        for d, off, w, cls in moves:
            v = u + off
            lv = level[v]
            if not lv or closed[v]:
                continue
            ng = gu + w
            if ng >= g[v] - _EPS:
                continue
            if (lu <= cls or lv <= cls) and not edge_clear(u, d):
                continue
            g[v] = ng
            push(heap, (ng + h[v], -ng, v))  # ties: deeper first
    return g, closed, ends, expanded


def _fewest_turns(
    lat: Lattice, s: int, goal: list, g: list, closed: bytearray, ends: list[int], expanded: int
) -> OraclePath:
    """Among the shortest flights (edges u→v with g[u] + w = g[v]), one with fewest turns."""
    offsets, lengths = lat.offsets, lat.lengths
    fstar = g[ends[0]]
    # backwards from the ends: the nodes and moves of every shortest flight
    incoming: dict[int, list[tuple[int, int]]] = {}
    stack, seen = list(ends), set(ends)
    while stack:
        v = stack.pop()
        edges = []
        for d, off in enumerate(offsets):
            u = v - off
            if (
                0 <= u < len(g)
                and closed[u]
                and not goal[u]
                and abs(g[u] + lengths[d] - g[v]) < _EPS
                and lat.edge_clear(u, d)
            ):
                edges.append((u, d))
                if u not in seen:
                    seen.add(u)
                    stack.append(u)
        incoming[v] = edges
    # forwards in order of g: fewest turns per (node, last move)
    best: dict[int, dict[int, tuple[int, int]]] = {s: {-1: (0, -1)}}
    for v in sorted(seen - {s}, key=g.__getitem__):
        here: dict[int, tuple[int, int]] = {}
        for u, d in incoming[v]:
            for d_prev, (t, _) in best.get(u, {}).items():
                turns = t + (d_prev not in (-1, d))
                if d not in here or turns < here[d][0]:
                    here[d] = (turns, d_prev)
        best[v] = here
    end, d = min(
        ((v, d) for v in ends for d in best.get(v, {})), key=lambda vd: best[vd[0]][vd[1]][0]
    )
    turns = best[end][d][0]
    nodes = [end]
    v = end
    while v != s:
        d_prev = best[v][d][1]
        v = v - offsets[d]
        nodes.append(v)
        d = d_prev
    positions = np.array([lat.position(n) for n in reversed(nodes)])
    return OraclePath(positions, float(fstar), int(turns), goal[end] - 1, expanded, lat.step)


class Oracle:
    """Shortest flights in one layout, a lattice per start offset (built once, reused)."""

    def __init__(
        self,
        obstacles: Sequence[Obstacle],
        bounds: Sequence[float],
        radius: float,
        step: float,
        targets: np.ndarray,
        target_radius: float,
    ) -> None:
        self.obstacles, self.bounds = list(obstacles), bounds
        self.radius, self.step = radius, step
        self.targets = np.asarray(targets, dtype=float).reshape(-1, 3)
        self.target_radius = target_radius
        self._lattices: dict[tuple[float, ...], Lattice] = {}

    @classmethod
    def from_scene(cls, scene: dict[str, Any], step: float) -> Oracle:
        """An oracle for a scene dict (``env.scene()`` or one episode of an export)."""
        return cls(
            [obstacle_from_dict(o) for o in scene["obstacles"]],
            scene["bounds"],
            scene["uavs"]["radius"],
            step,
            np.array([t["position"] for t in scene["targets"]]),
            scene["target_radius"],
        )

    def lattice(self, start: np.ndarray) -> Lattice:
        key = tuple(np.round(np.mod(start, self.step), 6))
        if key not in self._lattices:
            self._lattices[key] = Lattice(
                self.obstacles, self.bounds, self.radius, self.step, np.asarray(start, dtype=float)
            )
        return self._lattices[key]

    def flight(self, start: np.ndarray, target: int | None = None) -> OraclePath | None:
        """The shortest, fewest-turn flight from ``start`` to its nearest target, or to the
        target of index ``target`` (its ``target`` is then that index too)."""
        start = np.asarray(start, dtype=float)
        targets = self.targets if target is None else self.targets[target : target + 1]
        best = shortest_flight(self.lattice(start), start, targets, self.target_radius)
        if best is not None and target is not None:
            best.target = target
        return best
