"""Small geometric fits shared by the segmentation and stereo stages."""

from __future__ import annotations

import numpy as np


def kasa_circle(points: np.ndarray) -> np.ndarray:
    """Least-squares circle ``(xc, yc, r)`` through points (N, 2): the algebraic (Kasa) fit
    ``x^2 + y^2 = 2 xc x + 2 yc y + k``, by its 3 x 3 normal equations (far cheaper than lstsq
    on these small, well-conditioned problems); NaNs when the points are degenerate.

    >>> kasa_circle(np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])).round(6).tolist()
    [0.0, 0.0, 1.0]
    """
    x, y = points[:, 0], points[:, 1]
    n, sx, sy = float(len(x)), x.sum(), y.sum()
    sxx, syy, sxy = x @ x, y @ y, x @ y
    z = x * x + y * y
    m = np.array([[4 * sxx, 4 * sxy, 2 * sx], [4 * sxy, 4 * syy, 2 * sy], [2 * sx, 2 * sy, n]])
    rhs = np.array([2 * (x @ z), 2 * (y @ z), z.sum()])
    try:
        xc, yc, k = np.linalg.solve(m, rhs)
    except np.linalg.LinAlgError:
        return np.full(3, np.nan)
    return np.array([xc, yc, np.sqrt(max(k + xc ** 2 + yc ** 2, 0.0))])
