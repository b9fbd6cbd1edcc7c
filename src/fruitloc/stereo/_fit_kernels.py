"""Compiled per-apple work of the stereo fits and feature points, with numba.

The sphere fits (:mod:`fruitloc.stereo._centre`) run a few hundred rays per view through a
handful of formulas, some twenty times per pair. As NumPy expressions each step was a dozen
array operations on a few hundred numbers, so the time went to calling them rather than to the
arithmetic (the issue's 20-apple budget). Here each loop is one pass over the rays,
:func:`sphere_pair` does a pair's whole fit in one call, and :func:`locate_pairs` all apples of
an image pair (their points, edge points and fits) in one call. They replaced NumPy code of the
same formulas, with the same clipping and order of operations, and gave the same positions to
2e-13 m. :func:`locate_pairs` releases the interpreter lock, so that two threads can share a
pair's apples (:mod:`fruitloc.stereo._threads`). The matching's kernels are
:mod:`fruitloc.stereo._match_kernels`; how both are compiled, cached and loaded is
:mod:`fruitloc.stereo._compile`."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Columns of a view row (:func:`view_cone`).
VIEW_COLUMNS = 7
#: :func:`snap_edges`: a step this many times as strong as the mask's own takes its point
#: (chosen with ``_centre.SNAP_REACH_PX``).
SNAP_JUMP = 1.5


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
    n_score = score_rays.shape[0]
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
        # cone_residual_px's formula, counted as it goes: a cone that can no longer beat the
        # best (too few rays left) is dropped, which gives the same winner sooner
        norm = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        cos_a = 1.0 / norm
        sin_a = math.sqrt(max(1.0 - cos_a * cos_a, 1e-12))
        count, left = 0, n_score
        for i in range(n_score):
            if count + left <= best_count:
                break
            left -= 1
            count += abs(((w[0] * score_rays[i, 0] + w[1] * score_rays[i, 1]
                           + w[2] * score_rays[i, 2]) / norm - cos_a) / sin_a * f_px) <= inlier_px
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


@njit(cache=True)
def snap_edges(points, grey, reach_px):
    """:func:`edge_points` (N, 2) moved onto the image's edge, each midpoint along its own axis
    (a change along a row moves along the row, one along a column along the column), by the
    steps of ``grey`` (H, W) at the midpoint and ``reach_px`` pixels either side of it: to the
    vertex of the parabola through them (where they are concave), at most ``reach_px`` away;
    or, where a step ``reach_px`` off is :data:`SNAP_JUMP` times as strong as the one at the
    midpoint, onto that step. A flat profile leaves the point. A copy; points whose pixels
    would leave the image, and all where ``grey`` is empty (0, 0), stay where they are.
    ``_centre.SNAP_REACH_PX`` says why."""
    out = points.copy()
    h, w = grey.shape
    if h == 0 or reach_px < 1:
        return out
    for i in range(points.shape[0]):
        along_row = points[i, 0] != math.floor(points[i, 0])
        axis = 0 if along_row else 1
        a = int(math.floor(points[i, axis]))      # the pixel before the midpoint
        if a - reach_px < 0 or a + 1 + reach_px >= (w if along_row else h):
            continue
        fixed = int(points[i, 1 - axis])
        s = np.empty(3)                           # the steps at -reach, 0, +reach
        for k in range(3):
            q = a + (k - 1) * reach_px
            if along_row:
                s[k] = abs(float(grey[fixed, q + 1]) - float(grey[fixed, q]))
            else:
                s[k] = abs(float(grey[q + 1, fixed]) - float(grey[q, fixed]))
        if max(s[0], s[2]) >= SNAP_JUMP * s[1] and max(s[0], s[2]) > 0:
            shift = float(reach_px) if s[2] > s[0] else -float(reach_px)
        else:
            curve = s[0] - 2 * s[1] + s[2]
            shift = 0.0
            if curve < 0:
                shift = min(1.0, max(-1.0, 0.5 * (s[0] - s[2]) / curve)) * reach_px
        out[i, axis] += shift
    return out


@njit(cache=True)
def rays_of(points_px, fx_px, fy_px, cx_px, cy_px):
    """``_centre._rays``: unit rays (N, 3) through pixels (N, 2) of a rectified view."""
    n = points_px.shape[0]
    rays = np.empty((n, 3))
    for i in range(n):
        x = (points_px[i, 0] - cx_px) / fx_px
        y = (points_px[i, 1] - cy_px) / fy_px
        norm = math.sqrt(x * x + y * y + 1.0)
        rays[i, 0], rays[i, 1], rays[i, 2] = x / norm, y / norm, 1.0 / norm
    return rays


@njit(cache=True)
def _cone_inliers(rays, w, f_px, inlier_px):
    """Which rays lie within ``inlier_px`` of the cone ``w`` (False where ``w`` is NaN), and
    how many."""
    res = cone_residual_px(rays, w, f_px)
    keep = np.empty(res.shape[0], np.bool_)
    count = 0
    for i in range(res.shape[0]):
        keep[i] = abs(res[i]) <= inlier_px
        count += keep[i]
    return keep, count


@njit(cache=True)
def fit_cone(rays, triples, score_step, f_px, inlier_px, min_points, clean_fraction):
    """``_centre.fit_view``'s cone fit of one outline's rays (N, 3), N >= ``min_points``: the
    least squares of all rays, or where it explains under ``clean_fraction`` of them the
    :func:`ransac_cone` start over the ray ``triples`` (scored on every ``score_step``-th ray);
    then least squares on the inliers, twice, or until they are the rays already fitted.
    Returns ``(w (3,), inlier fraction, ok)``; ``ok`` is False where every triple was
    degenerate."""
    n = rays.shape[0]
    fitted = np.ones(n, np.bool_)
    have_fitted = True  # ``fitted`` holds the rays ``best`` was solved on
    best = solve_cone(rays, fitted)
    inliers, count = _cone_inliers(rays, best, f_px, inlier_px)
    finite = math.isfinite(best[0]) and math.isfinite(best[1]) and math.isfinite(best[2])
    if not (finite and count / n >= clean_fraction):
        best = ransac_cone(rays, triples, rays[::score_step], f_px, inlier_px)
        if not (math.isfinite(best[0]) and math.isfinite(best[1]) and math.isfinite(best[2])):
            return best, 0.0, False
        have_fitted = False
        inliers, count = _cone_inliers(rays, best, f_px, inlier_px)
    for _ in range(2):
        if count < min_points or (have_fitted and (inliers == fitted).all()):
            break
        best, fitted, have_fitted = solve_cone(rays, inliers), inliers, True
        inliers, count = _cone_inliers(rays, best, f_px, inlier_px)
    return best, count / n, True


@njit(cache=True)
def _best_on_cone(axis, origin, sin_a, disparity_px, fb, other_rays, other_origin, f_px,
                  inlier_px):
    """Of the spheres on the anchor's cone at the trial ``disparity_px``, the index of the one
    whose cone explains most ``other_rays`` (then the smallest squared residual, then the
    first), with every trial's centre (D, 3) and radius (D,)."""
    n = disparity_px.shape[0]
    centres = np.empty((n, 3))
    radii = np.empty(n)
    for k in range(n):
        d_m = fb / (disparity_px[k] * axis[2])  # depth Z = D axis_z
        for j in range(3):
            centres[k, j] = origin[j] + d_m * axis[j]
        radii[k] = d_m * sin_a
    counts, sq_sums = anchored_scores(centres, radii, other_rays, other_origin, f_px, inlier_px)
    best = 0
    for k in range(1, n):
        if counts[k] > counts[best] or (counts[k] == counts[best] and sq_sums[k] < sq_sums[best]):
            best = k
    return best, centres, radii, counts


@njit(cache=True)
def anchored_search(axis, origin, sin_a, disparity_px, fb, other_rays, other_origin, f_px,
                    inlier_px, coarse_step_px):
    """``_centre._anchored``'s search over the evenly spaced trial ``disparity_px`` (those
    > 0): every ``coarse_step_px`` first, then every trial within a coarse step of the best.
    Returns ``(centre (3,), radius, inlier count)``; NaN and 0 when no trial is > 0."""
    trial = disparity_px[disparity_px > 0]
    if trial.shape[0] == 0:
        return np.full(3, np.nan), np.nan, 0
    if trial.shape[0] > 1:
        step = np.min(trial[1:] - trial[:-1])
        stride = max(1, int(round(coarse_step_px / step)))
        coarse = trial[::stride]
        k = _best_on_cone(axis, origin, sin_a, coarse, fb, other_rays, other_origin, f_px,
                          inlier_px)[0]
        trial = trial[np.abs(trial - coarse[k]) <= stride * step + 1e-9]
    k, centres, radii, counts = _best_on_cone(axis, origin, sin_a, trial, fb, other_rays,
                                              other_origin, f_px, inlier_px)
    return centres[k].copy(), radii[k], counts[k]


@njit(cache=True)
def _median_index(line):
    """Median of the indices of the True entries of a 1-D bool array (at least one)."""
    n = 0
    for i in range(line.shape[0]):
        n += line[i]
    lo, hi, seen, a, b = (n - 1) // 2, n // 2, 0, 0, 0
    for i in range(line.shape[0]):
        if line[i]:
            if seen == lo:
                a = i
            if seen == hi:
                b = i
                break
            seen += 1
    return 0.5 * float(a + b)


@njit(cache=True)
def four_points(sub):
    """The ``"four"`` points (:mod:`fruitloc.stereo._points`) of a bool mask (H, W) holding at
    least one True: the extreme pixels ``[min u, max u, min v, max v]`` (4, 2), each tie's
    other coordinate the median."""
    h, w = sub.shape
    u_min, u_max, v_min, v_max = w, -1, h, -1
    for v in range(h):
        for u in range(w):
            if sub[v, u]:
                u_min, u_max = min(u_min, u), max(u_max, u)
                v_min, v_max = min(v_min, v), max(v_max, v)
    out = np.empty((4, 2))
    out[0, 0], out[0, 1] = u_min, _median_index(sub[:, u_min])
    out[1, 0], out[1, 1] = u_max, _median_index(sub[:, u_max])
    out[2, 0], out[2, 1] = _median_index(sub[v_min]), v_min
    out[3, 0], out[3, 1] = _median_index(sub[v_max]), v_max
    return out


@njit(cache=True)
def view_cone(rays, triples, fx_px, fy_px, cx_px, cy_px, inlier_px, min_points, clean_fraction,
              score_points):
    """``_centre.fit_view`` for ``model="sphere"``: the cone of one outline's rays
    (:func:`fit_cone`, scored on every ``max(1, N // score_points)``-th ray) read as a view,
    ``(u, v, radius_px, sin_half_angle, inlier_fraction, failure, inlier_rms_px)`` (7,): the
    image of its axis, its outline's radius, ``sin alpha``, ``failure`` 0 (fitted), 1 (under
    ``min_points`` rays), 2 (every RANSAC triple degenerate) or 3 (no cone in front of the
    camera), and the RMS of the inliers' distances to the cone (pixels: the outline's own
    noise, which the per-apple uncertainty reads); NaN but the fraction and failure where it
    failed."""
    view = np.full(VIEW_COLUMNS, np.nan)
    view[4], view[5] = 0.0, 1.0
    n = rays.shape[0]
    if n < min_points:
        return view
    w, fraction, fitted = fit_cone(rays, triples, max(1, n // score_points), fx_px, inlier_px,
                                   min_points, clean_fraction)
    view[5] = 2.0
    if not fitted:
        return view
    norm = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    ax, ay, az = w[0] / norm, w[1] / norm, w[2] / norm
    cos_a = 1 / norm
    view[4], view[5] = fraction, 3.0
    if az <= 0 or cos_a >= 1:
        return view
    sin_a = math.sqrt(1 - cos_a ** 2)
    view[0], view[1] = cx_px + fx_px * ax / az, cy_px + fy_px * ay / az
    view[2], view[3], view[5] = fx_px * math.tan(math.asin(sin_a)), sin_a, 0.0
    res = cone_residual_px(rays, w, fx_px)
    total, count = 0.0, 0
    for i in range(n):
        if abs(res[i]) <= inlier_px:
            total += res[i] * res[i]
            count += 1
    view[6] = math.sqrt(total / count) if count else np.nan
    return view


@njit(cache=True)
def arange(start, stop, step):
    """``np.arange(start, stop, step)`` for floats, value for value as NumPy computes it (the
    first value plus ``i`` times the difference of the first two)."""
    n = max(0, int(math.ceil((stop - start) / step)))
    delta = (start + step) - start
    out = np.empty(n)
    for i in range(n):
        out[i] = start + i * delta
    return out


@njit(cache=True)
def spread(rows, score_points):
    """``_centre._spread``: every ``max(1, N // score_points)``-th row of ``rows`` (N, K), a
    contiguous copy (one array type for the kernels that take it)."""
    return np.ascontiguousarray(rows[::max(1, rows.shape[0] // score_points)])


@njit(cache=True)
def unit_axis(u, v, fx_px, fy_px, cx_px, cy_px):
    """The unit ray (3,) through the pixel ``(u, v)`` of a rectified view."""
    x, y = (u - cx_px) / fx_px, (v - cy_px) / fy_px
    norm = math.sqrt(x * x + y * y + 1.0)
    return np.array([x / norm, y / norm, 1.0 / norm])


@njit(cache=True)
def sphere_pair(points_l, points_r, draws, n_triples, fx_px, fy_px, cx_px, cy_px,
                baseline_m, disparity_hint_px, inlier_px, min_points, clean_fraction,
                score_points, anchor_range_px, anchor_step_px, coarse_step_px, iterations):
    """``_centre.fit_centre`` for ``model="sphere", joint=True`` up to its plausibility checks,
    in one call: each view's cone (:func:`fit_cone`, :func:`view_cone`, on the
    :func:`ransac_triples` of ``draws``), the centre
    triangulated from the two, then the joint sphere: :func:`anchored_search` with each view
    as the anchor over the trial disparities ``anchor_range_px`` around the views' own fit and
    ``disparity_hint_px`` (when finite) and everything between, the start with more inliers in
    both views kept, then :func:`joint_refine` on both views' outlines.

    Returns ``(views (2, 7), position (3,), joint_radius, radii (2,), ok)``: each view's row is
    :func:`view_cone`'s (``failure`` 0 fitted, 1 too few points, 2 a degenerate outline, 3 no
    cone in front of the camera); ``ok``
    False where a view failed or the disparity is <= 0 (position NaN), else ``radii`` are the
    joint sphere's distance times each view's ``sin_half_angle``.
    """
    rays = (rays_of(points_l, fx_px, fy_px, cx_px, cy_px),
            rays_of(points_r, fx_px, fy_px, cx_px, cy_px))
    views = np.empty((2, VIEW_COLUMNS))
    for k in range(2):
        n = rays[k].shape[0]
        triples = ransac_triples(n if n >= min_points else 0, draws, n_triples)
        views[k] = view_cone(rays[k], triples, fx_px, fy_px, cx_px, cy_px, inlier_px,
                             min_points, clean_fraction, score_points)
    nan3, nan2 = np.full(3, np.nan), np.full(2, np.nan)
    disparity = views[0, 0] - views[1, 0]
    if views[0, 5] != 0 or views[1, 5] != 0 or not disparity > 0:
        return views, nan3, np.nan, nan2, False
    z = fx_px * baseline_m / disparity
    v = 0.5 * (views[0, 1] + views[1, 1])
    position = np.array([(views[0, 0] - cx_px) * z / fx_px, (v - cy_px) * z / fy_px, z])
    # the joint sphere: each view's cone as the anchor in turn, the better start refined
    outline_l, outline_r = spread(rays[0], score_points), spread(rays[1], score_points)
    origin_l, origin_r = np.zeros(3), np.array([baseline_m, 0.0, 0.0])
    own = fx_px * baseline_m / position[2]
    lo, hi = own, own
    if math.isfinite(disparity_hint_px):
        lo, hi = min(own, disparity_hint_px), max(own, disparity_hint_px)
    trial = arange(lo - anchor_range_px, hi + anchor_range_px + 1e-9, anchor_step_px)
    fb = fx_px * baseline_m
    axis_l = unit_axis(views[0, 0], views[0, 1], fx_px, fy_px, cx_px, cy_px)
    axis_r = unit_axis(views[1, 0], views[1, 1], fx_px, fy_px, cx_px, cy_px)
    on_left, r_l, in_right = anchored_search(axis_l, origin_l, views[0, 3], trial, fb,
                                             outline_r, origin_r, fx_px, inlier_px, coarse_step_px)
    on_right, r_r, in_left = anchored_search(axis_r, origin_r, views[1, 3], trial, fb,
                                             outline_l, origin_l, fx_px, inlier_px, coarse_step_px)
    score_l = views[0, 4] * outline_l.shape[0] + in_right
    score_r = views[1, 4] * outline_r.shape[0] + in_left
    start = np.empty(4)
    start[:3], start[3] = (on_left, r_l) if score_l >= score_r else (on_right, r_r)
    n_l, n_r = outline_l.shape[0], outline_r.shape[0]
    both = np.empty((n_l + n_r, 3))
    origins = np.zeros((n_l + n_r, 3))
    both[:n_l], both[n_l:] = outline_l, outline_r
    origins[n_l:, 0] = baseline_m
    sphere = joint_refine(start, both, origins, fx_px, inlier_px, iterations)
    position = sphere[:3].copy()
    right_centre = position - origin_r
    radii = np.array([math.sqrt(position[0] ** 2 + position[1] ** 2 + position[2] ** 2),
                      math.sqrt(right_centre[0] ** 2 + right_centre[1] ** 2
                                + right_centre[2] ** 2)]) * views[:, 3]
    return views, position, sphere[3], radii, True


@njit(cache=True)
def ransac_triples(n, draws, count):
    """``count`` triples of random indices below ``n`` (``n`` 0: none), those of three different
    indices kept, shape (T <= count, 3): each index drawn from the next of the uint32 ``draws``
    (held as int64) by Lemire's method, as NumPy's ``Generator.integers(0, n, (count, 3))``
    draws them from its bit generator's stream (tested equal), so that they need no
    round trip to Python. ``draws`` must hold over ``3 * count`` values; should the rare
    redraws of Lemire's method use up the rest, the last draw is kept."""
    out = np.empty((count if n > 0 else 0, 3), np.int64)
    if n <= 0:
        return out
    threshold = (4294967296 - n) % n
    k, kept, last = 0, 0, draws.shape[0] - 1
    for _ in range(count):
        for j in range(3):
            m = draws[min(k, last)] * n
            k += 1
            if (m & 0xFFFFFFFF) < n:
                while (m & 0xFFFFFFFF) < threshold and k <= last:
                    m = draws[k] * n
                    k += 1
            out[kept, j] = m >> 32
        if out[kept, 0] != out[kept, 1] and out[kept, 1] != out[kept, 2] and (
                out[kept, 0] != out[kept, 2]):
            kept += 1
    return out[:kept]


@njit(cache=True)
def two_points(sub):
    """The ``"two"`` points (:mod:`fruitloc.stereo._points`) of a bool mask (H, W) holding at
    least one True: the top pixel of its leftmost column and the bottom pixel of its rightmost
    column (2, 2)."""
    h, w = sub.shape
    first, last = w, -1
    for u in range(w):
        for v in range(h):
            if sub[v, u]:
                first, last = min(first, u), max(last, u)
                break
    out = np.empty((2, 2))
    out[0, 0], out[1, 0] = first, last
    for v in range(h):
        if sub[v, first]:
            out[0, 1] = v
            break
    for v in range(h - 1, -1, -1):
        if sub[v, last]:
            out[1, 1] = v
            break
    return out


@njit(cache=True)
def _any(sub):
    for v in range(sub.shape[0]):
        for u in range(sub.shape[1]):
            if sub[v, u]:
                return True
    return False


@njit(cache=True)
def _crop(mask, box, grow):
    """``mask`` inside the pixels covering ``box`` (x1, y1, x2, y2) grown by ``grow`` pixels,
    clipped to the image, and its top-left corner ``(x0, y0)``."""
    h, w = mask.shape
    x0, y0 = max(0, math.floor(box[0]) - grow), max(0, math.floor(box[1]) - grow)
    x1, y1 = min(w, math.ceil(box[2]) + grow), min(h, math.ceil(box[3]) + grow)
    return mask[y0:y1, x0:x1], x0, y0


@njit(cache=True)
def edge_points_in_box(mask, box):
    """:func:`edge_points` of the bool ``mask`` (H, W) inside ``box`` (x1, y1, x2, y2) grown by one
    pixel and clipped to the image (``_centre.edge_points``)."""
    sub, x0, y0 = _crop(mask, box, 1)
    return edge_points(sub, float(x0), float(y0))


@njit(cache=True, nogil=True)
def locate_pairs(left_masks, right_masks, left_idx, right_idx, left_boxes, right_boxes, hints,
                 rows, n_points, sphere, grey_l, grey_r, snap_reach_px, draws, n_triples,
                 fx_px, fy_px, cx_px, cy_px, baseline_m, inlier_px, min_points, clean_fraction,
                 score_points, anchor_range_px, anchor_step_px, coarse_step_px, iterations):
    """``_localize.localize_pairs``'s compiled part for the pairs ``rows``: the pair ``p``
    is left mask ``left_masks[left_idx[p]]`` in ``left_boxes[left_idx[p]]`` and right mask
    ``right_masks[right_idx[p]]`` in ``right_boxes[right_idx[p]]`` (boxes inside the image,
    checked by the caller). For each: the feature points of both views (``n_points`` 4:
    :func:`four_points`, 2: :func:`two_points`), and where ``sphere``, the views' edge points
    (:func:`edge_points`, inside the box grown by one pixel; :func:`snap_edges` onto
    ``grey_l`` / ``grey_r``, the views' grey images, unless empty) and their :func:`sphere_pair`
    with ``hints[p]`` as the disparity hint. Releases the interpreter lock, so that two
    threads can each take half of a pair's apples.

    Returns, one row per entry of ``rows``: ``points`` (R, 2, n_points, 2) ``(u, v)`` of the
    left and right view; ``empty`` (R, 2) bool, a view with no mask pixel in its box (its points
    NaN); ``n_edges`` (R, 2); and :func:`sphere_pair`'s ``views`` (R, 2, 7), ``position``
    (R, 3), ``joint_radius`` (R,), ``radii`` (R, 2) and ``ok`` (R,) (NaN / False unless
    ``sphere``).
    """
    n = rows.shape[0]
    points = np.full((n, 2, n_points, 2), np.nan)
    empty = np.zeros((n, 2), np.bool_)
    n_edges = np.zeros((n, 2), np.int64)
    views = np.full((n, 2, VIEW_COLUMNS), np.nan)
    position = np.full((n, 3), np.nan)
    joint_radius = np.full(n, np.nan)
    radii = np.full((n, 2), np.nan)
    ok = np.zeros(n, np.bool_)
    for r in range(n):
        p = rows[r]
        masks = (left_masks[left_idx[p]], right_masks[right_idx[p]])
        boxes = (left_boxes[left_idx[p]], right_boxes[right_idx[p]])
        for k in range(2):
            sub, x0, y0 = _crop(masks[k], boxes[k], 0)
            empty[r, k] = not _any(sub)
            if not empty[r, k]:
                found = four_points(sub) if n_points == 4 else two_points(sub)
                for i in range(n_points):
                    points[r, k, i, 0], points[r, k, i, 1] = found[i, 0] + x0, found[i, 1] + y0
        if not sphere or empty[r, 0] or empty[r, 1]:
            continue
        edges_l = snap_edges(edge_points_in_box(masks[0], boxes[0]), grey_l, snap_reach_px)
        edges_r = snap_edges(edge_points_in_box(masks[1], boxes[1]), grey_r, snap_reach_px)
        n_edges[r, 0], n_edges[r, 1] = edges_l.shape[0], edges_r.shape[0]
        fit = sphere_pair(edges_l, edges_r, draws, n_triples, fx_px, fy_px, cx_px, cy_px,
                          baseline_m, hints[p], inlier_px, min_points, clean_fraction,
                          score_points, anchor_range_px, anchor_step_px, coarse_step_px,
                          iterations)
        views[r], position[r], joint_radius[r], radii[r], ok[r] = fit
    return points, empty, n_edges, views, position, joint_radius, radii, ok
