"""Feature points on tiny hand-made masks: paper 001's two-point traversal, the four extremes."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.stereo import (POINT_METHODS, PointMethod, feature_point_pairs, feature_points,
                             point_method)


def _square() -> np.ndarray:
    # rows 2..4, columns 3..6 of an 8 x 10 mask
    m = np.zeros((8, 10), bool)
    m[2:5, 3:7] = True
    return m


def _disc() -> np.ndarray:
    # (u - 5)^2 + (v - 5)^2 <= 4 in 11 x 11: row 3 holds only u = 5, column 3 only v = 5
    vv, uu = np.mgrid[0:11, 0:11]
    return (uu - 5) ** 2 + (vv - 5) ** 2 <= 4


def _l_shape() -> np.ndarray:
    # vertical bar rows 1..5, columns 1..2; foot rows 4..5, columns 1..5
    #   . . . . . . .
    #   . X X . . . .
    #   . X X . . . .
    #   . X X . . . .
    #   . X X X X X .
    #   . X X X X X .
    m = np.zeros((7, 7), bool)
    m[1:6, 1:3] = True
    m[4:6, 1:6] = True
    return m


def test_four_points_square():
    # leftmost column 3 holds rows 2, 3, 4 -> median 3; rightmost column 6 -> (6, 3)
    # top row 2 holds columns 3..6 -> median 4.5; bottom row 4 -> (4.5, 4)
    assert feature_points(_square(), "four").tolist() == [[3, 3], [6, 3], [4.5, 2], [4.5, 4]]


def test_two_points_square():
    # top-left traversal: column 3 top-down -> first pixel row 2; bottom-right: column 6
    # bottom-up from row 7 -> first pixel row 4
    assert feature_points(_square(), "two").tolist() == [[3, 2], [6, 4]]


def test_disc():
    # the disc's extremes are single pixels: (3, 5), (7, 5), (5, 3), (5, 7)
    assert feature_points(_disc(), "four").tolist() == [[3, 5], [7, 5], [5, 3], [5, 7]]
    # two-point: column 3's only pixel is row 5, column 7's only pixel is row 5; neither is at
    # the box's corner (3, 3) / (7, 7), the traversal walks past the empty corner pixels
    assert feature_points(_disc(), "two").tolist() == [[3, 5], [7, 5]]


def test_l_shape():
    # leftmost column 1: rows 1..5 -> median 3 -> (1, 3); rightmost column 5: rows 4, 5 -> 4.5
    # top row 1: columns 1, 2 -> 1.5 -> (1.5, 1); bottom row 5: columns 1..5 -> 3 -> (3, 5)
    assert feature_points(_l_shape(), "four").tolist() == [[1, 3], [5, 4.5], [1.5, 1], [3, 5]]
    # two-point: column 1 top-down -> row 1; column 5 bottom-up -> row 5
    assert feature_points(_l_shape(), "two").tolist() == [[1, 1], [5, 5]]


def test_box_limits_the_traversal_and_offsets_points():
    # two squares; the box (x1, y1, x2, y2) = (6, 0, 10, 8) holds only the right one
    m = np.zeros((8, 10), bool)
    m[1:3, 0:2] = True
    m[4:7, 7:9] = True            # rows 4..6, columns 7..8
    # four: leftmost (7, median 4..6 = 5), rightmost (8, 5), top (7.5, 4), bottom (7.5, 6)
    assert feature_points(m, "four", (6, 0, 10, 8)).tolist() == [[7, 5], [8, 5], [7.5, 4], [7.5, 6]]
    assert feature_points(m, "two", (6.5, 0.2, 10, 8)).tolist() == [[7, 4], [8, 6]]
    assert feature_points(m, "two").tolist() == [[0, 1], [8, 6]]   # whole mask


def test_pairs_follow_a_shift():
    # the right mask is the left one moved 2 px left: every point moves by (-2, 0), same order
    left = np.zeros((11, 14), bool)
    left[:, 3:] = _disc()
    right = np.zeros_like(left)
    right[:, 1:12] = _disc()
    for method in ("two", "four"):
        pl, pr = feature_point_pairs(left, right, method)
        np.testing.assert_array_equal(pl - pr, np.tile([2.0, 0.0], (len(pl), 1)))
        assert pl.dtype == np.float64 and pl.shape == ((2, 2) if method == "two" else (4, 2))


def test_method_registry():
    assert POINT_METHODS == ("two", "four", "sphere", "circle", "sphere+texture", "dense")
    assert point_method("two") is PointMethod.TWO
    assert feature_points(_square(), PointMethod.TWO).tolist() == [[3, 2], [6, 4]]
    with pytest.raises(InputError, match=r"expected a feature-point method in \('two', 'four', "
                                         r"'sphere', 'circle', 'sphere\+texture', 'dense'\), "
                                         r"got 'three'"):
        feature_points(_square(), "three")


def test_bad_masks_raise():
    with pytest.raises(InputError, match="apple pixels"):
        feature_points(np.zeros((4, 4), bool))
    with pytest.raises(InputError, match="apple pixels"):
        feature_points(_square(), "four", (0, 0, 2, 2))   # the box misses the square
    with pytest.raises(InputError, match="bool mask"):
        feature_points(_square().astype(np.uint8))
    with pytest.raises(InputError, match="box"):
        feature_points(_square(), "four", (5, 0, 5, 8))   # empty box


def test_silhouette_methods_are_not_feature_points():
    with pytest.raises(InputError, match="silhouette fits go through localize_pair"):
        feature_points(_square(), "sphere")
