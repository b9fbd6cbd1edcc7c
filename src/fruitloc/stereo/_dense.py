"""Dense stereo (paper 003 s2.2): a disparity map by block matching, each apple's 3D position from
the disparities inside its mask.

:func:`disparity_px` runs OpenCV's ``StereoSGBM`` (default) or ``StereoBM`` on a rectified pair
and returns float32 disparities in pixels with NaN where the matcher gave none: OpenCV's
16x fixed point (``CV_16S``, 4 fractional bits) is undone here and nowhere else. A
``scale`` below 1 matches downscaled views and scales the map back up (the disparities with
it): SGBM's cost grows with width x height x disparities, so 0.5 is about 8x cheaper.

:func:`dense_position` is paper 003's localisation of one apple, with its vague steps chosen
and stated (the supplementary equations are not in the text):

1. holes: the mask's pixels without a disparity (occlusion edges, texture-less skin) are
   filled by morphological closing of the valid region and, inside the mask, by the mean
   of the valid disparities within a window (:data:`FILL_WINDOW_PX`) -- "morphological
   techniques combined with depth interpolation";
2. depth: the median disparity over the filled mask, after dropping disparities more than
   :data:`MAD_K` median absolute deviations from the median (leaves and background seen
   through the mask's edge); ``Z = fx B / d``;
3. centroid: the centre of mass of the region (every pixel weighted 1: "the weighted average of
   pixel coordinates within the region") with the bites a leaf or a neighbour takes out of
   its outline filled (the mask's convex hull: the paper meets "environmental occlusion" with "morphological
   techniques"), back-projected at that depth: a point on the visible surface, as the paper
   reports it;
4. beyond the paper: the depth is moved back by :data:`CENTRE_OFFSET_RADII` times ``r``, the
   apple's radius (half the mask's larger side at that depth), since the median depth of an
   apple's visible cap lies in front of its centre; so ``dense`` reports the centre as every
   other method does.

SGBM's smoothness penalties are an eighth of OpenCV's sample's (:data:`SGBM_P1_PER_AREA`,
:data:`SGBM_P2_PER_AREA`): with the sample's, an apple's disparities come out flatter than its
round surface.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import cv2
import numpy as np

from fruitloc.errors import expect

#: OpenCV's disparity maps are fixed point with this many steps per pixel.
DISPARITY_SCALE = 16
#: Disparities further than this many MADs from an apple's median are not the apple.
MAD_K = 3.0
#: Window (pixels) of valid disparities whose mean fills a hole inside the mask.
FILL_WINDOW_PX = 15
#: A mask needs this many pixels with a disparity (after filling) for a dense position.
MIN_VALID_PX = 20
#: The apple's centre lies this many radii behind the median depth of its mask: 1 / sqrt(2)
#: in an exact depth map of a sphere's cap, 0.57 in SGBM's (the median of (Z_centre - Z) / r
#: on the stereo development set seed 1, true masks, docs/tuning.md).
CENTRE_OFFSET_RADII = 0.57
#: SGBM's penalties for a disparity change of 1 px / more, per pixel of the block's area (OpenCV's
#: sample: 8 and 32 per channel). An eighth: median depth error of the centres 0.60 -> 0.47 %
#: on the stereo development sets with true masks; P1 0.5-2 with P2 2-8 tie (docs/tuning.md).
SGBM_P1_PER_AREA, SGBM_P2_PER_AREA = 1, 4
#: Default block sides (OpenCV's samples/python/stereo_match.py uses 5 for SGBM; BM's own default
#: is 21, 15 keeps more of a small apple's edge).
SGBM_BLOCK_PX, BM_BLOCK_PX = 5, 15


class DenseMatcher(str, enum.Enum):
    """OpenCV's two block matchers."""

    SGBM = "sgbm"   # semi-global (cv2.StereoSGBM, 3-way mode): smoother, slower
    BM = "bm"       # local block matching (cv2.StereoBM): faster, more holes


@dataclass(frozen=True)
class DenseConfig:
    """Block-matching parameters, by OpenCV's names.

    matcher : ``sgbm`` or ``bm``.
    scale : match at this fraction of the image size (1: full resolution).
    min_disparity_px, num_disparities_px : the searched range at full resolution (the number
        is rounded up to a multiple of 16 at the matching scale); None: ``locate`` searches
        the disparities the apples' template matches found, :func:`disparity_px` from
        ``min_disparity_px`` to its ``max_disparity_px``.
    block_size_px : matching block side (odd); None: 5 for SGBM, 15 for BM (whose local
        windows need more texture: at 5 px it leaves most apple pixels without a disparity).
    uniqueness_ratio, speckle_window_size, speckle_range : OpenCV's filters.
    p1, p2 : SGBM's smoothness penalties, OpenCV's ``P1`` and ``P2`` (``p2 > p1``); None:
        :data:`SGBM_P1_PER_AREA` / :data:`SGBM_P2_PER_AREA` x the block's area.
    """

    matcher: DenseMatcher | str = DenseMatcher.SGBM
    scale: float = 0.5
    min_disparity_px: int = 0
    num_disparities_px: int | None = None
    block_size_px: int | None = None
    uniqueness_ratio: int = 10
    speckle_window_size: int = 100
    speckle_range: int = 2
    p1: int | None = None
    p2: int | None = None

    def __post_init__(self) -> None:
        valid = [m.value for m in DenseMatcher]
        expect(getattr(self.matcher, "value", self.matcher) in valid, f"a matcher among {valid}",
               repr(self.matcher))
        expect(0.1 <= self.scale <= 1.0, "scale in [0.1, 1]", self.scale)
        block = self.block_size_px
        expect(block is None or (block % 2 == 1 and 1 <= block <= 51),
               "an odd block_size_px in [1, 51] or None", block)
        expect(DenseMatcher(self.matcher) is DenseMatcher.SGBM or block is None or block >= 5,
               "block_size_px >= 5 for bm", block)
        expect(self.num_disparities_px is None or self.num_disparities_px >= 16,
               "num_disparities_px >= 16 or None", self.num_disparities_px)
        p1, p2 = _sgbm_penalties(self)
        expect(0 <= p1 < p2, "SGBM penalties with 0 <= p1 < p2", f"p1={p1}, p2={p2}")


def _sgbm_penalties(config: DenseConfig) -> tuple[int, int]:
    """``(P1, P2)`` of ``config``'s SGBM: its own, else the block's area x the defaults."""
    area = (config.block_size_px or SGBM_BLOCK_PX) ** 2
    return (SGBM_P1_PER_AREA * area if config.p1 is None else int(config.p1),
            SGBM_P2_PER_AREA * area if config.p2 is None else int(config.p2))


def _matcher(config: DenseConfig, min_disp: int, num_disp: int):
    """OpenCV's matcher for grey images (SGBM's penalties: :func:`_sgbm_penalties`)."""
    bm = DenseMatcher(config.matcher) is DenseMatcher.BM
    block = config.block_size_px or (BM_BLOCK_PX if bm else SGBM_BLOCK_PX)
    if bm:
        m = cv2.StereoBM_create(num_disp, block)
        m.setMinDisparity(min_disp)
    else:
        p1, p2 = _sgbm_penalties(config)
        m = cv2.StereoSGBM_create(min_disp, num_disp, block, P1=p1, P2=p2,
                                  mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    m.setUniquenessRatio(config.uniqueness_ratio)
    m.setSpeckleWindowSize(config.speckle_window_size)
    m.setSpeckleRange(config.speckle_range)
    return m


def disparity_px(left_rect: np.ndarray, right_rect: np.ndarray, config: DenseConfig = DenseConfig(),
                 max_disparity_px: float | None = None) -> np.ndarray:
    """Float32 (H, W) disparities ``u_left - u_right`` of the rectified left image, pixels at
    full resolution, NaN where the matcher found none. ``max_disparity_px`` bounds the search
    when ``config.num_disparities_px`` is None (default 256 px).

    >>> rng = np.random.default_rng(0)
    >>> right = (rng.random((64, 160)) * 255).astype(np.uint8)
    >>> left = np.roll(right, 12, axis=1)                  # everything 12 px to the right
    >>> d = disparity_px(left, right, DenseConfig(scale=1.0, num_disparities_px=32))
    >>> float(np.nanmedian(d[:, 40:]))
    12.0
    """
    expect(left_rect.shape == right_rect.shape and left_rect.ndim in (2, 3),
           "two images of one size", f"{left_rect.shape} and {right_rect.shape}")
    grey = [im if im.ndim == 2 else cv2.cvtColor(im, cv2.COLOR_BGR2GRAY)
            for im in (left_rect, right_rect)]
    h, w = grey[0].shape
    s = config.scale
    if s < 1.0:
        size = (max(16, round(w * s)), max(16, round(h * s)))
        grey = [cv2.resize(g, size, interpolation=cv2.INTER_AREA) for g in grey]
        s = size[0] / w
    wanted = (config.num_disparities_px if config.num_disparities_px is not None
              else (256 if max_disparity_px is None else max_disparity_px - config.min_disparity_px))
    num = max(16, int(np.ceil(wanted * s / 16)) * 16)
    min_disp = int(np.floor(config.min_disparity_px * s))
    # OpenCV gives no disparity in the left image's first min + num columns, where part of the
    # search would leave the right image: both views padded by that much on the left, an apple
    # at the left edge keeps its disparities
    pad = max(0, min_disp + num)
    grey = [cv2.copyMakeBorder(g, 0, 0, pad, 0, cv2.BORDER_REPLICATE) for g in grey]
    raw = _matcher(config, min_disp, num).compute(grey[0], grey[1])[:, pad:]
    disp = raw.astype(np.float32) / DISPARITY_SCALE
    disp[raw < (min_disp * DISPARITY_SCALE)] = np.nan   # OpenCV marks "none" below the range
    disp[disp > np.arange(disp.shape[1], dtype=np.float32)] = np.nan  # matched in the padding
    if s != 1.0:
        disp = cv2.resize(disp, (w, h), interpolation=cv2.INTER_NEAREST) / s
    return disp


def _filled(disp: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The disparities inside ``mask`` with holes filled (step 1 of the module docstring)."""
    valid = mask & np.isfinite(disp)
    closed = cv2.morphologyEx(valid.astype(np.uint8), cv2.MORPH_CLOSE,
                              cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))).astype(bool)
    holes = mask & ~valid
    out = np.where(valid, disp, np.nan)
    if holes.any() and valid.sum() >= MIN_VALID_PX:
        # the local mean of the valid disparities: box sums of the values over box counts
        vals = np.where(valid, disp, 0).astype(np.float32)
        k = FILL_WINDOW_PX
        sums = cv2.boxFilter(vals, -1, (k, k), normalize=False)
        counts = cv2.boxFilter(valid.astype(np.float32), -1, (k, k), normalize=False)
        mean = np.divide(sums, counts, out=np.full_like(sums, np.nan), where=counts > 0)
        fill = holes & (closed | (counts > 0))
        out[fill] = mean[fill]
    return out


def _hull_centroid(mask: np.ndarray) -> np.ndarray:
    """``(u, v)`` centre of mass of ``mask``'s convex hull (its polygon's moments), pixels of
    ``mask``; the mask's own where the hull has no area (a line of pixels)."""
    contours, _ = cv2.findContours(np.ascontiguousarray(mask, np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_SIMPLE)
    m = cv2.moments(cv2.convexHull(np.vstack(contours)))
    if m["m00"] > 0:
        return np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


def dense_position(disp: np.ndarray, mask: np.ndarray, rect) -> tuple[np.ndarray, float, float]:
    """``(centre_in_rect_m (3,), surface_depth_m, diameter_m)`` of one apple from the
    disparity map ``disp`` (H, W) and its rectified-left ``mask`` (H, W) bool (steps 1-4 of
    the module docstring); NaNs where too few pixels have a disparity."""
    nan3 = np.full(3, np.nan)
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        return nan3, np.nan, np.nan
    r0, r1, c0, c1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    window = _filled(disp[r0:r1, c0:c1], mask[r0:r1, c0:c1])
    values = window[np.isfinite(window) & mask[r0:r1, c0:c1]]
    if len(values) < MIN_VALID_PX:
        return nan3, np.nan, np.nan
    med = float(np.median(values))
    mad = float(np.median(np.abs(values - med))) or 0.25
    kept = values[np.abs(values - med) <= MAD_K * 1.4826 * mad]
    d = float(np.median(kept)) if len(kept) else med
    if not d > 0:
        return nan3, np.nan, np.nan
    z = rect.fx_px * rect.baseline_m / d
    u, v = _hull_centroid(mask[r0:r1, c0:c1]) + np.array([c0, r0])
    ray = np.array([(u - rect.cx_px) / rect.fx_px, (v - rect.cy_px) / rect.fy_px, 1.0])
    radius_m = 0.5 * max(c1 - c0, r1 - r0) * z / rect.fx_px
    centre_z = z + radius_m * CENTRE_OFFSET_RADII
    return ray * centre_z, z, 2 * radius_m


__all__ = ["DenseConfig", "DenseMatcher", "dense_position", "disparity_px"]
