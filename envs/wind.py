"""Wind: a wind model of the plant, with gusts over time on top.

A *wind model* gives the steady (or slowly varying) wind vectors (N, 3) in km/h at positions
(N, 3) and step ``t``; :class:`GustyWind` adds the scenario's gusts, an Ornstein–Uhlenbeck
process (one 3-vector for the whole plant, horizontal, std ``sigma_kmh``, correlation time
``tau_steps``), and is what the env calls. The drift of a UAV in one step is
``drift_gain * wind`` cells: the wind really moves the aircraft.

Built-in models (``wind.model``; plugins follow the same protocol, see :mod:`fleet.envs.plugins`):

- ``power_law`` (:class:`PowerLawWind`): a base vector per episode and a power-law profile with
  height, ``base * (max(z, z_min) / z_ref) ** alpha`` plus a vertical component;
- ``field`` (:class:`FieldWind`): a gridded field from an ``.npz`` file (for example exported
  from a CFD run), interpolated trilinearly and clamped at the edges of its grid.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .schema import Scenario

_Z_MIN = 0.5  # the profile is held constant below half a cell
_Z_MIN_0D = np.array(_Z_MIN)
_HORIZONTAL, _VERTICAL = np.array([1.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
_NO_GUST = np.zeros(3)


@dataclass
class WindState:
    """The episode's wind: a reference vector (3,) in km/h (``power_law``: the base vector;
    any model: its wind at the world's centre at ``reference_height``, shown in ``env.scene()``),
    the current gust (3,) and the model's own state (``model``)."""

    base: np.ndarray
    gust: np.ndarray
    model: Any = None


def drift(wind_kmh: np.ndarray, gain: float | np.ndarray) -> np.ndarray:
    """Displacement (N, 3) in cells that the wind (N, 3) causes in one step: ``gain`` (the
    scenario's ``wind.drift_gain``, or one per UAV as an (N, 1) array) times the wind."""
    return wind_kmh * gain


# ---------------------------------------------------------------- models
class PowerLawWind:
    """Built-in model ``power_law``: the paper's wind, from the ``wind:`` keys (no params)."""

    def __init__(self, scenario: Scenario) -> None:
        self.params = scenario.wind
        self._reference = np.array(self.params.reference_height)
        self._exponent = np.array(self.params.shear_exponent)
        self._split: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """The episode's base vector (3,) km/h."""
        p = self.params
        speed = max(p.speed_kmh + p.speed_jitter_kmh * rng.standard_normal(), 0.0)
        theta = (
            rng.uniform(0.0, 2 * np.pi) if p.direction_deg is None else np.radians(p.direction_deg)
        )
        return np.array([np.cos(theta) * speed, np.sin(theta) * speed, p.vertical_kmh])

    def reference(self, state: np.ndarray) -> np.ndarray:
        return state

    def __call__(self, positions: np.ndarray, t: int, state: np.ndarray) -> np.ndarray:
        return self.with_gust(positions, state, _NO_GUST)

    def with_gust(self, positions: np.ndarray, state: np.ndarray, gust: np.ndarray) -> np.ndarray:
        """The wind (N, 3) at ``positions`` plus ``gust`` (3,), in one expression."""
        if self._split is None or self._split[0] is not state:
            self._split = (state, state * _HORIZONTAL, state * _VERTICAL)
        _, horizontal, vertical = self._split
        z = np.maximum(positions[:, 2:], _Z_MIN_0D)
        profile = libm_pow(z / self._reference, self._exponent)
        # horizontal: profile * base + gust; vertical: 0 * profile + (base + gust)
        return profile * horizontal + (vertical + gust)


def libm_pow(base: np.ndarray, exponent: float) -> np.ndarray:
    """``base ** exponent`` elementwise, by the C library's ``pow``.

    numpy's own ``power`` (and ``exp``, ``log``) take SVML kernels on CPUs with AVX-512, which
    round differently from the C library numpy calls on other x86-64 CPUs, so the same seed
    would fly a slightly different episode on an Intel Xeon than on an AMD EPYC. Through libm
    (one FMA build on both) the episodes agree bit for bit. A wind profile is one value per
    UAV, so the Python loop costs microseconds."""
    e = float(exponent)
    flat = [math.pow(b, e) for b in np.asarray(base, dtype=float).ravel().tolist()]
    return np.array(flat, dtype=float).reshape(np.shape(base))


@dataclass(frozen=True)
class WindField:
    """A gridded wind field: axes ``x`` (X,), ``y`` (Y,), ``z`` (Z,) strictly increasing, and
    vectors ``u`` (X, Y, Z, 3) in km/h."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    u: np.ndarray

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self.x), len(self.y), len(self.z))


@functools.lru_cache(maxsize=16)
def _load_field(path: str, mtime: float) -> WindField:
    try:
        with np.load(path) as data:
            arrays = {
                k: np.asarray(data[k], dtype=float) for k in ("x", "y", "z", "u") if k in data.files
            }
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot read wind field {path} ({exc})") from None
    missing = [k for k in ("x", "y", "z", "u") if k not in arrays]
    if missing:
        raise ValueError(f"wind field {path} has no array {missing[0]!r} (needs x, y, z, u)")
    for k in ("x", "y", "z"):
        ax = arrays[k]
        if ax.ndim != 1 or len(ax) < 2 or not np.all(np.diff(ax) > 0):
            raise ValueError(
                f"wind field {path}: axis {k!r} must be 1-D, at least 2 long and "
                f"strictly increasing (got shape {ax.shape})"
            )
    shape = (len(arrays["x"]), len(arrays["y"]), len(arrays["z"]), 3)
    if arrays["u"].shape != shape:
        raise ValueError(
            f"wind field {path}: u has shape {arrays['u'].shape}, expected "
            f"{shape} (len x, len y, len z, 3)"
        )
    if not all(np.isfinite(a).all() for a in arrays.values()):
        raise ValueError(f"wind field {path}: non-finite values")
    for a in arrays.values():
        a.setflags(write=False)
    return WindField(**arrays)


def load_field(file: str | Path) -> WindField:
    """Read and check a wind field ``.npz`` (cached while the file is unchanged); a problem
    raises ``ValueError`` with one line."""
    path = Path(file)
    try:
        mtime = path.stat().st_mtime
    except OSError:
        raise ValueError(f"no such wind field file: {path}") from None
    return _load_field(str(path.resolve()), mtime)


class FieldWind:
    """Built-in model ``field``: the field in ``file`` (``.npz``, see :class:`WindField`) times
    ``scale``, interpolated trilinearly (vectorised, clamped at the grid's edges). Steady: the
    scenario's gusts add the variation. Its reference vector (``env.scene()``) is the field's
    mean."""

    def __init__(self, scenario: Scenario, file: str, scale: float = 1.0) -> None:
        self.field = load_field(file)
        self.scale = float(scale)
        f = self.field
        self._axes = (f.x, f.y, f.z)
        self._index = [np.arange(n, dtype=float) for n in f.shape]
        steps = [np.diff(ax) for ax in self._axes]
        self._uniform = all(np.allclose(d, d[0], rtol=1e-9, atol=0.0) for d in steps)
        self._origin = np.array([ax[0] for ax in self._axes])
        self._inv_step = np.array([1.0 / d[0] for d in steps])
        self._top = np.array(f.shape, dtype=float) - 1.0  # the last grid index on each axis
        self._last = np.array(f.shape) - 2  # the lower corner of the last cell on each axis
        self._flat = (f.u * self.scale).reshape(-1, 3)
        sx, sy = f.shape[1] * f.shape[2], f.shape[2]
        self._strides = np.array([sx, sy, 1])
        # the 8 corners of a cell, x-major: (x0y0z0, x0y0z1, x0y1z0, x0y1z1, x1y0z0, ...)
        self._offsets = np.array(
            [dx * sx + dy * sy + dz for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)]
        )
        self._mean = self._flat.mean(axis=0)

    def reset(self, rng: np.random.Generator) -> None:
        return None

    def reference(self, state: Any) -> np.ndarray:
        return self._mean.copy()

    def _grid_index(self, positions: np.ndarray) -> np.ndarray:
        """Fractional grid index (N, 3) of each position, clamped to the grid."""
        if self._uniform:
            g = (positions - self._origin) * self._inv_step
            np.maximum(g, 0.0, out=g)
            return np.minimum(g, self._top, out=g)
        return np.stack(
            [np.interp(positions[:, k], self._axes[k], self._index[k]) for k in range(3)], axis=1
        )

    def __call__(self, positions: np.ndarray, t: int, state: Any) -> np.ndarray:
        g = self._grid_index(positions)
        cell = np.minimum(g.astype(np.intp), self._last)
        frac = g - cell
        c = self._flat[(cell @ self._strides)[:, None] + self._offsets].reshape(-1, 2, 4, 3)
        c = c[:, 0] + frac[:, 0, None, None] * (c[:, 1] - c[:, 0])  # along x: (N, 4, 3)
        c = c.reshape(-1, 2, 2, 3)
        c = c[:, 0] + frac[:, 1, None, None] * (c[:, 1] - c[:, 0])  # along y: (N, 2, 3)
        return c[:, 0] + frac[:, 2, None] * (c[:, 1] - c[:, 0])  # along z: (N, 3)


class GustyWind:
    """What the env calls: a wind ``model`` with the scenario's gusts on top.

    ``reset(rng)`` draws the model's episode state, then the gust (in its stationary law);
    ``step(state, rng)`` advances the gust by one step; ``state`` is a :class:`WindState`;
    calling it gives the wind (N, 3) km/h at ``positions`` (N, 3) at step ``t``.
    """

    def __init__(self, model: Any, scenario: Scenario) -> None:
        self.model = model
        self.params = scenario.wind
        gusts = self.params.gusts
        decay = math.exp(-1.0 / gusts.tau_steps)  # the OU process's, computed once (libm)
        self._decay, self._noise = np.array(decay), np.array(np.sqrt(1.0 - decay**2))
        self._sigma = np.array(gusts.sigma_kmh)
        bx, by, _ = scenario.world.bounds
        self._reference = np.array([[bx / 2, by / 2, self.params.reference_height]])

    def reset(self, rng: np.random.Generator) -> WindState:
        inner = self.model.reset(rng)
        gust = np.zeros(3)
        if self.params.gusts.sigma_kmh > 0:
            gust[:2] = rng.normal(0.0, self.params.gusts.sigma_kmh, 2)
        reference = getattr(self.model, "reference", None)
        if reference is not None:
            base = np.asarray(reference(inner), dtype=float)
        else:
            base = np.asarray(self.model(self._reference, 0, inner), dtype=float)[0]
        return WindState(base=base, gust=gust, model=inner)

    def step(self, state: WindState, rng: np.random.Generator) -> None:
        """Advance the OU gust by one step (exact discretisation), in place of ``state``."""
        if self.params.gusts.sigma_kmh <= 0:
            return
        noise = rng.standard_normal(2) * self._sigma * self._noise
        state.gust[:2] = state.gust[:2] * self._decay + noise

    def __call__(self, positions: np.ndarray, t: int, state: WindState) -> np.ndarray:
        if type(self.model) is PowerLawWind:  # the built-in profile in one expression
            return self.model.with_gust(positions, state.model, state.gust)
        return self.model(positions, t, state.model) + state.gust
