"""Texture depth of a fitted sphere (stereo/_photo.py) on rendered apples with known centres."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.stereo import localize_pair
from fruitloc.stereo._photo import refine_scale
from fruitloc.synth import render_stereo, sample_stereo_scene


@pytest.fixture(scope="module")
def one_apple():
    """One apple about 1.1 m away, near the image centre, 23 px in radius; exactly rectified
    rig (rectified frame = left frame)."""
    scene = sample_stereo_scene(8, image_wh=(640, 480), n_apples=1, occluders=False,
                                rectified=True, lighting="overcast", distance_range_m=(1.0, 1.2))
    render = render_stereo(scene, 8)
    apple = scene.apples[0]
    return (scene.rig.rectification, render.left, render.right, render.left_visible == 1,
            render.right_visible == 1, apple.center_m, apple.radius_m)


def _disparity_px(rect, centre_m):
    return rect.fx_px * rect.baseline_m / centre_m[2]


@pytest.mark.parametrize("depth_error", [0.985, 1.02])
def test_texture_recovers_the_depth_of_a_wrong_sphere(one_apple, depth_error):
    rect, left, right, lmask, rmask, centre, radius = one_apple
    # A sphere too near or too far along the left ray: the left silhouette is unchanged, the
    # disparity is off by 1.5-2 % (about 1.5-2 px here).
    photo = refine_scale(left, right, lmask, rmask, centre * depth_error, radius * depth_error,
                         rect)
    assert photo, photo.reason
    assert photo.zncc > 0.8 and photo.n_pixels > 500
    true_d = _disparity_px(rect, centre)
    start_d = _disparity_px(rect, centre * depth_error)
    refined_d = _disparity_px(rect, photo.scale * depth_error * centre)
    assert abs(start_d - true_d) > 0.9
    # Texture noise on a 23 px apple is about 0.15 px (0.35 px is 6 mm at this distance).
    assert abs(refined_d - true_d) < 0.35


def test_texture_ignores_what_the_right_view_hides(one_apple):
    rect, left, right, lmask, rmask, centre, radius = one_apple
    right = right.copy()
    cols = np.flatnonzero(rmask.any(axis=0))
    hidden = np.zeros_like(rmask)
    hidden[:, (cols[0] + cols[-1]) // 2:] = True
    right[hidden & rmask] = (40, 120, 40)       # a flat green leaf over the right half
    photo = refine_scale(left, right, lmask, rmask & ~hidden, centre * 1.02, radius * 1.02,
                         rect)
    assert photo, photo.reason
    assert abs(_disparity_px(rect, photo.scale * 1.02 * centre) - _disparity_px(rect, centre)) \
        < 0.35


def test_texture_less_apples_are_refused(one_apple):
    rect, left, right, lmask, rmask, centre, radius = one_apple
    left, right = left.copy(), right.copy()
    left[lmask] = (30, 30, 200)
    right[rmask] = (30, 30, 200)
    photo = refine_scale(left, right, lmask, rmask, centre, radius, rect)
    assert not photo and photo.scale == 1.0 and "ZNCC" in photo.reason
    tiny = np.zeros_like(lmask)
    tiny[:3, :3] = True
    assert "textured pixels" in refine_scale(left, right, tiny, rmask, centre, radius,
                                              rect).reason


def test_sphere_texture_method_in_localize_pair(one_apple):
    rect, left, right, lmask, rmask, centre, radius = one_apple
    loc = localize_pair(lmask, rmask, rect, method="sphere+texture", left_image=left,
                        right_image=right)
    assert loc and loc.method in ("sphere", "sphere+texture")
    assert abs(_disparity_px(rect, loc.position_m) - _disparity_px(rect, centre)) < 0.35
    with pytest.raises(Exception, match="left_image and right_image"):
        localize_pair(lmask, rmask, rect, method="sphere+texture")
