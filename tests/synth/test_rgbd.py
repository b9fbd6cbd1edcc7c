"""Tests of fruitloc.synth._rgbd: carved apples, exact and modelled depth, calyx visibility,
frame folders."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
import yaml

from fruitloc.errors import InputError
from fruitloc.synth import Leaf, render_stereo, sample_stereo_scene
from fruitloc.synth._rgbd import (
    CALYX_CUTTER,
    CALYX_DEPTH_FRACTION,
    CALYX_RIM_RAD,
    D435,
    MISSING_REASONS,
    STEM_DEPTH_FRACTION,
    STEM_RIM_RAD,
    DepthModel,
    RgbdRender,
    cutter_sphere,
    load_rgbd_frame,
    render_rgbd,
    sample_rgbd_scene,
    write_rgbd_frame,
)
from fruitloc.synth._scene import _frame_with_z

WH = (160, 120)
EXACT_TOL_M = 1e-6


def _base(seed: int = 3, lighting: str = "overcast"):
    return sample_rgbd_scene(seed, image_wh=WH, n_apples=1, occluders=False, lighting=lighting,
                             n_leaves=0, n_branches=0)


def _apple_scene(axis, center=(0.0, 0.0, 0.45), radius=0.0375, seed=3):
    """One apple, nothing else, its calyx along ``axis`` (camera frame)."""
    base = _base(seed)
    frame = _frame_with_z(np.asarray(axis, float), np.random.default_rng(0))
    apple = dataclasses.replace(base.apples[0], center_m=np.asarray(center, float),
                                radius_m=radius, left_from_apple=frame)
    return dataclasses.replace(base, apples=(apple,))


def _tilted(angle_deg: float):
    """Calyx axis ``angle_deg`` away from the direction toward the camera (-z), tilted in x."""
    a = np.radians(angle_deg)
    return [np.sin(a), 0.0, -np.cos(a)]


def _plane(z, semi=2.0, bgr=(0.35, 0.6, 0.45), center_xy=(0.0, 0.0)):
    return Leaf(np.array([center_xy[0], center_xy[1], z]), np.array([0.0, 0.0, -1.0]),
                np.array([1.0, 0.0, 0.0]), (semi, semi), np.array(bgr))


def _leaf_scene(*leaves, lighting="overcast"):
    return dataclasses.replace(_base(lighting=lighting), apples=(), leaves=tuple(leaves))


def _back_project(render: RgbdRender) -> np.ndarray:
    """(H, W, 3) camera-frame points of depth_true_m through the intrinsics."""
    K = render.K
    h, w = render.depth_true_m.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    z = render.depth_true_m.astype(np.float64)
    return np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=-1)


def _sphere_z(render: RgbdRender, center, radius) -> np.ndarray:
    """z of the first hit of each pixel ray with the uncarved sphere (NaN = miss)."""
    K = render.K
    h, w = render.depth_true_m.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    c = np.asarray(center)
    b = d @ -c
    disc = b * b - (c @ c - radius ** 2)
    with np.errstate(invalid="ignore"):
        return (-b - np.sqrt(disc)) * d[..., 2]


# --------------------------------------------------------------------------- smoke

@pytest.fixture(scope="module")
def cluttered():
    scene = sample_rgbd_scene(5, image_wh=(200, 150), n_apples=8, lighting="day",
                              distance_range_m=(0.4, 0.8))
    return scene, render_rgbd(scene, 5)


def test_smoke_shapes_types_and_label_consistency(cluttered):
    scene, r = cluttered
    w, h = 200, 150
    assert r.color.shape == (h, w, 3) and r.color.dtype == np.uint8
    assert r.depth_m.shape == r.depth_true_m.shape == (h, w)
    assert r.depth_m.dtype == r.depth_true_m.dtype == np.float32
    assert r.apple_visible.dtype == r.calyx_visible.dtype == np.uint16
    assert r.apple_amodal.shape == (len(scene.apples), h, w)
    assert r.depth_missing.dtype == np.uint8 and r.depth_missing.max() < len(MISSING_REASONS)
    # NaN exactly where a reason is given; apples always have exact depth.
    assert np.array_equal(np.isnan(r.depth_m), r.depth_missing > 0)
    assert np.isfinite(r.depth_true_m[r.apple_visible > 0]).all()
    calyx = r.calyx_visible > 0
    assert np.array_equal(r.calyx_visible[calyx], r.apple_visible[calyx])
    apples = r.truth["apples"]
    assert [a["id"] for a in apples] == list(range(len(scene.apples)))
    assert r.truth["kind"] == "rgbd" and r.truth["image_wh"] == [w, h] and r.truth["carved"]
    for a, apple in zip(apples, scene.apples):
        assert a["center_m"] == apple.center_m.tolist() and a["radius_m"] == apple.radius_m
        assert a["pose_axis"] == a["calyx_axis"] == apple.calyx_axis.tolist()
        assert np.linalg.norm(a["pose_axis"]) == pytest.approx(1.0)
        assert a["calyx_visibility"] in ("full", "partial", "none")
        assert a["visible_pixels"] == int((r.apple_visible == a["id"] + 1).sum())
        assert a["calyx_pixels"] == int((r.calyx_visible == a["id"] + 1).sum())
        assert 0.0 <= a["visible_fraction"] <= 1.0
        assert a["calyx_depth_m"] == pytest.approx(CALYX_DEPTH_FRACTION * apple.radius_m)
    json.dumps(r.truth, allow_nan=False)          # strict JSON: no NaN anywhere


def test_same_seed_same_bytes_other_seed_other_noise():
    scene = sample_rgbd_scene(9, image_wh=WH, n_apples=5)
    a, b, c = render_rgbd(scene, 4), render_rgbd(scene, 4), render_rgbd(scene, 5)
    assert a.color.tobytes() == b.color.tobytes()
    assert a.depth_m.tobytes() == b.depth_m.tobytes()
    assert a.depth_missing.tobytes() == b.depth_missing.tobytes() and a.truth == b.truth
    assert a.depth_true_m.tobytes() == c.depth_true_m.tobytes()
    assert a.depth_m.tobytes() != c.depth_m.tobytes() and a.color.tobytes() != c.color.tobytes()


def test_uncarved_rgbd_is_the_stereo_left_view_byte_for_byte():
    scene = sample_rgbd_scene(6, image_wh=WH, n_apples=6, lighting="sun", variety="bicolour")
    rgbd, stereo = render_rgbd(scene, 2, carve=False), render_stereo(scene, 2)
    assert np.array_equal(rgbd.color, stereo.left)
    assert np.array_equal(rgbd.apple_visible, stereo.left_visible)
    assert np.array_equal(rgbd.calyx_visible, stereo.left_calyx)
    assert np.array_equal(rgbd.apple_amodal, stereo.left_amodal)


# ---------------------------------------------------------------------------- geometry

def test_cutter_spheres_make_the_stated_basins():
    for rim, depth, (offset, radius) in ((CALYX_RIM_RAD, CALYX_DEPTH_FRACTION, CALYX_CUTTER),
                                         (STEM_RIM_RAD, STEM_DEPTH_FRACTION,
                                          cutter_sphere(STEM_RIM_RAD, STEM_DEPTH_FRACTION))):
        assert offset > 1.0                                   # centred outside the apple
        assert offset - radius == pytest.approx(1.0 - depth)  # bottom `depth` below the pole
        rim_point = np.array([np.sin(rim), 0.0, np.cos(rim)])
        assert np.linalg.norm(rim_point - [0, 0, offset]) == pytest.approx(radius)
    # About a third of the diameter across, 8-15 mm deep on a 75 mm apple.
    assert 0.3 < np.sin(CALYX_RIM_RAD) < 0.4
    assert 0.008 < CALYX_DEPTH_FRACTION * 0.0375 < 0.015
    with pytest.raises(InputError):
        cutter_sphere(0.38, 0.05)                             # shallower than a flat cut


def test_exact_depth_off_the_basins_lies_on_the_sphere():
    center, radius = np.array([0.02, -0.015, 0.42]), 0.04
    scene = _apple_scene([0.3, -0.5, -0.8], center, radius)
    r = render_rgbd(scene, 0, depth_model=None)
    assert np.array_equal(r.depth_m, r.depth_true_m, equal_nan=True)
    p = _back_project(r)[r.apple_visible == 1]
    rel = p - center
    dist = np.linalg.norm(rel, axis=1)
    cos_t = rel @ scene.apples[0].calyx_axis / dist
    on_sphere = (cos_t < np.cos(CALYX_RIM_RAD) - 1e-3) & (cos_t > -np.cos(STEM_RIM_RAD) + 1e-3)
    assert on_sphere.sum() > 300 and (~on_sphere).sum() > 20    # the basin shows too
    assert np.abs(dist[on_sphere] - radius).max() < EXACT_TOL_M
    assert (dist[~on_sphere] < radius - EXACT_TOL_M).mean() > 0.9  # carved: inside the sphere


@pytest.mark.parametrize("side", ["calyx", "stem"])
def test_basin_is_deeper_than_the_sphere_up_to_its_depth(side):
    radius = 0.0375
    center = np.array([0.0, 0.0, 0.4])
    axis = [0.0, 0.0, -1.0] if side == "calyx" else [0.0, 0.0, 1.0]   # basin toward the camera
    r = render_rgbd(_apple_scene(axis, center, radius), 0, depth_model=None)
    depth = (CALYX_DEPTH_FRACTION if side == "calyx" else STEM_DEPTH_FRACTION) * radius
    p = _back_project(r)
    rel = p - center
    cos_t = -rel[..., 2] / np.linalg.norm(rel, axis=-1)
    basin = (r.apple_visible == 1) & (cos_t > np.cos(CALYX_RIM_RAD if side == "calyx" else STEM_RIM_RAD))
    if side == "calyx":
        assert np.array_equal(basin, r.calyx_visible == 1)
    else:
        assert not r.calyx_visible.any()
    excess = r.depth_true_m[basin] - _sphere_z(r, center, radius)[basin]
    assert basin.sum() > 50
    assert excess.min() > 0 and excess.max() <= depth + EXACT_TOL_M
    assert excess.max() > 0.95 * depth                   # the pixel nearest the axis: the bottom


def test_calyx_basin_looks_darker_than_the_skin():
    r = render_rgbd(_apple_scene([0.0, 0.0, -1.0], (0, 0, 0.4)), 0, depth_model=None)
    grey = r.color.astype(float).mean(axis=2)
    calyx, apple = r.calyx_visible == 1, r.apple_visible == 1
    assert grey[calyx].mean() < grey[apple & ~calyx].mean()       # as the stereo test asks


# -------------------------------------------------------------------- calyx visibility

@pytest.mark.parametrize(("angle_deg", "expected"), [(0, "full"), (30, "full"), (60, "partial"),
                                                     (75, "partial"), (120, "none"),
                                                     (180, "none")])
def test_calyx_visibility_on_hand_placed_apples(angle_deg, expected):
    r = render_rgbd(_apple_scene(_tilted(angle_deg)), 0, depth_model=None)
    apple = r.truth["apples"][0]
    assert apple["calyx_visibility"] == expected
    assert apple["calyx_view_angle_rad"] == pytest.approx(np.radians(angle_deg), abs=0.05)
    if expected == "full":
        assert apple["calyx_rim_visible_fraction"] == 1.0
        assert apple["calyx_area_visible_fraction"] > 0.9
    if expected == "none":
        assert apple["calyx_pixels"] == 0 and apple["calyx_area_visible_fraction"] == 0.0
    else:
        assert apple["calyx_pixels"] > 0


def test_a_leaf_over_half_the_calyx_makes_it_partial():
    scene = _apple_scene([0.0, 0.0, -1.0], (0.0, 0.0, 0.45))
    # A leaf in front covering x < 0 (the calyx's left half).
    leaf = _plane(0.35, semi=0.05, center_xy=(-0.05, 0.0))
    r = render_rgbd(dataclasses.replace(scene, leaves=(leaf,)), 0, depth_model=None)
    apple = r.truth["apples"][0]
    assert apple["calyx_visibility"] == "partial"
    assert 0.3 < apple["calyx_area_visible_fraction"] < 0.7
    assert 0.3 < apple["calyx_rim_visible_fraction"] < 0.7


# ------------------------------------------------------------------------ depth model

def _noise_std(z: float, model: DepthModel, seed: int) -> tuple[float, float]:
    r = render_rgbd(_leaf_scene(_plane(z)), seed, depth_model=model)
    valid = r.depth_missing == 0
    assert valid.mean() > 0.99                             # a bright plane filling the view
    err = (r.depth_m - r.depth_true_m)[valid].astype(np.float64)
    return float(err.std()), float(np.abs(err.mean()))


def test_noise_std_grows_with_z_squared():
    model = DepthModel(depth_unit_m=None)
    zs = np.array([0.45, 0.7, 1.0])
    stds = []
    for seed, z in enumerate(zs):                           # independent draws per distance
        std, bias = _noise_std(z, model, seed)
        # 19200 pixels: the std estimate is within ~0.5 % (1 / sqrt(2N)); allow 3 %.
        assert std == pytest.approx(model.sigma_m(z), rel=0.03)
        assert bias < 0.1 * std
        stds.append(std)
    slope = np.polyfit(np.log(zs), np.log(stds), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.05)
    assert stds[2] / stds[0] == pytest.approx((1.0 / 0.45) ** 2, rel=0.05)
    # The stated D435 numbers: 2.5 mm at 1 m (0.08 px, 645 px, 50 mm).
    assert D435.sigma_m(1.0) == pytest.approx(1.0 * 0.08 / (645.0 * 0.050))


def test_depth_is_rounded_to_millimetres_by_default():
    r = render_rgbd(_leaf_scene(_plane(0.6)), 0)
    d = r.depth_m[r.depth_missing == 0].astype(np.float64)
    assert np.abs(d * 1000 - np.rint(d * 1000)).max() < 1e-4


def test_no_depth_below_the_minimum_range():
    near = render_rgbd(_leaf_scene(_plane(0.25)), 0)           # D435: 0.28 m
    assert np.isnan(near.depth_m).all()
    assert (near.depth_missing == MISSING_REASONS.index("too_near")).all()
    ok = render_rgbd(_leaf_scene(_plane(0.30)), 0)
    assert np.isfinite(ok.depth_m).mean() > 0.99
    far = render_rgbd(_leaf_scene(_plane(1.0)), 0, depth_model=DepthModel(max_range_m=0.9))
    assert (far.depth_missing == MISSING_REASONS.index("too_far")).all()


@pytest.fixture(scope="module")
def step_edge():
    """A small near disc (0.5 m) in front of a far plane (1.0 m)."""
    scene = _leaf_scene(_plane(1.0), _plane(0.5, semi=0.04))
    return scene, render_rgbd(scene, 3)


def test_missing_depth_at_occlusion_edges_on_the_far_side(step_edge):
    scene, r = step_edge
    h, w = r.depth_m.shape
    near = np.abs(r.depth_true_m - 0.5) < 1e-6
    row = int(round(r.K[1, 2]))
    cols = np.flatnonzero(near[row])
    left, right = cols.min(), cols.max()
    missing = np.isnan(r.depth_m[row])
    assert not missing[left:right + 1].any()                # the near surface keeps its depth
    # Left of the near disc: the second imager (at +x) cannot see the far plane there, a band
    # of fx * B * (1/z_near - 1/z_far) pixels (7.4 px here), then the plane is measured again.
    band = r.K[0, 0] * D435.baseline_m * (1 / 0.5 - 1 / 1.0)
    run_left = left - 1 - np.flatnonzero(~missing[:left])[-1]
    assert abs(run_left - band) <= 1.0
    # Right of it only the matching window's band on the far side.
    run_right = np.flatnonzero(~missing[right + 1:])[0]
    assert run_right == D435.edge_band_px
    reasons = r.depth_missing[row]
    assert reasons[left - 1] in (MISSING_REASONS.index("occluded"), MISSING_REASONS.index("edge"))
    assert reasons[right + 1] == MISSING_REASONS.index("edge")
    # Away from the disc the far plane is measured.
    assert np.isfinite(r.depth_m[5:-5, :5]).all() and np.isfinite(r.depth_m[5:-5, -5:]).all()


def test_flying_pixels_between_foreground_and_background(step_edge):
    scene, r = step_edge
    near = np.abs(r.depth_true_m - 0.5) < 1e-6
    far = np.abs(r.depth_true_m - 1.0) < 1e-6
    ring = near & ~cv2.erode(near.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    err = np.abs(r.depth_m[ring] - 0.5)
    flying = err > 5 * D435.sigma_m(0.5) + 0.001
    assert 0.15 < flying.mean() < 0.45                       # about FLYING_PIXEL_FRACTION
    d = r.depth_m[ring][flying]
    assert (d > 0.5).all() and (d < 1.0 + 5 * D435.sigma_m(1.0)).all()
    inner = near & ~ring
    assert (np.abs(r.depth_m[inner] - 0.5) < 5 * D435.sigma_m(0.5) + 0.001).all()
    assert np.isfinite(r.depth_m[far]).mean() > 0.9
    none = render_rgbd(scene, 3, depth_model=DepthModel(flying_pixel_fraction=0.0))
    assert (np.abs(none.depth_m[ring] - 0.5) < 5 * D435.sigma_m(0.5) + 0.001).all()


def test_dark_and_saturated_surfaces_have_no_depth():
    dark = render_rgbd(_leaf_scene(_plane(0.6, bgr=(0.002, 0.002, 0.002))), 0)
    assert (dark.depth_missing == MISSING_REASONS.index("dark")).mean() > 0.99
    # A white plane close to the night flash (5x its reference light) clips the sensor.
    white = render_rgbd(_leaf_scene(_plane(0.35, bgr=(1.0, 1.0, 1.0)), lighting="night"), 0)
    assert (white.depth_missing == MISSING_REASONS.index("saturated")).mean() > 0.5


def test_depth_model_validates_its_parameters():
    for bad in (dict(baseline_m=-0.05), dict(focal_px=0.0), dict(min_range_m=2.0, max_range_m=1.0),
                dict(flying_pixel_fraction=1.5), dict(edge_band_px=1.5), dict(depth_unit_m=0.0),
                dict(subpixel_rms_px=float("nan"))):
        with pytest.raises(InputError, match="expected DepthModel"):
            DepthModel(**bad)


# ------------------------------------------------------------------------------ errors

def test_bad_input():
    with pytest.raises(InputError, match="expected a StereoScene"):
        render_rgbd("scene", 0)
    with pytest.raises(InputError, match="no lens distortion"):
        render_rgbd(sample_stereo_scene(2, image_wh=(32, 24), n_apples=1, rectified=False), 0)
    with pytest.raises(InputError, match="depth_model"):
        render_rgbd(_base(), 0, depth_model="d435")
    with pytest.raises(InputError, match="expected rng"):
        render_rgbd(_base(), "seed")


def test_empty_scene_renders():
    scene = sample_rgbd_scene(0, image_wh=(32, 24), n_apples=0, n_leaves=0, n_branches=0)
    r = render_rgbd(scene, 0)
    assert r.truth["apples"] == [] and r.apple_amodal.shape == (0, 24, 32)
    assert np.isnan(r.depth_m).all() and np.isnan(r.depth_true_m).all()
    assert (r.depth_missing == MISSING_REASONS.index("no_surface")).all()


def test_sample_rgbd_scene_defaults():
    scene = sample_rgbd_scene(1, n_apples=4)
    assert scene.image_wh == (640, 480) and scene.rig.is_rectified
    assert not np.any(scene.rig.D1)
    assert all(0.4 <= np.linalg.norm(a.center_m) <= 1.2 for a in scene.apples)


# ------------------------------------------------------------------------ frame folders

def test_frame_folder_round_trip(tmp_path, cluttered):
    scene, r = cluttered
    out = write_rgbd_frame(r, scene, tmp_path / "frame_0000")
    names = {p.name for p in out.iterdir()}
    assert names == {"color.png", "depth.png", "intrinsics.yaml", "truth.json",
                     "apple_visible.png", "calyx_visible.png"}
    depth_png = cv2.imread(str(out / "depth.png"), cv2.IMREAD_UNCHANGED)
    assert depth_png.dtype == np.uint16
    assert np.array_equal(depth_png == 0, np.isnan(r.depth_m))
    intr = yaml.safe_load((out / "intrinsics.yaml").read_text())
    assert list(intr) == ["width", "height", "fx", "fy", "cx", "cy", "depth_scale"]
    assert intr["depth_scale"] == 0.001 and (intr["width"], intr["height"]) == scene.image_wh
    assert intr["fx"] == r.K[0, 0] and intr["cy"] == r.K[1, 2]
    loaded = load_rgbd_frame(out)
    assert np.array_equal(loaded.color, r.color)
    assert np.array_equal(loaded.depth_m, r.depth_m, equal_nan=True)   # depth is in whole mm
    assert np.array_equal(loaded.apple_visible, r.apple_visible)
    assert np.array_equal(loaded.calyx_visible, r.calyx_visible)
    assert loaded.truth == json.loads(json.dumps(r.truth)) and np.array_equal(loaded.K, r.K)
    # Rewriting replaces the folder.
    write_rgbd_frame(r, scene, out)
    assert {p.name for p in out.iterdir()} == names


def test_loading_something_else_fails(tmp_path):
    with pytest.raises(InputError, match="truth.json"):
        load_rgbd_frame(tmp_path)
    (tmp_path / "truth.json").write_text(json.dumps({"schema_version": 1}))
    with pytest.raises(InputError, match="RGB-D truth.json"):
        load_rgbd_frame(tmp_path)
    with pytest.raises(InputError, match="RgbdRender"):
        write_rgbd_frame("render", _base(), tmp_path / "x")


def test_stereo_truth_gives_each_views_calyx_visibility():
    """The stereo renderer's truth: the same definition per view, from each camera; the right
    camera sits at +x, so a calyx turned towards +x shows it more of the basin than the left."""
    from fruitloc.synth import render_stereo

    classes = {"left": [], "right": []}
    for angle in range(0, 124, 4):
        a = np.radians(angle)
        apple = render_stereo(_apple_scene([np.sin(a), 0.0, -np.cos(a)]), 0).truth["apples"][0]
        area = apple["calyx_area_visible_fraction"]
        assert area["right"] >= area["left"] - 1e-9, (angle, area)
        for view in classes:
            classes[view].append(apple["calyx_visibility"][view])
    order = ("full", "partial", "none")
    for view, seen in classes.items():
        assert seen[0] == "full" and seen[-1] == "none", (view, seen)
        assert [order.index(c) for c in seen] == sorted(order.index(c) for c in seen), seen
    assert classes["left"] != classes["right"]
