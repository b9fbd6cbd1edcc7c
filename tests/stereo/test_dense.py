"""Dense stereo (paper 003): the fixed-point disparity, an analytic disc at a known depth, the
disparity error against a rendered scene's truth, and ``--points dense`` end to end."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.camera import StereoRig
from fruitloc.errors import InputError
from fruitloc.stereo import DenseConfig, dense_position, disparity_px
from scene_helpers import small_scene

FX, B = 800.0, 0.1
RIG = StereoRig.rectified((320, 240), FX, 160.0, 120.0, B)


def _textured_disc(depth_m: float, radius_px: int = 50, seed: int = 0, width_px: int = 320):
    """A fronto-parallel textured disc at ``depth_m`` before a far textured wall (disparity
    4 px): left and right rectified views and the disc's mask in the left one (its centre
    150 px from the right edge)."""
    rng = np.random.default_rng(seed)
    h, w = 240, width_px
    wall = (rng.random((h, w + 64)) * 255).astype(np.uint8)
    disc_tex = (rng.random((h, w + 400)) * 255).astype(np.uint8)
    d = int(round(FX * B / depth_m))
    yy, xx = np.mgrid[0:h, 0:w]
    mask = (xx - (w - 150)) ** 2 + (yy - 120) ** 2 <= radius_px ** 2
    left = wall[:, 4:4 + w].copy()
    left[mask] = disc_tex[:, 200:200 + w][mask]
    right = wall[:, 0:w].copy()        # the wall 4 px to the left in the right view
    shifted = np.zeros_like(mask)
    shifted[:, :w - d] = mask[:, d:]   # the disc d px to the left
    right[shifted] = disc_tex[:, 200 + d:200 + d + w][shifted]
    return left, right, mask, d


def test_disc_at_a_known_depth_gives_that_depth():
    for depth in (0.8, 1.1):
        left, right, mask, d = _textured_disc(depth)
        disp = disparity_px(left, right, DenseConfig(scale=1.0, num_disparities_px=128))
        assert np.nanmedian(disp[mask]) == pytest.approx(d, abs=0.25)
        centre, surface_z, _ = dense_position(disp, mask, RIG.rectification)
        assert surface_z == pytest.approx(FX * B / d, rel=0.003)
        assert centre[2] > surface_z          # the centre behind the visible surface


def _textured_sphere(centre_m, radius_m: float = 0.04, wall_m: float = 1.5, seed: int = 0):
    """A sphere textured in 3D (a sum of random plane waves of the surface point, so both views
    see the same skin) before a wall ``wall_m`` away, ray-traced into both rectified views of
    ``RIG``: left, right and the sphere's mask in the left view."""
    rng = np.random.default_rng(seed)
    waves = rng.uniform(600, 1800, (12, 3)) * rng.choice([-1, 1], (12, 3))   # rad / m
    phase = rng.uniform(0, 2 * np.pi, 12)
    w, h = RIG.image_wh
    v, u = np.mgrid[0:h, 0:w].astype(float)
    rays = np.stack([(u - 160.0) / FX, (v - 120.0) / FX, np.ones_like(u)], -1)
    views, masks = [], []
    for origin in (np.zeros(3), np.array([B, 0.0, 0.0])):
        oc = origin - np.asarray(centre_m)
        half_b, a = (rays * oc).sum(-1), (rays ** 2).sum(-1)
        disc = half_b ** 2 - a * ((oc ** 2).sum() - radius_m ** 2)
        hit = disc > 0
        t = np.where(hit, (-half_b - np.sqrt(np.maximum(disc, 0))) / a, wall_m)
        points = origin + rays * t[..., None]
        skin = 128 + 10 * np.sin(points @ waves.T + phase).sum(axis=-1)
        views.append(np.clip(skin, 0, 255).astype(np.uint8))
        masks.append(hit)
    return views[0], views[1], masks[0]


def test_textured_sphere_gives_its_centre():
    """A round surface, not a flat disc: the default SGBM, the median depth and the offset
    behind it put the centre within 1.5 % of its depth (the offset is the one measured on
    rendered scenes, 0.57 radii; this sphere's cleaner disparities would need 0.6-0.8)."""
    for z in (0.8, 1.0, 1.2):
        centre_m = np.array([0.02, -0.01, z])
        left, right, mask = _textured_sphere(centre_m)
        disp = disparity_px(left, right, DenseConfig(num_disparities_px=128))
        centre, surface_z, diameter = dense_position(disp, mask, RIG.rectification)
        assert centre[2] == pytest.approx(z, rel=0.015)
        assert np.linalg.norm(centre[:2] - centre_m[:2]) < 0.002
        assert surface_z < centre[2] and diameter == pytest.approx(0.08, rel=0.1)


def test_a_bite_hidden_by_a_leaf_is_filled_for_the_centroid():
    """A leaf's round edge bites into the apple's mask: the centroid of the filled region (its
    convex hull) stays within 2 px of the disc's centre, where the mask's own is 6 px off."""
    yy, xx = np.mgrid[0:240, 0:320]
    disc = (xx - 160) ** 2 + (yy - 120) ** 2 <= 50 ** 2
    mask = disc & ((xx - 205) ** 2 + (yy - 120) ** 2 > 25 ** 2)
    assert np.nonzero(mask)[1].mean() < 156
    centre, _, _ = dense_position(np.full(mask.shape, 80.0, np.float32), mask, RIG.rectification)
    u = FX * centre[0] / centre[2] + 160.0
    v = FX * centre[1] / centre[2] + 120.0
    assert abs(u - 160.0) < 2.0 and abs(v - 120.0) < 0.5


def test_holes_inside_the_mask_are_filled_and_outliers_dropped():
    left, right, mask, d = _textured_disc(1.0)
    disp = disparity_px(left, right, DenseConfig(scale=1.0, num_disparities_px=128))
    holed = disp.copy()
    holed[100:140, 150:190] = np.nan        # a hidden patch
    holed[mask & (np.arange(320)[None] < 135)] = 4.0   # the wall seen through the mask's edge
    _, z, _ = dense_position(holed, mask, RIG.rectification)
    assert z == pytest.approx(FX * B / d, rel=0.005)
    assert np.isnan(dense_position(np.full_like(disp, np.nan), mask, RIG.rectification)[1])


def test_half_scale_and_bm_give_the_same_depth_roughly():
    left, right, mask, d = _textured_disc(0.9)
    for config in (DenseConfig(scale=0.5, num_disparities_px=128),
                   DenseConfig(matcher="bm", scale=1.0, num_disparities_px=128)):
        disp = disparity_px(left, right, config)
        assert np.nanmedian(disp[mask]) == pytest.approx(d, abs=1.0)


def test_an_apple_nearer_the_left_edge_than_the_search_keeps_its_disparities():
    """OpenCV gives none in the left view's first min + num columns; the padding does: the
    disc spans columns 120-220, inside a 256 px search."""
    left, right, mask, d = _textured_disc(1.0)
    for config in (DenseConfig(scale=1.0, num_disparities_px=256),
                   DenseConfig(scale=0.5, min_disparity_px=40, num_disparities_px=216)):
        disp = disparity_px(left, right, config)
        assert np.isfinite(disp[mask]).mean() > 0.9
        assert np.nanmedian(disp[mask]) == pytest.approx(d, abs=1.0)
    # nearer, the disc's left part is out of the right view: none of it is matched into the
    # padding (without the check, 96 of its pixels were)
    left, right, mask, d = _textured_disc(0.5)
    disp = disparity_px(left, right, DenseConfig(scale=1.0, num_disparities_px=256))
    columns = np.broadcast_to(np.arange(disp.shape[1]), disp.shape)
    assert not (np.isfinite(disp) & (disp > columns)).any()
    assert np.nanmedian(disp[mask]) == pytest.approx(d, abs=1.0)


def test_pairs_without_a_match_disparity_search_the_whole_range():
    """Pairs made by hand (no template match, so no disparity hint) still get dense depths,
    searched over the default range, 256 px."""
    from fruitloc.stereo import StereoPair, localize_pairs
    from fruitloc.types import boxes_from_masks

    left, right, mask, d = _textured_disc(1.0, width_px=640)
    right_mask = np.roll(mask, -d, axis=1)
    box = boxes_from_masks(mask[None])
    pair = StereoPair(0, 0, tuple(boxes_from_masks(right_mask[None])[0]), 0.0, 1.0)
    [loc] = localize_pairs([pair], mask[None], right_mask[None], box,
                           boxes_from_masks(right_mask[None]), RIG.rectification,
                           method="dense", left_image=left, right_image=right,
                           dense=DenseConfig(scale=1.0))
    assert loc.method == "dense"
    from fruitloc.stereo._dense import CENTRE_OFFSET_RADII

    z = FX * B / d
    radius_m = 0.5 * (box[0, 2] - box[0, 0]) * z / FX
    assert loc.position_in_rect_m[2] == pytest.approx(z + CENTRE_OFFSET_RADII * radius_m,
                                                      rel=0.003)


def test_bad_configs_are_refused():
    for kwargs in ({"matcher": "elas"}, {"scale": 0}, {"block_size_px": 4},
                   {"matcher": "bm", "block_size_px": 3}, {"num_disparities_px": 8},
                   {"p1": 100, "p2": 50}, {"p1": -1}):
        with pytest.raises(InputError):
            DenseConfig(**kwargs)


def test_disparity_errors_of_the_truth_itself_are_zero(tmp_path):
    """The truth's own disparity map scores 0 px; shifted by 2 px, every pixel is off by 2."""
    from fruitloc.evaluation import disparity_errors
    from fruitloc.synth import load_scene

    scene = load_scene(small_scene(tmp_path, rectified=True))
    rect = scene.rig.rectification
    truth = rect.fx_px * rect.baseline_m / scene.left_depth_m
    exact = disparity_errors(scene, truth)
    assert exact["apples"]["coverage"] == 1.0 and exact["apples"]["epe_px_mean"] < 1e-3
    assert exact["apples"]["n_truth"] == int((scene.left_visible > 0).sum())
    off = disparity_errors(scene, truth + 2.0)["all"]
    assert off["epe_px_median"] == pytest.approx(2.0, abs=1e-3) and off["bad1"] == 1.0
    assert off["bad3"] == 0.0


def test_dense_points_locate_rendered_apples(tmp_path):
    from fruitloc.pipeline import StereoConfig, StereoLocator
    from fruitloc.synth import load_scene

    scene = load_scene(small_scene(tmp_path, rectified=False))
    truth = np.array([a["center_m"] for a in scene.truth["apples"]])
    result = StereoLocator(scene.rig, StereoConfig(segmenter="color", points="dense",
                                                   parallel_views=False)).locate(
        scene.left, scene.right)
    assert len(result.fruits) == len(result.matches.pairs) == 2   # the third leaves the right view
    for f in result.fruits:
        assert f.method == "dense"
        # block matching on smooth skin: a few millimetres to 2 cm (docs/how-it-works.md)
        k = np.argmin(np.linalg.norm(truth - f.position_m, axis=1))
        assert np.linalg.norm(truth[k] - f.position_m) < 0.03
        assert abs(f.position_m[2] / truth[k, 2] - 1) < 0.05
