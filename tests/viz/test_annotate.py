"""The annotated stereo picture: shape, and marks where the apples and dropped apples are."""

from __future__ import annotations

import numpy as np

from fruitloc.types import Fruit, Instances
from fruitloc.viz import annotate_stereo, mark_target


def _instances(boxes, hw=(120, 160)):
    masks = np.zeros((len(boxes), *hw), bool)
    for m, (x1, y1, x2, y2) in zip(masks, boxes):
        m[y1:y2, x1:x2] = True
    return Instances.from_masks(masks)


def test_side_by_side_with_points_boxes_and_drops():
    left_img = np.zeros((120, 160, 3), np.uint8)
    right_img = np.zeros_like(left_img)
    left = _instances([(60, 40, 90, 70), (10, 90, 30, 110)])
    right = _instances([(40, 40, 70, 70), (120, 10, 140, 30)])
    fruit = Fruit(id=0, position_m=np.array([0.0, 0.0, 0.8]), diameter_m=0.07, score=1.0,
                  box_left=(60, 40, 90, 70), box_right=(40, 40, 70, 70),
                  points_left=np.array([[75.0, 55.0]]), points_right=np.array([[55.0, 55.0]]),
                  depths_m=np.array([0.8]), sd_m=0.0, lp=1.0, cov=0.0, pa=1.0, match_cost=0.01,
                  left_index=0, right_index=0)
    out = annotate_stereo(left_img, right_img, left, right, [fruit], left_only=[1], right_only=[1])
    assert out.shape == (120, 320, 3) and out.dtype == np.uint8
    assert out[55, 75].any() and out[55, 160 + 55].any()          # the centre in both views
    assert out[55, 100:200].any(axis=1).all()                      # joined by a line
    assert (out[90, 10] == (0, 0, 255)).all()                      # dropped: red box corner
    assert (out[10, 160 + 120] == (0, 0, 255)).all()
    assert not annotate_stereo(left_img, right_img, Instances.empty((120, 160)),
                               Instances.empty((120, 160)), []).any(axis=2)[60:, :].any()


def test_mark_target_draws_the_outline_where_the_apple_projects():
    K = np.array([[300.0, 0, 160], [0, 300, 120], [0, 0, 1]])
    canvas = np.zeros((240, 640, 3), np.uint8)
    out = mark_target(canvas, np.array([0.1, 0.0, 1.0]), 0.04, K, "t", ok=True)
    assert canvas.sum() == 0                              # a copy: the input is untouched
    # the apple projects about (190, 120) with a 12 px radius: green round that ring
    v, u = np.mgrid[0:240, 0:640]
    ring = np.abs(np.hypot(u - 190, v - 120) - 12) <= 1.5
    green = (out[:, :, 1] > 100) & (out[:, :, 2] < 60)
    assert np.count_nonzero(green & ring) > 0.3 * np.count_nonzero(ring)   # a 1 px line in 3
    assert not out[:, 320:].any() and not out[:60, :].any()
    failed = mark_target(canvas, np.array([0.1, 0.0, 1.0]), 0.04, K, "t", ok=False)
    assert np.count_nonzero((failed[:, :, 2] > 180) & (failed[:, :, 0] > 180) & ring) > 0
