"""Paper 003's training-free segmenter: enhanced K-means on colour, then each region judged by
colour, texture and shape (Eq. 4).

Steps, with the choices fruitloc makes where the paper is vague (its supplementary equations
are not in its text):

1. Gaussian (5x5) then median (5 px) filtering (Supp. Eq. 2), at the work resolution
   (:data:`WORK_SCALE`, at most :data:`WORK_SIDE_PX` on the long side).
2. HSI: ``H`` by Eq. 1, as ``atan2`` so that it covers the whole circle; ``S = 1 - min / I``;
   ``I`` the mean of R, G, B (0-1).
3. Each pixel's features ``F = (S cos H, S sin H, I)`` (hue on the circle, weighted by
   saturation so that grey pixels have none), scaled by Eq. 3's weights
   (:data:`FEATURE_WEIGHTS`): the weighted distance is then the Euclidean one.
4. Adaptive initial centres (Eq. 2): each pixel's homogeneity, the sum over its 8 neighbours
   of ``1 / (||F(i) - F(j)|| + eps)``; the centres are the most homogeneous pixels, each at
   least :data:`MIN_CENTRE_DISTANCE` from those taken.
5. K-means (Lloyd: the within-cluster variance falls at each step; the paper's text cites its
   Eq. 5 for it, a slip) with :data:`N_CLUSTERS` clusters until almost no pixel changes
   cluster. The paper does not give K; 8, since with 4 a green apple shares its cluster with
   the leaves around it (docs/tuning.md).
6. Each cluster's mask opened and closed (Supp. Eq. 3), its connected regions (Supp. Eq. 4).
7. Each region's score ``T = a1 H + a2 GLCM + a3 Shape`` (Eq. 4), each term in [0, 1]:
   ``H`` the mean over its pixels of the apple-vs-background colour probability (a mixture of
   Gaussians in ``F`` for each class, fitted on training tiles), ``GLCM`` the
   homogeneity of its grey levels (:func:`glcm_props`, on the grey image before the
   filtering of step 1, which would smooth the texture away: apple skin is smooth, leaves are
   veined and edged), ``Shape`` its circularity x solidity x axis ratio (a leaf is round
   enough and solid, but elongated). Regions with ``T`` above
   the threshold are apples; their union is split into instances as the colour rules' masks
   are (:func:`fruitloc.segmentation.split_instances`).

The colour Gaussians, ``a1-a3`` and the threshold come from ``models/kmeans_003.json``, fitted
by ``bench/kmeans_fit.py`` on the ``train.txt`` tiles of applebbch81 (red) and applebbch76
(green) and on rendered views of every variety (seeds of their own, neither the stereo
benchmark's nor its development set's) only (docs/tuning.md); nothing is tuned on
``val.txt``.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import cv2
import numpy as np

from fruitloc.errors import ModelError, expect
from fruitloc.segmentation._color import check_image_bgr

PARAMS_PATH = Path(__file__).resolve().parent.parent / "models" / "kmeans_003.json"
#: Clustering runs at half resolution, at most WORK_SIDE_PX on the long side (the mask is
#: scaled back up): the 640 px tiles the weights were fitted on at 320; a 1280x960 view at
#: 640, which on the stereo development set found more apples than 320 or 960 (docs/tuning.md).
WORK_SCALE = 0.5
WORK_SIDE_PX = 640
N_CLUSTERS = 8
#: Eq. 3's w_m for (S cos H, S sin H, I): hue counts twice intensity (shading on a round
#: apple changes I across it, not its hue).
FEATURE_WEIGHTS = (1.0, 1.0, 0.5)
#: Initial centres at least this far apart in F (a choice, not measured: about a twelfth of
#: the distance between saturated red and saturated green, 1.73).
MIN_CENTRE_DISTANCE = 0.15
MAX_ITERATIONS = 20
#: K-means stops when fewer labels than this share change in a step.
STABLE_FRACTION = 1e-3
#: The clustering itself runs on every CLUSTER_STEP-th pixel in each direction; every pixel
#: then goes to its nearest centre.
CLUSTER_STEP = 2
#: Regions smaller than this share of the work image are not scored: fragments, not apples
#: (the smallest labelled applebbch81 apple, about 15 px across at the work resolution, is
#: 1.7e-3 of it).
MIN_REGION_FRACTION = 1e-3
GLCM_LEVELS = 16
# GLCM offsets: distance 1 at 0, 45, 90 and 135 degrees (skimage's angles, averaged).
GLCM_ANGLES = (0.0, np.pi / 4, np.pi / 2, 3 * np.pi / 4)


# ----------------------------------------------------------------------------- features
def hsi_features(image_bgr: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 ``(S cos H, S sin H, I)`` of a BGR uint8 image (steps 2-3, unweighted)."""
    bgr = image_bgr.astype(np.float32) / 255.0
    b, g, r = bgr[..., 0], bgr[..., 1], bgr[..., 2]
    hue = np.arctan2(np.sqrt(3.0) * (g - b), 2 * r - g - b)          # Eq. 1, whole circle
    intensity = (r + g + b) / 3
    sat = 1 - np.divide(np.minimum(np.minimum(r, g), b), intensity,
                        out=np.ones_like(intensity), where=intensity > 1e-6)
    return np.stack([sat * np.cos(hue), sat * np.sin(hue), intensity], axis=-1)


def initial_centres(features: np.ndarray, k: int = N_CLUSTERS,
                    min_distance: float = MIN_CENTRE_DISTANCE) -> np.ndarray:
    """Eq. 2: the ``k`` most homogeneous pixels' features (sum of inverse distances to the 8
    neighbours), each at least ``min_distance`` from the centres already taken (fewer where
    the image has fewer distinct colours). ``features`` (H, W, C) -> (k', C)."""
    h, w, c = features.shape
    pad = np.pad(features, ((1, 1), (1, 1), (0, 0)), mode="edge")
    score = np.zeros((h, w), np.float32)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                nb = pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
                score += 1.0 / (np.linalg.norm(features - nb, axis=-1) + 1e-3)
    # greedy in order of homogeneity: take the first pixel left, drop those near it
    left = features.reshape(-1, c)[np.argsort(-score.ravel(), kind="stable")]
    centres: list[np.ndarray] = []
    while len(left) and len(centres) < k:
        centres.append(left[0])
        left = left[np.linalg.norm(left - left[0], axis=1) >= min_distance]
    return np.array(centres, np.float32)


def kmeans(features: np.ndarray, centres: np.ndarray, max_iterations: int = MAX_ITERATIONS
           ) -> tuple[np.ndarray, np.ndarray]:
    """Lloyd's K-means on (N, C) ``features`` from ``centres`` (K, C): ``(labels (N,), centres)``
    once at most :data:`STABLE_FRACTION` of the labels change (or after ``max_iterations``).
    An emptied cluster keeps its centre."""
    x = np.asarray(features, np.float64)
    centres = np.array(centres, np.float64)
    k = len(centres)
    labels = None
    for _ in range(max_iterations):
        # |x - c|^2 = |x|^2 - 2 x.c + |c|^2; |x|^2 does not change the argmin
        new = np.argmin((centres ** 2).sum(axis=1) - 2 * x @ centres.T, axis=1)
        if labels is not None and np.count_nonzero(new != labels) <= STABLE_FRACTION * len(x):
            labels = new
            break
        labels = new
        counts = np.bincount(labels, minlength=k)
        for c in range(x.shape[1]):
            sums = np.bincount(labels, weights=x[:, c], minlength=k)
            centres[:, c] = np.where(counts > 0, sums / np.maximum(counts, 1), centres[:, c])
    return labels, centres.astype(np.float32)


# ----------------------------------------------------------------------------- GLCM
def glcm(levels_img: np.ndarray, mask: np.ndarray | None = None, levels: int = GLCM_LEVELS,
         angles=GLCM_ANGLES, distance: int = 1) -> np.ndarray:
    """The symmetric, normalised grey-level co-occurrence matrices (levels, levels, 1, A) of an
    integer image in [0, levels), over the pixel pairs with both pixels in ``mask`` (all where
    None): skimage's ``graycomatrix(img, [distance], angles, levels, symmetric=True,
    normed=True)``, with its offsets (``round(sin a d)`` rows down, ``round(cos a d)``
    columns right), restricted to a region."""
    img = np.asarray(levels_img, np.int64)
    inside = np.ones(img.shape, bool) if mask is None else np.asarray(mask, bool)
    h, w = img.shape
    out = np.zeros((levels, levels, 1, len(angles)), np.float64)
    for a, angle in enumerate(angles):
        dr, dc = int(round(np.sin(angle) * distance)), int(round(np.cos(angle) * distance))
        r0, r1 = max(0, -dr), min(h, h - dr)
        c0, c1 = max(0, -dc), min(w, w - dc)
        first, second = img[r0:r1, c0:c1], img[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        both = inside[r0:r1, c0:c1] & inside[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        counts = np.bincount(first[both] * levels + second[both], minlength=levels * levels)
        m = counts.reshape(levels, levels).astype(np.float64)
        m = m + m.T
        total = m.sum()
        out[:, :, 0, a] = m / total if total else m
    return out


def glcm_props(P: np.ndarray) -> dict[str, float]:
    """skimage's ``graycoprops`` contrast, homogeneity, energy and correlation of GLCMs ``P``
    (levels, levels, 1, A), averaged over the angles."""
    n = P.shape[0]
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    i, j = i[..., None, None], j[..., None, None]
    contrast = (P * (i - j) ** 2).sum(axis=(0, 1))
    homogeneity = (P / (1.0 + (i - j) ** 2)).sum(axis=(0, 1))
    energy = np.sqrt((P ** 2).sum(axis=(0, 1)))
    mu_i, mu_j = (P * i).sum(axis=(0, 1)), (P * j).sum(axis=(0, 1))
    sd_i = np.sqrt((P * (i - mu_i) ** 2).sum(axis=(0, 1)))
    sd_j = np.sqrt((P * (j - mu_j) ** 2).sum(axis=(0, 1)))
    cov = (P * (i - mu_i) * (j - mu_j)).sum(axis=(0, 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.where((sd_i > 1e-12) & (sd_j > 1e-12), cov / (sd_i * sd_j), 1.0)
    return {"contrast": float(contrast.mean()), "homogeneity": float(homogeneity.mean()),
            "energy": float(energy.mean()), "correlation": float(corr.mean())}


# ----------------------------------------------------------------------------- regions
@functools.lru_cache(maxsize=4)
def load_params(path: str | None = None) -> dict:
    """The fitted colour model, weights and threshold (``models/kmeans_003.json``)."""
    p = Path(path) if path else PARAMS_PATH
    try:
        doc = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise ModelError(f"expected the K-means segmenter's parameters in {p}, got "
                         f"{type(exc).__name__}: {exc}") from None
    for key in ("apple", "background", "weights", "threshold"):
        expect(key in doc, f"key {key!r} in {p}", sorted(doc), ModelError)
    return doc


def colour_probability(features: np.ndarray, params: dict) -> np.ndarray:
    """P(apple | colour) per pixel: the apple and background classes each a mixture of equally
    weighted Gaussians in ``F`` (one per source of training tiles), equal class priors."""
    flat = features.reshape(-1, 3).astype(np.float64)

    def log_mixture(components) -> np.ndarray:
        logs = []
        for c in components:
            cov = np.asarray(c["cov"], np.float64)
            diff = flat - np.asarray(c["mean"], np.float64)
            mahalanobis = ((diff @ np.linalg.inv(cov)) * diff).sum(axis=1)
            logs.append(-0.5 * (mahalanobis + np.log(np.linalg.det(cov))))
        return np.logaddexp.reduce(np.array(logs), axis=0) - np.log(len(logs))

    llr = log_mixture(params["apple"]) - log_mixture(params["background"])
    return (1.0 / (1.0 + np.exp(-np.clip(llr, -30, 30)))).reshape(features.shape[:2])


def region_terms(region: np.ndarray, p_colour: np.ndarray, grey_levels: np.ndarray
                 ) -> tuple[float, float, float]:
    """Eq. 4's three terms of one region (bool mask), each in [0, 1]: colour, texture (GLCM
    homogeneity), shape (circularity x solidity x axis ratio)."""
    ys, xs = np.nonzero(region)
    r0, r1, c0, c1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    crop = region[r0:r1, c0:c1]
    colour = float(p_colour[r0:r1, c0:c1][crop].mean())
    texture = glcm_props(glcm(grey_levels[r0:r1, c0:c1], crop))["homogeneity"]
    contours, _ = cv2.findContours(crop.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    c = max(contours, key=cv2.contourArea)
    area, perimeter = float(crop.sum()), cv2.arcLength(c, True)
    hull = cv2.contourArea(cv2.convexHull(c))
    circularity = min(1.0, 4 * np.pi * area / perimeter ** 2) if perimeter > 0 else 0.0
    solidity = min(1.0, area / hull) if hull > 0 else 0.0
    # the axis ratio of the region's second moments: a leaf is an elongated ellipse
    cov = np.cov(np.stack([xs, ys]).astype(np.float64)) if len(xs) > 2 else np.eye(2)
    lo, hi = np.linalg.eigvalsh(cov)
    axis_ratio = float(np.sqrt(max(lo, 0.0) / hi)) if hi > 0 else 0.0
    return colour, texture, circularity * solidity * axis_ratio


def candidate_regions(image_bgr: np.ndarray) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, float]:
    """Steps 1-6 at the work resolution: ``(regions, features, grey levels, scale)``, each
    region a bool mask of the work image."""
    h, w = image_bgr.shape[:2]
    scale = min(WORK_SCALE, WORK_SIDE_PX / max(h, w))
    small = cv2.resize(image_bgr, (max(1, round(w * scale)), max(1, round(h * scale))),
                       interpolation=cv2.INTER_AREA) if scale < 1 else image_bgr
    grey = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)  # texture before the filtering smooths it
    small = cv2.medianBlur(cv2.GaussianBlur(small, (5, 5), 0), 5)
    features = hsi_features(small)
    weighted = features * np.asarray(FEATURE_WEIGHTS, np.float32)
    sub = weighted[::CLUSTER_STEP, ::CLUSTER_STEP]
    _, centres = kmeans(sub.reshape(-1, 3), initial_centres(sub, N_CLUSTERS))
    flat = weighted.reshape(-1, 3).astype(np.float64)
    labels = np.argmin((centres.astype(np.float64) ** 2).sum(axis=1)
                       - 2 * flat @ centres.T.astype(np.float64), axis=1)
    labels = labels.reshape(small.shape[:2])
    levels = (grey.astype(np.int64) * GLCM_LEVELS) // 256
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    min_area = max(4, int(MIN_REGION_FRACTION * labels.size))
    regions = []
    for j in np.unique(labels):
        m = (labels == j).astype(np.uint8)
        m = cv2.morphologyEx(cv2.morphologyEx(m, cv2.MORPH_OPEN, kernel), cv2.MORPH_CLOSE, kernel)
        n, comp, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        for k in range(1, n):
            # a region touching most of the image is background, not a fruit
            if min_area <= stats[k, cv2.CC_STAT_AREA] <= 0.25 * labels.size:
                regions.append(comp == k)
    return regions, features, levels, scale


def kmeans_mask(image_bgr: np.ndarray, *, params_path: str | None = None,
                threshold: float | None = None) -> np.ndarray:
    """Paper 003's apple mask (H, W) bool of a BGR uint8 image (the module's steps 1-7);
    ``threshold`` overrides the fitted one (``T`` above it is apple)."""
    image_bgr = check_image_bgr(image_bgr)
    params = load_params(params_path)
    a1, a2, a3 = params["weights"]
    t_min = params["threshold"] if threshold is None else threshold
    regions, features, levels, _ = candidate_regions(image_bgr)
    p_colour = colour_probability(features, params)
    keep = np.zeros(features.shape[:2], bool)
    for region in regions:
        hc, gt, sh = region_terms(region, p_colour, levels)
        if a1 * hc + a2 * gt + a3 * sh > t_min:
            keep |= region
    h, w = image_bgr.shape[:2]
    if keep.shape != (h, w):
        keep = cv2.resize(keep.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
    return keep


__all__ = ["candidate_regions", "colour_probability", "glcm", "glcm_props", "hsi_features",
           "initial_centres", "kmeans", "kmeans_mask", "load_params", "region_terms"]
