"""PoseLocator on analytic RGB-D frames: a sphere's depth image with a calyx patch, masks from
a stand-in segmenter, so the geometry is tested apart from any model."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.rgbd import CameraIntrinsics, PoseConfig, PoseLocator, angle_error_deg
from fruitloc.types import Instances

CAM = CameraIntrinsics(320, 240, 300.0, 300.0, 160.0, 120.0)
CENTRE_M = np.array([0.02, -0.01, 0.6])
RADIUS_M = 0.04
AXIS = np.array([0.3, -0.2, -1.0]) / np.linalg.norm([0.3, -0.2, -1.0])  # towards the camera
BASIN_RAD = 0.38  # the calyx patch: surface points within this angle of the axis
BASIN_DEPTH_M = 0.006  # at the patch's centre, nothing at its rim


def _sphere_frame(noise_m: float = 0.0, seed: int = 0, radius_m: float = RADIUS_M,
                  basin_depth_m: float = BASIN_DEPTH_M):
    """Depth of the sphere's visible cap (NaN elsewhere), its mask and its calyx patch, sunk
    by up to ``basin_depth_m`` along the rays (a basin; negative: a bump, a leaf on it)."""
    v, u = np.mgrid[0:CAM.height, 0:CAM.width].astype(float)
    d = np.stack([(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, np.ones_like(u)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    b = d @ CENTRE_M
    disc = b ** 2 - (CENTRE_M @ CENTRE_M - radius_m ** 2)
    hit = disc > 0
    t = np.where(hit, b - np.sqrt(np.where(hit, disc, 0)), np.nan)
    p = d * t[..., None]
    depth = p[..., 2].copy()
    if noise_m:
        depth += np.random.default_rng(seed).normal(0, noise_m, depth.shape) * hit
    normal = (p - CENTRE_M) / radius_m
    off_axis = np.arccos(np.clip(normal @ AXIS, -1, 1))
    calyx = hit & (off_axis < BASIN_RAD)
    depth += np.where(calyx, basin_depth_m * (1 - (off_axis / BASIN_RAD) ** 2), 0.0)
    return depth.astype(np.float32), hit, calyx


def _segmenter(apple, calyx):
    masks = np.array([apple, calyx]) if calyx.any() else apple[None]
    labels = np.array([0, 1] if calyx.any() else [0])
    inst = Instances.from_masks(masks, labels=labels, label_names=("apple", "calyx"))
    return lambda image: inst


@pytest.mark.parametrize("method", ["robust", "paper004"])
def test_exact_sphere_gives_centre_radius_and_pose(method):
    depth, apple, calyx = _sphere_frame()
    locator = PoseLocator(CAM, PoseConfig(method=method), segmenter=_segmenter(apple, calyx))
    result = locator.locate(np.zeros((240, 320, 3), np.uint8), depth)
    assert len(result.apples) == 1
    a = result.apples[0]
    assert np.linalg.norm(a.position_m - CENTRE_M) < 1e-3
    assert abs(a.radius_m - RADIUS_M) < 1e-3
    assert a.calyx_visible and a.pose is not None
    # The patch's rim is a circle around the axis (robust: its plane); the paper's mean of the
    # patch after outlier removal leans towards the camera (3.5 degrees here).
    assert angle_error_deg(a.pose, AXIS) < (0.5 if method == "robust" else 5.0)


def test_noisy_cap_robust_fit_beats_the_paper_linear_fit():
    """2 mm depth noise on a front cap: the free linear fit's radius collapses, the RANSAC
    fit with the radius prior keeps the centre (tests/rgbd/test_sphere.py does the caps)."""
    errors = {}
    for method in ("robust", "paper004"):
        e = []
        for seed in range(3):
            depth, apple, calyx = _sphere_frame(noise_m=0.002, seed=seed)
            a = PoseLocator(CAM, PoseConfig(method=method), segmenter=_segmenter(apple, calyx)
                            ).locate(np.zeros((240, 320, 3), np.uint8), depth).apples[0]
            e.append(np.linalg.norm(a.position_m - CENTRE_M))
        errors[method] = np.median(e)
    assert errors["robust"] < 0.004 and errors["robust"] < errors["paper004"], errors


@pytest.mark.parametrize("basin_depth_m", [0.0, -0.006])
def test_a_calyx_that_is_no_depression_gives_no_robust_pose(basin_depth_m):
    """A calyx patch level with the skin (a spot) or standing off it (a leaf): not a basin."""
    depth, apple, calyx = _sphere_frame(basin_depth_m=basin_depth_m)
    robust = PoseLocator(CAM, segmenter=_segmenter(apple, calyx)).locate(
        np.zeros((240, 320, 3), np.uint8), depth).apples[0]
    assert robust.pose is None and not robust.calyx_visible
    assert np.linalg.norm(robust.position_m - CENTRE_M) < 1e-3
    paper = PoseLocator(CAM, PoseConfig(method="paper004"), segmenter=_segmenter(apple, calyx)
                        ).locate(np.zeros((240, 320, 3), np.uint8), depth).apples[0]
    assert paper.pose is not None                      # the paper's steps take any calyx


def test_no_calyx_means_no_pose_and_no_depth_is_rejected():
    depth, apple, _ = _sphere_frame()
    none = np.zeros_like(apple)
    result = PoseLocator(CAM, segmenter=_segmenter(apple, none)).locate(
        np.zeros((240, 320, 3), np.uint8), depth)
    assert result.apples[0].pose is None and not result.apples[0].calyx_visible
    empty = np.full_like(depth, np.nan)
    result = PoseLocator(CAM, segmenter=_segmenter(apple, none)).locate(
        np.zeros((240, 320, 3), np.uint8), empty)
    assert result.apples == [] and result.rejected["no_depth"] == 1


def test_a_surface_flatter_than_any_apple_is_rejected_by_robust_only():
    """A 0.3 m sphere's cap, seen over an apple-sized disc: the bounded refit holds the radius
    at the prior's 55 mm, which ``robust`` reports as ``flat`` (a leaf), not as an apple."""
    depth, hit, _ = _sphere_frame(noise_m=0.001, radius_m=0.3)
    v, u = np.mgrid[0:CAM.height, 0:CAM.width]
    disc = hit & ((u - 175) ** 2 + (v - 112) ** 2 < 25 ** 2)
    none = np.zeros_like(disc)
    robust = PoseLocator(CAM, segmenter=_segmenter(disc, none)).locate(
        np.zeros((240, 320, 3), np.uint8), depth)
    assert robust.apples == [] and robust.rejected == {"no_depth": 0, "unfitted": 0, "flat": 1,
                                                        "off_size": 0}
    paper = PoseLocator(CAM, PoseConfig(method="paper004"), segmenter=_segmenter(disc, none)
                        ).locate(np.zeros((240, 320, 3), np.uint8), depth)
    assert len(paper.apples) == 1 and paper.rejected["flat"] == 0
    # an apple-sized sphere seen the same way is kept
    depth, hit, _ = _sphere_frame(noise_m=0.001)
    assert len(PoseLocator(CAM, segmenter=_segmenter(hit, none)).locate(
        np.zeros((240, 320, 3), np.uint8), depth).apples) == 1


def test_an_apple_with_depth_on_few_pixels_is_placed_by_its_outline():
    """Depth on a 4-pixel strip across the apple (13 % of it: the depth camera's second imager
    hidden behind a leaf): too little of the cap for a free fit (RANSAC gives a 45 mm sphere
    8.5 mm off here), so ``robust`` fits the sphere inside the mask outline's cone; ``paper004``
    never does."""
    depth, apple, _ = _sphere_frame(noise_m=0.001)
    v, _u = np.mgrid[0:CAM.height, 0:CAM.width]
    rows = np.nonzero(apple.any(axis=1))[0]
    strip = (v >= rows.mean() - 2) & (v < rows.mean() + 2)
    sparse = np.where(strip, depth, np.nan).astype(np.float32)
    assert 0.05 < np.isfinite(sparse[apple]).mean() < 0.15
    none = np.zeros_like(apple)
    robust = PoseLocator(CAM, segmenter=_segmenter(apple, none)).locate(
        np.zeros((240, 320, 3), np.uint8), sparse)
    assert len(robust.apples) == 1 and robust.apples[0].fit_method == "silhouette"
    assert np.linalg.norm(robust.apples[0].position_m - CENTRE_M) < 0.002
    assert abs(robust.apples[0].radius_m - RADIUS_M) < 0.001
    paper = PoseLocator(CAM, PoseConfig(method="paper004"), segmenter=_segmenter(apple, none)
                        ).locate(np.zeros((240, 320, 3), np.uint8), sparse)
    assert all(a.fit_method == "lsq" for a in paper.apples)
    full = PoseLocator(CAM, segmenter=_segmenter(apple, none)).locate(
        np.zeros((240, 320, 3), np.uint8), depth)
    assert full.apples[0].fit_method == "ransac"


@pytest.mark.parametrize("range_m, kept", [(None, True), ((0.07, 0.09), True),
                                            ((0.085, 0.1), False), ((0.05, 0.075), False)])
def test_diameter_range_leaves_out_apples_of_another_size(range_m, kept):
    depth, apple, calyx = _sphere_frame()          # an 80 mm apple
    locator = PoseLocator(CAM, PoseConfig(diameter_range_m=range_m),
                          segmenter=_segmenter(apple, calyx))
    result = locator.locate(np.zeros((240, 320, 3), np.uint8), depth)
    assert (len(result.apples) == 1) is kept
    assert result.rejected["off_size"] == (0 if kept else 1)


@pytest.mark.parametrize("range_m", [(0.09, 0.06), (0.0, 0.1), (0.05,), (True, 0.1)])
def test_diameter_range_must_be_metres(range_m):
    with pytest.raises(InputError, match="diameter_range_m"):
        PoseConfig(diameter_range_m=range_m)


def test_bad_input_is_refused():
    locator = PoseLocator(CAM, segmenter=lambda image: Instances.empty((240, 320)))
    with pytest.raises(InputError, match="intrinsics' size"):
        locator.locate(np.zeros((100, 100, 3), np.uint8), np.zeros((100, 100), np.float32))
    with pytest.raises(InputError, match="metres as floats"):
        locator.locate(np.zeros((240, 320, 3), np.uint8), np.zeros((240, 320), np.uint16))
    with pytest.raises(InputError, match="pose method"):
        PoseConfig(method="magic")
