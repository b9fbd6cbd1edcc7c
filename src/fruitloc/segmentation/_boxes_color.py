"""Boxes from any detector, then colour inside each box: paper 001 s2.2-2.3.

Paper 001 detects apples with Faster R-CNN (s2.2) and then separates apple pixels from the
background *inside each detected bounding box* by colour (s2.3), chromatic aberration and its
ratio (Eqs. 2, 3) being the rule it adopts. :class:`BoxesColorSegmenter` does the same with any
box detector (a segmenter whose boxes are used and whose masks are ignored, e.g. ``yolo``):

1. the box is rounded to the pixels whose centres it contains (``x1 <= u + 0.5 < x2``,
   likewise v), clipped to the image; a box with no pixel left is dropped;
2. the colour rule (:mod:`._color`) runs on the box's crop only, so the Otsu rules compute
   their threshold on the box's own pixels, as the paper does per detection;
3. the largest 8-connected component is kept (a neighbouring apple or a red leaf cut by the
   box is dropped) and its holes are filled (specular highlights, the calyx);
4. when nothing is left (the rule found no apple colour in the box, e.g. a green or dark
   apple), the mask falls back to the ellipse inscribed in the box: the detector's box is
   still taken for an apple, and its ellipse is the best shape guess.

The boxes, scores, labels and label names of the result are the detector's (boxes clipped to
the image); only the masks are the colour rule's, always inside their box.
"""

from __future__ import annotations

import enum
import inspect
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
from scipy import ndimage

from fruitloc.errors import InputError, expect
from fruitloc.segmentation._color import (
    check_image_bgr,
    chromatic_mask,
    hsv_window_mask,
    hue_mask,
    otsu_a_mask,
    otsu_r_mask,
)
from fruitloc.types import Instances


class BoxRule(enum.Enum):
    """The colour rule run inside each box (names as in the segmenter registry)."""

    CHROMATIC = "chromatic"
    """:func:`chromatic_mask`, paper 001 Eqs. 2, 3 (the paper's choice)."""
    HUE = "hue"
    """:func:`hue_mask`, paper 001 s2.3."""
    OTSU_R = "otsu-r"
    """:func:`otsu_r_mask`, Otsu on R computed over the box's pixels."""
    OTSU_A = "otsu-a"
    """:func:`otsu_a_mask`, Otsu on Lab a computed over the box's pixels."""
    COLOR = "color"
    """:func:`hsv_window_mask`, fruitloc's tuned HSV window."""


_RULES: dict[BoxRule, Callable[..., np.ndarray]] = {
    BoxRule.CHROMATIC: chromatic_mask,
    BoxRule.HUE: hue_mask,
    BoxRule.OTSU_R: otsu_r_mask,
    BoxRule.OTSU_A: otsu_a_mask,
    BoxRule.COLOR: hsv_window_mask,
}

DEFAULT_RULE: BoxRule = BoxRule.CHROMATIC
"""Paper 001 s2.3 adopts chromatic aberration and its ratio for the in-box segmentation."""


def box_pixel_range(box_xyxy: np.ndarray, image_hw: tuple[int, int]) -> tuple[int, int, int, int]:
    """Rows and columns ``(r0, r1, c0, c1)`` (half-open) whose pixel centres lie in the box.

    >>> box_pixel_range(np.array([30.0, 20.0, 71.0, 61.0]), (80, 100))
    (20, 61, 30, 71)
    """
    h, w = image_hw
    x1, y1, x2, y2 = (float(x) for x in box_xyxy)
    c0, c1 = (int(np.clip(np.ceil(x - 0.5), 0, w)) for x in (x1, x2))
    r0, r1 = (int(np.clip(np.ceil(y - 0.5), 0, h)) for y in (y1, y2))
    return r0, r1, c0, c1


def inscribed_ellipse(height_px: int, width_px: int) -> np.ndarray:
    """Bool (height, width) mask of the ellipse inscribed in a box of that many pixels.

    Pixel centres ``(u + 0.5, v + 0.5)`` within the ellipse centred on the box with semi-axes
    ``width / 2`` and ``height / 2`` are set; the middle row and column are always set.

    >>> inscribed_ellipse(3, 5).astype(int).tolist()
    [[0, 1, 1, 1, 0], [1, 1, 1, 1, 1], [0, 1, 1, 1, 0]]
    """
    v = (np.arange(height_px) + 0.5 - height_px / 2) / (height_px / 2)
    u = (np.arange(width_px) + 0.5 - width_px / 2) / (width_px / 2)
    return v[:, None] ** 2 + u[None, :] ** 2 <= 1.0


def largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected component of a bool mask (all False if the mask is empty)."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8),
                                                                connectivity=8)
    if count <= 1:
        return np.zeros(mask.shape, bool)
    biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return labels == biggest


def nested(masks: np.ndarray, boxes_xyxy: np.ndarray, candidates: np.ndarray,
           fraction: float) -> np.ndarray:
    """(N,) bool: which of the ``candidates`` masks (N, H, W), each inside its box's pixels
    (:func:`box_pixel_range`), have at least ``fraction`` of their pixels inside a larger
    candidate that is not itself nested (largest first)."""
    hw = masks.shape[1:]
    windows = [box_pixel_range(box, hw) for box in boxes_xyxy]
    area = masks.sum(axis=(1, 2))
    out = np.zeros(len(masks), bool)
    kept: list[int] = []
    for i in sorted(np.flatnonzero(candidates), key=lambda k: -area[k]):
        (a0, a1, b0, b1) = windows[i]
        for j in kept:
            r0, r1 = max(a0, windows[j][0]), min(a1, windows[j][1])
            c0, c1 = max(b0, windows[j][2]), min(b1, windows[j][3])
            if (r0 < r1 and c0 < c1 and np.count_nonzero(
                    masks[i, r0:r1, c0:c1] & masks[j, r0:r1, c0:c1]) >= fraction * area[i]):
                out[i] = True
                break
        else:
            kept.append(i)
    return out


class BoxesColorSegmenter:
    """A box detector followed by paper 001's in-box colour segmentation.

    Parameters
    ----------
    detector : callable ``(image_bgr) -> Instances``; its boxes, scores, labels and label names
        are used, its masks ignored (any fruitloc segmenter, e.g. ``make_segmenter("yolo")``)
    rule : BoxRule or its name (``"chromatic"`` (default, the paper's), ``"hue"``, ``"otsu-r"``,
        ``"otsu-a"``, ``"color"``)
    rule_params : dict, keyword arguments of the rule (e.g. ``{"min_ratio": 1.2}``)
    min_fraction : float in [0, 1), the kept component must cover more than this fraction of
        the box's pixels, else the box gets the ellipse; 0 (default): only an empty result does
    nested_fraction : float in (0, 1] or None, drop an instance when at least this fraction of
        its mask lies inside the mask of a larger one kept (two boxes on one apple give the
        same component, or a part of it); None (default, as the paper): keep every box

    I/O contract: ``__call__(image_bgr)`` takes a uint8 BGR (H, W, 3) image and returns
    :class:`Instances` with one instance per detector box that covers at least one pixel
    centre: the box clipped to the image, the detector's score and label, and a mask (H, W)
    inside the box that is the largest connected component of the rule's pixels with holes
    filled, or, when that is empty (or under ``min_fraction``), **the ellipse inscribed in the
    box**. :attr:`last_fallbacks` holds, after each call, which instances got the ellipse.

    >>> image = np.zeros((40, 40, 3), np.uint8); image[10:30, 10:30] = (60, 40, 200)
    >>> box = Instances(np.array([[5.0, 5, 35, 35]]), np.zeros((1, 40, 40), bool), [0.9], [0])
    >>> seg = BoxesColorSegmenter(lambda img: box)
    >>> int(seg(image).masks[0].sum()), seg.last_fallbacks.tolist()
    (400, [False])
    """

    def __init__(self, detector: Callable[[np.ndarray], Instances], *,
                 rule: BoxRule | str = DEFAULT_RULE, rule_params: dict[str, Any] | None = None,
                 min_fraction: float = 0.0, nested_fraction: float | None = None) -> None:
        expect(callable(detector), "a detector callable (image_bgr) -> Instances",
               type(detector).__name__)
        valid = [r.value for r in BoxRule]
        expect(isinstance(rule, BoxRule) or rule in valid, f"rule among {valid}", repr(rule))
        expect(0.0 <= float(min_fraction) < 1.0, "min_fraction in [0, 1)", min_fraction)
        expect(nested_fraction is None or 0.0 < float(nested_fraction) <= 1.0,
               "nested_fraction in (0, 1] or None", nested_fraction)
        self.nested_fraction = None if nested_fraction is None else float(nested_fraction)
        self.detector = detector
        self.rule = BoxRule(rule)
        self.rule_params = dict(rule_params or {})
        self.min_fraction = float(min_fraction)
        self.last_fallbacks = np.zeros(0, bool)
        # a wrong rule parameter fails now, not on the first image
        try:
            _RULES[self.rule](np.zeros((1, 1, 3), np.uint8), **self.rule_params)
        except TypeError as exc:
            raise InputError(f"expected parameters of {_RULES[self.rule].__name__}, got "
                             f"{sorted(self.rule_params)}") from exc

    def __repr__(self) -> str:
        return (f"BoxesColorSegmenter({self.detector!r}, rule={self.rule.value!r}, "
                f"rule_params={self.rule_params}, min_fraction={self.min_fraction}, "
                f"nested_fraction={self.nested_fraction})")

    def box_mask(self, crop_bgr: np.ndarray) -> np.ndarray | None:
        """The mask inside one box's crop (h, w, 3), or None when the ellipse must stand in."""
        raw = _RULES[self.rule](crop_bgr, **self.rule_params)
        kept = ndimage.binary_fill_holes(largest_component(raw))
        area = int(kept.sum())
        if area == 0 or area <= self.min_fraction * kept.size:
            return None
        return kept

    def __call__(self, image_bgr: np.ndarray) -> Instances:
        image_bgr = check_image_bgr(image_bgr)
        h, w = image_bgr.shape[:2]
        found = self.detector(image_bgr)
        expect(isinstance(found, Instances), "a detector returning Instances",
               type(found).__name__)
        if "apple" in found.label_names:
            found = found.of_label("apple")   # boxes of other classes (calyx) are not apples
        boxes = np.clip(found.boxes_xyxy, 0.0, [w, h, w, h])
        masks = np.zeros((len(found), h, w), bool)
        fallbacks = np.zeros(len(found), bool)
        keep = np.zeros(len(found), bool)
        for i, box in enumerate(boxes):
            r0, r1, c0, c1 = box_pixel_range(box, (h, w))
            if r0 >= r1 or c0 >= c1:
                continue
            keep[i] = True
            mask = self.box_mask(image_bgr[r0:r1, c0:c1])
            if mask is None:
                mask, fallbacks[i] = inscribed_ellipse(r1 - r0, c1 - c0), True
            masks[i, r0:r1, c0:c1] = mask
        if self.nested_fraction is not None:
            keep &= ~nested(masks, boxes, keep, self.nested_fraction)
        self.last_fallbacks = fallbacks[keep]
        return Instances(boxes[keep], masks[keep], found.scores[keep], found.labels[keep],
                         found.label_names)


#: Keyword parameters of :class:`BoxesColorSegmenter` after the detector.
PARAMS = tuple(inspect.signature(BoxesColorSegmenter.__init__).parameters)[2:]


__all__ = ["BoxRule", "BoxesColorSegmenter", "DEFAULT_RULE", "PARAMS", "box_pixel_range",
           "inscribed_ellipse", "largest_component", "nested"]
