"""localize_pair: a sphere projected analytically into a rectified pair, located again."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fruitloc.camera import StereoRig
from fruitloc.stereo import localize_pair

FX, B = 800.0, 0.12                     # px, m
W, H = 640, 480


def _disc(u: float, v: float, r: float) -> np.ndarray:
    vv, uu = np.mgrid[0:H, 0:W]
    return (uu - u) ** 2 + (vv - v) ** 2 <= r * r


def _sphere_pair(center_rect, radius_m, rect):
    """Filled circles at the sphere's projected centre and radius ``fx * r / Z`` in both views.

    (The exact silhouette of a sphere is a slightly larger ellipse; both views share its size,
    so the disparity of matching silhouette points is the centre's, ``fx * B / Z``.)
    """
    x, y, z = center_rect
    u_left = rect.fx_px * x / z + rect.cx_px
    u_right = rect.fx_px * (x - rect.baseline_m) / z + rect.cx_px
    v = rect.fy_px * y / z + rect.cy_px
    r_px = rect.fx_px * radius_m / z
    return _disc(u_left, v, r_px), _disc(u_right, v, r_px)


def _rotated_rig():
    K = np.array([[FX, 0, 320], [0, FX, 240], [0, 0, 1]])
    R = cv2.Rodrigues(np.array([0.0, np.radians(1.5), np.radians(0.5)]))[0]
    return StereoRig((W, H), K, np.zeros(5), K, np.zeros(5), R, np.array([-B, 0.0, 0.0]))


@pytest.mark.parametrize("method", ["two", "four"])
@pytest.mark.parametrize("center", [(0.05, -0.03, 0.9), (-0.12, 0.08, 1.4), (0.0, 0.0, 0.6)])
def test_sphere_round_trip(method, center):
    rect = _rotated_rig().rectification
    center = np.array(center)
    radius_m = 0.04
    left, right = _sphere_pair(center, radius_m, rect)
    loc = localize_pair(left, right, rect, method=method, match_cost=0.05)
    assert loc and loc.match_cost == 0.05
    z = center[2]
    # Bounds: each silhouette point sits on a pixel centre, so its disparity is off by < 1 px
    # and its (u, v) by <= 0.5 px (the four-point medians are exact by symmetry).
    # dZ = Z^2 / (fx B) * 1 px; dX <= 0.5 px * Z / fx + |X| / Z * dZ (same for Y)
    dz = z * z / (rect.fx_px * rect.baseline_m)               # e.g. 0.81 / 96 = 8.4 mm at 0.9 m
    assert abs(loc.position_in_rect_m[2] - z) < dz
    dxy = 0.5 * z / rect.fx_px + np.abs(center[:2]) / z * dz
    if method == "two":
        # paper 001's points are the top of the leftmost column and the bottom of the rightmost
        # one: for a disc both lie within sqrt(r_px) px of the equator, so v is off by that
        dxy = dxy + np.sqrt(rect.fx_px * radius_m / z) * z / rect.fx_px
    assert np.all(np.abs(loc.position_in_rect_m[:2] - center[:2]) < dxy)
    # physical left frame: the same point rotated by left_from_rect
    np.testing.assert_allclose(loc.position_m, rect.left_from_rect @ loc.position_in_rect_m,
                               atol=1e-12)
    # diameter = mask width * Z / fx: width is 2 r fx / Z within 1 px -> 2 r within
    # Z / fx + 2 r dZ / Z
    assert abs(loc.diameter_m - 2 * radius_m) < z / rect.fx_px + 2 * radius_m * dz / z
    # spread of the feature depths: all within dZ of each other
    assert loc.depths_m.shape == (2 if method == "two" else 4,)
    assert loc.sd_m < dz and loc.lp > 1 - dz / z and loc.pa > 1 - dz / z and loc.cov < dz / z


def test_negative_disparity_gives_a_falsy_result():
    # the right disc lies right of the left one: d < 0 for every point, nothing is divided
    rect = StereoRig.rectified((W, H), FX, 320.0, 240.0, B).rectification
    loc = localize_pair(_disc(300, 240, 20), _disc(340, 240, 20), rect)
    assert not loc and "<= 0" in loc.reason
    assert np.isnan(loc.position_m).all() and np.isnan(loc.diameter_m) and np.isnan(loc.sd_m)
    assert np.isnan(loc.depths_m).all() and loc.points_left.shape == (4, 2)


def _apples_in_a_row(n: int, rect, occluded: bool = False):
    """``n`` apples side by side at 0.7-1.2 m seen by ``rect``: left and right masks (n, H, W),
    boxes (n, 4) and their pairs (i with i); every third one with a leaf over its left side in
    the left view when ``occluded``."""
    from fruitloc.stereo import StereoPair
    rng = np.random.default_rng(3)
    left, right = [], []
    for k in range(n):
        z = rng.uniform(0.7, 1.2)
        x = (k - (n - 1) / 2) * 0.05 * z / 0.9
        masks = _sphere_pair((x, rng.uniform(-0.05, 0.05), z), 0.035, rect)
        if occluded and k % 3 == 0:
            u, v = np.argwhere(masks[0])[:, ::-1].mean(axis=0)
            masks[0][int(v) - 30:int(v) + 30, :int(u) - 5] = False
        left.append(masks[0])
        right.append(masks[1])
    boxes = []
    for stack in (left, right):
        b = []
        for m in stack:
            vv, uu = np.nonzero(m)
            b.append([uu.min(), vv.min(), uu.max() + 1, vv.max() + 1])
        boxes.append(np.array(b, float))
    pairs = [StereoPair(k, k, tuple(boxes[1][k]), 0.01 * k, 0.9,
                        float(boxes[0][k, 0] - boxes[1][k, 0])) for k in range(n)]
    return np.array(left), np.array(right), boxes[0], boxes[1], pairs


@pytest.mark.parametrize("method", ["two", "four", "sphere", "circle"])
def test_localize_pairs_is_localize_pair_of_each_apple(method):
    # 7 apples: the compiled work is split over two threads (THREADED_ITEMS), in pair order
    from fruitloc.stereo import localize_pairs
    from fruitloc.stereo._threads import THREADED_ITEMS

    rect = StereoRig.rectified((W, H), FX, 320.0, 240.0, B).rectification
    left, right, lboxes, rboxes, pairs = _apples_in_a_row(7, rect, occluded=True)
    assert len(pairs) >= THREADED_ITEMS
    batch = localize_pairs(pairs, left, right, lboxes, rboxes, rect, method=method)
    assert len(batch) == len(pairs)
    for p, loc in zip(pairs, batch):
        one = localize_pair(left[p.left], right[p.right], rect, method=method,
                            left_box_xyxy=lboxes[p.left], right_box_xyxy=rboxes[p.right],
                            match_cost=p.cost, disparity_hint_px=p.disparity_px)
        assert loc.method == one.method and loc.match_cost == p.cost
        for field in ("position_m", "position_in_rect_m", "points_left", "points_right",
                      "depths_m"):
            np.testing.assert_array_equal(getattr(loc, field), getattr(one, field))
        for field in ("diameter_m", "sd_m", "lp", "cov", "pa"):
            assert getattr(loc, field) == getattr(one, field)
        assert bool(loc) and loc.reason == one.reason


def test_localize_pairs_refuses_bad_input_and_takes_no_pairs():
    from fruitloc.errors import InputError
    from fruitloc.stereo import localize_pairs

    rect = StereoRig.rectified((W, H), FX, 320.0, 240.0, B).rectification
    left, right, lboxes, rboxes, pairs = _apples_in_a_row(3, rect)
    assert localize_pairs([], left, right, lboxes, rboxes, rect, method="sphere") == []
    with pytest.raises(InputError, match="bool masks of shape"):
        localize_pairs(pairs, left.astype(np.uint8), right, lboxes, rboxes, rect)
    with pytest.raises(InputError, match="left indices within the 2 masks"):
        localize_pairs(pairs, left[:2], right, lboxes, rboxes, rect)
    outside = lboxes.copy()
    outside[1] = [W + 5, 10, W + 30, 40]
    with pytest.raises(InputError, match="box inside the 640x480 mask"):
        localize_pairs(pairs, left, right, outside, rboxes, rect)
    with pytest.raises(InputError, match=r"a box \(x1, y1, x2, y2\)"):
        localize_pairs(pairs, left, right, lboxes, np.where(rboxes > 0, np.nan, 0), rect)
    empty = right.copy()
    empty[2] = False
    with pytest.raises(InputError, match="apple pixels inside the box"):
        localize_pairs(pairs, left, empty, lboxes, rboxes, rect, method="sphere")
