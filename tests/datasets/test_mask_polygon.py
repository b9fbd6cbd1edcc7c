"""Masks to polygons: the outline on the pixel edges, so COCO's rasteriser gives the mask back."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fruitloc.datasets import mask_polygon, rle_decode
from fruitloc.train import simplified_polygon

mask_api = pytest.importorskip("pycocotools.mask")


def rasterised(polygon: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """``polygon`` filled as COCOeval fills a truth polygon (pycocotools ``frPyObjects``)."""
    rle = mask_api.frPyObjects([polygon.reshape(-1).astype(float).tolist()], *hw)
    return rle_decode(mask_api.merge(rle))


def largest_blob_filled(mask: np.ndarray) -> np.ndarray:
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    filled = np.zeros(mask.shape, np.uint8)
    cv2.drawContours(filled, [max(contours, key=cv2.contourArea)], 0, 1, cv2.FILLED)
    return filled.astype(bool)


def test_one_pixel_is_its_square():
    mask = np.zeros((4, 5), bool)
    mask[2, 3] = True
    assert sorted(map(tuple, mask_polygon(mask).tolist())) == [(3, 2), (3, 3), (4, 2), (4, 3)]


@pytest.mark.parametrize("seed", range(4))
def test_random_blobs_come_back_exactly(seed):
    rng = np.random.default_rng(seed)
    for _ in range(100):
        h, w = (int(v) for v in rng.integers(3, 40, 2))
        noise = rng.random((h, w))
        mask = (cv2.GaussianBlur(noise.astype(np.float32), (0, 0), rng.uniform(0.5, 3))
                > 0.5) if rng.random() < 0.5 else noise < 0.6
        if not mask.any():
            continue
        assert np.array_equal(rasterised(mask_polygon(mask), (h, w)),
                              largest_blob_filled(mask))


@pytest.mark.parametrize("radius", [2, 3, 6, 12])
def test_small_discs_survive_simplification(radius):
    # the centre-contour polygons used before gave a 13 px disc back as 8 px (IoU 0.4)
    mask = np.zeros((40, 40), np.uint8)
    cv2.circle(mask, (20, 19), radius, 1, -1)
    mask = mask.astype(bool)
    back = rasterised(simplified_polygon(mask), mask.shape)
    assert (back & mask).sum() / (back | mask).sum() >= 0.95


def test_empty_mask_has_no_polygon():
    assert mask_polygon(np.zeros((5, 5), bool)) is None
