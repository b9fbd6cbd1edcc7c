"""Outline refinement: a learned model's coarse masks moved onto each apple's true edge.

A YOLO-seg mask comes from prototypes at a quarter of the network's input, so at a 1280x960
view its outline is off by several pixels, and the stereo sphere fits that use the outline
inherit that error. :class:`RefinedSegmenter` keeps the detector's instances (which apples,
their scores) and redraws each mask at full resolution, inside a window around its box, with
no fixed colour window: the colours that count as apple are learned per apple from the
mask's own core against its surrounding ring, so a green apple among green leaves is told
from them by whatever differs in that one window. Two routes (:class:`RefineMethod`; GrabCut
is the default, chosen on perturbed truth masks of rendered views of every variety: median
outline IoU 0.97-0.99 against the ring route's 0.89-0.96, docs/tuning.md):

- ``ring`` (:func:`refine_ring`): colour histograms (Lab, ``RING_BINS`` per axis) of the
  eroded mask (apple) and of a ring outside the dilated mask (background); each pixel of the
  uncertain band between them is apple where the histograms' posterior, with the coarse mask as
  prior, says so. The largest component with holes filled is kept.
- ``grabcut`` (:func:`refine_grabcut`): OpenCV's GrabCut (Gaussian mixtures and a graph cut
  that also follows image edges) in the window, started from the same core / band / ring.

Both fall back to the detector's mask when it is too small to learn from, or when the result
loses most of it (a refinement never turns one apple into nothing). The band width scales
with the apple: ``BAND_FRACTION`` of its equivalent radius, at least ``MIN_BAND_PX``.
"""

from __future__ import annotations

import enum
from collections.abc import Callable

import cv2
import numpy as np
from scipy import ndimage

from fruitloc.errors import expect
from fruitloc.segmentation._boxes_color import largest_component
from fruitloc.segmentation._color import check_image_bgr
from fruitloc.types import Instances, boxes_from_masks

# The uncertain band on each side of the coarse outline, as a fraction of the apple's
# equivalent radius (the YOLO outline's error at 1280x960 is a few pixels: see docs/tuning.md).
BAND_FRACTION = 0.2
MIN_BAND_PX = 3
# Masks smaller than this have too few pixels to learn colours from: kept as they are.
MIN_REFINE_AREA_PX = 80
# Lab histogram bins per axis of the ring route.
RING_BINS = 12
# Prior probability of "apple" inside / outside the coarse mask, in the band.
MASK_PRIOR = (0.6, 0.4)
# A refined mask keeping less than this share of the coarse one is rejected (the colour model
# failed, e.g. a touching apple of the same colour filled the ring).
MIN_KEPT_FRACTION = 0.5
# One iteration: the same outline IoU as three on perturbed truth masks (docs/tuning.md), 1.5x faster.
GRABCUT_ITERATIONS = 1
GRABCUT_SEED = 0
# GrabCut's colour models are started (k-means) on every GMM_INIT_STEP-th pixel of each row and
# column, then learnt from every pixel in its iteration: GrabCut a third faster, the same 3D
# errors on the stereo development sets (docs/tuning.md, *Speed*).
GMM_INIT_STEP = 2
# A window darker than this mean grey level (0-1) is brightened before GrabCut by the gamma that
# lifts its mean to it: a flash at night leaves each apple's limb nearly black, and GrabCut then
# gives the limb to the black background. Chosen on perturbed truth masks (docs/tuning.md).
DARK_WINDOW_MEAN = 0.3
MIN_GAMMA = 0.35
# Refine windows at most this long (pixels), larger apples scaled down and back: chosen on the
# stereo development set against 96 px and full resolution (docs/tuning.md).
DEFAULT_MAX_SIDE_PX = 160


class RefineMethod(enum.Enum):
    """How :class:`RefinedSegmenter` redraws each mask."""

    RING = "ring"
    GRABCUT = "grabcut"


def _disk(radius_px: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius_px + 1, 2 * radius_px + 1))


def band_px(area_px: int) -> int:
    """The band half-width, pixels, for a mask of ``area_px`` pixels."""
    return max(MIN_BAND_PX, int(round(BAND_FRACTION * np.sqrt(area_px / np.pi))))


def _zones(mask: np.ndarray, band: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(core, band, ring) of a bool window mask: eroded mask, the uncertain band around the
    outline, and a ring of background just outside it."""
    m8 = mask.astype(np.uint8)
    core = cv2.erode(m8, _disk(band)).astype(bool)
    grown = cv2.dilate(m8, _disk(band)).astype(bool)
    outer = cv2.dilate(m8, _disk(2 * band)).astype(bool)
    return core, grown & ~core, outer & ~grown


def _lab_bins(crop_bgr: np.ndarray) -> np.ndarray:
    lab = cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2LAB).astype(np.int32)
    b = lab * RING_BINS // 256
    return (b[..., 0] * RING_BINS + b[..., 1]) * RING_BINS + b[..., 2]


def refine_ring(crop_bgr: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
    """The ring route on one window: ``crop_bgr`` (h, w, 3) uint8, ``mask`` (h, w) bool the
    coarse mask in it. Returns the refined bool mask, or None where it cannot refine."""
    band = band_px(int(mask.sum()))
    core, uncertain, ring = _zones(mask, band)
    if core.sum() < MIN_REFINE_AREA_PX // 4 or ring.sum() < MIN_REFINE_AREA_PX // 4:
        return None
    bins = _lab_bins(crop_bgr)
    n = RING_BINS ** 3
    # Laplace smoothing: a colour seen in neither sample stays at the prior.
    fg = (np.bincount(bins[core], minlength=n) + 1.0) / (core.sum() + n)
    bg = (np.bincount(bins[ring], minlength=n) + 1.0) / (ring.sum() + n)
    prior = np.where(mask, MASK_PRIOR[0], MASK_PRIOR[1])
    p_fg = fg[bins] * prior
    apple = np.where(uncertain, p_fg > bg[bins] * (1 - prior), core)
    return ndimage.binary_fill_holes(largest_component(apple))


def lift_shadows(crop_bgr: np.ndarray) -> np.ndarray:
    """``crop_bgr`` with its dark tones spread out (a gamma below 1) when its mean grey level is
    below :data:`DARK_WINDOW_MEAN`; a brighter window is returned as it is.

    >>> dark = np.full((4, 4, 3), 20, np.uint8)
    >>> int(lift_shadows(dark)[0, 0, 0]) > 20, int(lift_shadows(dark + 100)[0, 0, 0])
    (True, 120)
    """
    mean = float(cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2GRAY).mean()) / 255.0
    if mean >= DARK_WINDOW_MEAN:
        return crop_bgr
    gamma = max(MIN_GAMMA, np.log(DARK_WINDOW_MEAN) / np.log(max(mean, 1e-3)))
    lut = np.round(255.0 * (np.arange(256) / 255.0) ** gamma).astype(np.uint8)
    return cv2.LUT(crop_bgr, lut)


def refine_grabcut(crop_bgr: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
    """The GrabCut route on one window (arguments and result as :func:`refine_ring`); a dark
    window is brightened first (:func:`lift_shadows`)."""
    band = band_px(int(mask.sum()))
    core, uncertain, ring = _zones(mask, band)
    if core.sum() < MIN_REFINE_AREA_PX // 4 or ring.sum() < MIN_REFINE_AREA_PX // 4:
        return None
    gc = np.full(mask.shape, cv2.GC_BGD, np.uint8)
    gc[uncertain & ~mask] = cv2.GC_PR_BGD
    gc[uncertain & mask] = cv2.GC_PR_FGD
    gc[core] = cv2.GC_FGD
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    # GrabCut starts its colour models with k-means from OpenCV's (thread-local) random state:
    # seeded, so that one image gives one outline whatever ran before (the view process too).
    cv2.setRNGSeed(GRABCUT_SEED)
    image = lift_shadows(crop_bgr)
    sample = np.ascontiguousarray(gc[::GMM_INIT_STEP, ::GMM_INIT_STEP])
    n_apple = int(np.count_nonzero((sample == cv2.GC_FGD) | (sample == cv2.GC_PR_FGD)))
    mode = cv2.GC_INIT_WITH_MASK
    if min(n_apple, sample.size - n_apple) >= MIN_REFINE_AREA_PX // 4:
        # the models' k-means on the sample (no iteration); the iteration below relearns them
        # from every pixel of the window
        cv2.grabCut(np.ascontiguousarray(image[::GMM_INIT_STEP, ::GMM_INIT_STEP]), sample,
                    None, bgd, fgd, 0, cv2.GC_INIT_WITH_MASK)
        mode = cv2.GC_EVAL
    cv2.grabCut(image, gc, None, bgd, fgd, GRABCUT_ITERATIONS, mode)
    apple = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
    return ndimage.binary_fill_holes(largest_component(apple))


_METHODS: dict[RefineMethod, Callable[[np.ndarray, np.ndarray], np.ndarray | None]] = {
    RefineMethod.RING: refine_ring,
    RefineMethod.GRABCUT: refine_grabcut,
}


def _refine_window(crop_bgr: np.ndarray, mask: np.ndarray, method: RefineMethod,
                   max_side_px: int | None) -> np.ndarray | None:
    """One window refined, at most ``max_side_px`` on its long side (a larger window is
    refined scaled down and its result scaled back up, bilinearly)."""
    h, w = mask.shape
    scale = 1.0 if max_side_px is None else min(1.0, max_side_px / max(h, w))
    if scale == 1.0:
        return _METHODS[method](crop_bgr, mask)
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    small = cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
    refined = _METHODS[method](cv2.resize(crop_bgr, size, interpolation=cv2.INTER_AREA), small)
    if refined is None:
        return None
    return cv2.resize(refined.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) > 0.5


def _refine_in_place(image_bgr: np.ndarray, masks: np.ndarray, method: RefineMethod,
                     max_side_px: int | None, which: np.ndarray | None = None) -> np.ndarray:
    """Refine ``masks[i]`` for every ``i`` in ``which`` (default all), writing each result
    into ``masks``; returns the (N, 4) tight boxes of all masks afterwards. Works in each
    mask's window only: a 1280x960 view's full-size masks are scanned once, never copied."""
    h, w = image_bgr.shape[:2]
    boxes = boxes_from_masks(masks)
    for i in range(len(masks)) if which is None else which:
        x1, y1, x2, y2 = boxes[i].astype(int)
        area = int(np.count_nonzero(masks[i, y1:y2, x1:x2]))
        if area < MIN_REFINE_AREA_PX:
            continue
        pad = 2 * band_px(area) + 1
        r0, r1, c0, c1 = max(0, y1 - pad), min(h, y2 + pad), max(0, x1 - pad), min(w, x2 + pad)
        window = masks[i, r0:r1, c0:c1]
        refined = _refine_window(np.ascontiguousarray(image_bgr[r0:r1, c0:c1]), window, method,
                                 max_side_px)
        if refined is None or (refined & window).sum() < MIN_KEPT_FRACTION * area:
            continue
        masks[i, r0:r1, c0:c1] = refined   # the coarse mask lies inside its box, so in the window
        box = boxes_from_masks(refined[None])[0]
        boxes[i] = box + [c0, r0, c0, r0] if box[2] > 0 else 0.0
    return boxes


def refine_masks(image_bgr: np.ndarray, masks: np.ndarray,
                 method: RefineMethod | str = RefineMethod.GRABCUT, *,
                 max_side_px: int | None = None) -> np.ndarray:
    """Every mask of ``masks`` (N, H, W) bool refined on ``image_bgr`` (H, W, 3) uint8 BGR, in a
    window of twice the band around it; a mask that cannot be refined is returned as it is.
    ``max_side_px`` caps the window's long side that the refinement works on (None: full
    resolution), for speed on large apples.

    >>> img = np.zeros((60, 60, 3), np.uint8); img[15:45, 15:45] = (40, 200, 120)
    >>> coarse = np.zeros((1, 60, 60), bool); coarse[0, 18:48, 12:42] = True
    >>> refined = refine_masks(img, coarse)[0]     # the 30 x 30 square, not the shifted guess
    >>> bool(refined[15:45, 15:45].mean() > 0.99 and refined.sum() <= 900)
    True
    """
    out = masks.copy()
    _refine_in_place(image_bgr, out, RefineMethod(method), max_side_px)
    return out


class RefinedSegmenter:
    """A detector's instances with refined masks (:func:`refine_masks`); boxes are the refined
    masks' tight boxes, scores, labels and label names the detector's. Only ``apple``
    instances are refined (a calyx keeps its mask).

    >>> img = np.zeros((60, 60, 3), np.uint8); img[15:45, 15:45] = (40, 200, 120)
    >>> coarse = np.zeros((1, 60, 60), bool); coarse[0, 18:48, 12:42] = True
    >>> seg = RefinedSegmenter(lambda im: Instances.from_masks(coarse))
    >>> seg(img).boxes_xyxy.tolist()
    [[15.0, 15.0, 45.0, 45.0]]
    """

    def __init__(self, detector: Callable[[np.ndarray], Instances], *,
                 method: RefineMethod | str = RefineMethod.GRABCUT,
                 max_side_px: int | None = DEFAULT_MAX_SIDE_PX) -> None:
        expect(callable(detector), "a detector callable (image_bgr) -> Instances",
               type(detector).__name__)
        valid = [m.value for m in RefineMethod]
        expect(isinstance(method, RefineMethod) or method in valid, f"method among {valid}",
               repr(method))
        expect(max_side_px is None or int(max_side_px) >= 16, "max_side_px >= 16 or None",
               max_side_px)
        self.detector = detector
        self.method = RefineMethod(method)
        self.max_side_px = None if max_side_px is None else int(max_side_px)

    def __repr__(self) -> str:
        return (f"RefinedSegmenter({self.detector!r}, method={self.method.value!r}, "
                f"max_side_px={self.max_side_px})")

    def __call__(self, image_bgr: np.ndarray) -> Instances:
        image_bgr = check_image_bgr(image_bgr)
        found = self.detector(image_bgr)
        expect(isinstance(found, Instances), "a detector returning Instances",
               type(found).__name__)
        if len(found) == 0:
            return found
        apple = (np.array([found.label_names[int(k)] == "apple" for k in found.labels])
                 if "apple" in found.label_names else np.ones(len(found), bool))
        masks = found.masks.copy()
        refined_boxes = _refine_in_place(image_bgr, masks, self.method, self.max_side_px,
                                         np.flatnonzero(apple))
        keep = refined_boxes[:, 2] > 0
        boxes = np.where(apple[:, None], refined_boxes, found.boxes_xyxy)
        return Instances(boxes[keep], masks[keep], found.scores[keep], found.labels[keep],
                         found.label_names)


__all__ = ["RefineMethod", "RefinedSegmenter", "band_px", "lift_shadows", "refine_grabcut",
           "refine_masks", "refine_ring"]
