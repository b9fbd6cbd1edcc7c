"""Sphere fits to an apple's point cloud: paper 004's linear least squares, and a robust one.

Paper 004 (2.3.3) takes the apple's centre as the centre of the sphere fitted to its cloud by
linear least squares (:func:`fit_sphere_lsq`). A depth camera sees only the front cap of an
apple, and on a cap that linear fit is ill-conditioned: moving the centre along the viewing
axis while changing the radius barely changes the residuals, and the algebraic residual
favours small radii: on a 60-degree cap, 1 mm of depth noise moves its centre by about a
centimetre and shrinks a 40 mm radius to 30 mm (tests/rgbd/test_sphere.py). Stray points (a
leaf, the background through a loose mask) pull it too. :func:`fit_sphere_ransac` (beyond
the paper) adds what keeps it sane: RANSAC on 4-point spheres that only accepts apple-sized
radii, then a geometric least-squares refit on the inliers with the radius held inside that
prior.

Points are ``(N, 3)`` float64 arrays in any Cartesian frame (the camera's, in practice),
metres; fits are returned in the same frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fruitloc.errors import expect
from fruitloc.rgbd._cloud import as_points

# A sphere has 4 parameters: fewer points cannot fix one.
MIN_POINTS = 4
# Apples are 40-110 mm across (fruitlets and small cider apples to the largest dessert apples),
# the same plausibility range as stereo's APPLE_RADIUS_RANGE_M.
APPLE_RADIUS_PRIOR_M = (0.020, 0.055)
# A point within this distance of the sphere's surface is an inlier. Not tuned yet: about
# 3 sigma of a D4xx-class stereo depth camera's noise at 0.5-1 m (~0.3-1 mm) plus the few
# millimetres by which an apple departs from a sphere.
INLIER_M = 0.003
# 4-point samples drawn: an all-inlier sample turns up with probability
# 1 - (1 - 0.5**4)**100 > 0.998 when half of the points are outliers (after the edge erosion
# and the outlier removal an apple's cloud has far fewer).
RANSAC_ITERATIONS = 100
# A 4-point sample whose linear system (in coordinates normalised to the cloud's spread)
# has |det| below this is degenerate (repeated or coplanar points): float64 rounding is
# ~1e-16, real samples of a 60-degree cap 2e-4 and more (0.1st percentile, measured).
DEGENERATE_DET = 1e-12
# The linear least-squares system (same normalisation) is rank-deficient (coplanar or
# collinear points) when its smallest singular value is below this share of its largest:
# rounding gives ~1e-16 there, a 60-degree cap 0.16, a hemisphere 0.5 (measured).
DEGENERATE_RCOND = 1e-10
# Inliers -> refit -> inliers at most this many times (the inliers settle after 1-2 refits
# on synthetic caps with 1 mm noise; not tuned yet).
REFIT_ROUNDS = 3
# Gauss-Newton steps of the geometric refinement, and the step below which it stops: it
# converges in 3-5 on synthetic caps with 1 mm noise; a cap on runaway cost, not tuned.
REFINE_STEPS = 10
REFINE_TOL_M = 1e-7
# RANSAC scores each hypothesis on at most this many evenly spread points (the inlier count
# of 256 points ranks hypotheses as all of an apple's 500-3000 do; a speed bound, not tuned).
SCORE_POINTS = 256
# Hypotheses scored against the points at once, to bound memory (chunk x N floats).
_SCORE_CHUNK = 1024


@dataclass(frozen=True)
class SphereFit:
    """A sphere fitted to a point cloud; falsy when the fit failed (``reason`` says why).

    ``centre_m`` (3,) and ``radius_m`` in the points' frame, metres (NaN when failed);
    ``rms_m`` the RMS of the geometric residuals ``| |p - c| - r |`` over the points the fit
    used (all of them for ``"lsq"``, the inliers for ``"ransac"``); ``n_inliers`` of
    ``n_points``; ``method`` ``"lsq"``, ``"ransac"`` or ``"silhouette"``
    (:func:`fit_sphere_on_cone`).
    """

    centre_m: np.ndarray
    radius_m: float
    rms_m: float
    n_inliers: int
    n_points: int
    method: str
    reason: str = ""

    def __post_init__(self) -> None:
        centre = np.array(self.centre_m, dtype=np.float64).reshape(3)
        centre.setflags(write=False)
        object.__setattr__(self, "centre_m", centre)

    def __bool__(self) -> bool:
        return not self.reason


def _failed(n_points: int, method: str, reason: str) -> SphereFit:
    return SphereFit(np.full(3, np.nan), math.nan, math.nan, 0, n_points, method, reason)


def _distances_m(points: np.ndarray, centre_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(p - c, |p - c|)`` for every point: (N, 3) and (N,), metres."""
    d = points - centre_m
    return d, np.sqrt(np.einsum("ij,ij->i", d, d))


def _residuals_m(points: np.ndarray, centre_m: np.ndarray, radius_m: float) -> np.ndarray:
    """Signed geometric residuals ``|p - c| - r`` (N,), metres (positive: outside)."""
    return _distances_m(points, centre_m)[1] - radius_m


def _rms(points: np.ndarray, centre_m: np.ndarray, radius_m: float) -> float:
    return float(np.sqrt(np.mean(_residuals_m(points, centre_m, radius_m) ** 2)))


def _normalisation(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The cloud's mean and RMS distance from it (1.0 for a single point): the linear systems
    are solved in ``(p - mean) / scale`` for conditioning. The algebraic residual
    ``|p|^2 - 2 p.c - (r^2 - |c|^2)`` is ``|p - c|^2 - r^2``, unchanged by a translation and
    scaled by ``scale^2``, so the solution is the same sphere."""
    mean = points.mean(axis=0)
    scale = float(np.sqrt(((points - mean) ** 2).sum(axis=1).mean()))
    return mean, scale if scale > 0 else 1.0


def _algebraic_sphere(points: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Paper 004's linear least-squares sphere ``(centre, radius)``, or None if degenerate."""
    mean, scale = _normalisation(points)
    q = (points - mean) / scale
    a = np.column_stack([2 * q, np.ones(len(q))])
    b = (q**2).sum(axis=1)
    s = np.linalg.svd(a, compute_uv=False)
    if s[-1] <= DEGENERATE_RCOND * s[0]:
        return None
    x = np.linalg.lstsq(a, b, rcond=None)[0]
    r2 = x[3] + x[:3] @ x[:3]  # x[3] = r^2 - |c|^2
    if not r2 > 0:
        return None
    return mean + scale * x[:3], scale * math.sqrt(r2)


def fit_sphere_lsq(points: np.ndarray) -> SphereFit:
    """Paper 004's sphere fit: linear least squares on the sphere equation (2.3.3).

    ``|p - c|^2 = r^2`` is linear in ``x = (c, r^2 - |c|^2)``: ``|p|^2 = 2 p.c + (r^2 - |c|^2)``.
    Each point ``p_i = (x_i, y_i, z_i)`` gives one row of ``A x = b``::

        A_i = [2 x_i, 2 y_i, 2 z_i, 1],    b_i = x_i^2 + y_i^2 + z_i^2

    solved in the least-squares sense (``numpy.linalg.lstsq``; in coordinates centred on the
    cloud's mean and scaled by its spread, which is the same problem, better conditioned);
    ``r = sqrt(x_3 + |c|^2)``. It minimises the algebraic residuals ``|p - c|^2 - r^2``,
    not the distances to the surface: exact on exact points, but on a small cap of a noisy
    sphere it is ill-conditioned and biased towards small radii (see
    :func:`fit_sphere_ransac`).

    Parameters
    ----------
    points : ndarray of shape (N, 3), metres.

    Returns
    -------
    :class:`SphereFit` with ``method="lsq"``, ``n_inliers = n_points = N`` and ``rms_m`` over all
    points; falsy when N < 4, the points are coplanar or collinear (no unique sphere), or
    the solution is no real sphere (``r^2 <= 0``).

    >>> t = np.linspace(0, 2 * np.pi, 9)[:-1]
    >>> ring = np.column_stack([np.cos(t), np.sin(t), np.zeros(8)])
    >>> fit = fit_sphere_lsq(np.vstack([ring, [[0, 0, 1], [0, 0, -1]]]) * 0.04 + [0, 0, 0.5])
    >>> (np.round(fit.centre_m, 6) + 0.0).tolist(), round(fit.radius_m, 6)
    ([0.0, 0.0, 0.5], 0.04)
    >>> bool(fit_sphere_lsq(ring))  # one circle: coplanar
    False
    """
    pts = as_points(points)
    n = len(pts)
    if n < MIN_POINTS:
        return _failed(n, "lsq", f"{n} points, need {MIN_POINTS}")
    sphere = _algebraic_sphere(pts)
    if sphere is None:
        return _failed(n, "lsq", "degenerate points (coplanar or collinear): no unique sphere")
    centre, radius = sphere
    return SphereFit(centre, radius, _rms(pts, centre, radius), n, n, "lsq")


def _four_point_spheres(samples: np.ndarray) -> np.ndarray:
    """The spheres through each of the (T, 4, 3) point quadruples, (T, 4) ``(cx, cy, cz, r)``,
    rows NaN where the quadruple is degenerate (:data:`DEGENERATE_DET`) or gives no real
    sphere. The same linear system as :func:`fit_sphere_lsq`, square."""
    a = np.concatenate([2 * samples, np.ones(samples.shape[:2] + (1,))], axis=2)
    b = (samples**2).sum(axis=2)
    out = np.full((len(samples), 4), np.nan)
    ok = np.abs(np.linalg.det(a)) > DEGENERATE_DET
    if ok.any():
        x = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
        r2 = x[:, 3] + (x[:, :3] ** 2).sum(axis=1)
        with np.errstate(invalid="ignore"):
            out[ok] = np.column_stack([x[:, :3], np.sqrt(np.where(r2 > 0, r2, np.nan))])
    return out


def _best_hypothesis(points: np.ndarray, spheres: np.ndarray, inlier_m: float) -> int:
    """Index of the sphere (rows ``(cx, cy, cz, r)``) with the most points within ``inlier_m``
    of its surface; ties go to the smaller sum of the inliers' squared residuals. At most
    :data:`SCORE_POINTS` evenly spread points are scored."""
    if len(points) > SCORE_POINTS:
        points = points[np.linspace(0, len(points) - 1, SCORE_POINTS).astype(np.int64)]
    # |p - c|^2 = |p|^2 - 2 p.c + |c|^2 for every (sphere, point) at once, from the points'
    # mean (cancels most of the rounding of the expansion: a 1e-16 relative error of a
    # 0.1 m^2 term is 1e-8 mm in the residual)
    mean = points.mean(axis=0)
    p = points - mean
    p2 = (p * p).sum(axis=1)[None]
    counts = np.empty(len(spheres), np.int64)
    cost = np.empty(len(spheres))
    for start in range(0, len(spheres), _SCORE_CHUNK):
        s = spheres[start:start + _SCORE_CHUNK]
        c = s[:, :3] - mean
        d2 = p2 - 2.0 * (c @ p.T) + (c * c).sum(axis=1)[:, None]
        res = np.abs(np.sqrt(np.maximum(d2, 0.0)) - s[:, 3:4])
        inlier = res <= inlier_m
        counts[start:start + len(s)] = inlier.sum(axis=1)
        cost[start:start + len(s)] = np.where(inlier, res * res, 0.0).sum(axis=1)
    best = np.flatnonzero(counts == counts.max())
    return int(best[np.argmin(cost[best])])


def _gauss_newton(points: np.ndarray, x: np.ndarray, free: slice) -> np.ndarray:
    """Gauss-Newton steps on ``sum (|p - c| - r)^2`` over the parameters ``x[free]`` of
    ``x = (cx, cy, cz, r)`` (the rest held), at most :data:`REFINE_STEPS`."""
    jac = np.empty((len(points), 4))
    jac[:, 3] = -1.0
    for _ in range(REFINE_STEPS):
        d, dist = _distances_m(points, x[:3])
        np.divide(d, -np.maximum(dist, 1e-12)[:, None], out=jac[:, :3])
        j = jac[:, free]
        normal = j.T @ j
        # a degenerate cloud gives no step to trust: condition number (of the symmetric
        # normal matrix, its eigenvalues' ratio) above 1e12
        eig = np.linalg.eigvalsh(normal)
        if not eig[0] > 1e-12 * eig[-1]:
            break
        step = np.linalg.solve(normal, j.T @ (x[3] - dist))
        x = x.copy()
        x[free] += step
        if np.abs(step).max() < REFINE_TOL_M:
            break
    return x


def _refine(points: np.ndarray, centre_m: np.ndarray, radius_m: float,
            radius_prior_m: tuple[float, float]) -> tuple[np.ndarray, float]:
    """Geometric least squares: minimise ``sum (|p - c| - r)^2`` over ``(c, r)`` with ``r`` in
    ``radius_prior_m``, from ``(centre_m, radius_m)``: Gauss-Newton on all four, and where the
    free optimum's radius lies outside the prior, on the centre alone with the radius on the
    bound (the best sphere of that radius: the bounded problem's solution, the error being
    convex enough in ``r`` near a good start)."""
    lo, hi = radius_prior_m
    x = _gauss_newton(points, np.r_[centre_m, min(max(radius_m, lo), hi)], slice(0, 4))
    if not (lo <= x[3] <= hi) or not np.isfinite(x).all():
        x = _gauss_newton(points, np.r_[centre_m, min(max(x[3] if np.isfinite(x[3]) else
                                                           radius_m, lo), hi)], slice(0, 3))
    return x[:3], float(x[3])


def _check_prior(radius_prior_m) -> tuple[float, float]:
    prior = tuple(np.asarray(radius_prior_m, dtype=np.float64).ravel().tolist())
    expect(len(prior) == 2 and all(math.isfinite(v) for v in prior)
           and 0 < prior[0] < prior[1], "radius_prior_m (min, max) with 0 < min < max, metres",
           repr(radius_prior_m))
    return prior


def fit_sphere_ransac(points: np.ndarray,
                      radius_prior_m: tuple[float, float] = APPLE_RADIUS_PRIOR_M,
                      inlier_m: float = INLIER_M, iterations: int = RANSAC_ITERATIONS,
                      rng: np.random.Generator | int | None = 0) -> SphereFit:
    """A robust sphere fit for an apple's front cap: RANSAC with a radius prior, then a
    bounded geometric refit on the inliers (beyond paper 004, which fits :func:`fit_sphere_lsq`).

    1. ``iterations`` random samples of 4 points (indices drawn from ``rng``, with
       replacement) each give the sphere through them (the 4x4 case of
       :func:`fit_sphere_lsq`'s system). Degenerate samples (a repeated point, four coplanar
       points) and spheres whose radius lies outside ``radius_prior_m`` are rejected.
    2. Each remaining sphere scores the points within ``inlier_m`` of its surface
       (``| |p - c| - r | <= inlier_m``); the most inliers wins, ties to the smaller sum of their
       squared residuals.
    3. Refit on the inliers by geometric least squares (``sum (|p - c| - r)^2``, a few
       Gauss-Newton steps of scipy's bounded trust-region solver) with the radius **bounded to
       the prior**: on a cap the free fit can trade radius for depth, the bound stops it
       where the radius stops being an apple's. Then the inliers of the refit, and refit
       again, until they no longer change (at most :data:`REFIT_ROUNDS` times).

    Parameters
    ----------
    points : ndarray of shape (N, 3), metres.
    radius_prior_m : (min, max) radius, metres; default :data:`APPLE_RADIUS_PRIOR_M`.
    inlier_m : float > 0, metres; default :data:`INLIER_M`.
    iterations : int >= 1, 4-point samples; default :data:`RANSAC_ITERATIONS`.
    rng : numpy Generator, seed or None; the same seed gives the same fit.

    Returns
    -------
    :class:`SphereFit` with ``method="ransac"``, ``radius_m`` inside the prior, ``rms_m`` and
    ``n_inliers`` over the final inliers; falsy when N < 4, no sample gives an apple-sized
    sphere, or the refit keeps fewer than 4 inliers.

    >>> rng = np.random.default_rng(1)
    >>> d = rng.normal(size=(300, 3)); d /= np.linalg.norm(d, axis=1, keepdims=True)
    >>> fit = fit_sphere_ransac(np.vstack([[0, 0, 0.5] + 0.04 * d, rng.uniform(-1, 1, (50, 3))]))
    >>> (np.round(fit.centre_m, 6) + 0.0).tolist(), round(fit.radius_m, 6), fit.n_inliers
    ([0.0, 0.0, 0.5], 0.04, 300)
    """
    pts = as_points(points)
    prior = _check_prior(radius_prior_m)
    expect(isinstance(inlier_m, (int, float, np.integer, np.floating))
           and math.isfinite(inlier_m) and inlier_m > 0, "inlier_m a finite number > 0, metres",
           repr(inlier_m))
    expect(isinstance(iterations, (int, np.integer)) and not isinstance(iterations, bool)
           and iterations >= 1, "iterations an integer >= 1", repr(iterations))
    n = len(pts)
    if n < MIN_POINTS:
        return _failed(n, "ransac", f"{n} points, need {MIN_POINTS}")
    gen = np.random.default_rng(rng)
    samples = gen.integers(0, n, size=(int(iterations), MIN_POINTS))
    mean, scale = _normalisation(pts)
    spheres = _four_point_spheres((pts[samples] - mean) / scale)
    spheres[:, :3] = mean + scale * spheres[:, :3]
    spheres[:, 3] *= scale
    with np.errstate(invalid="ignore"):
        spheres = spheres[(spheres[:, 3] >= prior[0]) & (spheres[:, 3] <= prior[1])]
    if not len(spheres):
        return _failed(n, "ransac", f"no 4-point sample gives a sphere of radius "
                       f"{prior[0] * 1e3:.0f}-{prior[1] * 1e3:.0f} mm")
    best = spheres[_best_hypothesis(pts, spheres, inlier_m)]
    centre, radius = best[:3], float(best[3])
    inliers = np.abs(_residuals_m(pts, centre, radius)) <= inlier_m
    for _ in range(REFIT_ROUNDS):
        if inliers.sum() < MIN_POINTS:
            break
        centre, radius = _refine(pts[inliers], centre, radius, prior)
        refitted = np.abs(_residuals_m(pts, centre, radius)) <= inlier_m
        if np.array_equal(refitted, inliers):
            break
        inliers = refitted
    n_in = int(inliers.sum())
    if n_in < MIN_POINTS:
        return _failed(n, "ransac", f"{n_in} inliers after the refit, need {MIN_POINTS}")
    return SphereFit(centre, radius, _rms(pts[inliers], centre, radius), n_in, n, "ransac")


def fit_sphere_on_cone(points: np.ndarray, axis: np.ndarray, sin_half_angle: float,
                      radius_prior_m: tuple[float, float] = APPLE_RADIUS_PRIOR_M,
                      inlier_m: float = INLIER_M) -> SphereFit:
    """The sphere inside a silhouette's cone that the points lie on (beyond paper 004): for an
    apple with depth on a few of its pixels, where a free fit sees too little of its cap.

    A sphere seen from the camera's centre fills the cone of its outline, so its centre is
    ``D * axis`` and its radius ``D * sin_half_angle`` for some distance ``D``. Each point
    ``p`` gives its own ``D``, the larger root of ``|p - D a|^2 = (D s)^2`` (the point on the
    sphere's near side); the fit takes their median, so a few stray points do not move it.

    points : (N, 3) metres, in the frame of the cone's apex (the camera's).
    axis : (3,) the cone's axis (normalised here), pointing away from the camera.
    sin_half_angle : sine of the cone's half-angle, in (0, 1).

    Returns a :class:`SphereFit` with ``method="silhouette"``, ``n_inliers`` the points
    within ``inlier_m`` of its surface and ``rms_m`` over them; falsy when there are fewer
    than :data:`MIN_POINTS` points, the radius lies outside ``radius_prior_m``, or the
    points' median distance to the surface exceeds ``inlier_m`` (they are not on that
    sphere: a leaf, or the wrong cone).

    >>> c, r = np.array([0.01, 0.0, 0.5]), 0.04
    >>> d = np.random.default_rng(0).normal(size=(50, 3)); d /= np.linalg.norm(d, axis=1)[:, None]
    >>> front = c + r * d[d[:, 2] < -0.5]                       # a cap facing the camera
    >>> fit = fit_sphere_on_cone(front, c, r / np.linalg.norm(c))
    >>> (np.round(fit.centre_m, 6) + 0.0).tolist(), round(fit.radius_m, 6)
    ([0.01, 0.0, 0.5], 0.04)
    """
    pts = as_points(points)
    prior = _check_prior(radius_prior_m)
    a = np.asarray(axis, np.float64).reshape(3)
    expect(np.isfinite(a).all() and np.linalg.norm(a) > 0, "a finite, non-zero axis", a)
    s = float(sin_half_angle)
    expect(0 < s < 1, "sin_half_angle in (0, 1)", sin_half_angle)
    n = len(pts)
    if n < MIN_POINTS:
        return _failed(n, "silhouette", f"{n} points, need {MIN_POINTS}")
    a = a / np.linalg.norm(a)
    cos2 = 1.0 - s * s
    pa = pts @ a
    root = np.sqrt(np.clip(pa * pa - cos2 * np.einsum("ij,ij->i", pts, pts), 0.0, None))
    distance = float(np.median((pa + root) / cos2))
    centre, radius = distance * a, distance * s
    if not prior[0] <= radius <= prior[1]:
        return _failed(n, "silhouette", f"radius {radius * 1e3:.0f} mm outside "
                       f"{prior[0] * 1e3:.0f}-{prior[1] * 1e3:.0f} mm")
    residuals = np.abs(_residuals_m(pts, centre, radius))
    if float(np.median(residuals)) > inlier_m:
        return _failed(n, "silhouette", f"median residual {np.median(residuals) * 1e3:.1f} mm "
                       f"above {inlier_m * 1e3:.1f} mm")
    inliers = residuals <= inlier_m
    return SphereFit(centre, radius, _rms(pts[inliers], centre, radius), int(inliers.sum()), n,
                     "silhouette")


__all__ = ["APPLE_RADIUS_PRIOR_M", "INLIER_M", "RANSAC_ITERATIONS", "SphereFit",
           "fit_sphere_lsq", "fit_sphere_on_cone", "fit_sphere_ransac"]
