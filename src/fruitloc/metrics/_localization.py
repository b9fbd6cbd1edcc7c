"""Localization against ground truth: one-to-one matching of reported and true 3D centres."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

# A reported apple further than this from every true centre is a false positive: well over
# the errors the pipeline makes (a few mm) and under the distance between touching apples'
# centres (>= 60 mm, the smallest apple diameter).
MATCH_GATE_M = 0.030


def match_to_truth(reported_m: np.ndarray, truth_m: np.ndarray, gate_m: float = MATCH_GATE_M
                   ) -> list[tuple[int, int, float]]:
    """Pair reported centres with true ones: Hungarian on 3D distance, pairs beyond the gate dropped.

    Parameters
    ----------
    reported_m : ndarray of shape (N, 3), metres, same frame as ``truth_m``.
    truth_m : ndarray of shape (M, 3), metres.
    gate_m : a pair further apart than this is no match.

    Returns
    -------
    list of ``(reported_index, truth_index, distance_m)``, sorted by reported index.

    >>> match_to_truth(np.array([[0, 0, 1.0]]), np.array([[0.5, 0, 1], [0, 0.01, 1]]))
    [(0, 1, 0.01)]
    """
    reported_m = np.asarray(reported_m, np.float64).reshape(-1, 3)
    truth_m = np.asarray(truth_m, np.float64).reshape(-1, 3)
    if not len(reported_m) or not len(truth_m):
        return []
    dist = np.linalg.norm(reported_m[:, None] - truth_m[None], axis=2)
    # Gated entries get a cost above any admissible one, so the assignment never trades a
    # good pair for a gated one.
    cost = np.where(dist <= gate_m, dist, gate_m * 10 + dist)
    rows, cols = linear_sum_assignment(cost)
    return sorted((int(i), int(j), round(float(dist[i, j]), 12)) for i, j in zip(rows, cols)
                  if dist[i, j] <= gate_m)
