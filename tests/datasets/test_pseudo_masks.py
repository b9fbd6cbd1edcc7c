"""Tests of fruitloc.datasets._pseudo_masks: box -> ellipse / colour / GrabCut masks."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fruitloc.datasets._pseudo_masks import (PseudoMaskMethod, ellipse_mask, pseudo_masks,
                                             stretch_to_box)
from fruitloc.errors import InputError

HW = (120, 160)


def _iou(a, b):
    return np.logical_and(a, b).sum() / np.logical_or(a, b).sum()


def _scene(seed=0, occluder=False):
    """Textured green foliage with a red disc (centre (70, 60), radius 25); its mask and box."""
    rng = np.random.default_rng(seed)
    img = np.empty((*HW, 3), np.uint8)
    img[:] = (40, 110, 50)
    img = np.clip(img + rng.normal(0, 12, img.shape), 0, 255).astype(np.uint8)
    disc = np.zeros(HW, np.uint8)
    cv2.circle(disc, (70, 60), 25, 1, -1)
    shade = np.clip(np.array([35, 35, 190]) + rng.normal(0, 10, (*HW, 3)), 0, 255)
    img[disc > 0] = shade[disc > 0].astype(np.uint8)
    truth = disc > 0
    if occluder:                                   # a leaf across the disc's right side
        leaf = np.zeros(HW, np.uint8)
        cv2.ellipse(leaf, (88, 60), (14, 30), 0, 0, 360, 1, -1)
        img[leaf > 0] = (45, 140, 60)
        truth &= leaf == 0
    rows, cols = np.flatnonzero(truth.any(1)), np.flatnonzero(truth.any(0))
    box = np.array([[cols[0], rows[0], cols[-1] + 1, rows[-1] + 1]], np.float64)
    return img, truth, box


@pytest.mark.parametrize("method", list(PseudoMaskMethod))
def test_red_disc_in_its_box_gives_iou_above_0_9(method):
    img, truth, box = _scene()
    masks = pseudo_masks(img, box, method=method)
    assert masks.shape == (1, *HW) and masks.dtype == bool
    assert _iou(masks[0], truth) > 0.9


def test_grabcut_beats_the_ellipse_on_an_occluded_disc():
    img, truth, box = _scene(1, occluder=True)
    ellipse = pseudo_masks(img, box, method="ellipse")[0]
    grabcut = pseudo_masks(img, box, method="grabcut")[0]
    assert _iou(grabcut, truth) > _iou(ellipse, truth) + 0.05
    assert _iou(grabcut, truth) > 0.85


def test_masks_stay_in_their_boxes_and_are_deterministic():
    img, _, box = _scene(2)
    boxes = np.vstack([box, [[5, 5, 40, 30]]])
    a = pseudo_masks(img, boxes)
    b = pseudo_masks(img, boxes)
    assert np.array_equal(a, b)
    for m, (x1, y1, x2, y2) in zip(a, boxes.astype(int)):
        outside = m.copy()
        outside[y1:y2, x1:x2] = False
        assert m.any() and not outside.any()


def test_flat_image_falls_back_to_the_ellipse():
    img = np.full((*HW, 3), 128, np.uint8)
    box = np.array([[40.0, 30.0, 90.0, 80.0]])
    assert np.array_equal(pseudo_masks(img, box)[0], ellipse_mask(box[0], HW))


def _mask_box(mask):
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    return (cols[0], rows[0], cols[-1] + 1, rows[-1] + 1)


@pytest.mark.parametrize("method", list(PseudoMaskMethod))
def test_masks_span_their_boxes(method):
    # A box tight around the visible fruit: each mask reaches all four of its sides.
    img, _, box = _scene(1, occluder=True)
    assert _mask_box(pseudo_masks(img, box, method=method)[0]) == tuple(box[0].astype(int))


def test_stretch_to_box_scales_the_mask_onto_the_box():
    mask = np.zeros((40, 50), bool)
    mask[10:20, 5:15] = True                            # a 10 x 10 square
    out = stretch_to_box(mask, (20.0, 4.0, 40.0, 34.0))
    assert _mask_box(out) == (20, 4, 40, 34) and out.sum() == 20 * 30
    assert not stretch_to_box(np.zeros((4, 4), bool), (0, 0, 2, 2)).any()


def test_ellipse_mask_is_inscribed():
    m = ellipse_mask((10, 20, 30, 60), HW)
    rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
    assert (cols[0], cols[-1] + 1, rows[0], rows[-1] + 1) == (10, 30, 20, 60)
    assert abs(m.sum() - np.pi * 10 * 20) < 0.05 * np.pi * 10 * 20


def test_empty_boxes_give_no_masks():
    img, _, _ = _scene()
    assert pseudo_masks(img, np.empty((0, 4))).shape == (0, *HW)


def test_bad_input_raises():
    img, _, box = _scene()
    with pytest.raises(InputError, match="expected boxes of shape"):
        pseudo_masks(img, np.zeros(4))
    with pytest.raises(InputError, match="x1 < x2"):
        pseudo_masks(img, [[50, 10, 40, 30]])
    with pytest.raises(InputError, match="BGR uint8"):
        pseudo_masks(img.astype(np.float32), box)
    with pytest.raises(InputError, match="expected method"):
        pseudo_masks(img, box, method="snake")
