"""How far off a stereo centre may be: a position covariance per apple and a confidence.

A sphere centre's error comes from its two outlines: depth is their disparity, so a
disparity error of ``d`` px moves the centre ``z^2 d / (f B)`` along the ray, and an outline
error of ``d`` px moves it ``z d / f`` across. How many pixels the outlines are off is not
known, but two numbers of the fit say how much of them it could trust
(:func:`fruitloc.stereo._fit_kernels.sphere_pair`): each view's share of outline points on
its cone (occluders and a bad mask lower it) and the number of outline points (more average
the noise). So, with ``g = (1 - min inlier share + C) / sqrt(min outline points)``:

    sigma_ray = K_RAY * g * z^2 / (f B),   sigma_across = K_ACROSS * g * z / f

(metres), a covariance with those along the ray from the left camera and across it. ``K_RAY``
and ``K_ACROSS`` were fitted on the stereo development set (their ratio from the medians of the
errors along and across the ray, their scale so that 95 % of the true centres lie inside the
95 % ellipsoid; docs/tuning.md). A fit without those numbers (the papers' point methods)
gets :data:`G_UNKNOWN`, a poor fit's ``g``.

``confidence`` is the probability, under that covariance, that the true centre lies within
:data:`CONFIDENCE_RADIUS_M` of the reported one (a picking tolerance).
"""

from __future__ import annotations

import math

import numpy as np

#: Added to the outlier share so that a fit with every point on its cone still has an error.
C_INLIER = 0.1
#: Fitted on the stereo development set (docs/tuning.md): the ratio from the medians of the
#: squared errors along and across the ray, the scale for 95 % coverage of the 95 % ellipsoid.
K_RAY = 33.7
K_ACROSS = 26.7
#: ``g`` of a fit that gives no inlier share (the 90th percentile of the development set's).
G_UNKNOWN = 0.0387
#: ``confidence``: the probability that the true centre is within this of the reported one.
CONFIDENCE_RADIUS_M = 0.005
CONFIDENCE_SAMPLES = 8192
_SAMPLES = np.random.default_rng(0).standard_normal((CONFIDENCE_SAMPLES, 3))


def fit_spread(inlier_fractions, n_edges) -> float:
    """``g`` of the module docstring from the two views' inlier shares and outline points;
    :data:`G_UNKNOWN` where they are missing (NaN)."""
    inl = float(np.min(inlier_fractions))
    n = float(np.min(n_edges))
    if not (math.isfinite(inl) and n >= 1):
        return G_UNKNOWN
    return (1.0 - inl + C_INLIER) / math.sqrt(n)


def position_covariance_m2(position_m, fx_px: float, baseline_m: float, g: float) -> np.ndarray:
    """The 3x3 covariance (m^2) of a centre at ``position_m`` (left camera frame), of spread
    ``g``: ``sigma_ray`` along the ray from the camera, ``sigma_across`` on the plane across."""
    p = np.asarray(position_m, dtype=np.float64)
    z = float(p[2])
    if not (np.isfinite(p).all() and z > 0):
        return np.full((3, 3), np.nan)
    ray = p / np.linalg.norm(p)
    s_ray = K_RAY * g * z * z / (fx_px * baseline_m)
    s_across = K_ACROSS * g * z / fx_px
    outer = np.outer(ray, ray)
    return s_ray ** 2 * outer + s_across ** 2 * (np.eye(3) - outer)


def confidence(cov_m2) -> float:
    """P(|error| <= :data:`CONFIDENCE_RADIUS_M`) for a zero-mean Gaussian error of covariance
    ``cov_m2`` (from :data:`CONFIDENCE_SAMPLES` fixed normal samples: within 0.01 of the exact
    value, and the same for the same covariance); NaN for a NaN covariance."""
    c = np.asarray(cov_m2, dtype=np.float64)
    if not np.isfinite(c).all():
        return math.nan
    w, v = np.linalg.eigh(c)
    x = (_SAMPLES * np.sqrt(np.maximum(w, 0.0))) @ v.T
    return float(np.mean(np.einsum("ij,ij->i", x, x) <= CONFIDENCE_RADIUS_M ** 2))


__all__ = ["CONFIDENCE_RADIUS_M", "K_ACROSS", "K_RAY", "confidence", "fit_spread",
           "position_covariance_m2"]
