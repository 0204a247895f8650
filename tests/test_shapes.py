"""One class per obstacle shape: a shape written in one place works everywhere.

:class:`Octahedron` (``|x| + |y| + |z| <= r`` around its centre, not a shipped shape) is
defined once below and registered through :func:`fleet.envs.shapes.register_shape`. It crashes
a UAV in the real env (a layout plugin builds it by name from its scene dict), is blocked in
the clearance grid and the occupancy sensor, read by the clearance sensor, drawn, exported in
``env.scene()`` and read back from it (the oracle flies around it). The shipped shapes'
scene dicts round-trip too, and every scenario ``shape:`` has its class.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from typing import Any, ClassVar

import fcl
import numpy as np
import pytest
from conftest import NO_SHAPING, SCENARIO_FILES, make_env

from fleet.envs import CRASH_CODE, OUTCOME_CODE, InspectionEnv, action_of
from fleet.envs import geometry as geo
from fleet.envs.collision import CollisionWorld
from fleet.envs.render import _COLORS, draw_scene, figure_of_scene, figure_to_rgb
from fleet.envs.scenario import SHAPE_NAMES
from fleet.envs.sensing import NEIGHBOR_OFFSETS
from fleet.envs.shapes import SHAPES, Obstacle, obstacle_from_dict, register_shape
from fleet.oracle import Oracle

EAST = action_of((1, 0, 0))
RADIUS = 0.4  # conftest's hand-built UAVs
_VERTS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def _faces() -> list[tuple[int, int, int]]:
    """The 8 triangles (one per octant), wound outwards."""
    out = []
    for x in (0, 1):
        for y in (2, 3):
            for z in (4, 5):
                a, b, c = _VERTS[[x, y, z]]
                out.append((x, y, z) if np.cross(b - a, c - a) @ a > 0 else (x, z, y))
    return out


# ---------------------------------------------------------------- the toy shape, in one place
@dataclass(frozen=True)
class Octahedron(Obstacle):
    """A regular octahedron: sizes (r,), its centre-to-vertex distance (``yaw`` unused)."""

    shape: ClassVar[str] = "octahedron"

    def fcl_object(self) -> fcl.CollisionObject:
        faces = _faces()
        flat = np.array([[3, *f] for f in faces]).ravel()
        geom = fcl.Convex(_VERTS * self.sizes[0], len(faces), flat)
        return fcl.CollisionObject(geom, fcl.Transform(np.asarray(self.center, dtype=float)))

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(self.center, dtype=float)
        return c - self.sizes[0], c + self.sizes[0]

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        """Exact (after Inigo Quilez): inside, to the nearest face plane; outside, to the
        nearest face, edge or vertex, found in the first octant by symmetry."""
        s = self.sizes[0]
        q = np.abs(np.asarray(p, dtype=float) - np.asarray(self.center, dtype=float))
        m = q.sum(axis=1) - s
        order = np.select([3 * q[:, 0] < m, 3 * q[:, 1] < m, 3 * q[:, 2] < m], [0, 1, 2], -1)
        turns = np.stack([q, q[:, [1, 2, 0]], q[:, [2, 0, 1]]])
        r = turns[np.maximum(order, 0), np.arange(len(q))]
        k = np.clip(0.5 * (r[:, 2] - r[:, 1] + s), 0.0, s)
        edge = np.linalg.norm(np.stack([r[:, 0], r[:, 1] - s + k, r[:, 2] - k], axis=1), axis=1)
        return np.where(order < 0, m / np.sqrt(3.0), edge)

    def draw(self, ax: Any, color: str) -> None:
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        v = _VERTS * self.sizes[0] + np.asarray(self.center)
        ax.add_collection3d(
            Poly3DCollection(
                [v[list(f)] for f in _faces()], facecolor=color, edgecolor="#444444", linewidths=0.3
            )
        )


@pytest.fixture
def octahedron():
    """The shape registered for one test (the registry is left as it was found)."""
    assert register_shape(Octahedron) is Octahedron
    yield Octahedron
    del SHAPES["octahedron"]


PLUGIN_MODULE = "fleet_test_octahedra"
PLUGIN_SOURCE = '''
from fleet.envs.geometry import obstacle_from_dict
from fleet.envs.plugins import LayoutResult


def octahedra(scenario, rng, centers, radius):
    """Octahedra, built by name from their scene dicts."""
    return LayoutResult([obstacle_from_dict({"shape": "octahedron", "center": c,
                                             "sizes": [radius], "kind": "tower"})
                         for c in centers])
'''


@pytest.fixture(scope="module")
def plugin_module(tmp_path_factory):
    """A layout plugin ``fleet_test_octahedra:octahedra`` placing octahedra."""
    folder = tmp_path_factory.mktemp("octahedra")
    (folder / f"{PLUGIN_MODULE}.py").write_text(PLUGIN_SOURCE)
    sys.path.insert(0, str(folder))
    yield
    sys.path.remove(str(folder))
    sys.modules.pop(PLUGIN_MODULE, None)


def _env(start, center=(12.5, 10.5, 5.5), radius=3.0, **over):
    """A hand-built plant holding one octahedron, one UAV at ``start``."""
    layout = {
        "plugin": f"{PLUGIN_MODULE}:octahedra",
        "params": {"centers": [list(center)], "radius": radius},
    }
    return make_env(
        layout=layout,
        uavs={"positions": [list(start)]},
        targets={"points": [[5.5, 30.5, 5.5]]},
        **over,
    )


def _points_near(ob: Obstacle, n: int, seed: int) -> np.ndarray:
    lo, hi = ob.aabb()
    return np.random.default_rng(seed).uniform(lo - 2.0, hi + 2.0, size=(n, 3))


# ---------------------------------------------------------------- geometry
def test_octahedron_signed_distance_is_fcl_distance_and_contact(octahedron):
    ob = octahedron((0.0, 0.0, 0.0), (2.0,))
    obj = geo.fcl_object(ob)
    pts = _points_near(ob, 400, seed=1)
    sd = geo.signed_distance(ob, pts)
    assert (sd < -0.05).sum() > 5 and (sd > 0.05).sum() > 100
    req = fcl.DistanceRequest(enable_signed_distance=True)
    for p, d in zip(pts, sd, strict=True):
        probe = fcl.CollisionObject(fcl.Sphere(1e-3), fcl.Transform(p))
        if d > 0.05:
            got = fcl.distance(probe, obj, req, fcl.DistanceResult()) + 1e-3
            assert got == pytest.approx(d, abs=2e-3), (p, d, got)
        if abs(d) > 0.02:
            assert (fcl.collide(probe, obj, fcl.CollisionRequest(), fcl.CollisionResult()) > 0) == (
                d < 0
            )
    np.testing.assert_allclose(
        geo.signed_distance(ob, np.array([[0.0, 0.0, 0.0], [5.0, 0, 0]])),
        [-2.0 / np.sqrt(3.0), 3.0],
    )


def test_octahedron_collides_in_the_collision_world(octahedron):
    ob = octahedron((10.0, 10.0, 5.0), (2.0,))
    grid = geo.rasterise([ob], (20.0, 20.0, 10.0), cap=3.0)
    one = np.array([True])
    for world in (CollisionWorld([ob], 1, RADIUS, grid), CollisionWorld([ob], 1, RADIUS)):
        for y, hits in ((10.0, True), (12.5, False)):  # through the vertex, then beside it
            world.sweep(np.array([[5.0, y, 5.0]]), np.array([[8.0, y, 5.0]]), one)
            assert world.hits_obstacles()[0] == hits, (y, hits)


def test_octahedron_is_blocked_in_the_clearance_grid(octahedron):
    ob = octahedron((7.0, 6.5, 4.5), (3.3,))
    bounds, cap = (14.0, 13.0, 10.0), 4.0
    grid = geo.rasterise([ob], bounds, cap)
    axes = [np.arange(n) + 0.5 for n in grid.dist.shape]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    want = np.minimum(geo.signed_distance(ob, pts), cap).reshape(grid.dist.shape)
    np.testing.assert_allclose(grid.dist, want, atol=1e-5)
    inside = (np.abs(pts - ob.center).sum(axis=1) < 3.3).reshape(grid.dist.shape)
    assert inside.sum() > 30
    np.testing.assert_array_equal(grid.dist < 0, inside)


# ---------------------------------------------------------------- in the env
def test_env__a_uav_flown_into_the_octahedron_crashes(octahedron, plugin_module):
    """The octahedron's west vertex is at x 9.5: the move 8.5 -> 9.5 reaches it."""
    env, _, info = _env((5.5, 10.5, 5.5), rewards={**NO_SHAPING, "crash": -777.0})
    assert [type(o) for o in env.layout.obstacles] == [Octahedron]
    assert info["uav_0"]["clearance"] == pytest.approx(4.0 - RADIUS, abs=1e-3)
    for _ in range(3):  # x 6.5, 7.5, 8.5: the UAV's sphere stays clear of the vertex
        _, _, term, _, info = env.step({"uav_0": EAST})
        assert info["uav_0"]["outcome"] == 0 and not term["uav_0"]
    _, rew, term, _, info = env.step({"uav_0": EAST})
    assert info["uav_0"]["outcome"] == OUTCOME_CODE["crashed"]
    assert info["uav_0"]["crash"] == CRASH_CODE["obstacle"]
    assert rew["uav_0"] == pytest.approx(-777.0) and term["uav_0"]


def test_env__the_octahedron_is_sensed(octahedron, plugin_module):
    """Occupancy: a neighbouring cell is blocked exactly where its centre is within
    radius + 1/2 of the octahedron; the clearance sensor points at the vertex."""
    start = np.array([8.5, 10.5, 5.5])  # 1.0 west of the vertex
    env, obs, info = _env(start)
    ob = env.layout.obstacles[0]
    occ = obs["uav_0"][env.obs_slices.slices["occupancy"]]
    blocked = geo.signed_distance(ob, start + NEIGHBOR_OFFSETS) < RADIUS + 0.5
    assert 0 < blocked.sum() < 26 and blocked[NEIGHBOR_OFFSETS.tolist().index([1, 0, 0])]
    np.testing.assert_array_equal(occ, blocked.astype(np.float32))
    assert info["uav_0"]["clearance"] == pytest.approx(1.0 - RADIUS, abs=1e-3)
    direction = obs["uav_0"][env.obs_slices.slices["clearance_direction"]]
    np.testing.assert_allclose(direction, (1.0, 0.0, 0.0), atol=1e-3)


def test_env__the_octahedron_is_exported_and_read_back(octahedron, plugin_module):
    """``env.scene()`` writes its dict; read back from JSON it is the same obstacle, and the
    oracle built from the exported scene flies around it."""
    env, _, _ = _env((5.5, 10.5, 5.5))
    scene = json.loads(json.dumps(env.scene()))
    (d,) = scene["obstacles"]
    assert d == {
        "shape": "octahedron",
        "center": [12.5, 10.5, 5.5],
        "sizes": [3.0],
        "yaw": 0.0,
        "kind": "tower",
    }
    assert obstacle_from_dict(d) == env.layout.obstacles[0]
    flight = Oracle.from_scene(scene, step=1.0).flight(np.array([5.5, 10.5, 5.5]))
    assert flight is not None and flight.length > 0
    clear = geo.signed_distance(env.layout.obstacles[0], flight.positions)
    assert clear.min() >= RADIUS


def test_the_octahedron_draws(octahedron, plugin_module):
    """Drawn by its class, in its kind's colour: one more artist, and other pixels."""
    import matplotlib.pyplot as plt

    env, _, _ = _env((5.5, 10.5, 5.5))
    scene = env.scene()
    bare = {**scene, "obstacles": []}
    fig, empty = figure_of_scene(scene), figure_of_scene(bare)
    try:
        (with_it,), (without,) = fig.axes, empty.axes
        assert len(with_it.collections) == len(without.collections) + 1
        added = next(c for c in with_it.collections if type(c).__name__ == "Poly3DCollection")
        img, img_bare = figure_to_rgb(fig), figure_to_rgb(empty)
        assert len(added.get_paths()) == 8  # its triangles, projected
        assert not np.array_equal(img, img_bare)
    finally:
        plt.close(fig)
        plt.close(empty)
    fig = plt.figure()
    try:
        ax = fig.add_subplot(111, projection="3d")
        draw_scene(ax, scene)
        from matplotlib.colors import to_rgb

        (poly,) = [c for c in ax.collections if type(c).__name__ == "Poly3DCollection"]
        np.testing.assert_allclose(poly.get_facecolor()[0][:3], to_rgb(_COLORS["tower"]))
    finally:
        plt.close(fig)


# ---------------------------------------------------------------- the registry
def test_every_scenario_shape_has_its_class():
    assert set(SHAPE_NAMES) <= set(SHAPES)
    for name in SHAPE_NAMES:
        assert SHAPES[name].shape == name


def test_a_taken_or_missing_name_is_refused(octahedron):
    assert register_shape(Octahedron) is Octahedron  # registering again is harmless

    @dataclass(frozen=True)
    class Other(Octahedron):
        pass

    with pytest.raises(ValueError, match="already"):
        register_shape(Other)
    with pytest.raises(ValueError, match="unknown obstacle shape 'dodecahedron'"):
        obstacle_from_dict({"shape": "dodecahedron", "center": [0, 0, 0], "sizes": [1]})
    assert SHAPES["octahedron"] is Octahedron


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=[p.stem for p in SCENARIO_FILES])
def test_shipped_scene_dicts_round_trip(path):
    """Every obstacle of a shipped plant comes back from its JSON scene dict unchanged, as
    the class its ``shape`` names, with the fields the dict format has always had."""
    env = InspectionEnv(path)
    env.reset(seed=1)
    common = ["shape", "center", "sizes", "yaw", "kind"]
    extra = {"capsule": ["axis"], "mesh": ["file", "scale", "position"]}
    for ob, d in zip(
        env.layout.obstacles, json.loads(json.dumps(env.scene()))["obstacles"], strict=True
    ):
        assert list(d) == common + extra.get(d["shape"], [])
        back = obstacle_from_dict(d)
        assert back == ob and type(back) is SHAPES[d["shape"]] is type(ob)
