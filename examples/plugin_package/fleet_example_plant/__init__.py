"""Example fleet plugins (entry points in this package's ``pyproject.toml``).

- ``pipe_rack`` (group ``fleet.layouts``): a layout generator. Each episode it lays out pipe
  racks (rows of bents, two posts and a cross beam each, carrying parallel pipes) and proposes
  inspection points just above the pipes between the bents as candidate targets.
- ``valley`` (group ``fleet.wind``): a wind model. The wind blows along a valley, fastest on
  its centre line and weaker towards its sides, growing with height; its speed is redrawn each
  episode.

Both follow the protocol of :mod:`fleet.envs.plugins`: a layout generator is
``generate(scenario, rng, **params) -> LayoutResult``; a wind model factory is
``factory(scenario, **params)`` returning an object with ``reset(rng) -> state`` and
``model(positions, t, state) -> (N, 3)`` km/h.
"""

from __future__ import annotations

import numpy as np

from fleet.envs import geometry as geo
from fleet.envs.plugins import LayoutResult
from fleet.envs.scenario import Scenario

__all__ = ["Valley", "pipe_rack"]


def _uniform(rng: np.random.Generator, r) -> float:
    lo, hi = float(r[0]), float(r[1])
    return float(rng.uniform(lo, hi)) if hi > lo else lo


def pipe_rack(
    scenario: Scenario,
    rng: np.random.Generator,
    *,
    racks: tuple[int, int] = (1, 2),
    length: tuple[float, float] = (16.0, 28.0),
    height: tuple[float, float] = (5.0, 8.0),
    width: float = 3.0,
    bay: float = 6.0,
    pipes: int = 3,
    pipe_radius: float = 0.3,
    post_radius: float = 0.3,
    area: tuple[tuple[float, float], tuple[float, float]] = ((15.0, 8.0), (35.0, 42.0)),
    inspect_above: float = 2.5,
) -> LayoutResult:
    """Pipe racks for one episode.

    ``racks`` [lo, hi] racks, each ``length`` [lo, hi] cells long at ``height`` [lo, hi],
    ``width`` wide, with a bent every ``bay`` cells, carrying ``pipes`` pipes; a rack starts in
    ``area`` [[x0, y0], [x1, y1]] and runs along x or y. Candidate targets: ``inspect_above``
    cells above each pipe, in the middle of each bay.
    """
    if pipes < 1 or bay <= 0 or width <= 0:
        raise ValueError("pipes must be >= 1, bay and width > 0")
    (x0, y0), (x1, y1) = area
    obstacles: list[geo.Obstacle] = []
    candidates: list[np.ndarray] = []
    for _ in range(int(rng.integers(racks[0], racks[1] + 1))):
        start = np.array([_uniform(rng, (x0, x1)), _uniform(rng, (y0, y1))])
        along = np.array([1.0, 0.0]) if rng.random() < 0.5 else np.array([0.0, 1.0])
        across = np.array([-along[1], along[0]])
        span, h = _uniform(rng, length), _uniform(rng, height)
        n_bays = max(1, int(span // bay))
        bents = [start + along * bay * k for k in range(n_bays + 1)]
        offsets = np.linspace(-width / 2 + pipe_radius, width / 2 - pipe_radius, pipes)
        for b in bents:
            left, right = b - across * width / 2, b + across * width / 2
            for post in (left, right):
                obstacles.append(geo.cylinder_from_base((*post, 0.0), post_radius, h, "tower"))
            obstacles.append(geo.capsule((*left, h), (*right, h), post_radius, "beam"))
        end = bents[-1]
        for off in offsets:
            a, b = start + across * off, end + across * off
            obstacles.append(
                geo.capsule(
                    (*a, h + pipe_radius + post_radius),
                    (*b, h + pipe_radius + post_radius),
                    pipe_radius,
                    "pipe",
                )
            )
        for k in range(n_bays):
            mid = start + along * bay * (k + 0.5)
            for off in offsets:
                p = mid + across * off
                candidates.append(np.array([p[0], p[1], h + inspect_above]))
    return LayoutResult(obstacles=obstacles, targets=np.array(candidates))


class Valley:
    """Wind along a valley.

    Blows towards ``axis_deg`` (from +x, counter-clockwise) at ``speed_kmh`` (at z = 10, redrawn
    each episode with std ``jitter_kmh``) on the valley's centre line, which passes through
    ``center`` [x, y] (default: the world's centre) along the wind; ``floor`` of that speed at
    the valley's sides, a Gaussian across it of half-width ``width``; a power law with height
    (exponent ``shear``).
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        speed_kmh: float = 15.0,
        axis_deg: float = 0.0,
        center: tuple[float, float] | None = None,
        width: float = 15.0,
        floor: float = 0.3,
        jitter_kmh: float = 2.0,
        shear: float = 0.2,
    ) -> None:
        if width <= 0 or not 0 <= floor <= 1:
            raise ValueError("width must be > 0 and floor in [0, 1]")
        bx, by, _ = scenario.world.bounds
        th = np.radians(axis_deg)
        self.direction = np.array([np.cos(th), np.sin(th)])
        self.normal = np.array([-np.sin(th), np.cos(th)])
        self.center = np.array(center if center is not None else (bx / 2, by / 2), dtype=float)
        self.speed, self.jitter, self.width = float(speed_kmh), float(jitter_kmh), float(width)
        self.floor, self.shear = float(floor), float(shear)

    def reset(self, rng: np.random.Generator) -> float:
        """The episode's speed on the centre line at z = 10 (km/h)."""
        return max(self.speed + self.jitter * rng.standard_normal(), 0.0)

    def __call__(self, positions: np.ndarray, t: int, state: float) -> np.ndarray:
        off = (positions[:, :2] - self.center) @ self.normal  # distance across the valley
        across = self.floor + (1.0 - self.floor) * np.exp(-((off / self.width) ** 2))
        height = (np.maximum(positions[:, 2], 0.5) / 10.0) ** self.shear
        speed = state * across * height
        out = np.zeros_like(positions, dtype=float)
        out[:, :2] = speed[:, None] * self.direction
        return out
