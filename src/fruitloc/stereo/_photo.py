"""Depth of a fitted sphere refined by its surface texture in both views (beyond the papers).

The silhouette fit (:mod:`fruitloc.stereo._centre`) takes the depth from the outlines alone,
so at 1.3 m, where 1 px of disparity is 1-3 cm, a ragged colour edge moves the apple by
centimetres. The apple's surface carries texture (lenticels, stripes, shading) over thousands
of pixels, which pins the disparity far better, but the disparity is not one number: the
front of the apple is nearer than its rim. So the texture is matched through the sphere:

- the left fit's sphere, scaled by ``t`` about the left camera centre (centre ``t C``, radius
  ``t r``), keeps the left silhouette exactly, whatever ``t``;
- each left apple pixel's ray meets that sphere at depth ``t Z_i`` (``Z_i`` its depth at
  ``t = 1``), so it appears in the right image at ``u_i - f B / (t Z_i)``, same row;
- ``t`` is chosen to maximise the zero-mean normalised cross-correlation (ZNCC) between the
  left pixels and the right image sampled there (bilinear), over pixels that the right mask
  shows; a coarse scan of the disparity, then a finer one, then a parabola through the best
  three.

ZNCC ignores the cameras' gain and offset difference. Pixels near the rim (mixed with
background) and the brightest fifth of the apple (highlights move with the viewpoint) are left
out. All the shifts of one scan are sampled by a single ``cv2.remap``. The
refinement is refused (the silhouette depth is kept) when too few pixels remain, the best
ZNCC is low (a texture-less or mismatched apple) or the best shift is at the end of the scan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

#: Disparity scanned about the silhouette fit's, pixels: outline errors are below 1-2 px, and a
#: wider scan finds false peaks; chosen on the stereo development set (docs/tuning.md).
SCAN_HALF_WIDTH_PX = 3.0
COARSE_STEP_PX = 0.5
FINE_STEP_PX = 0.125
#: Pixels this close to the left outline are left out (colour edges mix apple and background).
RIM_MARGIN_PX = 2
#: Left pixels brighter (largest channel) than this, or than this percentile of the apple's
#: pixels, are left out (specular highlights).
SATURATED = 235
BRIGHTEST_PERCENTILE = 80.0
#: At most this many pixels are compared (evenly spread over the apple).
MAX_PIXELS = 1500
MIN_PIXELS = 60
#: The best ZNCC must reach this, or the texture is too weak to trust.
MIN_ZNCC = 0.5


@dataclass(frozen=True)
class PhotoDepth:
    """Result of :func:`refine_scale`: the scale ``t`` of the sphere (1 = the silhouette
    fit's), the same as a change of the apple's mean disparity (``shift_px``, positive:
    nearer), the ZNCC there, the pixels used; falsy (``reason`` says why) when refused."""

    scale: float
    shift_px: float
    zncc: float
    n_pixels: int
    reason: str = ""

    def __bool__(self) -> bool:
        return not self.reason


def _left_pixels(left_mask: np.ndarray, left_image: np.ndarray, window: tuple[slice, slice]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Interior, not too bright left apple pixels: columns, rows (float) and values (N, C)."""
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * RIM_MARGIN_PX + 1,) * 2)
    inner = cv2.erode(left_mask[window].view(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT,
                      borderValue=0)
    rows, cols = np.nonzero(inner)
    every = max(1, len(rows) // MAX_PIXELS)
    rows, cols = rows[::every], cols[::every]
    values = left_image[window][rows, cols]
    values = values[:, None] if values.ndim == 1 else values  # grey images: one channel
    if len(rows):
        # Highlights move over the surface with the viewpoint: the brightest part of the apple
        # is left out, not only what is saturated.
        brightness = values.max(axis=1)
        keep = brightness <= min(float(SATURATED),
                                 float(np.percentile(brightness, BRIGHTEST_PERCENTILE)))
        rows, cols, values = rows[keep], cols[keep], values[keep]
    return ((cols + window[1].start).astype(np.float64),
            (rows + window[0].start).astype(np.float64), values.astype(np.float32))


def _zncc_with(left_values: np.ndarray):
    """``right_values (S, N, C) -> (S,) ZNCC`` of each of S samplings against ``left_values``
    (N, C), per-channel means removed; the left side is normalised once."""
    a = left_values - left_values.mean(axis=0)
    a = (a / max(float(np.linalg.norm(a)), 1e-12)).astype(np.float32).ravel()
    n = len(left_values)
    ones = np.ones(n, np.float32)

    def zncc(right_values: np.ndarray) -> np.ndarray:
        b = right_values.reshape(len(right_values), n, -1).astype(np.float32)
        sums = ones @ b                      # (S, C); a BLAS call, far cheaper than sum()
        b = b.reshape(len(b), -1)
        # sum a (b - mean b) = sum a b, since a has zero mean per channel.
        var = np.einsum("ij,ij->i", b, b) - (sums * sums).sum(axis=1) / n
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(var > 1e-9, (b @ a) / np.sqrt(var), -1.0)

    return zncc


def refine_scale(left_image: np.ndarray, right_image: np.ndarray, left_mask: np.ndarray,
                 right_mask: np.ndarray, centre_rect_m: np.ndarray, radius_m: float, rect,
                 left_box_xyxy: np.ndarray | None = None) -> PhotoDepth:
    """The scale ``t`` of the sphere ``(centre_rect_m, radius_m)`` that best explains the
    apple's texture in both rectified views (module docstring).

    Parameters
    ----------
    left_image, right_image : rectified images (H, W) or (H, W, C), uint8.
    left_mask, right_mask : the apple's masks (H, W) bool in the rectified views.
    centre_rect_m, radius_m : the silhouette fit, rectified left frame, metres.
    rect : :class:`fruitloc.camera.Rectification`.
    left_box_xyxy : the left mask's box (limits the work to it); None: the whole image.

    Returns
    -------
    :class:`PhotoDepth`; the refined centre is ``scale * centre_rect_m``, radius
    ``scale * radius_m``.
    """
    h, w = left_mask.shape
    if left_box_xyxy is None:
        window = (slice(0, h), slice(0, w))
    else:
        x1, y1, x2, y2 = np.asarray(left_box_xyxy, np.float64)
        window = (slice(max(0, int(y1)), min(h, math.ceil(y2))),
                  slice(max(0, int(x1)), min(w, math.ceil(x2))))
    u, v, left_values = _left_pixels(left_mask, left_image, window)
    # Each pixel's ray (z = 1) against the sphere: nearest intersection's depth.
    fx, fy, cx, cy = rect.fx_px, rect.fy_px, rect.cx_px, rect.cy_px
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=1)
    centre = np.asarray(centre_rect_m, np.float64)
    b = rays @ centre
    a = (rays ** 2).sum(axis=1)
    disc = b ** 2 - a * (centre @ centre - radius_m ** 2)
    on_sphere = disc > 0
    depth = (b[on_sphere] - np.sqrt(disc[on_sphere])) / a[on_sphere]
    u, v, left_values = u[on_sphere], v[on_sphere], left_values[on_sphere]
    disparity = fx * rect.baseline_m / depth
    # Only pixels the right view shows at the silhouette fit's depth (not hidden there).
    ur, vr = np.rint(u - disparity).astype(int), np.rint(v).astype(int)
    inside = (ur >= 0) & (ur < w) & (vr >= 0) & (vr < h)
    seen = np.zeros(len(u), bool)
    seen[inside] = right_mask[vr[inside], ur[inside]]
    u, v, left_values, disparity = u[seen], v[seen], left_values[seen], disparity[seen]
    if len(u) < MIN_PIXELS:
        return PhotoDepth(1.0, 0.0, math.nan, len(u),
                          f"{len(u)} textured pixels, need {MIN_PIXELS}")
    u32, v32, d32 = (x.astype(np.float32) for x in (u, v, disparity))
    mean_d = float(disparity.mean())
    zncc = _zncc_with(left_values)

    def scores(shifts_px: np.ndarray) -> np.ndarray:
        # A shift of the mean disparity by s is the scale t = d / (d + s); all shifts are
        # sampled by one remap, one row each.
        factor = ((mean_d + np.asarray(shifts_px)) / mean_d).astype(np.float32)[:, None]
        map_x = u32[None] - d32[None] * factor
        map_y = np.broadcast_to(v32, map_x.shape)
        return zncc(cv2.remap(right_image, map_x, np.ascontiguousarray(map_y),
                              cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE))

    coarse = np.arange(-SCAN_HALF_WIDTH_PX, SCAN_HALF_WIDTH_PX + 1e-9, COARSE_STEP_PX)
    coarse_scores = scores(coarse)
    best = float(coarse[int(np.argmax(coarse_scores))])
    if coarse_scores.max() < MIN_ZNCC:
        return PhotoDepth(1.0, 0.0, float(coarse_scores.max()), len(u),
                          f"texture ZNCC {coarse_scores.max():.2f} < {MIN_ZNCC}")
    if abs(best) >= SCAN_HALF_WIDTH_PX:
        return PhotoDepth(1.0, 0.0, float(coarse_scores.max()), len(u), "best texture match at "
                          f"the end of the +-{SCAN_HALF_WIDTH_PX:g} px scan")
    fine = best + np.arange(-COARSE_STEP_PX, COARSE_STEP_PX + 1e-9, FINE_STEP_PX)
    fine_scores = scores(fine)
    k = int(np.clip(np.argmax(fine_scores), 1, len(fine) - 2))
    s0, s1, s2 = fine_scores[k - 1:k + 2]
    curvature = s0 - 2 * s1 + s2
    offset = 0.5 * (s0 - s2) / curvature if curvature < 0 else 0.0
    shift = float(fine[k] + np.clip(offset, -1, 1) * FINE_STEP_PX)
    best_zncc = float(fine_scores.max())
    if best_zncc < MIN_ZNCC:
        return PhotoDepth(1.0, 0.0, best_zncc, len(u),
                          f"texture ZNCC {best_zncc:.2f} < {MIN_ZNCC}")
    return PhotoDepth(mean_d / (mean_d + shift), shift, best_zncc, len(u))
