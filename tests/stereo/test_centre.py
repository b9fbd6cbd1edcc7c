"""Silhouette centre estimators on analytic spheres, with and without a half-hiding occluder."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.camera import StereoRig
from fruitloc.stereo._centre import edge_points, fit_centre, fit_view

FX, CX, CY, BASELINE_M = 1100.0, 320.0, 240.0, 0.08
RECT = StereoRig.rectified((640, 480), FX, CX, CY, BASELINE_M).rectification


def sphere_mask(centre_m, radius_m, camera_x_m, wh=(640, 480)):
    """Exact silhouette: pixels whose centre ray passes within radius_m of the centre."""
    u, v = np.meshgrid(np.arange(wh[0]), np.arange(wh[1]))
    cx, cy = (wh[0] - 1) / 2 + 0.5, (wh[1] - 1) / 2 + 0.5  # = CX, CY at 640x480
    rays = np.stack([(u - cx) / FX, (v - cy) / FX, np.ones(u.shape)], axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    oc = np.asarray(centre_m) - np.array([camera_x_m, 0, 0])
    along = rays @ oc
    return (oc @ oc - along**2 <= radius_m**2) & (along > 0)


def test_edge_points_of_a_square_are_midpoints():
    m = np.zeros((6, 6), bool)
    m[1:3, 2:5] = True  # rows 1-2, columns 2-4
    pts = {tuple(p) for p in edge_points(m).tolist()}
    assert (1.5, 1.0) in pts and (4.5, 2.0) in pts and (3.0, 0.5) in pts and (3.0, 2.5) in pts
    assert len(pts) == 2 * 2 + 2 * 3


def test_edge_points_skip_the_image_border():
    m = np.zeros((4, 4), bool)
    m[:, :2] = True  # touches the left, top and bottom borders
    assert edge_points(m).tolist() == [[1.5, 0.0], [1.5, 1.0], [1.5, 2.0], [1.5, 3.0]]


@pytest.mark.parametrize("centre_m", [(0.0, 0.0, 0.6), (0.12, 0.07, 0.7), (-0.1, -0.05, 1.2)])
def test_sphere_fit_recovers_an_unoccluded_sphere(centre_m):
    r = 0.04
    fit = fit_centre(sphere_mask(centre_m, r, 0), sphere_mask(centre_m, r, BASELINE_M), RECT)
    assert fit
    # Bound: a fraction of the depth change for 0.1 px disparity (Z^2 / (f B) * 0.1 px).
    bound_m = centre_m[2] ** 2 / (FX * BASELINE_M) * 0.1
    assert np.linalg.norm(fit.position_in_rect_m - centre_m) < bound_m
    assert fit.radius_m == pytest.approx(r, abs=0.002)


def test_sphere_fit_ignores_a_half_hiding_occluder_where_four_points_fail():
    from fruitloc.stereo import localize_pair

    centre_m, r = np.array([0.1, 0.05, 0.7]), 0.04
    left = sphere_mask(centre_m, r, 0)
    right = sphere_mask(centre_m, r, BASELINE_M)
    cols = np.flatnonzero(left.any(axis=0))
    left[:, : cols[0] + (cols[-1] - cols[0]) // 2] = False  # a leaf hides the left half
    fit = fit_centre(left, right, RECT)
    assert np.linalg.norm(fit.position_in_rect_m - centre_m) < 0.003
    four = localize_pair(left, right, RECT, method="four")
    assert np.linalg.norm(four.position_in_rect_m - centre_m) > 0.02  # the papers' points move


def test_circle_model_is_biased_off_axis_where_the_cone_is_not():
    centre_m, r = np.array([0.25, 0.15, 0.6]), 0.04  # about 24 deg off-axis
    wide = StereoRig.rectified((1280, 960), FX, 640, 480, BASELINE_M).rectification
    left = sphere_mask(centre_m, r, 0, (1280, 960))
    right = sphere_mask(centre_m, r, BASELINE_M, (1280, 960))
    sphere = fit_centre(left, right, wide, model="sphere")
    circle = fit_centre(left, right, wide, model="circle")
    assert np.linalg.norm(sphere.position_in_rect_m - centre_m) < 0.001
    assert np.linalg.norm(circle.position_in_rect_m - centre_m) > np.linalg.norm(
        sphere.position_in_rect_m - centre_m)


def test_failures_say_why():
    empty = np.zeros((480, 640), bool)
    fit = fit_centre(empty, empty, RECT)
    assert not fit and "outline points" in fit.reason
    assert not fit_view(empty, RECT)
    with pytest.raises(ValueError, match="model"):
        fit_view(empty, RECT, model="ellipse")
    # swapped views: the centre would lie behind the cameras
    centre_m = (0.0, 0.0, 0.6)
    left, right = sphere_mask(centre_m, 0.04, 0), sphere_mask(centre_m, 0.04, BASELINE_M)
    swapped = fit_centre(right, left, RECT)
    assert not swapped and "disparity" in swapped.reason


def test_localize_pair_with_the_sphere_method_and_its_fallback():
    from fruitloc.stereo import localize_pair

    centre_m = np.array([0.05, -0.02, 0.8])
    left, right = sphere_mask(centre_m, 0.035, 0), sphere_mask(centre_m, 0.035, BASELINE_M)
    loc = localize_pair(left, right, RECT, method="sphere")
    assert loc.method == "sphere" and loc.points_left.shape == (1, 2)
    assert np.linalg.norm(loc.position_in_rect_m - centre_m) < 0.002
    assert loc.diameter_m == pytest.approx(0.07, abs=0.003)
    assert np.isfinite(loc.sd_m)  # the spread still comes from the four extreme points
    tiny = np.zeros((480, 640), bool)
    tiny[100:102, 300:302] = True      # too few edge points to fit; 2 px at 29 m: 53 mm
    fallback = localize_pair(tiny, np.roll(tiny, -3, axis=1), RECT, method="sphere")
    assert fallback.method == "four (fallback)" and fallback
    # at 88 m (1 px of disparity) the same blob is a 160 mm "apple": not located
    refused = localize_pair(tiny, np.roll(tiny, -1, axis=1), RECT, method="sphere")
    assert not refused and "larger than an apple's" in refused.reason


def test_implausible_fits_are_refused():
    centre_m = (0.0, 0.0, 0.6)
    big = fit_centre(sphere_mask(centre_m, 0.09, 0), sphere_mask(centre_m, 0.09, BASELINE_M), RECT)
    assert not big and "not an apple's" in big.reason
    # the right view shows a different (smaller) sphere at the same place
    odd = fit_centre(sphere_mask(centre_m, 0.04, 0), sphere_mask(centre_m, 0.025, BASELINE_M), RECT)
    assert not odd and "radii disagree" in odd.reason


def test_localize_pair_refuses_two_different_apples():
    from fruitloc.stereo import localize_pair

    centre_m = (0.0, 0.0, 0.6)
    loc = localize_pair(sphere_mask(centre_m, 0.04, 0), sphere_mask(centre_m, 0.025, BASELINE_M),
                        RECT, method="sphere")
    assert not loc and "refused" in loc.reason


def test_anchored_search_finds_the_depth_from_the_other_views_outline():
    from fruitloc.stereo._centre import ANCHOR_STEP_PX, _anchored, _rays

    centre_m, r = np.array([0.06, -0.03, 0.8]), 0.04
    left = fit_view(sphere_mask(centre_m, r, 0), RECT)
    right_rays = _rays(edge_points(sphere_mask(centre_m, r, BASELINE_M)), RECT)
    # search +-4 px around a start 2.1 px of disparity off (5 cm at 0.8 m): it comes back
    start_px = FX * BASELINE_M / centre_m[2] + 2.1
    trial = start_px + np.arange(-4.0, 4.0 + 1e-9, ANCHOR_STEP_PX)
    found, radius, inliers = _anchored(left, np.zeros(3), right_rays,
                                       np.array([BASELINE_M, 0, 0]), RECT, trial)
    step_m = centre_m[2] ** 2 / (FX * BASELINE_M) * ANCHOR_STEP_PX   # one search step
    assert abs(found[2] - centre_m[2]) <= step_m
    assert radius == pytest.approx(r, rel=0.02) and inliers > 0.9 * len(right_rays)


@pytest.mark.parametrize("joint", [True, False])
def test_joint_and_per_view_fits_agree_on_exact_silhouettes(joint):
    centre_m, r = np.array([0.12, 0.07, 0.7]), 0.04
    fit = fit_centre(sphere_mask(centre_m, r, 0), sphere_mask(centre_m, r, BASELINE_M), RECT,
                     joint=joint)
    assert np.linalg.norm(fit.position_in_rect_m - centre_m) < centre_m[2] ** 2 / (
        FX * BASELINE_M) * 0.1


def test_a_mask_merging_two_apples_in_one_view_is_rescued():
    # the left mask merges the apple with a larger one touching it (one colour blob); the right
    # view shows the apple alone. The left cone fits the wrong arcs, so the views disagree;
    # the right view's cone anchors a search of the left outline for the apple's own arc.
    centre_m, r = np.array([0.0, 0.02, 0.7]), 0.04
    neighbour_m, r_neighbour = centre_m + np.array([0.095, 0.01, 0.01]), 0.06
    left = sphere_mask(centre_m, r, 0) | sphere_mask(neighbour_m, r_neighbour, 0)
    right = sphere_mask(centre_m, r, BASELINE_M)
    assert not fit_centre(left, right, RECT, joint=False)  # the per-view fits disagree
    fit = fit_centre(left, right, RECT)
    assert fit, fit.reason
    # within the depth change of 0.5 px of disparity (the rescue's step), 3.1 mm at 0.7 m
    assert np.linalg.norm(fit.position_in_rect_m - centre_m) < centre_m[2] ** 2 / (
        FX * BASELINE_M) * 0.5
    assert fit.radius_m == pytest.approx(r, abs=0.003)


def test_two_different_apples_paired_are_not_rescued():
    # the right view shows a different, smaller apple 10 cm to the side: no sphere explains both
    left = sphere_mask((0.0, 0.0, 0.6), 0.045, 0)
    right = sphere_mask((-0.1, 0.0, 0.65), 0.025, BASELINE_M)
    fit = fit_centre(left, right, RECT)
    assert not fit and fit.implausible


@pytest.mark.parametrize("offset_m, scale", [((0.02, 0.0, 0.08), 1.15), ((-0.02, 0.0, 0.06), 1.1)])
def test_the_template_matchs_disparity_finds_the_apple_behind_a_merged_outline(offset_m, scale):
    # the right mask merges the apple with a neighbour behind it that looks a little larger:
    # the right cone fits the neighbour, radii agree within 25 %, and the views' own fit lands
    # decimetres off (or is refused); the template match's disparity (3 px off here) lets the
    # joint search reach the apple.
    centre_m, r = np.array([0.0, 0.0, 0.7]), 0.04
    behind_m = centre_m + np.array(offset_m)
    r_behind = scale * r * np.linalg.norm(behind_m) / np.linalg.norm(centre_m)
    left = sphere_mask(centre_m, r, 0)
    right = sphere_mask(centre_m, r, BASELINE_M) | sphere_mask(behind_m, r_behind, BASELINE_M)
    free = fit_centre(left, right, RECT)
    assert not free or np.linalg.norm(free.position_in_rect_m - centre_m) > 0.03
    hint_px = FX * BASELINE_M / centre_m[2] + 3.0
    fit = fit_centre(left, right, RECT, disparity_hint_px=hint_px)
    step_m = centre_m[2] ** 2 / (FX * BASELINE_M) * 0.25  # one search step, 1.4 mm
    assert fit and np.linalg.norm(fit.position_in_rect_m - centre_m) < step_m


@pytest.mark.parametrize("points", ["sphere", "sphere+texture"])
def test_an_unmatched_apple_is_located_in_its_matched_window(points):
    # StereoLocator's window fallback (stereo/_window.py), here for the silhouettes it needs
    # the right view's mask merges the apple with a larger neighbour, so the matched box
    # overlaps that detection too little and the apple is `unmatched`; the window fallback
    # fits the apple's outline inside the matched box instead.
    from fruitloc.camera import StereoRig
    from fruitloc.stereo import StereoMatches
    from fruitloc.stereo._window import located_in_window
    from fruitloc.types import Instances

    rig = StereoRig.rectified((640, 480), FX, CX, CY, BASELINE_M)
    centre_m, r = np.array([0.0, 0.0, 0.7]), 0.04
    neighbour_m = centre_m + np.array([0.11, 0.0, -0.05])
    left = Instances.from_masks(sphere_mask(centre_m, r, 0)[None])
    right = Instances.from_masks((sphere_mask(centre_m, r, BASELINE_M)
                                  | sphere_mask(neighbour_m, 0.065, BASELINE_M))[None])
    d_px = FX * BASELINE_M / centre_m[2]
    matched = left.boxes_xyxy - [d_px - 2, 0, d_px - 2, 0]  # the coarse match is 2 px off
    matches = StereoMatches((), (), (0,), (0,), matched, np.array([0.02]))
    image = np.zeros((480, 640, 3), np.uint8)  # textureless: sphere+texture keeps the outline
    fruits = located_in_window(left, right, matches, rig.rectification, 0, image, image, points)
    assert len(fruits) == 1 and fruits[0].method == "sphere (window)"
    assert fruits[0].right_index == -1
    # within 0.25 px of disparity (1.4 mm at 0.7 m)
    assert np.linalg.norm(fruits[0].position_m - centre_m) < 0.0014
    # without the window (the whole merged detection) the views disagree
    assert not fit_centre(left.masks[0], right.masks[0], rig.rectification, joint=False)


def test_angular_residuals_are_the_angle_inside_the_cone_with_their_derivatives():
    from fruitloc.stereo._centre import _angular_residuals_px

    params = np.array([0.05, -0.02, 0.8, 0.04])
    rng = np.random.default_rng(0)
    origins = np.where(rng.random((50, 1)) < 0.5, 0.0, np.array([[0.08, 0.0, 0.0]]))
    # rays at angles alpha + [-3, 3] px / f from each camera's axis, all the way round it
    axis = (params[:3] - origins) / np.linalg.norm(params[:3] - origins, axis=1, keepdims=True)
    e1 = np.cross(axis, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(axis, e1)
    theta = (np.arcsin(params[3] / np.linalg.norm(params[:3] - origins, axis=1))
             + rng.uniform(-3, 3, 50) / FX)[:, None]
    phi = rng.uniform(0, 2 * np.pi, (50, 1))
    rays = np.cos(theta) * axis + np.sin(theta) * (np.cos(phi) * e1 + np.sin(phi) * e2)
    res, jac = _angular_residuals_px(params, rays, origins, FX)
    q = params[:3] - origins
    d = np.linalg.norm(q, axis=1)
    angle_px = FX * (np.arcsin(params[3] / d) - np.arccos(np.sum(rays * q, axis=1) / d))
    inside_band = np.abs(angle_px) <= 1.0
    assert 10 <= inside_band.sum() < 50
    assert np.abs(res - angle_px)[inside_band].max() < 1e-6
    assert (np.sign(res) == np.sign(angle_px)).all()
    step = 1e-7
    numeric = np.stack([(_angular_residuals_px(params + step * e, rays, origins, FX)[0]
                         - _angular_residuals_px(params - step * e, rays, origins, FX)[0])
                        / (2 * step) for e in np.eye(4)], axis=1)
    np.testing.assert_allclose(jac, numeric, rtol=1e-5, atol=1e-3)
    assert _angular_residuals_px(params, rays, origins, FX, jacobian=False)[1] is None


def test_warm_up_loads_the_compiled_stages():
    from fruitloc.stereo import _fit_kernels as fit
    from fruitloc.stereo import _match_kernels as match
    from fruitloc.stereo import warm_up

    warm_up()
    for kernel in (fit.locate_pairs, match.match_in_bands,
                   match.search_band,  # the common path
                   fit.edge_points_in_box, fit.rays_of, fit.view_cone,
                   fit.anchored_search,
                   fit.joint_refine, fit.angular_residuals_px):  # the rescue
        assert kernel.signatures  # loaded (or compiled) for at least one argument type


def test_passes_checks_is_the_joint_fits_acceptance():
    # rows of sphere_pair's outputs: fitted views (u, v, radius px, sin, fraction, failure)
    from fruitloc.stereo._centre import passes_checks

    good = [[700.0, 400, 50, 0.05, 0.9, 0], [650.0, 400, 50, 0.05, 0.9, 0]]
    views = np.array([good, good, good, good, good], float)
    views[1, 1, 5] = 2                    # the right view's fit failed
    views[2, 1, 0] = 710.0                # centre disparity <= 0
    radii = np.array([[0.04, 0.04], [0.04, 0.04], [0.04, 0.04], [0.03, 0.045], [0.08, 0.08]])
    # (row 3: the radii disagree by over a quarter of their mean; row 4: not an apple's size)
    assert passes_checks(views, radii).tolist() == [True, False, False, False, False]


def test_compile_lock_makes_processes_take_turns():
    # a second holder (here a thread with its own file handle, as another process would have)
    # waits until the first lets go
    import threading
    import time

    from fruitloc.stereo._compile import compile_lock

    order = []

    def second():
        with compile_lock():
            order.append("second in")

    with compile_lock():
        order.append("first in")
        other = threading.Thread(target=second)
        other.start()
        time.sleep(0.3)
        order.append("first out")
    other.join(5)
    assert order == ["first in", "first out", "second in"]
