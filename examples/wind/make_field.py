"""Write the example wind field of ``scenarios/wind_field.yaml`` (run from anywhere)::

    python examples/wind/make_field.py

``scenarios/assets/plant_field.npz`` (shipped with the package, next to the scenario files)
holds what the built-in wind model ``field`` reads, as a CFD export would: grid axes ``x`` (X,),
``y`` (Y,), ``z`` (Z,) in cells and wind vectors ``u`` (X, Y, Z, 3) in km/h at the grid points.
The flow is a hand-made stand-in for a CFD solution around one building (a 16 x 16 x 12 block
centred at (50, 50), the box of the scenario): a 20 km/h power-law wind towards +x that rises in
front of the building, splits around its sides, speeds up over its roof and rolls into a rotor
(a swirl about the cross-wind axis, reversed flow near the ground) in its wake; zero inside the
building.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: where the field goes: the shipped scenarios' assets (the path in wind_field.yaml is
#: relative to the scenario file)
ASSETS = Path(__file__).resolve().parents[2] / "scenarios" / "assets"
CENTER, HALF, HEIGHT = np.array([50.0, 50.0]), 8.0, 12.0  # the building
U10, ALPHA = 20.0, 0.2  # free stream: km/h at z = 10, power-law exponent


def flow(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Wind (…, 3) km/h at points given by broadcastable coordinate arrays."""
    x, y, z = np.broadcast_arrays(x, y, z)
    dx, dy = x - CENTER[0], y - CENTER[1]
    free = U10 * (np.maximum(z, 0.5) / 10.0) ** ALPHA
    u, v, w = free.copy(), np.zeros_like(free), np.zeros_like(free)
    lateral = np.exp(-((dy / (HALF + 2.0)) ** 2))
    below = np.exp(-((np.maximum(z - HEIGHT, 0.0) / 4.0) ** 2))
    # upwash in front of the windward face
    w += 0.35 * free * np.exp(-(((dx + HALF + 2.0) / 5.0) ** 2)) * lateral * below
    # the flow splits around the sides below the roof
    side = np.exp(-(((np.abs(dy) - HALF) / 4.0) ** 2)) * np.exp(-((dx / 10.0) ** 2))
    v += 0.3 * free * np.sign(dy) * side * (z < HEIGHT + 2.0)
    u += 0.25 * free * side
    # speed-up over the roof
    roof = np.exp(-((dx / (HALF + 6.0)) ** 2)) * lateral
    u += 0.5 * free * roof * np.exp(-np.maximum(z - HEIGHT, 0.0) / 3.0) * (z >= HEIGHT)
    # a rotor in the wake, stream function psi = G exp(-r^2 / R^2) about (x0, z0) with G < 0:
    # forward on top, back towards the building along the ground, rising at the lee face
    x0, z0, radius, gamma = CENTER[0] + HALF + 9.0, 6.0, 7.0, -0.8 * U10 * 7.0
    rx, rz = x - x0, z - z0
    psi = gamma * np.exp(-(rx**2 + rz**2) / radius**2) * lateral
    u += -2.0 * rz / radius**2 * psi  # u = d(psi)/dz
    w += 2.0 * rx / radius**2 * psi  # w = -d(psi)/dx
    wake = np.exp(-np.maximum(dx - HALF, 0.0) / 25.0) * lateral * (dx > HALF) * (z < HEIGHT)
    u -= 0.6 * free * wake  # the sheltered, slower wake below the roof
    inside = (np.abs(dx) <= HALF) & (np.abs(dy) <= HALF) & (z <= HEIGHT)
    out = np.stack([u, v, w], axis=-1)
    out[inside] = 0.0
    return out


def main() -> None:
    x = np.linspace(0.0, 100.0, 21)
    y = np.linspace(0.0, 100.0, 21)
    z = np.linspace(0.0, 22.0, 12)
    u = flow(x[:, None, None], y[None, :, None], z[None, None, :]).astype(np.float32)
    ASSETS.mkdir(parents=True, exist_ok=True)
    path = ASSETS / "plant_field.npz"
    np.savez_compressed(path, x=x, y=y, z=z, u=u)
    print(
        f"{path}: u {u.shape}, |u| {np.linalg.norm(u, axis=-1).min():.1f}.."
        f"{np.linalg.norm(u, axis=-1).max():.1f} km/h"
    )


if __name__ == "__main__":
    main()
