"""Target allocation in ``shared`` mode: which inspection point each UAV flies to.

``targets.assignment`` picks the rule:

- ``nearest``: every UAV flies to its nearest point not yet inspected, chosen anew every step.
  Simple, and the fleet converges on the same point (several UAVs, one point).
- ``matching``: a minimum-total-distance matching of the flying UAVs to the points left
  (``scipy.optimize.linear_sum_assignment``), so different UAVs fly to different points. When
  fewer points are left than UAVs fly, the UAVs left out are *spares* (:data:`SPARE`): each holds
  where it was when it was left out (its goal becomes that position) instead of flying to a
  point a teammate already flies to, where the two would meet. The matching is made at reset
  and made again only when a point is inspected or a flight ends (a spare then takes over the
  point of a UAV that crashed), so a UAV keeps its point while nothing changes (no switching
  back and forth on the way).

Both read the straight-line distances; a finished UAV keeps its last point (it is not observed).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

SPARE = -1  # the goal index of a UAV that no point is left for (it holds its position)


def nearest(target_d2: np.ndarray, left: np.ndarray) -> np.ndarray:
    """(N,) index of each UAV's nearest target among ``left`` (K_left,); ``target_d2`` (N, K):
    squared distances to every target."""
    if len(left) == target_d2.shape[1]:
        return target_d2.argmin(axis=1)
    return left[target_d2[:, left].argmin(axis=1)]


def matching(
    target_d2: np.ndarray, left: np.ndarray, flying: np.ndarray, previous: np.ndarray
) -> np.ndarray:
    """(N,) target index per UAV: the flying UAVs (``flying`` (N,) bool) matched to the targets
    ``left`` at minimum total straight-line distance; flying UAVs left out (more of them than
    targets) get :data:`SPARE`. UAVs that do not fly keep ``previous`` (N,)."""
    out = previous.copy()
    todo = flying.nonzero()[0]
    if len(todo) == 0 or len(left) == 0:
        return out
    rows, cols = linear_sum_assignment(np.sqrt(target_d2.take(todo, axis=0).take(left, axis=1)))
    out[todo] = SPARE
    out[todo[rows]] = left[cols]
    return out
