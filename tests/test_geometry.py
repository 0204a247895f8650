"""Geometry: the numpy signed distance, FCL's objects and the rasterised grid agree."""

from __future__ import annotations

import fcl
import numpy as np
import pytest

from fleet.envs import geometry as geo

SHAPES = {
    "box": geo.box((5.0, -2.0, 3.0), (4.0, 2.0, 6.0)),
    "box_yaw30": geo.box((5.0, -2.0, 3.0), (4.0, 2.0, 6.0), yaw=30.0),
    "box_yaw125": geo.box((0.0, 0.0, 0.0), (8.0, 1.0, 3.0), yaw=125.0),
    "cylinder": geo.cylinder_from_base((1.0, 2.0, 0.0), 1.5, 7.0),
    "capsule_level": geo.capsule((0.0, 0.0, 8.0), (10.0, 4.0, 8.0), 0.15),
    "capsule_slanted": geo.capsule((-2.0, 1.0, 0.0), (3.0, -4.0, 6.0), 0.8),
    "capsule_down": geo.capsule((0.0, 0.0, 5.0), (0.0, 0.0, 1.0), 0.5),
    "sphere": geo.sphere((2.0, 3.0, 4.0), 2.5),
}
PROBE = 1e-3  # FCL measures from a tiny sphere around each point


def _points_near(ob: geo.Obstacle, n: int, seed: int) -> np.ndarray:
    """``n`` random points: half in the obstacle's bounding box, half up to 3 around it."""
    lo, hi = ob.aabb()
    rng = np.random.default_rng(seed)
    return np.vstack(
        [
            rng.uniform(lo, hi, size=(n // 2, 3)),
            rng.uniform(lo - 3.0, hi + 3.0, size=(n - n // 2, 3)),
        ]
    )


def _probe(p: np.ndarray) -> fcl.CollisionObject:
    return fcl.CollisionObject(fcl.Sphere(PROBE), fcl.Transform(np.asarray(p, dtype=float)))


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_signed_distance_matches_fcl_outside(name: str):
    ob = SHAPES[name]
    obj = geo.fcl_object(ob)
    pts = _points_near(ob, 400, seed=1)
    sd = geo.signed_distance(ob, pts)
    outside = sd > 0.05
    assert outside.sum() > 100
    req = fcl.DistanceRequest(enable_signed_distance=True)
    for p, d in zip(pts[outside], sd[outside], strict=True):
        got = fcl.distance(_probe(p), obj, req, fcl.DistanceResult()) + PROBE
        assert got == pytest.approx(d, abs=2e-3), (name, p, d, got)


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_signed_distance_sign_matches_fcl_contact(name: str):
    """Negative inside, positive outside: FCL sees a contact exactly where the sign says."""
    ob = SHAPES[name]
    obj = geo.fcl_object(ob)
    pts = _points_near(ob, 600, seed=2)
    sd = geo.signed_distance(ob, pts)
    clear = np.abs(sd) > 0.02
    assert (sd[clear] < 0).sum() > 5 or name == "capsule_level"  # 0.15 thin: few inside
    assert (sd[clear] > 0).sum() > 100
    req = fcl.CollisionRequest()
    for p, d in zip(pts[clear], sd[clear], strict=True):
        hit = fcl.collide(_probe(p), obj, req, fcl.CollisionResult()) > 0
        assert hit == (d < 0), (name, p, d)


def test_signed_distance_inside_is_minus_depth():
    ob = geo.box((0.0, 0.0, 0.0), (4.0, 2.0, 6.0), yaw=90.0)  # x half-width 1 after the turn
    got = geo.signed_distance(ob, np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 1.5, 0.0]]))
    np.testing.assert_allclose(got, [-1.0, -0.5, -0.5], atol=1e-12)
    cyl = geo.cylinder_from_base((0.0, 0.0, 0.0), 2.0, 10.0)
    np.testing.assert_allclose(geo.signed_distance(cyl, np.array([[0.5, 0.0, 5.0]])), [-1.5])


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_aabb_holds_the_shape(name: str):
    ob = SHAPES[name]
    lo, hi = ob.aabb()
    pts = _points_near(ob, 3000, seed=3)
    inside = geo.signed_distance(ob, pts) <= 0
    assert inside.sum() > 10
    assert np.all((pts[inside] >= lo - 1e-9) & (pts[inside] <= hi + 1e-9))


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def test_quat_z_to_rotates_z_onto_direction():
    rng = np.random.default_rng(4)
    dirs = rng.normal(size=(50, 3))
    dirs = np.vstack([dirs, [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, -1, 0]]])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    quats = geo.quat_z_to(dirs)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0)
    for q, d in zip(quats, dirs, strict=True):
        np.testing.assert_allclose(_rotate(q, np.array([0.0, 0.0, 1.0])), d, atol=1e-9)


def test_capsule_endpoints_and_dict():
    ob = geo.capsule((1.0, 2.0, 3.0), (4.0, 6.0, 3.0), 0.2)
    a, b = ob.endpoints
    np.testing.assert_allclose(a, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(b, [4.0, 6.0, 3.0])
    d = ob.to_dict()
    assert d["shape"] == "capsule" and d["sizes"] == [0.2, 5.0]
    np.testing.assert_allclose(d["axis"], [0.6, 0.8, 0.0])


# ---------------------------------------------------------------- rasterise
def _brute_force(obstacles, bounds, cap: float) -> np.ndarray:
    shape = tuple(int(np.ceil(b)) for b in bounds)
    axes = [np.arange(n) + 0.5 for n in shape]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    dist = np.full(len(pts), cap)
    for ob in obstacles:
        dist = np.minimum(dist, geo.signed_distance(ob, pts))
    return dist.reshape(shape)


@pytest.mark.parametrize("cap", [2.5, 6.0])
def test_rasterise_matches_brute_force(cap: float):
    obstacles = [
        geo.box((10.0, 8.0, 4.0), (6.0, 3.0, 8.0), yaw=0.0),
        geo.box((20.0, 20.0, 5.0), (7.0, 2.0, 10.0), yaw=37.0),
        geo.box((-1.0, 15.0, 3.0), (4.0, 4.0, 6.0)),  # half outside the world
        geo.cylinder_from_base((5.0, 22.0, 0.0), 2.0, 12.0),
        geo.capsule((2.0, 2.0, 9.0), (27.0, 14.0, 10.0), 0.15),
        geo.sphere((25.0, 5.0, 14.0), 3.0),
        geo.box((60.0, 60.0, 5.0), (2.0, 2.0, 2.0)),  # entirely outside
    ]
    bounds = (30.0, 25.5, 15.0)  # a fractional extent: the last cell is partly outside
    grid = geo.rasterise(obstacles, bounds, cap)
    want = _brute_force(obstacles, bounds, cap)
    assert grid.dist.shape == want.shape == (30, 26, 15)
    assert grid.dist.dtype == np.float32
    np.testing.assert_allclose(grid.dist, want, atol=1e-5)
    assert grid.dist.min() < 0  # cells inside obstacles are negative
    assert grid.dist.max() == pytest.approx(cap)


def test_rasterise_without_obstacles_is_all_cap():
    grid = geo.rasterise([], (4.0, 5.0, 3.0), cap=7.0)
    assert grid.dist.shape == (4, 5, 3)
    np.testing.assert_array_equal(grid.dist, 7.0)


def test_clearance_grid_lookup():
    obstacles = [geo.box((5.0, 5.0, 2.0), (2.0, 2.0, 4.0))]
    grid = geo.rasterise(obstacles, (10.0, 10.0, 5.0), cap=4.0)
    pts = np.array([[1.2, 5.9, 2.01], [6.99, 5.0, 1.0], [-0.1, 3.0, 3.0], [3.0, 3.0, 5.0]])
    got = grid.at(pts, outside=-9.0)
    cells = np.floor(pts[:2]).astype(int)
    np.testing.assert_allclose(got[:2], grid.dist[tuple(cells.T)])
    np.testing.assert_allclose(
        got[0], geo.signed_distance(obstacles[0], np.array([[1.5, 5.5, 2.5]]))[0]
    )
    np.testing.assert_array_equal(got[2:], [-9.0, -9.0])  # outside the grid
    # batched lookups keep their leading shape
    assert grid.at(np.zeros((4, 26, 3)) + 2.5).shape == (4, 26)
