"""Rectified triangulation (paper 000 Eqs. 1-3, geometry corrected) and the rotation back."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fruitloc.camera import StereoRig
from fruitloc.errors import InputError
from fruitloc.stereo import rect_to_left, triangulate

# f = 1000 px, B = 0.1 m, principal point (640, 480), 1280x960
RECT = StereoRig.rectified((1280, 960), 1000.0, 640.0, 480.0, 0.1).rectification


def test_known_answer():
    # uL = 740, uR = 690: d = 50 px, Z = 1000 * 0.1 / 50 = 2 m
    # X = (740 - 640) * 2 / 1000 = 0.2 m, Y = (380 - 480) * 2 / 1000 = -0.2 m
    # second point: uL = 640, uR = 540: d = 100, Z = 1 m, X = 0, Y = (530 - 480) * 1 / 1000 = 0.05
    tri = triangulate([[740.0, 380.0], [640.0, 530.0]], [[690.0, 380.0], [540.0, 530.0]], RECT)
    assert tri and tri.reason == ""
    np.testing.assert_allclose(tri.points_in_rect, [[0.2, -0.2, 2.0], [0.0, 0.05, 1.0]], atol=1e-12)
    np.testing.assert_allclose(tri.disparity_px, [50, 100])
    np.testing.assert_allclose(tri.depths_m, [2.0, 1.0])
    # position = mean of the two points = (0.1, -0.075, 1.5)
    np.testing.assert_allclose(tri.position_in_rect, [0.1, -0.075, 1.5], atol=1e-12)


def test_fy_differs_from_fx():
    # fy = 500: Y = (380 - 480) * 2 / 500 = -0.4 m; X and Z use fx as before
    rect = StereoRig.rectified((1280, 960), 1000.0, 640.0, 480.0, 0.1, fy=500.0).rectification
    tri = triangulate([[740.0, 380.0]], [[690.0, 380.0]], rect)
    np.testing.assert_allclose(tri.points_in_rect, [[0.2, -0.4, 2.0]], atol=1e-12)


def test_row_error_is_reported_not_used():
    # vR = 383: the row error vL - vR = -3 px is reported; Y still uses vL
    tri = triangulate([[740.0, 380.0]], [[690.0, 383.0]], RECT)
    assert tri.row_error_px.tolist() == [-3.0]
    np.testing.assert_allclose(tri.points_in_rect, [[0.2, -0.2, 2.0]], atol=1e-12)


def test_non_positive_disparity_is_refused():
    # d = 700 - 700 = 0 and 700 - 710 = -10: neither is divided by
    tri = triangulate([[700.0, 480.0], [700.0, 480.0]], [[700.0, 480.0], [710.0, 480.0]], RECT)
    assert not tri
    assert tri.failed.tolist() == [0, 1]
    assert "[0, 1]" in tri.reason and "<= 0" in tri.reason
    assert np.isnan(tri.points_in_rect).all() and np.isnan(tri.position_in_rect).all()
    assert tri.depths_m.shape == (0,)


def test_mixed_valid_and_refused_points():
    # point 0: d = 50 -> (0.2, -0.2, 2); point 1: d = -5 refused; the position is point 0 alone
    tri = triangulate([[740.0, 380.0], [600.0, 480.0]], [[690.0, 380.0], [605.0, 480.0]], RECT)
    assert tri and tri.valid.tolist() == [True, False] and tri.failed.tolist() == [1]
    np.testing.assert_allclose(tri.position_in_rect, [0.2, -0.2, 2.0], atol=1e-12)
    assert np.isnan(tri.points_in_rect[1]).all()


def test_empty_input_gives_empty_falsy_result():
    tri = triangulate(np.empty((0, 2)), np.empty((0, 2)), RECT)
    assert not tri and tri.points_in_rect.shape == (0, 3) and tri.reason == ""


@pytest.mark.parametrize("left, right", [
    (np.zeros((2, 3)), np.zeros((2, 3))),      # not (N, 2)
    (np.zeros((2, 2)), np.zeros((3, 2))),      # different lengths
])
def test_bad_shapes_raise(left, right):
    with pytest.raises(InputError, match="expected"):
        triangulate(left, right, RECT)


def test_rect_to_left_known_rotation():
    # left_from_rect = rotation of +90 deg about y: (x, y, z) -> (z, y, -x)
    # rectified (0, 0, 2) -> left (2, 0, 0); (1, 2, 3) -> (3, 2, -1)
    R = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    np.testing.assert_allclose(rect_to_left([[0.0, 0, 2], [1, 2, 3]], R), [[2, 0, 0], [3, 2, -1]],
                               atol=1e-12)
    np.testing.assert_allclose(rect_to_left(np.array([0.0, 0, 2]), R), [2, 0, 0], atol=1e-12)
    assert np.isnan(rect_to_left([[np.nan] * 3], R)).all()
    with pytest.raises(InputError, match="left_from_rect"):
        rect_to_left([[0.0, 0, 1]], np.eye(2))


def test_round_trip_through_a_rotated_rig():
    # A rig whose right camera is rotated 2 deg about y and 1 deg about x: rectification rotates
    # the left camera by R1, so a point P in the physical left frame is R1 @ P = left_from_rect.T
    # @ P in the rectified frame. Project it there (uR sees it B to the left), triangulate, and
    # rotate back: P again, to floating point.
    K = np.array([[900.0, 0, 640], [0, 900, 480], [0, 0, 1]])
    R = cv2.Rodrigues(np.array([np.radians(1.0), np.radians(2.0), 0.0]))[0]
    rig = StereoRig((1280, 960), K, np.zeros(5), K, np.zeros(5), R, np.array([-0.12, 0.0, 0.01]))
    rect = rig.rectification
    assert not np.allclose(rect.left_from_rect, np.eye(3))
    points_in_left = np.array([[0.1, -0.05, 1.2], [-0.2, 0.1, 0.8]])
    p = points_in_left @ rect.left_from_rect          # rows: left_from_rect.T @ P
    uL = rect.fx_px * p[:, 0] / p[:, 2] + rect.cx_px
    uR = rect.fx_px * (p[:, 0] - rect.baseline_m) / p[:, 2] + rect.cx_px
    v = rect.fy_px * p[:, 1] / p[:, 2] + rect.cy_px
    tri = triangulate(np.c_[uL, v], np.c_[uR, v], rect)
    np.testing.assert_allclose(tri.points_in_rect, p, atol=1e-12)
    np.testing.assert_allclose(rect_to_left(tri.points_in_rect, rect.left_from_rect),
                               points_in_left, atol=1e-12)
