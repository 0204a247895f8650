"""Wind models: the gridded ``field`` (trilinear, clamped, from an ``.npz``) and the unchanged
``power_law``, both with the gusts on top, through the scenario file and the env."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import SCENARIO_DIR, make_env, make_scenario
from scipy.interpolate import RegularGridInterpolator

from fleet.envs import HOVER, InspectionEnv
from fleet.envs import wind as wnd
from fleet.envs.plugins import resolve_wind
from fleet.envs.scenario import ScenarioError, Wind, load_scenario
from fleet.envs.sensing import WIND_SCALE_KMH

FIELD = SCENARIO_DIR / "assets" / "plant_field.npz"


def _write_field(path: Path, x, y, z, fn) -> Path:
    x, y, z = (np.asarray(a, dtype=float) for a in (x, y, z))
    pts = np.stack(np.meshgrid(x, y, z, indexing="ij"), axis=-1)
    np.savez(path, x=x, y=y, z=z, u=fn(pts))
    return path


def _linear(p: np.ndarray) -> np.ndarray:
    a = np.array([[0.5, -0.2, 0.1], [0.3, 0.4, -0.6], [0.05, 0.0, 0.2]])
    return p @ a.T + np.array([3.0, -1.0, 0.5])


def _field_model(file: Path, scale: float = 1.0) -> wnd.FieldWind:
    return wnd.FieldWind(make_scenario(), str(file), scale)


@pytest.fixture
def linear_field(tmp_path: Path) -> Path:
    return _write_field(
        tmp_path / "lin.npz",
        np.arange(0, 41, 5),
        np.arange(0, 41, 4),
        np.arange(0, 21, 2.5),
        _linear,
    )


# ---------------------------------------------------------------- interpolation
def test_field_is_exact_on_a_linear_wind_and_clamped_outside(linear_field: Path):
    model = _field_model(linear_field)
    rng = np.random.default_rng(0)
    inside = rng.uniform([0, 0, 0], [40, 40, 20], size=(200, 3))
    np.testing.assert_allclose(model(inside, 0, None), _linear(inside), atol=1e-9)
    outside = np.array([[-5.0, 10.0, 3.0], [50.0, 45.0, 30.0], [20.0, -1.0, -2.0]])
    clamped = np.clip(outside, [0, 0, 0], [40, 40, 20])
    np.testing.assert_allclose(model(outside, 0, None), _linear(clamped), atol=1e-9)


def test_field_matches_scipy_on_uneven_axes(tmp_path: Path):
    rng = np.random.default_rng(1)
    x, y, z = np.cumsum(rng.uniform(1, 4, 9)), np.cumsum(rng.uniform(1, 4, 7)), [0, 1, 3, 8]
    u = rng.normal(size=(9, 7, 4, 3))
    path = tmp_path / "uneven.npz"
    np.savez(path, x=x, y=y, z=np.array(z, float), u=u)
    model = _field_model(path, scale=2.0)
    assert not model._uniform
    ref = RegularGridInterpolator((x, y, np.array(z, float)), u)
    lo, hi = np.array([x[0], y[0], 0.0]), np.array([x[-1], y[-1], 8.0])
    pts = rng.uniform(lo - 2, hi + 2, size=(300, 3))
    np.testing.assert_allclose(model(pts, 0, None), 2.0 * ref(np.clip(pts, lo, hi)), atol=1e-12)


def test_field_grid_points_and_shapes():
    model = _field_model(FIELD)
    f = model.field
    idx = np.array([[0, 0, 0], [20, 20, 11], [10, 10, 3], [14, 9, 6]])
    pts = np.stack([f.x[idx[:, 0]], f.y[idx[:, 1]], f.z[idx[:, 2]]], axis=1)
    np.testing.assert_allclose(model(pts, 0, None), f.u[tuple(idx.T)], atol=1e-6)
    for n in (1, 64):
        assert model(np.full((n, 3), 7.0), 5, None).shape == (n, 3)


@pytest.mark.parametrize(
    ("arrays", "problem"),
    [
        ({"x": [0, 1], "y": [0, 1], "z": [0, 1]}, "no array 'u'"),
        ({"x": [0, 1], "y": [1, 0], "z": [0, 1], "u": np.zeros((2, 2, 2, 3))}, "axis 'y'"),
        ({"x": [0, 1], "y": [0, 1], "z": [0, 1], "u": np.zeros((2, 2, 2))}, "u has shape"),
        ({"x": [0, 1], "y": [0, 1], "z": [0, 1], "u": np.full((2, 2, 2, 3), np.nan)}, "non-finite"),
    ],
    ids=["missing_u", "decreasing_axis", "wrong_shape", "nan"],
)
def test_bad_field_file_is_a_one_line_scenario_error(tmp_path: Path, arrays, problem):
    path = tmp_path / "bad.npz"
    np.savez(path, **{k: np.asarray(v, dtype=float) for k, v in arrays.items()})
    with pytest.raises(ScenarioError) as info:
        make_scenario(wind={"model": "field", "params": {"file": str(path)}})
    assert info.value.key == "wind.params" and problem in str(info.value)
    assert "'field'" in str(info.value) and "\n" not in str(info.value)


def test_field_params_are_checked_at_load(tmp_path: Path):
    with pytest.raises(ScenarioError) as info:
        make_scenario(wind={"model": "field", "params": {"file": str(FIELD), "scal": 2}})
    assert info.value.key == "wind.params" and "scal" in str(info.value)
    with pytest.raises(ScenarioError) as info:
        make_scenario(wind={"model": "field"})
    assert info.value.key == "wind.params" and "file" in str(info.value)
    with pytest.raises(ScenarioError, match="no such wind field file"):
        make_scenario(wind={"model": "field", "params": {"file": str(tmp_path / "x.npz")}})


# ---------------------------------------------------------------- in scenarios and the env
def test_field_path_is_relative_to_the_scenario_file(tmp_path: Path, monkeypatch):
    (tmp_path / "plant" / "wind").mkdir(parents=True)
    _write_field(tmp_path / "plant" / "wind" / "lin.npz", [0, 40], [0, 40], [0, 20], _linear)
    path = tmp_path / "plant" / "windy.yaml"
    path.write_text(
        textwrap.dedent("""\
        world: {bounds: [40, 40, 20]}
        uavs: {start: {low: [2, 2, 2], high: [8, 38, 8]}}
        targets: {region: {low: [30, 2, 2], high: [38, 38, 10]}, min_start_distance: 5}
        wind: {model: field, params: {file: wind/lin.npz}}
        """)
    )
    monkeypatch.chdir(tmp_path)
    scn = load_scenario(path)
    assert scn.wind.params["file"] == str((tmp_path / "plant" / "wind" / "lin.npz").resolve())


def test_env__wind_at_the_uav_is_the_field(linear_field: Path):
    """Without gusts the observed wind is the field at the UAV, and it drifts the UAV."""
    env, obs, _ = make_env(
        uavs={"positions": [[10.5, 12.5, 5.5]]},
        wind={"model": "field", "params": {"file": str(linear_field)}, "drift_gain": 0.01},
    )
    start = env.positions[0]
    want = _linear(start[None])[0]
    np.testing.assert_allclose(
        obs["uav_0"][env.obs_slices.slices["wind"]],
        np.clip(want / WIND_SCALE_KMH, -1, 1),
        atol=1e-6,
    )
    env.step({"uav_0": HOVER})
    np.testing.assert_allclose(env.positions[0], start + 0.01 * want, atol=1e-9)


def test_env__gusts_ride_on_the_field(linear_field: Path):
    scn = make_scenario(
        wind={
            "model": "field",
            "params": {"file": str(linear_field)},
            "gusts": {"sigma_kmh": 4.0, "tau_steps": 10.0},
        }
    )
    wind = resolve_wind(scn)
    state = wind.reset(np.random.default_rng(0))
    pts = np.array([[5.0, 5.0, 5.0], [30.0, 20.0, 10.0]])
    diff = wind(pts, 0, state) - _linear(pts)
    np.testing.assert_allclose(diff[0], diff[1], atol=1e-9)  # one gust for the whole plant
    assert np.abs(diff[0, :2]).sum() > 0 and diff[0, 2] == 0.0
    before = state.gust.copy()
    wind.step(state, np.random.default_rng(1))
    assert not np.array_equal(before, state.gust)


def test_shipped_wind_field_scenario():
    scn = load_scenario(SCENARIO_DIR / "wind_field.yaml")
    assert scn.wind.model == "field" and Path(scn.wind.params["file"]) == FIELD.resolve()
    env = InspectionEnv(scn)
    env.reset(seed=0)
    scene = env.scene()
    np.testing.assert_allclose(
        scene["wind_kmh"], env._plant.wind.model.field.u.reshape(-1, 3).mean(axis=0), atol=1e-6
    )
    # the field: faster over the roof than upwind at that height, reversed near the ground in
    # the building's wake (the rotor), calm in the wake at mid height
    model = env._plant.wind.model
    roof, upwind, ground_wake, wake = model(
        np.array([[50.0, 50.0, 14.0], [20.0, 50.0, 14.0], [66.0, 50.0, 2.0], [66.0, 50.0, 4.0]]),
        0,
        None,
    )
    assert roof[0] > 1.2 * upwind[0] > 0
    assert ground_wake[0] < 0 and abs(wake[0]) < 0.2 * upwind[0]


# the paper's wind as it was first written, as plain functions: the reference of the model form
def _reset_wind(params: Wind, rng: np.random.Generator) -> wnd.WindState:
    speed = max(params.speed_kmh + params.speed_jitter_kmh * rng.standard_normal(), 0.0)
    if params.direction_deg is None:
        theta = rng.uniform(0.0, 2 * np.pi)
    else:
        theta = np.radians(params.direction_deg)
    base = np.array([np.cos(theta) * speed, np.sin(theta) * speed, params.vertical_kmh])
    gust = np.zeros(3)
    if params.gusts.sigma_kmh > 0:
        gust[:2] = rng.normal(0.0, params.gusts.sigma_kmh, 2)  # start in the stationary law
    return wnd.WindState(base=base, gust=gust)


def _step_gust(state: wnd.WindState, params: Wind, rng: np.random.Generator) -> None:
    """Advance the OU gust by one step (exact discretisation), in place."""
    sigma = params.gusts.sigma_kmh
    if sigma <= 0:
        return
    decay = np.exp(-1.0 / params.gusts.tau_steps)
    noise = rng.standard_normal(2) * sigma * np.sqrt(1.0 - decay**2)
    gust = state.gust[:2]  # a view: updated in place
    gust *= decay
    gust += noise


def _wind_at(positions: np.ndarray, state: wnd.WindState, params: Wind) -> np.ndarray:
    """Wind vectors (N, 3) in km/h at ``positions`` (N, 3)."""
    z = np.maximum(positions[:, 2], 0.5)  # the profile is held constant below half a cell
    profile = (z / params.reference_height) ** params.shear_exponent
    out = np.empty_like(positions)
    out[:, :2] = profile[:, None] * state.base[:2] + state.gust[:2]
    out[:, 2] = state.base[2] + state.gust[2]
    return out


def test_power_law_is_unchanged():
    """The model form of the paper's wind draws and returns exactly what the reference
    functions above do."""
    scn = make_scenario(
        wind={
            "speed_kmh": 30.0,
            "speed_jitter_kmh": 5.0,
            "direction_deg": None,
            "vertical_kmh": 1.5,
            "gusts": {"sigma_kmh": 4.0, "tau_steps": 20.0},
        }
    )
    pos = np.random.default_rng(3).uniform(0, 20, size=(5, 3))
    old_rng, new_rng = np.random.default_rng(7), np.random.default_rng(7)
    old = _reset_wind(scn.wind, old_rng)
    wind = resolve_wind(scn)
    new = wind.reset(new_rng)
    np.testing.assert_array_equal(new.base, old.base)
    np.testing.assert_array_equal(new.gust, old.gust)
    for t in range(5):
        np.testing.assert_array_equal(wind(pos, t, new), _wind_at(pos, old, scn.wind))
        _step_gust(old, scn.wind, old_rng)
        wind.step(new, new_rng)
    assert old_rng.bit_generator.state == new_rng.bit_generator.state
