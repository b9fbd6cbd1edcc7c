"""Sphere fits on exact and noisy caps of known spheres, as a depth camera sees them.

A *cap of half-angle theta* is the part of the sphere whose outward normal is within theta of
the direction from the sphere's centre to the camera (at the origin): theta = 180 deg is the
full sphere, 90 deg the hemisphere facing the camera, 30 deg the "60-degree cap" (it spans
60 deg at the centre). Points are spread uniformly over the cap's area; noise is depth noise,
along each point's ray from the camera.

Bounds on noisy fits come from the Cramer-Rao bound of the geometric fit: with residuals of
standard deviation sigma normal to the surface, the centre's covariance is
``sigma^2 (J^T J)^-1`` (J the residuals' Jacobian in (c, r) at the truth); its RMS is
computed per cloud by :func:`crb_centre_m`. Depth noise along the ray has a normal
component <= sigma, so the bound is conservative.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.rgbd._sphere import (APPLE_RADIUS_PRIOR_M, SphereFit, fit_sphere_lsq,
                                   fit_sphere_on_cone, fit_sphere_ransac)

CENTRE_M = np.array([0.05, -0.03, 0.6])
RADIUS_M = 0.04
DEPTH_SIGMA_M = 0.001  # a D4xx-class stereo depth camera at ~1 m
N_POINTS = 400  # an apple's cloud after a few-mm voxel grid
# A fit's centre error is within this many Cramer-Rao RMS errors (the RMS of a 3-D error;
# 4x leaves room for the tail over the seeds used and for the inlier band's truncation).
CRB_FACTOR = 4.0


def cap_points(n: int, half_angle_deg: float, centre_m=CENTRE_M, radius_m=RADIUS_M,
               rng: np.random.Generator | int = 0) -> np.ndarray:
    """``n`` points uniform over the cap of half-angle ``half_angle_deg`` facing the origin."""
    rng = np.random.default_rng(rng)
    centre_m = np.asarray(centre_m, float)
    axis = -centre_m / np.linalg.norm(centre_m)
    e1 = np.cross(axis, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    cos_polar = rng.uniform(np.cos(np.radians(half_angle_deg)), 1.0, n)  # uniform area
    azimuth = rng.uniform(0, 2 * np.pi, n)
    sin_polar = np.sqrt(1 - cos_polar**2)
    normal = (cos_polar[:, None] * axis + (sin_polar * np.cos(azimuth))[:, None] * e1
              + (sin_polar * np.sin(azimuth))[:, None] * e2)
    return centre_m + radius_m * normal


def with_depth_noise(points: np.ndarray, sigma_m: float, rng: np.random.Generator
                     ) -> np.ndarray:
    """Each point moved along its ray from the origin so that its depth z changes by
    N(0, sigma_m)."""
    return points * (1 + rng.normal(0, sigma_m, (len(points), 1)) / points[:, 2:3])


def crb_centre_m(points: np.ndarray, sigma_m: float, centre_m=CENTRE_M,
                 radius_m=RADIUS_M) -> float:
    """RMS centre error of an efficient geometric sphere fit (Cramer-Rao), metres."""
    d = points - centre_m
    jac = np.column_stack([-d / np.linalg.norm(d, axis=1, keepdims=True), -np.ones(len(d))])
    cov = np.linalg.inv(jac.T @ jac) * sigma_m**2
    return float(np.sqrt(np.trace(cov[:3, :3])))


def centre_error_m(fit: SphereFit, centre_m=CENTRE_M) -> float:
    return float(np.linalg.norm(fit.centre_m - centre_m))


@pytest.mark.parametrize("half_angle_deg", [180, 90, 30])
def test_exact_caps_are_fitted_exactly_by_both(half_angle_deg):
    points = cap_points(N_POINTS, half_angle_deg)
    for fit in (fit_sphere_lsq(points), fit_sphere_ransac(points)):
        assert fit, fit.reason
        assert centre_error_m(fit) < 1e-9  # rounding only
        assert fit.radius_m == pytest.approx(RADIUS_M, abs=1e-9)
        assert fit.rms_m < 1e-9 and fit.n_inliers == fit.n_points == N_POINTS


@pytest.mark.parametrize("half_angle_deg", [180, 90])
def test_noisy_full_sphere_and_hemisphere_within_the_bound(half_angle_deg):
    rng = np.random.default_rng(10)
    exact = cap_points(N_POINTS, half_angle_deg, rng=rng)
    points = with_depth_noise(exact, DEPTH_SIGMA_M, rng)
    bound = CRB_FACTOR * crb_centre_m(exact, DEPTH_SIGMA_M)  # 0.6 (180) - 0.9 mm (90)
    lsq, ransac = fit_sphere_lsq(points), fit_sphere_ransac(points)
    assert centre_error_m(lsq) < bound
    assert centre_error_m(ransac) < bound
    assert ransac.n_inliers > 0.98 * N_POINTS  # 3 mm band = 3 sigma
    # residual RMS: at most the true sphere's (a least-squares optimum on its inliers), and
    # not much less (4 parameters fitted to ~400 residuals, the 3-sigma band drops a few)
    true_rms = np.sqrt(np.mean((np.linalg.norm(points - CENTRE_M, axis=1) - RADIUS_M) ** 2))
    assert 0.9 * true_rms < ransac.rms_m <= true_rms


def test_noisy_60_degree_cap_ransac_with_prior_within_bound_lsq_degrades():
    # Measured (8 seeds): Cramer-Rao RMS 1.3 mm; RANSAC + prior 0.6-2.4 mm (median 0.8);
    # the paper's linear LSQ 10-12 mm (radius 29-31 mm for 40: the algebraic fit's bias
    # towards small radii on a small cap).
    ransac_err, lsq_err, lsq_radius, crb = [], [], [], []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        exact = cap_points(N_POINTS, 30, rng=rng)
        points = with_depth_noise(exact, DEPTH_SIGMA_M, rng)
        crb.append(crb_centre_m(exact, DEPTH_SIGMA_M))
        ransac, lsq = fit_sphere_ransac(points), fit_sphere_lsq(points)
        assert ransac and lsq
        ransac_err.append(centre_error_m(ransac))
        lsq_err.append(centre_error_m(lsq))
        lsq_radius.append(lsq.radius_m)
        assert APPLE_RADIUS_PRIOR_M[0] <= ransac.radius_m <= APPLE_RADIUS_PRIOR_M[1]
    ransac_err, lsq_err, crb = map(np.array, (ransac_err, lsq_err, crb))
    assert (ransac_err < CRB_FACTOR * crb).all()  # each within 4 CRB, about 5 mm
    assert np.median(ransac_err) < 1.0 * np.median(crb)
    # LSQ: every seed beyond the bound RANSAC meets, median over 3x RANSAC's
    assert (lsq_err > CRB_FACTOR * crb).all()
    assert np.median(lsq_err) > 3 * np.median(ransac_err)
    assert np.max(lsq_radius) < RADIUS_M - 0.005


def test_ransac_keeps_the_radius_inside_the_prior_on_a_noisier_cap():
    for seed in range(4):
        rng = np.random.default_rng(seed)
        points = with_depth_noise(cap_points(N_POINTS, 30, rng=rng), 0.002, rng)
        fit = fit_sphere_ransac(points)
        assert fit and APPLE_RADIUS_PRIOR_M[0] <= fit.radius_m <= APPLE_RADIUS_PRIOR_M[1]


def _far_points(n: int, rng: np.random.Generator) -> np.ndarray:
    """Points in a 30 cm box around the apple, at least 2 cm off its surface."""
    out = []
    while len(out) < n:
        q = CENTRE_M + rng.uniform(-0.15, 0.15, 3)
        if abs(np.linalg.norm(q - CENTRE_M) - RADIUS_M) > 0.02:
            out.append(q)
    return np.array(out)


@pytest.mark.parametrize("seed", [0, 1])
def test_ransac_recovers_the_sphere_among_20_percent_far_points_lsq_does_not(seed):
    # Measured: RANSAC 0.04-0.19 mm, LSQ 13-54 mm (radius 79-101 mm), seeds 0-3.
    rng = np.random.default_rng(seed)
    exact = cap_points(N_POINTS, 90, rng=rng)
    apple = with_depth_noise(exact, DEPTH_SIGMA_M, rng)
    points = np.vstack([apple, _far_points(N_POINTS // 4, rng)])  # 100 of 500: 20 %
    points = points[rng.permutation(len(points))]
    ransac, lsq = fit_sphere_ransac(points), fit_sphere_lsq(points)
    assert centre_error_m(ransac) < CRB_FACTOR * crb_centre_m(exact, DEPTH_SIGMA_M)
    assert 0.98 * N_POINTS < ransac.n_inliers <= N_POINTS + 5  # a far point may touch the band
    assert ransac.n_points == 500
    assert centre_error_m(lsq) > 0.01


def test_too_few_collinear_coplanar_or_empty_points_give_a_falsy_fit():
    t = np.linspace(0, 2 * np.pi, 13)[:-1]
    ring = CENTRE_M + RADIUS_M * np.column_stack([np.cos(t), np.sin(t), np.zeros(12)])
    line = CENTRE_M + np.outer(np.linspace(-0.04, 0.04, 20), [1.0, 2.0, 3.0])
    cases = {"3 points": cap_points(3, 90), "collinear": line, "coplanar": ring,
             "empty": np.empty((0, 3))}
    for name, points in cases.items():
        for fit in (fit_sphere_lsq(points), fit_sphere_ransac(points)):
            assert not fit, name
            assert fit.reason and np.isnan(fit.centre_m).all() and np.isnan(fit.radius_m)
            assert fit.n_inliers == 0 and fit.n_points == len(points)
    assert "need 4" in fit_sphere_lsq(cases["3 points"]).reason


def test_the_geometric_refit_takes_no_step_on_a_degenerate_cloud():
    # every point at one place: the Jacobian's rows are equal (rank 1), or zero at the centre
    from fruitloc.rgbd._sphere import _gauss_newton

    start = np.r_[CENTRE_M, RADIUS_M]
    for points in (np.tile(CENTRE_M + [RADIUS_M, 0, 0], (20, 1)), np.tile(CENTRE_M, (20, 1))):
        for free in (slice(0, 4), slice(0, 3)):
            assert np.array_equal(_gauss_newton(points, start, free), start)


def test_ransac_refuses_a_sphere_outside_the_prior():
    melon = cap_points(N_POINTS, 60, radius_m=0.08)
    fit = fit_sphere_ransac(melon)
    assert not fit and "radius" in fit.reason
    wide = fit_sphere_ransac(melon, radius_prior_m=(0.02, 0.1))
    assert wide and wide.radius_m == pytest.approx(0.08, abs=1e-9)


def test_ransac_is_deterministic_per_seed():
    rng = np.random.default_rng(7)
    points = np.vstack([with_depth_noise(cap_points(300, 60, rng=rng), 0.001, rng),
                        _far_points(60, rng)])
    a, b = fit_sphere_ransac(points, rng=3), fit_sphere_ransac(points, rng=3)
    np.testing.assert_array_equal(a.centre_m, b.centre_m)
    assert (a.radius_m, a.n_inliers) == (b.radius_m, b.n_inliers)
    c = fit_sphere_ransac(points, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(a.centre_m, c.centre_m)


def test_sphere_fit_is_frozen_and_reports_its_method():
    fit = fit_sphere_ransac(cap_points(50, 90))
    assert fit.method == "ransac" and fit_sphere_lsq(cap_points(50, 90)).method == "lsq"
    with pytest.raises(dataclasses.FrozenInstanceError):
        fit.radius_m = 1.0
    with pytest.raises(ValueError):
        fit.centre_m[0] = 1.0


@pytest.mark.parametrize("kwargs, match", [
    ({"radius_prior_m": (0.05, 0.02)}, "radius_prior_m"),
    ({"radius_prior_m": (0.0, 0.05)}, "radius_prior_m"),
    ({"radius_prior_m": (0.02,)}, "radius_prior_m"),
    ({"inlier_m": 0.0}, "inlier_m"),
    ({"iterations": 0}, "iterations"),
])
def test_ransac_rejects_bad_settings(kwargs, match):
    with pytest.raises(InputError, match=match):
        fit_sphere_ransac(cap_points(20, 90), **kwargs)


@pytest.mark.parametrize("points", [np.zeros((5, 2)), np.array([[0.0, 0, np.nan]] * 5),
                                    np.zeros(3)])
def test_fits_reject_bad_points(points):
    for fit in (fit_sphere_lsq, fit_sphere_ransac,
                lambda p: fit_sphere_on_cone(p, CENTRE_M, 0.05)):
        with pytest.raises(InputError):
            fit(points)


SIN_HALF_ANGLE = RADIUS_M / np.linalg.norm(CENTRE_M)  # the exact sphere's outline cone


@pytest.mark.parametrize("half_angle_deg", [15, 30, 90])
def test_on_cone_a_few_cap_points_place_the_sphere(half_angle_deg):
    """Inside its outline's cone a sphere has one free parameter, its distance: 12 noisy
    points of a cap, down to 15 degrees (where a free fit has no hold on the radius), place it."""
    rng = np.random.default_rng(3)
    points = with_depth_noise(cap_points(12, half_angle_deg, rng=rng), DEPTH_SIGMA_M, rng)
    fit = fit_sphere_on_cone(points, CENTRE_M, SIN_HALF_ANGLE)
    assert fit and fit.method == "silhouette" and fit.n_points == 12
    assert centre_error_m(fit) < 0.002 and abs(fit.radius_m - RADIUS_M) < 0.0002
    exact = fit_sphere_on_cone(cap_points(12, half_angle_deg), CENTRE_M, SIN_HALF_ANGLE)
    assert centre_error_m(exact) < 1e-9 and exact.n_inliers == 12 and exact.rms_m < 1e-9


def test_on_cone_a_few_stray_points_do_not_move_it():
    points = np.vstack([cap_points(30, 40), cap_points(8, 40) + [0, 0, 0.05]])  # a leaf behind
    fit = fit_sphere_on_cone(points, CENTRE_M, SIN_HALF_ANGLE)
    assert centre_error_m(fit) < 1e-9 and fit.n_inliers == 30


def test_on_cone_refuses_a_plane_and_a_radius_outside_the_prior():
    """A flat patch (a leaf) filling the cone is not on the sphere it would give; a cone
    whose sphere at those points is smaller than any apple is no apple's."""
    u, v = np.meshgrid(np.linspace(-0.03, 0.03, 9), np.linspace(-0.03, 0.03, 9))
    leaf = np.column_stack([u.ravel(), v.ravel(), np.full(u.size, CENTRE_M[2] - RADIUS_M)])
    leaf += CENTRE_M * [1, 1, 0]                  # a leaf touching the apple's front
    fit = fit_sphere_on_cone(leaf, CENTRE_M, SIN_HALF_ANGLE)
    assert not fit and "median residual" in fit.reason
    small = fit_sphere_on_cone(cap_points(20, 40), CENTRE_M, 0.01)
    assert not small and "outside" in small.reason
    assert not fit_sphere_on_cone(cap_points(3, 40), CENTRE_M, SIN_HALF_ANGLE)


@pytest.mark.parametrize("axis, sin_half_angle", [([0, 0, 0], 0.05), ([0, 0, 1], 0.0),
                                                  ([0, 0, 1], 1.0), ([np.nan, 0, 1], 0.05)])
def test_on_cone_rejects_a_bad_cone(axis, sin_half_angle):
    with pytest.raises(InputError):
        fit_sphere_on_cone(cap_points(20, 40), axis, sin_half_angle)
