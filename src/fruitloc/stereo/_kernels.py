"""Compiled inner loops of the sphere fits (:mod:`fruitloc.stereo._centre`), with numba.

The fits run a few hundred rays per view through a handful of formulas, some twenty times per
pair. As NumPy expressions each step was a dozen array operations on a few hundred numbers, so
the time went to calling them rather than to the arithmetic (the issue's 20-apple budget).
Here each loop is one pass over the rays. They replaced NumPy code of the same formulas, with
the same clipping and order of operations, and gave the same positions to 1e-10 mm.

Compiled on first use and cached next to this file (or in numba's user cache when that is not
writable), so only the first run on a machine pays the compile time (a few seconds).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _ray_angle(params, rays, origins, i, f_px, jacobian):
    """Ray ``i``'s ``f sin(alpha - theta)`` (see ``_centre._angular_residuals_px``) and, when
    ``jacobian``, its four derivatives (else zeros), as a tuple of five floats. (Indexing the
    arrays here, not passing row views, halves the time.)"""
    qx, qy, qz = params[0] - origins[i, 0], params[1] - origins[i, 1], params[2] - origins[i, 2]
    r = params[3]
    d2 = qx * qx + qy * qy + qz * qz
    d = math.sqrt(d2)
    ax, ay, az = qx / d, qy / d, qz / d
    cos_t = min(1.0, max(-1.0, rays[i, 0] * ax + rays[i, 1] * ay + rays[i, 2] * az))
    sin_t = math.sqrt(max(1.0 - cos_t * cos_t, 1e-12))
    tangent = math.sqrt(max(d2 - r * r, 1e-12))
    sin_a, cos_a = min(r / d, 1.0), tangent / d
    res = f_px * (sin_a * cos_t - cos_a * sin_t)
    if not jacobian:
        return res, 0.0, 0.0, 0.0, 0.0
    # d sin(alpha - theta) = cos(alpha - theta) (d alpha - d theta)
    scale = f_px * (cos_a * cos_t + sin_a * sin_t)
    k_centre, k_ray = -r / (d2 * tangent), 1.0 / (d * sin_t)
    return (res, scale * (k_centre * qx + (rays[i, 0] - cos_t * ax) * k_ray),
            scale * (k_centre * qy + (rays[i, 1] - cos_t * ay) * k_ray),
            scale * (k_centre * qz + (rays[i, 2] - cos_t * az) * k_ray), scale / tangent)


@njit(cache=True)
def angular_residuals_px(params, rays, origins, f_px, jacobian):
    """Residuals (N,) of rays (N, 3) from their cameras ``origins`` (N, 3) against the sphere
    ``params`` (x, y, z, r), and their derivatives (N, 4) (shape (0, 4) unless ``jacobian``)."""
    n = rays.shape[0]
    res = np.empty(n)
    jac = np.empty((n if jacobian else 0, 4))
    for i in range(n):
        res[i], j0, j1, j2, j3 = _ray_angle(params, rays, origins, i, f_px, jacobian)
        if jacobian:
            jac[i, 0], jac[i, 1], jac[i, 2], jac[i, 3] = j0, j1, j2, j3
    return res, jac


@njit(cache=True)
def _solve(a, b):
    """``a x = b`` for a small square ``a`` by Gaussian elimination with partial pivoting (as
    LAPACK's gesv, which np.linalg.solve calls); None where a pivot is exactly zero (singular)."""
    a, b = a.copy(), b.copy()
    n = a.shape[0]
    for col in range(n):
        p = col
        for row in range(col + 1, n):
            if abs(a[row, col]) > abs(a[p, col]):
                p = row
        if a[p, col] == 0.0:
            return None
        if p != col:
            for k in range(n):
                a[col, k], a[p, k] = a[p, k], a[col, k]
            b[col], b[p] = b[p], b[col]
        for row in range(col + 1, n):
            f = a[row, col] / a[col, col]
            for k in range(col, n):
                a[row, k] -= f * a[col, k]
            b[row] -= f * b[col]
    x = np.empty(n)
    for row in range(n - 1, -1, -1):
        s = b[row]
        for k in range(row + 1, n):
            s -= a[row, k] * x[k]
        x[row] = s / a[row, row]
    return x


@njit(cache=True)
def joint_refine(start, rays, origins, f_px, inlier_px, iterations):
    """``_centre._joint_refine``'s loop: up to two rounds of Gauss-Newton on (x, y, z, r) over
    the rays within ``inlier_px`` of the round's start, each of at most ``iterations`` steps,
    stopping once a step is under 1e-4 m; the start where the result is not a sphere in front
    of the cameras."""
    n = rays.shape[0]
    params = start.copy()
    used = np.zeros(n, np.bool_)
    for round_ in range(2):
        keep = np.empty(n, np.bool_)
        same = round_ > 0
        for i in range(n):
            keep[i] = abs(_ray_angle(params, rays, origins, i, f_px, False)[0]) <= inlier_px
            same = same and keep[i] == used[i]
        if same:
            break
        used = keep
        for _ in range(iterations):
            normal = np.zeros((4, 4))
            gradient = np.zeros(4)
            for i in range(n):
                if keep[i]:
                    res, j0, j1, j2, j3 = _ray_angle(params, rays, origins, i, f_px, True)
                    jac = (j0, j1, j2, j3)
                    for a in range(4):
                        gradient[a] += jac[a] * res
                        for b in range(a, 4):
                            normal[a, b] += jac[a] * jac[b]
            for a in range(4):
                for b in range(a):
                    normal[a, b] = normal[b, a]
            step = _solve(normal, gradient)
            if step is None:
                break
            params = params - step
            if np.abs(step).max() < 1e-4:
                break
    finite = True
    for k in range(4):
        finite = finite and math.isfinite(params[k])
    if not (finite and 0.0 < params[3] < params[2]):
        return start.copy()
    return params


@njit(cache=True)
def anchored_scores(centres, radii, other_rays, other_origin, f_px, inlier_px):
    """For each trial sphere (centres (D, 3), radii (D,)), the number of ``other_rays`` (N, 3)
    within ``inlier_px`` of its cone seen from ``other_origin`` (3,), and the sum of their
    squared residuals (``_cone_residual_px`` of ``_cone_of_sphere``)."""
    n_trials, n = centres.shape[0], other_rays.shape[0]
    counts = np.zeros(n_trials, np.int64)
    sq_sums = np.zeros(n_trials)
    for k in range(n_trials):
        qx = centres[k, 0] - other_origin[0]
        qy = centres[k, 1] - other_origin[1]
        qz = centres[k, 2] - other_origin[2]
        dist = math.sqrt(qx * qx + qy * qy + qz * qz)
        cos_a = math.sqrt(max(1.0 - (radii[k] / dist) ** 2, 1e-12))
        sin_a = math.sqrt(max(1.0 - cos_a * cos_a, 1e-12))
        ax, ay, az = qx / dist, qy / dist, qz / dist
        for i in range(n):
            res = ((ax * other_rays[i, 0] + ay * other_rays[i, 1] + az * other_rays[i, 2])
                   - cos_a) / sin_a * f_px
            if abs(res) <= inlier_px:
                counts[k] += 1
                sq_sums[k] += res * res
    return counts, sq_sums


@njit(cache=True)
def cone_residual_px(rays, w, f_px):
    """``_centre._cone_residual_px`` of one cone ``w`` (3,): signed pixels (N,)."""
    norm = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    cos_a = 1.0 / norm
    sin_a = math.sqrt(max(1.0 - cos_a * cos_a, 1e-12))
    res = np.empty(rays.shape[0])
    for i in range(rays.shape[0]):
        res[i] = ((w[0] * rays[i, 0] + w[1] * rays[i, 1] + w[2] * rays[i, 2]) / norm
                  - cos_a) / sin_a * f_px
    return res


@njit(cache=True)
def solve_cone(rays, keep):
    """``_centre._solve_cone`` of the rays where ``keep``: least-squares ``w`` (3,) with
    ``rays @ w = 1`` by the normal equations; NaN where they are singular."""
    normal = np.zeros((3, 3))
    total = np.zeros(3)
    for i in range(rays.shape[0]):
        if keep[i]:
            for a in range(3):
                total[a] += rays[i, a]
                for b in range(3):
                    normal[a, b] += rays[i, a] * rays[i, b]
    w = _solve(normal, total)
    return np.full(3, np.nan) if w is None else w


@njit(cache=True)
def ransac_cone(rays, triples, score_rays, f_px, inlier_px):
    """``_centre._ransac_start`` for cones: of the cones through the ray ``triples`` (T, 3)
    (each solving ``rays[t] @ w = 1``; triples whose determinant is under 1e-15 skipped), the
    first with the most ``score_rays`` within ``inlier_px``; NaN (3,) if every triple is
    degenerate."""
    best = np.full(3, np.nan)
    best_count = -1
    a = np.empty((3, 3))
    ones = np.ones(3)
    for t in range(triples.shape[0]):
        for row in range(3):
            for col in range(3):
                a[row, col] = rays[triples[t, row], col]
        det = (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
               - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
               + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))
        if not abs(det) > 1e-15:
            continue
        w = _solve(a, ones)
        if w is None:
            continue
        res = cone_residual_px(score_rays, w, f_px)
        count = 0
        for i in range(res.shape[0]):
            count += abs(res[i]) <= inlier_px
        if count > best_count:
            best, best_count = w, count
    return best


@njit(cache=True)
def edge_points(mask, x0, y0):
    """``_centre.edge_points`` of a (cropped) bool ``mask`` whose top-left pixel is
    ``(x0, y0)``: (N, 2) midpoints ``(u, v)``, the changes along rows first (row by row), then
    those along columns (row by row), the order of NumPy's ``nonzero`` on each."""
    h, w = mask.shape
    count = 0
    for v in range(h):
        for u in range(w - 1):
            count += mask[v, u] != mask[v, u + 1]
    for v in range(h - 1):
        for u in range(w):
            count += mask[v, u] != mask[v + 1, u]
    out = np.empty((count, 2))
    k = 0
    for v in range(h):
        for u in range(w - 1):
            if mask[v, u] != mask[v, u + 1]:
                out[k, 0], out[k, 1] = u + 0.5 + x0, v + y0
                k += 1
    for v in range(h - 1):
        for u in range(w):
            if mask[v, u] != mask[v + 1, u]:
                out[k, 0], out[k, 1] = u + x0, v + 0.5 + y0
                k += 1
    return out
