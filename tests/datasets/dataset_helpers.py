"""Helpers of the dataset tests: tiny images, annotation comparison."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from fruitloc.datasets import LabelledImage

IMAGE_WH = (64, 48)


def write_png(path: Path, size_wh=IMAGE_WH) -> Path:
    """A small grey PNG at ``path`` (folders made)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    w, h = size_wh
    cv2.imwrite(str(path), np.full((h, w, 3), 90, np.uint8))
    return path


def same_annotations(a: LabelledImage, b: LabelledImage, tol_px: float = 1e-2) -> None:
    """Assert ``b`` holds the annotations of ``a`` (labels, boxes, polygons and masks)."""
    assert a.size_wh == b.size_wh
    assert Path(a.image_path).resolve().name == Path(b.image_path).resolve().name
    assert len(a.annotations) == len(b.annotations)
    for x, y in zip(a.annotations, b.annotations):
        assert x.label == y.label
        np.testing.assert_allclose(x.box_xyxy, y.box_xyxy, atol=tol_px)
        if x.polygon is not None:
            np.testing.assert_allclose(x.polygon, y.polygon, atol=tol_px)
        if x.mask is not None:
            assert y.mask is not None and np.array_equal(x.mask, y.mask)


