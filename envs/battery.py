"""Battery: energy used per step by each UAV, from the scenario's consumption model."""

from __future__ import annotations

import numpy as np

from .scenario import Battery

_ZERO = np.array(0.0)  # a 0-d constant: faster than a Python float in ufuncs on small arrays


def step_energy(commanded: np.ndarray, wind_kmh: np.ndarray, params: Battery) -> np.ndarray:
    """Energy (N,) used in one step with commanded displacement (N, 3) in wind (N, 3, km/h).

    hover + horizontal·|xy move| + climb·max(dz, 0) + descend·max(-dz, 0)
    + headwind·(wind speed against the motion)·|move| + wind_hover·|horizontal wind|.
    """
    horiz = np.hypot(commanded[:, 0], commanded[:, 1])
    dz = commanded[:, 2]
    length = np.linalg.norm(commanded, axis=1)
    unit = np.divide(
        commanded, length[:, None], out=np.zeros_like(commanded), where=length[:, None] > 0
    )
    against = np.maximum(-(unit * wind_kmh).sum(axis=1), 0.0)
    return (
        params.hover
        + params.horizontal * horiz
        + params.climb * np.maximum(dz, 0.0)
        + params.descend * np.maximum(-dz, 0.0)
        + params.headwind * against * length
        + params.wind_hover * np.hypot(wind_kmh[:, 0], wind_kmh[:, 1])
    )


def drain(level: np.ndarray, used: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """New battery levels (clipped at 0) and a flag (N,) for batteries that are now empty."""
    new = np.maximum(level - used, _ZERO)
    return new, new <= _ZERO


class EnergyModel:
    """:func:`step_energy` for discrete actions, with the per-action terms tabulated once.

    ``model(actions, wind_kmh)`` equals ``step_energy(ACTION_OFFSETS[actions] * step, wind_kmh,
    params)`` (checked in the tests) at a fraction of the cost on the hot path.
    """

    def __init__(self, params: Battery, offsets: np.ndarray, step: float) -> None:
        moves = offsets * step
        self._params = params
        self._wind_hover = np.array(params.wind_hover)
        self._still = step_energy(moves, np.zeros_like(moves), params)  # (A,)
        length = np.linalg.norm(moves, axis=1)
        unit = np.divide(
            moves, length[:, None], out=np.zeros_like(moves), where=length[:, None] > 0
        )
        self._against = -unit * (params.headwind * length)[:, None]  # (A, 3)

    def calm(self, wind_kmh: np.ndarray) -> np.ndarray:
        """(N,) the energy term of the horizontal wind alone (``wind_hover`` × its speed)."""
        wx, wy = wind_kmh[:, 0], wind_kmh[:, 1]
        return self._wind_hover * np.sqrt(wx * wx + wy * wy)

    def __call__(
        self, actions: np.ndarray, wind_kmh: np.ndarray, calm: np.ndarray | None = None
    ) -> np.ndarray:
        """Energy (N,) of ``actions`` (N,) in ``wind_kmh`` (N, 3); ``calm``: :meth:`calm` of
        that wind, when already known."""
        against = self._against.take(actions, axis=0)
        head = np.maximum(np.einsum("nc,nc->n", against, wind_kmh), _ZERO)
        return self._still[actions] + head + (self.calm(wind_kmh) if calm is None else calm)
