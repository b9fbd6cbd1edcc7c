"""Tests of fruitloc.synth._render: geometry of the ray casting against analytic answers."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.synth import (StereoRender, StereoScene, occlusion_class, pixel_rays,
                            render_stereo, sample_stereo_scene)

WH = (320, 240)


def _with_apple(scene: StereoScene, center_m, radius_m=0.04) -> StereoScene:
    apple = dataclasses.replace(scene.apples[0], center_m=np.asarray(center_m, float),
                                radius_m=radius_m)
    return dataclasses.replace(scene, apples=(apple,))


def _centroid(mask: np.ndarray) -> np.ndarray:
    v, u = np.nonzero(mask)
    return np.array([u.mean(), v.mean()])


@pytest.fixture(scope="module")
def cluttered() -> tuple[StereoScene, StereoRender]:
    scene = sample_stereo_scene(3, image_wh=WH, n_apples=10, lighting="day",
                                distance_range_m=(0.5, 0.9))
    return scene, render_stereo(scene, 3)


def test_smoke_shapes_and_types(cluttered):
    scene, r = cluttered
    w, h = WH
    assert r.left.shape == r.right.shape == (h, w, 3) and r.left.dtype == np.uint8
    assert r.left_visible.shape == (h, w) and r.left_visible.dtype == np.uint16
    assert r.left_amodal.shape == (len(scene.apples), h, w) and r.left_amodal.dtype == bool
    assert [a["id"] for a in r.truth["apples"]] == list(range(len(scene.apples)))
    assert r.truth["image_wh"] == [w, h] and r.truth["lighting"] == "day"


def test_sphere_projects_to_its_analytic_ellipse():
    base = sample_stereo_scene(0, image_wh=WH, n_apples=1, rectified=True, occluders=False)
    center = np.array([0.1, -0.06, 0.7])
    r = render_stereo(_with_apple(base, center), 0)
    K = base.rig.K1
    f = K[0, 0]
    # The image of a sphere is an ellipse centred on the radial line between the projections
    # of its two tangent rays at angles alpha +- rho from the optical axis.
    alpha = np.arccos(center[2] / np.linalg.norm(center))
    rho = np.arcsin(0.04 / np.linalg.norm(center))
    radial = center[:2] / np.linalg.norm(center[:2])
    expected = K[:2, 2] + f * (np.tan(alpha + rho) + np.tan(alpha - rho)) / 2 * radial
    mask = r.left_visible == 1
    assert np.array_equal(mask, r.left_amodal[0])          # nothing in front of it
    assert np.abs(_centroid(mask) - expected).max() < 0.15
    projected = (K @ center)[:2] / center[2]
    assert np.abs(_centroid(mask) - projected).max() < 1.5
    apple = r.truth["apples"][0]
    assert apple["visible_fraction"] == {"left": 1.0, "right": 1.0}
    assert apple["occlusion_class"] == "slight"
    assert apple["center_m"] == center.tolist() and apple["radius_m"] == 0.04


def test_visible_labels_match_truth(cluttered):
    scene, r = cluttered
    for view in ("left", "right"):
        labels = getattr(r, f"{view}_visible")
        amodal = getattr(r, f"{view}_amodal")
        assert labels.max() <= len(scene.apples)
        for apple in r.truth["apples"]:
            i = apple["id"]
            vis = labels == i + 1
            assert not (vis & ~amodal[i]).any()              # visible part inside the silhouette
            if vis.any():
                v, u = np.nonzero(vis)
                assert apple[f"box_{view}"] == [u.min(), v.min(), u.max() + 1, v.max() + 1]
            else:
                assert apple[f"box_{view}"] is None
            if amodal[i].any():
                v, u = np.nonzero(amodal[i])
                assert apple[f"amodal_box_{view}"] == [u.min(), v.min(), u.max() + 1, v.max() + 1]
            frac = apple["visible_fraction"][view]
            assert 0.0 <= frac <= 1.0
            in_frame = apple[f"in_frame_fraction_{view}"]
            assert frac == pytest.approx(vis.sum() / amodal[i].sum() * in_frame if amodal[i].any() else 0.0)
            assert apple["occlusion"][view] == occlusion_class(frac)
        worst = max(apple["occlusion"].values(), key=("slight", "moderate", "severe",
                                                      "complete").index)
        assert apple["occlusion_class"] == worst
    # A cluttered scene has some occlusion.
    assert any(a["visible_fraction"]["left"] < 0.99 for a in r.truth["apples"])


def test_occlusion_class_thresholds():
    assert occlusion_class(1.0) == "slight" and occlusion_class(0.71) == "slight"
    assert occlusion_class(0.69) == "moderate" and occlusion_class(0.41) == "moderate"
    assert occlusion_class(0.39) == "severe" and occlusion_class(0.11) == "severe"
    assert occlusion_class(0.09) == "complete" and occlusion_class(0.0) == "complete"


def test_apple_outside_one_view_is_complete():
    base = sample_stereo_scene(1, image_wh=WH, n_apples=1, rectified=True, occluders=False)
    K = base.rig.K1
    z = 0.6
    # Centre on the left image's left border: half of it in the left view, all of it left of
    # the right image (disparity fx * b / z exceeds the radius fx * r / z as b > r).
    center = z * np.linalg.solve(K, [0.0, K[1, 2], 1.0])
    r = render_stereo(_with_apple(base, center, 0.035), 1)
    apple = r.truth["apples"][0]
    # the image border hides half of it: visible fractions count the whole apple
    assert apple["visible_fraction"]["left"] == pytest.approx(0.5, abs=0.02)
    assert apple["in_frame_fraction_left"] == pytest.approx(0.5, abs=0.02) and apple["box_left"][0] == 0
    assert apple["visible_fraction"]["right"] == 0.0 and apple["box_right"] is None
    assert apple["amodal_box_right"] is None and not r.right_amodal[0].any()
    assert apple["occlusion"] == {"left": "moderate", "right": "complete"}
    assert apple["occlusion_class"] == "complete"


def test_whole_silhouette_area_matches_the_rendered_one():
    from fruitloc.synth._truth import silhouette_area_px

    base = sample_stereo_scene(1, image_wh=WH, n_apples=1, rectified=True, occluders=False)
    for center in ([0.0, 0.0, 0.6], [0.08, -0.05, 0.7]):  # on and off the optical axis
        r = render_stereo(_with_apple(base, center, 0.035), 1)
        area = silhouette_area_px(np.array(center), 0.035, base.rig.K1)
        assert area == pytest.approx(r.left_amodal[0].sum(), rel=0.02)
        assert r.truth["apples"][0]["in_frame_fraction_left"] == pytest.approx(1.0, abs=0.02)


@pytest.fixture(scope="module")
def distorted() -> tuple[StereoScene, StereoRender]:
    base = sample_stereo_scene(2, image_wh=WH, n_apples=1, rectified=False, occluders=False)
    assert not base.rig.is_rectified and np.any(base.rig.D1 != 0)
    scene = _with_apple(base, [-0.12, 0.08, 0.75], 0.04)
    return scene, render_stereo(scene, 2)


def test_distorted_views_agree_with_projection(distorted):
    scene, r = distorted
    rig = scene.rig
    center = scene.apples[0].center_m.reshape(1, 3)
    for mask, rvec, tvec, K, D in ((r.left_amodal[0], np.zeros(3), np.zeros(3), rig.K1, rig.D1),
                                   (r.right_amodal[0], cv2.Rodrigues(rig.R)[0], rig.T, rig.K2, rig.D2)):
        uv, _ = cv2.projectPoints(center, rvec, tvec, K, D)
        assert np.abs(_centroid(mask) - uv.reshape(2)).max() < 2.0


def test_distorted_pair_rectifies_to_common_rows(distorted):
    scene, r = distorted
    left, right = scene.rig.rectify(r.left_amodal[0].astype(np.uint8) * 255,
                                    r.right_amodal[0].astype(np.uint8) * 255)
    rows_l, rows_r = np.nonzero(left > 127)[0], np.nonzero(right > 127)[0]
    assert abs(rows_l.mean() - rows_r.mean()) < 1.0
    assert abs(rows_l.min() - rows_r.min()) <= 1 and abs(rows_l.max() - rows_r.max()) <= 1
    # Without rectification the rows differ measurably (the rig really is rotated).
    raw_l, raw_r = np.nonzero(r.left_amodal[0])[0], np.nonzero(r.right_amodal[0])[0]
    assert abs(raw_l.mean() - raw_r.mean()) > 1.0


def _brute_force_silhouettes(scene, view):
    """Every pixel's ray against every apple sphere, no culling."""
    rig = scene.rig
    w, h = rig.image_wh
    v, u = np.mgrid[0:h, 0:w]
    uv = np.column_stack([u.ravel(), v.ravel()]).astype(float)
    if view == "left":
        origin, rays = np.zeros(3), pixel_rays(rig.K1, rig.D1, np.eye(3), uv)
    else:
        origin, rays = -rig.R.T @ rig.T, pixel_rays(rig.K2, rig.D2, rig.R.T, uv)
    masks = []
    for apple in scene.apples:
        oc = origin - apple.center_m
        b = rays @ oc
        masks.append(((b * b - (oc @ oc - apple.radius_m ** 2) >= 0) & (b < 0)).reshape(h, w))
    return np.array(masks).reshape(len(scene.apples), h, w)


def test_culling_misses_no_pixel():
    scene = sample_stereo_scene(8, image_wh=WH, n_apples=8, rectified=False)
    r = render_stereo(scene, 8)
    assert np.array_equal(r.left_amodal, _brute_force_silhouettes(scene, "left"))
    assert np.array_equal(r.right_amodal, _brute_force_silhouettes(scene, "right"))


def test_pixel_rays_round_trip_through_distortion():
    K = np.array([[1000.0, 0, 640], [0, 1003, 470], [0, 0, 1]])
    D = np.array([-0.15, 0.04, 0.001, -0.0008, 0.0])
    uv = np.random.default_rng(0).uniform([-16, -16], [1296, 976], (2000, 2))
    rays = pixel_rays(K, D, np.eye(3), uv)
    assert np.allclose(np.linalg.norm(rays, axis=1), 1)
    back, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, D)
    assert np.abs(back.reshape(-1, 2) - uv).max() < 1e-5


def test_colours_read_as_apples_and_leaves(cluttered):
    scene, r = cluttered
    hsv = cv2.cvtColor(r.left, cv2.COLOR_BGR2HSV)
    hue = hsv[..., 0]
    apple = r.left_visible > 0
    red = (hue <= 15) | (hue >= 165)
    assert red[apple].mean() > 0.75
    assert red[~apple & (hsv[..., 1] > 80) & (hsv[..., 2] > 60)].mean() < 0.05


def test_noise_is_independent_between_views_and_seeded():
    base = sample_stereo_scene(4, image_wh=(64, 48), n_apples=1, rectified=True, occluders=False)
    a, b = render_stereo(base, 1), render_stereo(base, 1)
    assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
    c = render_stereo(base, 2)
    assert not np.array_equal(a.left, c.left)
    assert np.array_equal(a.left_visible, c.left_visible)


def test_bad_input():
    with pytest.raises(InputError, match="expected a StereoScene"):
        render_stereo("scene", 0)
    scene = sample_stereo_scene(0, image_wh=(32, 24), n_apples=0)
    with pytest.raises(InputError, match="expected rng"):
        render_stereo(scene, "seed")


def test_empty_scene_renders():
    scene = sample_stereo_scene(0, image_wh=(32, 24), n_apples=0, n_leaves=0, n_branches=0)
    r = render_stereo(scene, 0)
    assert r.truth["apples"] == [] and r.left_amodal.shape == (0, 24, 32)
    assert not r.left_visible.any()
