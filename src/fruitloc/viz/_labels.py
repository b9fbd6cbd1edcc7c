"""Pictures of annotations: each object's box, polygon or mask and class name on its image."""

from __future__ import annotations

import cv2
import numpy as np

from fruitloc.datasets import LabelledImage
from fruitloc.viz._annotate import _colour, _label

FILL_ALPHA = 0.35  # opacity of polygon and mask tints
REFERENCE_WIDTH_PX = 640  # line widths and text scale grow with the image from this width
COLOUR_OFFSET = 2  # class 0 gets _colour(2), a cyan-blue that reads on red apples and leaves


def draw_labels(image_bgr: np.ndarray, labelled: LabelledImage,
                class_names: tuple[str, ...] = ()) -> np.ndarray:
    """A copy of ``image_bgr`` (H, W, 3) uint8 BGR with ``labelled``'s annotations drawn: a
    tinted polygon or mask, the box, and the class name, one colour per class (the index in
    ``class_names``; labels not in it come after)."""
    canvas = image_bgr.copy()
    h, w = canvas.shape[:2]
    scale = max(w / REFERENCE_WIDTH_PX, 0.5)
    thick = max(1, round(2 * scale))
    names = list(class_names)
    tint = canvas.copy()
    for ann in labelled.annotations:
        if ann.label not in names:
            names.append(ann.label)
        colour = _colour(names.index(ann.label) + COLOUR_OFFSET)
        if ann.mask is not None and ann.mask.shape == (h, w):
            tint[ann.mask] = colour
        elif ann.polygon is not None:
            cv2.fillPoly(tint, [np.round(ann.polygon).astype(np.int32)], colour)
    cv2.addWeighted(tint, FILL_ALPHA, canvas, 1 - FILL_ALPHA, 0, dst=canvas)
    for ann in labelled.annotations:
        colour = _colour(names.index(ann.label) + COLOUR_OFFSET)
        if ann.polygon is not None:
            cv2.polylines(canvas, [np.round(ann.polygon).astype(np.int32)], True, colour, thick,
                          cv2.LINE_AA)
        x1, y1, x2, y2 = (int(round(v)) for v in ann.box_xyxy)
        cv2.rectangle(canvas, (x1, y1), (x2 - 1, y2 - 1), colour, thick)
        _label(canvas, ann.label, (x1, y1 - 3), colour, 0.4 * scale)
    return canvas
