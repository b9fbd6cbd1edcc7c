"""Stereo pose (StereoConfig.pose): the calyx found in both views gives the apple's direction
centre -> calyx (its rim on the fitted sphere, or its triangulated centroid), checked against a
rendered scene's exact calyx axes."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.evaluation._stereo import with_calyx_pixels
from fruitloc.metrics import LocalizationEval
from fruitloc.pipeline import StereoConfig, StereoLocator
from fruitloc.segmentation import DEFAULT_CALYX_MODEL
from fruitloc.synth import load_scene, render_stereo, sample_stereo_scene, write_scene

pytestmark = pytest.mark.skipif(not DEFAULT_CALYX_MODEL.is_file(),
                                reason="the shipped calyx model is not in this source tree")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    s = sample_stereo_scene(11, image_wh=(1280, 960), n_apples=6, lighting="overcast",
                            rectified=True, distance_range_m=(0.5, 0.8))
    folder = tmp_path_factory.mktemp("pose") / "scene_0000"
    write_scene(render_stereo(s, 11), s, folder)
    return load_scene(folder)


def test_poses_point_at_the_calyx(scene):
    plain = StereoLocator(scene.rig, StereoConfig(parallel_views=False)).locate(scene.left,
                                                                                 scene.right)
    result = StereoLocator(scene.rig, StereoConfig(parallel_views=False, pose=True)).locate(
        scene.left, scene.right)
    assert all(f.pose is None for f in plain.fruits)
    # the pose is added, nothing else changes
    assert [tuple(f.position_m) for f in plain.fruits] == [tuple(f.position_m) for f in
                                                            result.fruits]
    posed = [f for f in result.fruits if f.pose is not None]
    assert posed and all(abs(np.linalg.norm(f.pose) - 1) < 1e-9 for f in posed)
    ev = LocalizationEval()
    ev.update_from_result(result, with_calyx_pixels(scene))
    p = ev.compute()["pose"]
    assert p["angle_error_deg_calyx_in_both"]["n"] >= 1, p
    assert p["angle_error_deg_calyx_in_both"]["median"] < 15.0, p


def test_both_stereo_pose_methods_point_at_the_calyx(scene):
    # which is better is measured on the stereo benchmark (bench/pose.py), not on two apples
    medians = {}
    for method in ("robust", "paper004"):
        result = StereoLocator(scene.rig, StereoConfig(parallel_views=False, pose=True,
                                                       pose_method=method)).locate(
            scene.left, scene.right)
        ev = LocalizationEval()
        ev.update_from_result(result, with_calyx_pixels(scene))
        p = ev.compute()["pose"]
        assert p["by_calyx_visibility"]["full"]["n_matched"] + p["by_calyx_visibility"][
            "partial"]["n_matched"] >= 1, p
        medians[method] = p["angle_error_deg_calyx_in_both"]["median"]
    assert medians["robust"] < 10.0 and medians["paper004"] < 10.0, medians


def test_an_unknown_pose_method_is_refused():
    from fruitloc.errors import InputError

    with pytest.raises(InputError, match="pose_method"):
        StereoConfig(pose=True, pose_method="guess")
