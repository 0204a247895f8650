"""Triangle-mesh obstacles (``shape: mesh``): loading, distances, grids, collisions, scenes.

A cube written as a mesh must behave exactly like the box it is: the same signed distance, the
same clearance grid, the same crash and the same clearance sensor reading. The shipped meshes
(``scenarios/assets/``) are checked against FCL's own distance to them.
"""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import fcl
import numpy as np
import pytest
from conftest import NO_SHAPING, SCENARIO_DIR, box_spec, make_env, make_scenario

from fleet.envs import CRASH_CODE, OUTCOME_CODE, InspectionEnv, action_of, shapes
from fleet.envs import geometry as geo
from fleet.envs.scenario import ScenarioError, load_scenario

MESHES = SCENARIO_DIR / "assets"
COOLING = MESHES / "cooling_tower.stl"
LATTICE = MESHES / "lattice_tower.obj"
EAST = action_of((1, 0, 0))

_CUBE_V = [(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]
_CUBE_F = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
           (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]  # fmt: skip


def _write_cube(path: Path) -> Path:
    """A unit cube centred on its origin, as an OBJ file."""
    lines = [f"v {x} {y} {z}" for x, y, z in _CUBE_V]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in _CUBE_F]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def cube(tmp_path_factory) -> Path:
    return _write_cube(tmp_path_factory.mktemp("mesh") / "cube.obj")


def _mesh_spec(file, position, scale=1.0, yaw=0.0) -> dict:
    return {
        "shape": "mesh",
        "file": str(file),
        "position": list(position),
        "scale": scale,
        "yaw": yaw,
    }


# ---------------------------------------------------------------- loading
def test_shipped_meshes_load_closed_and_small():
    for path, n in ((COOLING, 288), (LATTICE, 348)):
        verts, faces = geo.load_mesh(str(path))
        assert faces.shape == (n, 3) and verts.shape[1] == 3
        assert len(faces) <= 400  # "a few hundred triangles at most"
    ob = geo.mesh(COOLING, (30.0, 40.0, 0.0))
    np.testing.assert_allclose(ob.center, (30.0, 40.0, 9.0), atol=1e-6)
    np.testing.assert_allclose(ob.sizes[2], 18.0, atol=1e-6)
    lo, hi = ob.aabb()
    tri = geo.mesh_triangles(ob).reshape(-1, 3)
    np.testing.assert_allclose(tri.min(axis=0), lo, atol=1e-9)
    np.testing.assert_allclose(tri.max(axis=0), hi, atol=1e-9)


def test_mesh_transform_scale_yaw_position(cube: Path):
    ob = geo.mesh(cube, (10.0, 20.0, 3.0), scale=4.0, yaw=45.0)
    half = 2.0 * np.sqrt(2.0)  # a 4-cube turned 45 degrees: its corners on the axes
    np.testing.assert_allclose(ob.sizes, (2 * half, 2 * half, 4.0), atol=1e-9)
    np.testing.assert_allclose(ob.center, (10.0, 20.0, 3.0), atol=1e-9)
    d = ob.to_dict()
    assert d["shape"] == "mesh" and d["file"] == str(cube.resolve())
    assert d["scale"] == 4.0 and d["yaw"] == 45.0 and d["position"] == [10.0, 20.0, 3.0]
    assert d["sizes"] == pytest.approx(list(ob.sizes))


def test_cube_mesh_signed_distance_is_the_box(cube: Path):
    ob = geo.mesh(cube, (5.0, 5.0, 5.0), scale=4.0, yaw=30.0)
    box = geo.box((5.0, 5.0, 5.0), (4.0, 4.0, 4.0), yaw=30.0)
    pts = np.random.default_rng(0).uniform(-1.0, 11.0, size=(2000, 3))
    np.testing.assert_allclose(
        geo.signed_distance(ob, pts), geo.signed_distance(box, pts), atol=1e-9
    )


@pytest.mark.parametrize("cap", [2.5, 6.0])
def test_cube_mesh_rasterises_as_the_box(cube: Path, cap: float):
    """Capped at ``cap`` like every obstacle, inside negative, also half outside the world."""
    bounds = (20.0, 16.0, 10.0)
    for position in ((8.0, 8.0, 3.0), (1.0, 14.0, 2.0)):
        ob = geo.mesh(cube, position, scale=5.0, yaw=20.0)
        box = geo.box(position, (5.0, 5.0, 5.0), yaw=20.0)
        got = geo.rasterise([ob], bounds, cap).dist
        want = geo.rasterise([box], bounds, cap).dist
        np.testing.assert_allclose(got, want, atol=1e-5)
        assert (got < 0).sum() > 10


@pytest.mark.parametrize(("path", "yaw"), [(COOLING, 0.0), (LATTICE, 30.0)])
def test_shipped_mesh_distance_matches_fcl(path: Path, yaw: float):
    ob = geo.mesh(path, (20.0, 20.0, 0.0), scale=0.8, yaw=yaw)
    obj = geo.fcl_object(ob)
    lo, hi = ob.aabb()
    pts = np.random.default_rng(1).uniform(lo - 3.0, hi + 3.0, size=(300, 3))
    sd = geo.signed_distance(ob, pts)
    req = fcl.DistanceRequest(enable_signed_distance=True)
    outside = sd > 0.05
    assert outside.sum() > 100
    for p, d in zip(pts[outside][:150], sd[outside][:150], strict=True):
        probe = fcl.CollisionObject(fcl.Sphere(1e-3), fcl.Transform(p))
        got = fcl.distance(probe, obj, req, fcl.DistanceResult()) + 1e-3
        assert got == pytest.approx(d, abs=2e-3), (p, d, got)
    inside = geo.signed_distance(ob, np.array([[20.0, 20.0, 5.0]]))  # the cooling tower's axis
    assert (inside[0] < 0) == (path == COOLING)


def test_mesh_grid_matches_pointwise_and_is_cached():
    ob = geo.mesh(COOLING, (12.0, 12.0, 0.0), scale=0.6)
    cap = 3.0
    first = geo.rasterise([ob], (24.0, 24.0, 14.0), cap)
    axes = [np.arange(n) + 0.5 for n in first.dist.shape]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    pick = np.random.default_rng(2).choice(len(pts), 1500, replace=False)
    want = np.clip(geo.signed_distance(ob, pts[pick]), -cap, cap)
    np.testing.assert_allclose(first.dist.reshape(-1)[pick], want, atol=1e-5)
    # a fixed mesh is rasterised once: the next episode reuses the cached block
    key_hits = len(shapes._MESH_GRIDS)
    again = geo.rasterise([ob], (24.0, 24.0, 14.0), cap)
    assert len(shapes._MESH_GRIDS) == key_hits
    np.testing.assert_array_equal(first.dist, again.dist)
    moved = geo.rasterise([geo.mesh(COOLING, (13.0, 12.0, 0.0), scale=0.6)], (24, 24, 14), cap)
    assert not np.array_equal(moved.dist, first.dist)  # another position is another block


# ---------------------------------------------------------------- scenario files
def test_scenario_mesh_path_is_relative_to_the_file(tmp_path: Path, monkeypatch, cube: Path):
    (tmp_path / "plant" / "meshes").mkdir(parents=True)
    _write_cube(tmp_path / "plant" / "meshes" / "tank.obj")
    yaml_path = tmp_path / "plant" / "tank.yaml"
    yaml_path.write_text(
        textwrap.dedent("""\
        world: {bounds: [40, 40, 20]}
        obstacles:
          fixed:
            - {shape: mesh, file: meshes/tank.obj, position: [20, 20, 3], scale: 6, yaw: 15}
        uavs: {count: 1, start: {low: [2, 2, 2], high: [8, 38, 8]}}
        targets: {region: {low: [30, 2, 2], high: [38, 38, 10]}, min_start_distance: 5}
        """)
    )
    monkeypatch.chdir(tmp_path)  # anywhere but the file's folder
    scn = load_scenario(yaml_path)
    spec = scn.obstacles.fixed[0]
    assert spec.file == str((tmp_path / "plant" / "meshes" / "tank.obj").resolve())
    assert Path(spec.file).is_absolute()
    assert scn.obstacles.fixed[0].kind == "structure"
    # the stored absolute path survives a dump and reload (a run's config.json)
    again = type(scn).model_validate(scn.model_dump())
    assert again.obstacles.fixed[0].file == spec.file


@pytest.mark.parametrize(
    ("file", "problem"),
    [("nowhere.stl", "no such file"), ("cube.txt", "must end in .stl or .obj")],
)
def test_scenario_bad_mesh_file_is_one_line(tmp_path: Path, file: str, problem: str):
    (tmp_path / "cube.txt").write_text("not a mesh\n")
    with pytest.raises(ScenarioError) as info:
        make_scenario(obstacles={"fixed": [_mesh_spec(tmp_path / file, (20, 20, 3))]})
    assert info.value.key == "obstacles.fixed[0].file"
    assert problem in str(info.value) and "\n" not in str(info.value)


def test_scenario_unreadable_mesh_is_one_line(tmp_path: Path):
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"\x00\x01garbage")
    with pytest.raises(ScenarioError) as info:
        make_scenario(obstacles={"fixed": [_mesh_spec(bad, (20, 20, 3))]})
    assert info.value.key == "obstacles.fixed[0].file" and "\n" not in str(info.value)


def test_scenario_without_trimesh_says_how_to_install(monkeypatch, cube: Path):
    geo.load_mesh.cache_clear()
    monkeypatch.setitem(sys.modules, "trimesh", None)  # import trimesh -> ImportError
    try:
        with pytest.raises(ScenarioError) as info:
            make_scenario(obstacles={"fixed": [_mesh_spec(cube, (20, 20, 3), scale=4)]})
        assert info.value.key == "obstacles.fixed[0].file"
        assert 'pip install "fleet-inspect[mesh]"' in str(info.value)
        assert "\n" not in str(info.value)
    finally:
        geo.load_mesh.cache_clear()


# ---------------------------------------------------------------- in the env
@pytest.mark.parametrize("shape", ["mesh", "box"])
def test_env__crash_into_a_mesh_like_into_its_box(cube: Path, shape: str):
    """The wall of test_env_behaviour's crash test (x in [7.5, 11.5]), as a mesh or a box."""
    wall = (
        {**_mesh_spec(cube, (9.5, 10.5, 5.0)), "scale": 4.0}
        if shape == "mesh"
        else box_spec((9.5, 10.5, 5.0), (4.0, 4.0, 4.0))
    )
    env, _, _ = make_env(
        uavs={"positions": [[5.5, 10.5, 5.5]]},
        targets={"points": [[5.5, 30.5, 5.5]]},
        obstacles={"fixed": [wall]},
        rewards={**NO_SHAPING, "crash": -777.0},
    )
    _, _, _, _, info = env.step({"uav_0": EAST})  # x 6.5: 1.0 from the wall
    assert info["uav_0"]["outcome"] == 0
    _, rew, term, _, info = env.step({"uav_0": EAST})  # x 7.5: the wall's face
    assert info["uav_0"]["outcome"] == OUTCOME_CODE["crashed"]
    assert info["uav_0"]["crash"] == CRASH_CODE["obstacle"]
    assert rew["uav_0"] == pytest.approx(-777.0) and term["uav_0"]


@pytest.mark.parametrize(
    ("position", "gap", "direction"),
    [((14.5, 20.5, 5.5), 3.5, (1.0, 0.0, 0.0)), ((20.5, 20.5, 11.5), 4.5, (0.0, 0.0, -1.0))],
    ids=["face", "top"],
)
def test_env__clearance_sensor_sees_a_mesh(cube: Path, position, gap, direction):
    """The box test's readings with a mesh cube (x [18, 22], y [18.5, 22.5], z [3, 7]): the
    direction comes from FCL's nearest point on the mesh."""
    env, obs, info = make_env(
        uavs={"positions": [list(position)]},
        obstacles={"fixed": [{**_mesh_spec(cube, (20.0, 20.5, 5.0)), "scale": 4.0}]},
    )
    r = env.scenario.uavs.radius
    assert info["uav_0"]["clearance"] == pytest.approx(gap - r, abs=1e-3)
    got = obs["uav_0"][env.obs_slices.slices["clearance_direction"]]
    np.testing.assert_allclose(got, direction, atol=1e-3)


def test_env__mesh_plant_runs_and_its_scene_is_json():
    env = InspectionEnv(SCENARIO_DIR / "mesh_plant.yaml", render_mode="rgb_array")
    env.reset(seed=3)
    env.step({a: 13 for a in env.agents})
    scene = json.loads(json.dumps(env.scene()))
    meshes = [o for o in scene["obstacles"] if o["shape"] == "mesh"]
    assert len(meshes) == 4
    for o in meshes:
        assert Path(o["file"]).is_file() and len(o["sizes"]) == 3 and "yaw" in o
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.std() > 0
    env.close()
    # a scene whose mesh file is gone still draws (its bounding box)
    from fleet.envs.render import figure_of_scene

    scene["obstacles"][0]["file"] = "/nonexistent/tower.stl"
    import matplotlib.pyplot as plt

    plt.close(figure_of_scene(scene))


def test_env__mesh_plant_layouts_certified_clear_of_the_meshes():
    """Starts and targets keep their clearance from the meshes by FCL's own distance."""
    env = InspectionEnv(SCENARIO_DIR / "mesh_plant.yaml")
    u, t = env.scenario.uavs, env.scenario.targets
    req = fcl.DistanceRequest(enable_signed_distance=True)
    for seed in range(3):
        env.reset(seed=seed)
        objs = [geo.fcl_object(o) for o in env.layout.obstacles if isinstance(o, geo.Mesh)]
        for p, need in [(p, u.radius + 0.5) for p in env.layout.starts] + [
            (p, t.clearance) for p in env.layout.targets
        ]:
            probe = fcl.CollisionObject(fcl.Sphere(1e-3), fcl.Transform(p))
            d = min(fcl.distance(probe, o, req, fcl.DistanceResult()) for o in objs) + 1e-3
            assert d >= need - 1e-6, (seed, p, d)
