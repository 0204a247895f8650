"""Wind: a base vector per episode, a power-law profile with height, and gusts over time.

The wind at position ``p`` and step ``t`` is ``base * (max(z, z_min) / z_ref) ** alpha + gust(t)``
plus a vertical component, in km/h. Gusts follow an Ornstein–Uhlenbeck process (one 3-vector
for the whole plant, horizontal, std ``sigma_kmh``, correlation time ``tau_steps``). The drift
of a UAV in one step is ``drift_gain * wind`` cells: the wind really moves the aircraft.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleet.scenario import Wind

_Z_MIN = 0.5  # the profile is held constant below half a cell


@dataclass
class WindState:
    """The episode's wind: horizontal base vector (3,) in km/h and the current gust (3,)."""

    base: np.ndarray
    gust: np.ndarray


def reset_wind(params: Wind, rng: np.random.Generator) -> WindState:
    speed = max(params.speed_kmh + params.speed_jitter_kmh * rng.standard_normal(), 0.0)
    if params.direction_deg is None:
        theta = rng.uniform(0.0, 2 * np.pi)
    else:
        theta = np.radians(params.direction_deg)
    base = np.array([np.cos(theta) * speed, np.sin(theta) * speed, params.vertical_kmh])
    gust = np.zeros(3)
    if params.gusts.sigma_kmh > 0:
        gust[:2] = rng.normal(0.0, params.gusts.sigma_kmh, 2)  # start in the stationary law
    return WindState(base=base, gust=gust)


def step_gust(state: WindState, params: Wind, rng: np.random.Generator) -> None:
    """Advance the OU gust by one step (exact discretisation), in place."""
    sigma = params.gusts.sigma_kmh
    if sigma <= 0:
        return
    decay = np.exp(-1.0 / params.gusts.tau_steps)
    noise = rng.standard_normal(2) * sigma * np.sqrt(1.0 - decay**2)
    state.gust[:2] = state.gust[:2] * decay + noise


def wind_at(positions: np.ndarray, state: WindState, params: Wind) -> np.ndarray:
    """Wind vectors (N, 3) in km/h at ``positions`` (N, 3)."""
    z = np.maximum(positions[:, 2], _Z_MIN)
    profile = (z / params.reference_height) ** params.shear_exponent
    out = np.empty_like(positions)
    out[:, :2] = profile[:, None] * state.base[:2] + state.gust[:2]
    out[:, 2] = state.base[2] + state.gust[2]
    return out


def drift(wind_kmh: np.ndarray, params: Wind) -> np.ndarray:
    """Displacement (N, 3) in cells that the wind causes in one step."""
    return params.drift_gain * wind_kmh
