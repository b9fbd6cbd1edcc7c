"""How far off a stereo centre may be: a position covariance per apple and a confidence.

A sphere centre's error comes from its two outlines: depth is their disparity, so a
disparity error of ``d`` px moves the centre ``z^2 d / (f B)`` along the ray, and an outline
error of ``d`` px moves it ``z d / f`` across. How many pixels the outlines are off is not
known, but the fit and the image say how much of them it could trust
(:func:`fruitloc.stereo._fit_kernels.sphere_pair`): each view's share of outline points on
its cone (occluders and a bad mask lower it), the number of outline points (more average the
noise), the inliers' RMS distance to the cone (the outline's own noise) and how bright the
scene is (in a dark scene, a flash at night, an apple's limb fades into the background and
the outline errs the most). So, with

    g = (1 - min inlier share + C) / sqrt(min outline points)
        * (max(max inlier RMS, MIN_RMS_PX) / RMS_REF_PX)
        * (GREY_REF / max(mean grey of the left view, MIN_GREY)),

    sigma_ray = K_RAY * g * z^2 / (f B),   sigma_across = K_ACROSS * g * z / f

(metres), a covariance with those along the ray from the left camera and across it. ``K_RAY``
and ``K_ACROSS`` were fitted on the stereo development sets (their ratio from the medians of
the errors along and across the ray, their scale so that 95 % of the true centres lie inside
the 95 % ellipsoid; docs/tuning.md). A fit without those numbers (the papers' point methods)
gets :data:`G_UNKNOWN`, a poor fit's ``g``; a term that is missing (no image given, no RMS)
is taken at its reference.

``confidence`` is the probability, under that covariance, that the true centre lies within
:data:`CONFIDENCE_RADIUS_M` of the reported one (a picking tolerance).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

#: Added to the outlier share so that a fit with every point on its cone still has an error.
C_INLIER = 0.1
#: The references of the RMS and brightness terms: the development apples' medians, so that
#: ``g`` keeps its scale (docs/tuning.md).
RMS_REF_PX = 0.4
GREY_REF = 0.27
#: The darkest scene the brightness term counts (a black frame would give no bound); a safety
#: floor, not tuned: 5 of the 160 development views are darker (the darkest 0.035).
MIN_GREY = 0.05
#: The least outline noise the RMS term counts: a pixel grid's rounding, 1/sqrt(12) px (a
#: short clean arc can fit its cone better than the pixels it came from allow).
MIN_RMS_PX = 1 / math.sqrt(12)
#: Fitted on the stereo development sets (docs/tuning.md): the ratio from the medians of the
#: squared errors along and across the ray, the scale for 95 % coverage of the 95 % ellipsoid.
K_RAY = 19.3
K_ACROSS = 13.2
#: ``g`` of a fit that gives no inlier share (the 90th percentile of the development sets').
G_UNKNOWN = 0.0921
#: ``confidence``: the probability that the true centre is within this of the reported one.
CONFIDENCE_RADIUS_M = 0.005
CONFIDENCE_SAMPLES = 8192
_SAMPLES = np.random.default_rng(0).standard_normal((CONFIDENCE_SAMPLES, 3))


def fit_spread(inlier_fractions, n_edges, inlier_rms_px=None, grey: float | None = None) -> float:
    """``g`` of the module docstring from the two views' inlier shares, outline points and
    inlier RMS (pixels) and the left view's mean grey level (0-1); :data:`G_UNKNOWN` where the
    shares or points are missing (NaN), a missing RMS or grey level at its reference.

    >>> fit_spread([0.9, 0.8], [400, 300]) < fit_spread([0.9, 0.8], [400, 300], [0.4, 0.8])
    True
    >>> fit_spread([0.9, 0.8], [400, 300], grey=0.1) > fit_spread([0.9, 0.8], [400, 300])
    True
    """
    inl = float(np.min(inlier_fractions))
    n = float(np.min(n_edges))
    if not (math.isfinite(inl) and n >= 1):
        return G_UNKNOWN
    rms = math.nan if inlier_rms_px is None else float(np.max(inlier_rms_px))
    rms_term = max(rms, MIN_RMS_PX) / RMS_REF_PX if math.isfinite(rms) else 1.0
    grey_term = 1.0 if grey is None else GREY_REF / max(float(grey), MIN_GREY)
    return (1.0 - inl + C_INLIER) / math.sqrt(n) * rms_term * grey_term


def mean_grey(image_bgr: np.ndarray) -> float:
    """The mean grey level (0-1, ``cv2.COLOR_BGR2GRAY``'s ITU-R BT.601 weights) of a uint8 BGR
    image: its channel means (``cv2.mean``) converted, which is the grey image's mean without
    making the grey copy (the conversion is linear).

    >>> round(mean_grey(np.full((4, 4, 3), (0, 0, 255), np.uint8)), 3)
    0.299
    """
    means_bgr = np.float32([[cv2.mean(image_bgr)[:3]]])
    return float(cv2.cvtColor(means_bgr, cv2.COLOR_BGR2GRAY)[0, 0]) / 255.0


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


__all__ = ["CONFIDENCE_RADIUS_M", "K_ACROSS", "K_RAY", "confidence", "fit_spread", "mean_grey",
           "position_covariance_m2"]
