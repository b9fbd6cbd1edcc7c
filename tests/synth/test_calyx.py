"""Tests of the synthetic calyx truth (``left_calyx`` / ``right_calyx`` of a StereoRender)."""

from __future__ import annotations

import dataclasses

import numpy as np

from fruitloc.synth import load_scene, render_stereo, sample_stereo_scene, write_scene
from fruitloc.synth._render import CALYX_BASIN_RAD

WH = (160, 120)


def _facing_scene(seed: int = 3):
    """One unoccluded apple in front of the camera with its calyx toward the camera (-z)."""
    scene = sample_stereo_scene(seed, image_wh=WH, n_apples=1, occluders=False)
    apple = scene.apples[0]
    centre = np.array([0.0, 0.0, 0.5])
    # Local +z (the calyx) along -z of the camera: a rotation of pi about x.
    facing = np.diag([1.0, -1.0, -1.0])
    apple = dataclasses.replace(apple, center_m=centre, left_from_apple=facing)
    return dataclasses.replace(scene, apples=(apple,))


def test_calyx_labels_are_inside_visible_apples():
    scene = sample_stereo_scene(7, image_wh=WH, n_apples=6)
    render = render_stereo(scene, 7)
    for calyx, visible in ((render.left_calyx, render.left_visible),
                           (render.right_calyx, render.right_visible)):
        assert calyx.dtype == np.uint16 and calyx.shape == visible.shape
        assert np.all(visible[calyx > 0] == calyx[calyx > 0])


def test_calyx_facing_the_camera_is_a_dark_disc_of_the_basin_size():
    scene = _facing_scene()
    render = render_stereo(scene, 0)
    calyx = render.left_calyx == 1
    apple = render.left_visible == 1
    assert calyx.any() and apple.sum() > 4 * calyx.sum()
    # The basin is a cap of angular radius CALYX_BASIN_RAD seen head-on: its image radius
    # over the apple's is about sin(CALYX_BASIN_RAD).
    ratio = np.sqrt(calyx.sum() / apple.sum())
    assert abs(ratio - np.sin(CALYX_BASIN_RAD)) < 0.06
    # Centred on the apple's image centre, and darker than the rest of the skin (the shading).
    vv, uu = np.nonzero(calyx)
    av, au = np.nonzero(apple)
    assert abs(vv.mean() - av.mean()) < 1.5 and abs(uu.mean() - au.mean()) < 1.5
    grey = render.left.mean(axis=2)
    assert grey[calyx].mean() < grey[apple & ~calyx].mean()


def test_calyx_away_from_the_camera_is_absent():
    scene = _facing_scene()
    apple = dataclasses.replace(scene.apples[0], left_from_apple=np.eye(3))   # calyx along +z
    render = render_stereo(dataclasses.replace(scene, apples=(apple,)), 0)
    assert render.left_visible.any() and not render.left_calyx.any()


def test_calyx_round_trip_and_determinism(tmp_path):
    scene = sample_stereo_scene(11, image_wh=WH, n_apples=5)
    a, b = render_stereo(scene, 1), render_stereo(scene, 1)
    assert np.array_equal(a.left_calyx, b.left_calyx)
    assert np.array_equal(a.right_calyx, b.right_calyx)
    loaded = load_scene(write_scene(a, scene, tmp_path / "s"))
    assert loaded.left_calyx.dtype == np.uint16
    assert np.array_equal(loaded.left_calyx, a.left_calyx)
    assert np.array_equal(loaded.right_calyx, a.right_calyx)


def test_load_scene_without_calyx_files_gives_none(tmp_path):
    scene = sample_stereo_scene(12, image_wh=(64, 48), n_apples=1)
    out = write_scene(render_stereo(scene, 0), scene, tmp_path / "s")
    (out / "left_calyx.png").unlink()
    (out / "right_calyx.png").unlink()
    loaded = load_scene(out)
    assert loaded.left_calyx is None and loaded.right_calyx is None
