"""A second stage that finds each apple's calyx in an upscaled crop of the apple.

Why a second stage: a calyx is about 0.37 of its apple's diameter when it faces the camera,
14 px in a 640 px orchard tile and 9 px at the apple model's 416 px training input, close to
the 8 px stride of YOLO's finest head; the one-stage model never learned it
(docs/model-cards.md). Cut
out and scaled so the apple fills most of ``crop_px`` pixels, the same calyx is 30-40 px.

:func:`crop_affine` is the one definition of the crop, shared by training
(:mod:`fruitloc.train._data`, ``crop_px``) and inference (:class:`CalyxCropSegmenter`): a square
of ``CROP_SCALE`` times the box's longer side, centred on the box, scaled to ``crop_px``; parts
outside the image are grey 114 (the YOLO letterbox padding).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from fruitloc.errors import expect
from fruitloc.segmentation._yolo_onnx import nms
from fruitloc.types import Instances, boxes_from_masks

CROP_SCALE = 1.3
"""Crop side / the apple box's longer side (room for a box that is a little too small)."""

CROP_PAD_VALUE = 114
"""Grey outside the image (YOLO's letterbox padding)."""

MIN_ON_APPLE = 0.25
"""A calyx found in a crop is kept when at least this fraction of it lies on the crop's own
apple mask (a neighbour's calyx in the same crop is found in the neighbour's crop). Chosen on
the 40 rendered development views, seed 2000 (docs/tuning.md)."""

MIN_CALYX_ON_APPLE = 0.5
"""A calyx belongs to the apple whose mask holds most of it, at least this share
(:func:`assign_calyxes`)."""

CALYX_NMS_IOU = 0.5
"""Of calyxes whose boxes overlap by more than this IoU the higher-scoring one is kept: one
calyx found in the crops of two overlapping apple boxes (the apple model's NMS IoU). Checked
on the 40 rendered development views, seed 2000 (docs/tuning.md)."""


def crop_affine(box_xyxy, crop_px: int, scale: float = CROP_SCALE,
                shift_xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The 2x3 affine (``cv2.warpAffine`` convention) from image pixels to the crop of
    ``box_xyxy``: a square of ``scale`` x the box's longer side around the box centre (moved
    by ``shift_xy`` times that side, training jitter), mapped to ``crop_px`` x ``crop_px``.

    >>> crop_affine((10, 20, 30, 60), 52, scale=1.3).round(3).tolist()
    [[1.0, 0.0, 6.0], [0.0, 1.0, -14.0]]
    """
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    side = scale * max(x2 - x1, y2 - y1, 1.0)
    cx = 0.5 * (x1 + x2) + shift_xy[0] * side
    cy = 0.5 * (y1 + y2) + shift_xy[1] * side
    k = crop_px / side
    # pixel centres: image (cx, cy) lands on the crop's centre (crop_px / 2, crop_px / 2)
    return np.array([[k, 0.0, crop_px / 2 - k * cx], [0.0, k, crop_px / 2 - k * cy]])


def cut_crop(image: np.ndarray, affine: np.ndarray, crop_px: int, *, nearest: bool = False,
             pad_value: int = CROP_PAD_VALUE) -> np.ndarray:
    """``image`` (an image, or a uint8 label map with ``nearest=True``) seen through
    ``affine``, ``crop_px`` square."""
    return cv2.warpAffine(image, affine, (crop_px, crop_px),
                          flags=cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT,
                          borderValue=(pad_value,) * 3 if image.ndim == 3 else pad_value)


def _mask_in_image(crop_mask: np.ndarray, affine: np.ndarray, image_hw: tuple[int, int]
                   ) -> np.ndarray:
    """A crop's bool mask back in the image: full size, warped only inside the crop's window."""
    h, w = image_hw
    inverse = cv2.invertAffineTransform(affine)
    n = crop_mask.shape[0]
    corners = inverse @ np.array([[0, 0, 1], [n, 0, 1], [0, n, 1], [n, n, 1]], float).T
    x0, y0 = np.maximum(np.floor(corners.min(axis=1)).astype(int), 0)
    x1 = min(int(np.ceil(corners[0].max())), w)
    y1 = min(int(np.ceil(corners[1].max())), h)
    out = np.zeros((h, w), bool)
    if x1 <= x0 or y1 <= y0:
        return out
    window = affine.copy()
    window[:, 2] += affine[:, :2] @ np.array([x0, y0], float)   # window pixel -> crop pixel
    out[y0:y1, x0:x1] = cv2.warpAffine(crop_mask.astype(np.uint8), window, (x1 - x0, y1 - y0),
                                       flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                       borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0
    return out


class CalyxCropSegmenter:
    """Apples from ``apples``, then each apple's calyx from ``calyx`` run on its crop.

    Parameters
    ----------
    apples : a segmenter (``image_bgr -> Instances``) whose ``apple`` instances are kept; its
        own ``calyx`` instances are replaced
    calyx : a segmenter run on each ``crop_px`` square crop (:func:`crop_affine`), whose
        ``calyx`` instances are taken (a YOLO-seg model trained on such crops:
        ``fruitloc.train`` with ``data.crop_px``)
    crop_px : side of the crops, pixels (the calyx model's training size)

    ``__call__(image_bgr)`` returns the apples followed by the calyxes, labels ``apple`` and
    ``calyx``. A calyx is kept when at least ``MIN_ON_APPLE`` of it lies on its crop's apple
    mask; its mask is the calyx model's (not cut to the apple's, whose coarser edge cost mask
    AP on the rendered development views, docs/tuning.md), its score the calyx model's. Calyxes
    found twice (in the crops of overlapping apple boxes) are suppressed (``CALYX_NMS_IOU``).
    """

    def __init__(self, apples: Any, calyx: Any, *, crop_px: int = 128) -> None:
        expect(int(crop_px) >= 32, "crop_px >= 32", crop_px)
        self.apples, self.calyx, self.crop_px = apples, calyx, int(crop_px)

    def __repr__(self) -> str:
        return f"CalyxCropSegmenter({self.apples!r}, {self.calyx!r}, crop_px={self.crop_px})"

    def __call__(self, image_bgr: np.ndarray) -> Instances:
        found = self.apples(image_bgr)
        apples = found.of_label("apple")
        names = ("apple", "calyx")
        masks, scores = [], []
        affines = [crop_affine(box, self.crop_px) for box in apples.boxes_xyxy]
        crops = [cut_crop(image_bgr, a, self.crop_px) for a in affines]
        # one onnxruntime run for all crops where the calyx model can (YoloOnnxSegmenter)
        batch = getattr(self.calyx, "run_batch", None)
        found_in_crops = batch(crops) if batch else [self.calyx(c) for c in crops]
        for affine, apple_mask, in_crop in zip(affines, apples.masks, found_in_crops):
            if "calyx" not in in_crop.label_names:
                continue
            in_crop = in_crop.of_label("calyx")
            for crop_mask, score in zip(in_crop.masks, in_crop.scores):
                mask = _mask_in_image(crop_mask, affine, image_bgr.shape[:2])
                if (mask & apple_mask).sum() >= MIN_ON_APPLE * max(mask.sum(), 1):
                    masks.append(mask)
                    scores.append(score)
        calyx_masks = np.array(masks, bool).reshape(-1, *image_bgr.shape[:2])
        calyx_boxes, scores = boxes_from_masks(calyx_masks), np.asarray(scores, float)
        keep = np.sort(nms(calyx_boxes, scores, np.zeros(len(scores), np.int64), CALYX_NMS_IOU))
        n_apples, n_calyx = len(apples), len(keep)
        return Instances(
            np.concatenate([apples.boxes_xyxy, calyx_boxes[keep]]),
            np.concatenate([apples.masks, calyx_masks[keep]]),
            np.concatenate([apples.scores, scores[keep]]),
            np.r_[np.zeros(n_apples, np.int64), np.ones(n_calyx, np.int64)], names)


def assign_calyxes(apple_masks: np.ndarray, calyx_masks: np.ndarray,
                   calyx_scores: np.ndarray) -> np.ndarray:
    """For each apple, the index of its calyx (-1: none): a calyx goes to the apple whose mask
    holds most of it (at least :data:`MIN_CALYX_ON_APPLE`); of two on one apple the higher
    scoring is kept.

    >>> a = np.zeros((2, 4, 4), bool); a[0, :2] = True; a[1, 2:] = True
    >>> c = np.zeros((1, 4, 4), bool); c[0, 3, 1:3] = True
    >>> assign_calyxes(a, c, np.array([0.9])).tolist()
    [-1, 0]
    """
    out = np.full(len(apple_masks), -1, np.int64)
    best = np.full(len(apple_masks), -np.inf)
    for j, (mask, score) in enumerate(zip(calyx_masks, calyx_scores)):
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        if not len(rows) or not len(apple_masks):
            continue
        window = np.s_[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]   # the calyx's box only
        area = mask[window].sum()
        overlap = (apple_masks[(slice(None),) + window] & mask[window]).reshape(
            len(apple_masks), -1).sum(axis=1)
        i = int(np.argmax(overlap))
        if overlap[i] >= MIN_CALYX_ON_APPLE * area and score > best[i]:
            out[i], best[i] = j, score
    return out
