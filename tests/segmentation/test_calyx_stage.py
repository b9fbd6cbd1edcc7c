"""Tests of the calyx crop stage (fruitloc.segmentation._calyx) with stand-in segmenters."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.segmentation._calyx import (MIN_ON_APPLE, CalyxCropSegmenter, _mask_in_image,
                                          crop_affine, cut_crop)
from fruitloc.types import Instances

H, W = 120, 160


def _disc(shape_hw, centre_xy, radius) -> np.ndarray:
    m = np.zeros(shape_hw, np.uint8)
    cv2.circle(m, tuple(int(round(c)) for c in centre_xy), int(radius), 1, -1)
    return m.astype(bool)


def test_crop_maps_box_centre_to_crop_centre_and_side_to_scale():
    a = crop_affine((40, 30, 80, 50), 128, scale=1.25)      # side 1.25 * 40 = 50 px
    centre = a @ np.array([60.0, 40.0, 1.0])
    assert np.allclose(centre, [64, 64])
    assert np.isclose(a[0, 0], 128 / 50) and np.isclose(a[1, 1], 128 / 50)
    shifted = crop_affine((40, 30, 80, 50), 128, scale=1.25, shift_xy=(0.1, 0.0))
    assert np.allclose(shifted @ np.array([65.0, 40.0, 1.0]), [64, 64])   # 0.1 * 50 px


def test_crop_outside_image_is_grey():
    image = np.zeros((H, W, 3), np.uint8)
    crop = cut_crop(image, crop_affine((0, 0, 20, 20), 64), 64)
    assert (crop[0, 0] == 114).all() and (crop[40, 40] == 0).all()


def test_mask_round_trip_through_the_crop():
    mask = _disc((H, W), (100, 60), 15)
    affine = crop_affine((85, 45, 116, 76), 128)
    back = _mask_in_image(cut_crop(mask.astype(np.uint8), affine, 128, nearest=True, pad_value=0)
                          > 0, affine, (H, W))
    inter, union = (back & mask).sum(), (back | mask).sum()
    assert inter / union > 0.95


def test_mask_of_a_crop_hanging_off_the_image_is_clipped():
    affine = crop_affine((-20, -20, 10, 10), 64)
    back = _mask_in_image(np.ones((64, 64), bool), affine, (H, W))
    assert back.shape == (H, W) and back[0, 0] and not back[40, 40]


class _Apples:
    def __init__(self, masks):
        self.masks = np.array(masks)

    def __call__(self, image):
        return Instances.from_masks(self.masks, scores=np.full(len(self.masks), 0.9))


class _CalyxAt:
    """Finds one calyx disc at a fixed crop position (crop pixels)."""

    def __init__(self, centre_xy, radius=12, score=0.7):
        self.centre_xy, self.radius, self.score = centre_xy, radius, score

    def __call__(self, crop):
        m = _disc(crop.shape[:2], self.centre_xy, self.radius)[None]
        return Instances.from_masks(m, scores=[self.score], labels=[1])


def test_calyx_in_crop_centre_lands_on_the_apple_centre():
    apple = _disc((H, W), (60, 60), 25)
    seg = CalyxCropSegmenter(_Apples([apple]), _CalyxAt((64, 64)), crop_px=128)
    out = seg(np.zeros((H, W, 3), np.uint8))
    assert out.label_names == ("apple", "calyx") and out.labels.tolist() == [0, 1]
    calyx = out.masks[1]
    ys, xs = np.nonzero(calyx)
    assert abs(xs.mean() - 60) < 1.5 and abs(ys.mean() - 60) < 1.5
    # crop side 1.3 * 51 px -> 12 crop px are about 6 image px
    assert 4 < np.sqrt(calyx.sum() / np.pi) < 8
    assert out.scores[1] == pytest.approx(0.7)


def test_calyx_off_its_apple_is_dropped():
    apple = _disc((H, W), (60, 60), 25)
    seg = CalyxCropSegmenter(_Apples([apple]), _CalyxAt((120, 120), radius=10), crop_px=128)
    out = seg(np.zeros((H, W, 3), np.uint8))
    assert out.labels.tolist() == [0]


def test_calyx_straddling_its_apple_edge_is_kept():
    # a disc centred just outside the apple's edge: under half of it, more than a quarter, on
    # the apple (true calyxes straddle the apple model's mask edge)
    apple = _disc((H, W), (60, 60), 25)
    seg = CalyxCropSegmenter(_Apples([apple]), _CalyxAt((114, 64), radius=10), crop_px=128)
    out = seg(np.zeros((H, W, 3), np.uint8))
    assert out.labels.tolist() == [0, 1]
    on_apple = (out.masks[1] & apple).sum() / out.masks[1].sum()
    assert MIN_ON_APPLE <= on_apple < 0.5


def test_no_apples_gives_no_calyx():
    seg = CalyxCropSegmenter(_Apples(np.zeros((0, H, W), bool)), _CalyxAt((64, 64)))
    out = seg(np.zeros((H, W, 3), np.uint8))
    assert len(out) == 0 and out.masks.shape == (0, H, W)


def test_crop_px_validated():
    with pytest.raises(InputError, match="crop_px"):
        CalyxCropSegmenter(_Apples([]), _CalyxAt((0, 0)), crop_px=8)


def test_one_calyx_seen_in_two_overlapping_apple_crops_is_kept_once():
    # two detections of one apple (a box a little off): both crops find the calyx at the
    # apple's centre; it is one calyx
    apple = _disc((H, W), (60, 60), 25)
    near_copy = _disc((H, W), (62, 60), 25)
    seg = CalyxCropSegmenter(_Apples([apple, near_copy]), _CalyxAt((64, 64)), crop_px=128)
    out = seg(np.zeros((H, W, 3), np.uint8))
    assert out.labels.tolist() == [0, 0, 1]
    # two apples far apart keep a calyx each
    far = _disc((H, W), (125, 60), 25)
    out = CalyxCropSegmenter(_Apples([apple, far]), _CalyxAt((64, 64)), crop_px=128)(
        np.zeros((H, W, 3), np.uint8))
    assert out.labels.tolist() == [0, 0, 1, 1]
