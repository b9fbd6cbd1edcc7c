"""Instance masks for box-only labels: an inscribed ellipse, a colour model, then GrabCut.

Real orchard data (applebbch81) has boxes, not masks. To train an instance segmenter on it,
each box gets a pseudo-mask:

1. the **ellipse** inscribed in the box (a round fruit fills about pi/4 of its box);
2. a **colour model**: one Gaussian in CIE Lab for the fruit (pixels of the ellipse's core,
   ``CORE_SCALE`` of its semi-axes) and one for the surroundings (a ring of
   ``RING_MARGIN_FRACTION`` of the box size around it, less the ellipses of the other boxes, so a
   neighbouring apple does not count as background); a pixel is fruit-coloured where the fruit
   Gaussian is the more likely;
3. ``cv2.grabCut`` on a crop around the box, initialised from both: ``GC_BGD`` outside the box,
   ``GC_PR_BGD`` in the box's corners outside the ellipse and on non-fruit-coloured pixels of
   the ellipse, ``GC_PR_FGD`` on fruit-coloured pixels of the ellipse, ``GC_FGD`` on the
   fruit-coloured core;
4. the largest connected part of GrabCut's foreground, holes filled. Where GrabCut collapses
   (less than ``MIN_AREA_OF_ELLIPSE`` of the ellipse's area left, or overlapping the ellipse with
   IoU below ``MIN_IOU_WITH_ELLIPSE``) the mask falls back to the ellipse;
5. **stretched to the box**: a labelled box is tight around the visible fruit, so the mask's
   own box is scaled onto it (per axis). Without this the colour model and GrabCut leave masks
   whose boxes overlap the labelled ones with IoU 0.76 on average (applebbch81 ``train.txt``),
   and a detector trained on them (Ultralytics derives each training box from its polygon)
   learns boxes too small for the labels it is scored against.

How good these masks are, against exact synthetic truth: ``bench/pseudo_masks.py``.

>>> import numpy as np, cv2
>>> img = np.full((64, 64, 3), (40, 120, 40), np.uint8)
>>> _ = cv2.circle(img, (32, 32), 14, (30, 30, 200), -1)
>>> masks = pseudo_masks(img, np.array([[18.0, 18.0, 47.0, 47.0]]))
>>> masks.shape, masks.dtype.name
((1, 64, 64), 'bool')
"""

from __future__ import annotations


import cv2
import numpy as np

from fruitloc.errors import expect
from fruitloc.types import Choice

# The ellipse's core (fruit colour samples, GC_FGD seeds): this share of each semi-axis.
CORE_SCALE = 0.5
# Background colour samples: a ring this fraction of the box's size wide around the box.
RING_MARGIN_FRACTION = 0.25
# GrabCut works on the box grown by this fraction per side (clipped to the image), so it sees
# sure background around the fruit.
CROP_MARGIN_FRACTION = 0.25
GRABCUT_ITERATIONS = 4
# Fewer colour samples than this, and the model is not fitted (the ellipse alone is used).
MIN_COLOUR_SAMPLES = 20
# A box smaller than this (either side, pixels) keeps its ellipse: GrabCut needs a few pixels.
MIN_GRABCUT_SIDE_PX = 6
# GrabCut "collapsed" when its mask keeps less than this share of the ellipse's area, or
# overlaps the ellipse less than this IoU (it latched onto a leaf or a neighbour).
MIN_AREA_OF_ELLIPSE = 0.35
MIN_IOU_WITH_ELLIPSE = 0.45
# Covariance regulariser of the Lab Gaussians (8-bit Lab units squared).
COVARIANCE_FLOOR = 4.0


class PseudoMaskMethod(Choice):
    """``ELLIPSE``: the inscribed ellipse only; ``COLOUR``: ellipse AND fruit colour;
    ``GRABCUT``: the full recipe (default)."""

    ELLIPSE = "ellipse"
    COLOUR = "colour"
    GRABCUT = "grabcut"


def _check_boxes(boxes_xyxy: object, image_hw: tuple[int, int]) -> np.ndarray:
    boxes = np.asarray(boxes_xyxy, np.float64)
    if boxes.size == 0:
        return np.zeros((0, 4))
    expect(boxes.ndim == 2 and boxes.shape[1] == 4, "boxes of shape (N, 4) (x1, y1, x2, y2)",
           f"shape {boxes.shape}")
    expect(bool(np.all(np.isfinite(boxes))), "finite box coordinates", "NaN or inf")
    h, w = image_hw
    boxes = np.column_stack([np.clip(boxes[:, 0], 0, w), np.clip(boxes[:, 1], 0, h),
                             np.clip(boxes[:, 2], 0, w), np.clip(boxes[:, 3], 0, h)])
    expect(bool(np.all(boxes[:, 2] > boxes[:, 0]) and np.all(boxes[:, 3] > boxes[:, 1])),
           "boxes with x1 < x2 and y1 < y2 inside the image", boxes.tolist())
    return boxes


def ellipse_mask(box_xyxy, image_hw: tuple[int, int], scale: float = 1.0) -> np.ndarray:
    """bool (H, W): pixel centres inside the ellipse inscribed in ``box_xyxy`` (pixel edges,
    so columns ``x1 .. x2 - 1``), semi-axes scaled by ``scale``."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    h, w = image_hw
    cx, cy = (x1 + x2) / 2 - 0.5, (y1 + y2) / 2 - 0.5        # pixel centres at integers
    ax, ay = max((x2 - x1) / 2 * scale, 0.5), max((y2 - y1) / 2 * scale, 0.5)
    c0, c1 = max(int(np.floor(cx - ax)), 0), min(int(np.ceil(cx + ax)) + 1, w)
    r0, r1 = max(int(np.floor(cy - ay)), 0), min(int(np.ceil(cy + ay)) + 1, h)
    out = np.zeros((h, w), bool)
    if c1 <= c0 or r1 <= r0:
        return out
    vv, uu = np.mgrid[r0:r1, c0:c1]
    out[r0:r1, c0:c1] = ((uu - cx) / ax) ** 2 + ((vv - cy) / ay) ** 2 <= 1.0
    return out


def _box_mask(box, image_hw, grow: float = 0.0) -> np.ndarray:
    x1, y1, x2, y2 = box
    h, w = image_hw
    gx, gy = (x2 - x1) * grow, (y2 - y1) * grow
    out = np.zeros((h, w), bool)
    out[max(int(np.floor(y1 - gy)), 0):min(int(np.ceil(y2 + gy)), h),
        max(int(np.floor(x1 - gx)), 0):min(int(np.ceil(x2 + gx)), w)] = True
    return out


def _gaussian_loglik(samples: np.ndarray, values: np.ndarray) -> np.ndarray:
    mean = samples.mean(axis=0)
    cov = np.cov(samples, rowvar=False) + COVARIANCE_FLOOR * np.eye(samples.shape[1])
    inv = np.linalg.inv(cov)
    diff = values - mean
    return -0.5 * np.einsum("mi,ij,mj->m", diff, inv, diff) - 0.5 * np.linalg.slogdet(cov)[1]


def _fruit_coloured(lab: np.ndarray, fruit: np.ndarray, around: np.ndarray,
                    where: np.ndarray) -> np.ndarray | None:
    """bool (H, W), True on pixels of ``where`` more likely fruit than surroundings; None when
    either sample set is too small to fit."""
    if fruit.sum() < MIN_COLOUR_SAMPLES or around.sum() < MIN_COLOUR_SAMPLES:
        return None
    out = np.zeros(where.shape, bool)
    values = lab[where]
    out[where] = _gaussian_loglik(lab[fruit], values) > _gaussian_loglik(lab[around], values)
    return out


def _largest_filled(mask: np.ndarray) -> np.ndarray:
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=4)
    if n <= 1:
        return np.zeros_like(mask)
    keep = labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    # Fill holes: background not connected to the crop's border.
    pad = np.pad(~keep, 1, constant_values=True).astype(np.uint8)
    cv2.floodFill(pad, None, (0, 0), 0)
    return keep | pad[1:-1, 1:-1].astype(bool)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 0.0


def pseudo_masks(image_bgr: np.ndarray, boxes_xyxy, *,
                 method: PseudoMaskMethod | str = PseudoMaskMethod.GRABCUT) -> np.ndarray:
    """Pseudo instance masks of the fruit in ``boxes_xyxy``.

    Parameters
    ----------
    image_bgr : ndarray (H, W, 3) uint8, BGR.
    boxes_xyxy : array-like (N, 4), float pixels ``(x1, y1, x2, y2)``, pixel edges (a box of
        columns c0..c1 has x1 = c0, x2 = c1 + 1); clipped to the image.
    method : PseudoMaskMethod or its value (``"ellipse"``, ``"colour"``, ``"grabcut"``).

    Returns
    -------
    ndarray (N, H, W) bool, one mask per box, each inside its box (masks of overlapping boxes
    may overlap). Deterministic: GrabCut's GMMs are seeded from OpenCV's fixed RNG state.
    """
    expect(isinstance(image_bgr, np.ndarray) and image_bgr.ndim == 3
           and image_bgr.shape[2] == 3 and image_bgr.dtype == np.uint8,
           "a BGR uint8 image of shape (H, W, 3)",
           getattr(image_bgr, "shape", type(image_bgr).__name__))
    method = PseudoMaskMethod.parse(method, "method")
    h, w = image_bgr.shape[:2]
    boxes = _check_boxes(boxes_xyxy, (h, w))
    masks = np.zeros((len(boxes), h, w), bool)
    if not len(boxes):
        return masks
    ellipses = np.stack([ellipse_mask(b, (h, w)) for b in boxes])
    if method is PseudoMaskMethod.ELLIPSE:
        return ellipses
    lab = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2LAB).astype(np.float64)
    all_ellipses = ellipses.any(axis=0)
    cv2.setRNGSeed(0)
    for i, box in enumerate(boxes):
        ellipse = ellipses[i]
        core = ellipse_mask(box, (h, w), CORE_SCALE)
        inside_box = _box_mask(box, (h, w))
        ring = _box_mask(box, (h, w), RING_MARGIN_FRACTION) & ~inside_box & ~all_ellipses
        coloured = _fruit_coloured(lab, core, ring, ellipse)
        if coloured is None:
            masks[i] = ellipse
            continue
        if method is PseudoMaskMethod.COLOUR:
            colour_mask = _largest_filled(coloured & ellipse)
            masks[i] = colour_mask if colour_mask.sum() >= MIN_AREA_OF_ELLIPSE * ellipse.sum() \
                else ellipse
            continue
        masks[i] = _grabcut_one(image_bgr, box, ellipse, core, inside_box, coloured)
    for i, box in enumerate(boxes):
        masks[i] = stretch_to_box(masks[i], box)
    return masks


def _pixel_box(box_xyxy, image_hw: tuple[int, int]) -> tuple[int, int, int, int]:
    """The pixels ``(c0, r0, c1, r1)`` (end-exclusive) whose centres a pixel-edge box
    ``(x1, y1, x2, y2)`` covers, clipped to the image; at least one pixel each way."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    h, w = image_hw
    c0, r0 = min(max(int(round(x1)), 0), w - 1), min(max(int(round(y1)), 0), h - 1)
    return c0, r0, max(min(int(round(x2)), w), c0 + 1), max(min(int(round(y2)), h), r0 + 1)


def stretch_to_box(mask: np.ndarray, box_xyxy) -> np.ndarray:
    """``mask`` (bool (H, W)) with its own bounding box scaled and moved onto ``box_xyxy``'s
    pixels (:func:`_pixel_box`), per axis; an empty mask stays empty."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if not len(rows):
        return mask
    c0, r0, c1, r1 = _pixel_box(box_xyxy, mask.shape)
    piece = mask[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1].astype(np.uint8) * 255
    out = np.zeros_like(mask)
    out[r0:r1, c0:c1] = cv2.resize(piece, (c1 - c0, r1 - r0),
                                   interpolation=cv2.INTER_LINEAR) >= 128
    return out


def _grabcut_one(image_bgr, box, ellipse, core, inside_box, coloured) -> np.ndarray:
    h, w = ellipse.shape
    x1, y1, x2, y2 = box
    if min(x2 - x1, y2 - y1) < MIN_GRABCUT_SIDE_PX:
        return ellipse
    crop = _box_mask(box, (h, w), CROP_MARGIN_FRACTION)
    rows, cols = np.flatnonzero(crop.any(axis=1)), np.flatnonzero(crop.any(axis=0))
    sl = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    init = np.full(crop[sl].shape, cv2.GC_BGD, np.uint8)
    init[inside_box[sl]] = cv2.GC_PR_BGD
    init[(ellipse & coloured)[sl]] = cv2.GC_PR_FGD
    fgd = (core & coloured)[sl]
    init[fgd] = cv2.GC_FGD
    if not fgd.any() or not np.isin(init, (cv2.GC_BGD, cv2.GC_PR_BGD)).any():
        return ellipse
    bgd_model, fgd_model = np.zeros((1, 65)), np.zeros((1, 65))
    try:
        cv2.grabCut(np.ascontiguousarray(image_bgr[sl]), init, None, bgd_model, fgd_model,
                    GRABCUT_ITERATIONS, cv2.GC_INIT_WITH_MASK)
    except cv2.error:                      # degenerate GMM (e.g. a flat crop)
        return ellipse
    fg = np.zeros((h, w), bool)
    fg[sl] = _largest_filled(np.isin(init, (cv2.GC_FGD, cv2.GC_PR_FGD)))
    fg &= inside_box
    if fg.sum() < MIN_AREA_OF_ELLIPSE * ellipse.sum() or _iou(fg, ellipse) < MIN_IOU_WITH_ELLIPSE:
        return ellipse
    return fg
