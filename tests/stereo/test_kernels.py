"""The compiled loops of the stereo stages against the NumPy and OpenCV code they replace."""

import cv2
import numpy as np
import pytest

from fruitloc.stereo import _fit_kernels as _kernels
from fruitloc.stereo import _match_kernels

FX = 1000.0


def _rays(rng, n):
    rays = np.column_stack([rng.normal(0, 0.1, (n, 2)), np.ones(n)])
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def test_solve_is_gaussian_elimination_and_says_singular():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(4, 4)), rng.normal(size=4)
    np.testing.assert_allclose(_kernels._solve(a, b), np.linalg.solve(a, b), rtol=1e-12)
    a[:, 2] = 0.0
    assert _kernels._solve(a, b) is None


def test_solve_cone_is_least_squares_of_the_kept_rays():
    rng = np.random.default_rng(1)
    rays = _rays(rng, 40)
    keep = rng.random(40) < 0.7
    expected = np.linalg.lstsq(rays[keep], np.ones(keep.sum()), rcond=None)[0]
    np.testing.assert_allclose(_kernels.solve_cone(rays, keep), expected, rtol=1e-9)
    assert np.isnan(_kernels.solve_cone(rays, np.zeros(40, bool))).all()


def test_cone_residual_is_the_signed_pixel_distance_from_the_cone():
    # a cone of half-angle alpha around the optical axis: w = (0, 0, 1 / cos alpha)
    alpha = 0.05
    theta = alpha + np.array([-2.0, 0.0, 1.5]) / FX  # angles of three rays from the axis
    rays = np.column_stack([np.sin(theta), np.zeros(3), np.cos(theta)])
    res = _kernels.cone_residual_px(rays, np.array([0.0, 0.0, 1 / np.cos(alpha)]), FX)
    np.testing.assert_allclose(res, (np.cos(theta) - np.cos(alpha)) / np.sin(alpha) * FX,
                               rtol=1e-9, atol=1e-9)
    # which is (alpha - theta) f to first order (second order: 0.04 px at 2 px here)
    np.testing.assert_allclose(res, [2.0, 0.0, -1.5], atol=0.05)


def test_anchored_scores_count_the_inliers_of_each_trial_sphere():
    rng = np.random.default_rng(2)
    rays = _rays(rng, 300)
    centres = np.array([[0.0, 0.0, 1.0], [0.02, -0.01, 0.9]])
    radii = np.array([0.04, 0.05])
    origin = np.array([0.08, 0.0, 0.0])
    counts, sq_sums = _kernels.anchored_scores(centres, radii, rays, origin, FX, 1.0)
    for k in range(2):
        q = centres[k] - origin
        dist = np.linalg.norm(q)
        cos_a = np.sqrt(1 - (radii[k] / dist) ** 2)
        res = (rays @ (q / dist) - cos_a) / np.sqrt(1 - cos_a**2) * FX
        inliers = np.abs(res) <= 1.0
        assert counts[k] == inliers.sum()
        assert sq_sums[k] == pytest.approx((res[inliers] ** 2).sum(), rel=1e-9)


def test_joint_refine_finds_the_sphere_whose_cones_the_rays_touch():
    # rays tangent to a known sphere from both cameras, the refinement started 3 mm off
    truth = np.array([0.03, -0.02, 0.8, 0.04])
    origins = np.repeat([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0]], 100, axis=0)
    axis = truth[:3] - origins
    dist = np.linalg.norm(axis, axis=1, keepdims=True)
    axis /= dist
    e1 = np.cross(axis, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(axis, e1)
    alpha = np.arcsin(truth[3] / dist)
    phi = np.tile(np.linspace(0, 2 * np.pi, 100, endpoint=False), 2)[:, None]
    rays = np.cos(alpha) * axis + np.sin(alpha) * (np.cos(phi) * e1 + np.sin(phi) * e2)
    start = truth + np.array([0.002, -0.001, 0.002, 0.001])
    found = _kernels.joint_refine(start, rays, origins, FX, 1.0, 3)
    np.testing.assert_allclose(found, truth, atol=1e-6)
    # a start behind the camera is refused: the start comes back
    behind = np.array([0.0, 0.0, -1.0, 0.04])
    np.testing.assert_array_equal(_kernels.joint_refine(behind, rays, origins, FX, 1.0, 3), behind)


def test_ransac_cone_picks_the_cone_most_rays_lie_on():
    # 60 rays on a cone of half-angle 0.05 around the optical axis, 40 inside it (a leaf edge)
    alpha = 0.05
    phi = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    theta = np.where(np.arange(100) < 60, alpha, alpha * 0.6)
    rays = np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                            np.cos(theta)])
    triples = np.random.default_rng(0).integers(0, 100, (64, 3))
    w = _kernels.ransac_cone(rays, triples, rays, FX, 1.0)
    np.testing.assert_allclose(w, [0.0, 0.0, 1 / np.cos(alpha)], atol=1e-9)
    # every triple degenerate (three times the same ray): no cone
    assert np.isnan(_kernels.ransac_cone(rays, np.zeros((5, 3), np.int64), rays, FX, 1.0)).all()


def test_edge_points_are_numpys_row_and_column_changes_in_order():
    mask = np.random.default_rng(3).random((30, 40)) < 0.5
    m = mask.view(np.uint8)
    v, u = np.nonzero(m[:, 1:] != m[:, :-1])
    rows = np.stack([u + 0.5 + 7, v + 5.0], axis=1)
    v, u = np.nonzero(m[1:] != m[:-1])
    cols = np.stack([u + 7.0, v + 0.5 + 5], axis=1)
    np.testing.assert_array_equal(_kernels.edge_points(mask, 7.0, 5.0),
                                  np.concatenate([rows, cols]))
    assert _kernels.edge_points(np.zeros((3, 3), bool), 0.0, 0.0).shape == (0, 2)


def test_sqdiff_normed_is_opencvs_masked_cost():
    rng = np.random.default_rng(4)
    image = rng.integers(0, 256, (30, 60, 3), dtype=np.uint8)
    template = image[8:20, 20:34].copy()
    mask = rng.random((12, 14)) < 0.7
    costs = _match_kernels.sqdiff_normed(image, template, mask, 0, 60 - 14, 0, 30 - 12)
    expected = cv2.matchTemplate(image, template, cv2.TM_SQDIFF_NORMED,
                                 mask=mask.view(np.uint8))
    np.testing.assert_allclose(costs, expected, atol=1e-5)
    assert costs[8, 20] == pytest.approx(0.0, abs=1e-9)  # the template's own place
    window = _match_kernels.sqdiff_normed(image, template, mask, 18, 22, 7, 9)  # a window of it
    np.testing.assert_array_equal(window, costs[7:10, 18:23])
    black = np.zeros_like(template)
    assert np.isinf(_match_kernels.sqdiff_normed(image, black, mask, 0, 3, 0, 0)).all()


def test_arange_is_numpys_value_for_value():
    rng = np.random.default_rng(5)
    for start, length, step in zip(rng.uniform(-50, 200, 50), rng.uniform(0, 12, 50),
                                   rng.choice([0.25, 0.5, 0.1, 1 / 3], 50)):
        np.testing.assert_array_equal(_kernels.arange(start, start + length + 1e-9, step),
                                      np.arange(start, start + length + 1e-9, step))
    assert _kernels.arange(3.0, 1.0, 0.5).shape == (0,)


def test_view_cone_reads_the_cone_of_a_circle_of_rays_and_says_why_it_fails():
    # rays on a cone of half-angle alpha around the ray through pixel (600, 420)
    fx, cx, cy, alpha = 1000.0, 640.0, 480.0, 0.04
    axis = np.array([(600 - cx) / fx, (420 - cy) / fx, 1.0])
    axis /= np.linalg.norm(axis)
    e1 = np.cross(axis, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phi = np.linspace(0, 2 * np.pi, 200, endpoint=False)[:, None]
    rays = np.cos(alpha) * axis + np.sin(alpha) * (np.cos(phi) * e1 + np.sin(phi) * e2)
    triples = np.zeros((0, 3), np.int64)  # a clean outline needs no RANSAC
    view = _kernels.view_cone(rays, triples, fx, fx, cx, cy, 1.0, 12, 0.9, 200)
    np.testing.assert_allclose(view[:2], [600.0, 420.0], atol=1e-6)
    np.testing.assert_allclose(view[3], np.sin(alpha), rtol=1e-9)
    assert view[4] == 1.0 and view[5] == 0.0
    np.testing.assert_allclose(view[2], fx * np.tan(alpha), rtol=1e-9)
    assert view[6] < 1e-6                     # every ray on the cone: no outline noise
    # rays moved off the cone by +-0.3 px in turn: the inliers' RMS is that
    wobble = alpha + np.where(np.arange(len(phi)) % 2, 0.3, -0.3)[:, None] / fx
    noisy = np.cos(wobble) * axis + np.sin(wobble) * (np.cos(phi) * e1 + np.sin(phi) * e2)
    view = _kernels.view_cone(noisy, triples, fx, fx, cx, cy, 1.0, 12, 0.9, 200)
    assert view[6] == pytest.approx(0.3, rel=0.05)
    few = _kernels.view_cone(rays[:5], triples, fx, fx, cx, cy, 1.0, 12, 0.9, 200)
    assert few[5] == 1.0 and np.isnan(few[:4]).all()
    behind = _kernels.view_cone(-rays, triples, fx, fx, cx, cy, 1.0, 12, 0.9, 200)
    assert behind[5] == 3.0 and np.isnan(behind[:4]).all()


def test_four_points_are_the_extremes_with_median_ties():
    sub = np.zeros((6, 7), bool)
    sub[1:5, 2:6] = True
    sub[2, 1] = True           # a lone leftmost pixel
    sub[1:4, 6] = True         # a rightmost run of three (median row 2), also in the top row
    np.testing.assert_array_equal(_kernels.four_points(sub),
                                  [[1, 2], [6, 2], [4, 1], [3.5, 4]])


def test_halve_template_is_opencvs_area_halving_and_the_masks_majority():
    rng = np.random.default_rng(7)
    template = rng.integers(0, 256, (13, 10, 3), dtype=np.uint8)  # odd height: last row dropped
    mask = rng.random((13, 10)) < 0.5
    half, half_mask = _match_kernels.halve_template(template, mask)
    np.testing.assert_array_equal(half, cv2.resize(template[:12], (5, 6),
                                                   interpolation=cv2.INTER_AREA))
    np.testing.assert_array_equal(half_mask, cv2.resize(mask[:12].view(np.uint8) * 255, (5, 6),
                                                        interpolation=cv2.INTER_AREA) >= 128)


def test_ransac_triples_are_numpys_generator_draws():
    # the kernel draws NumPy's Generator.integers(0, n, (64, 3)) from PCG64's stream itself
    from fruitloc.stereo._centre import _DRAWS, RANSAC_TRIPLES
    for n in [*range(12, 300), 1000, 4097, 65536, 10**6]:
        idx = np.random.default_rng(0).integers(0, n, (RANSAC_TRIPLES, 3))
        distinct = (idx[:, 0] != idx[:, 1]) & (idx[:, 1] != idx[:, 2]) & (idx[:, 0] != idx[:, 2])
        np.testing.assert_array_equal(_kernels.ransac_triples(n, _DRAWS, RANSAC_TRIPLES),
                                      idx[distinct])
    assert _kernels.ransac_triples(0, _DRAWS, RANSAC_TRIPLES).shape == (0, 3)


def test_two_points_is_the_papers_traversal():
    rng = np.random.default_rng(1)
    for _ in range(20):
        sub = rng.random((rng.integers(1, 12), rng.integers(1, 12))) < 0.3
        sub[rng.integers(sub.shape[0]), rng.integers(sub.shape[1])] = True
        cols = np.flatnonzero(sub.any(axis=0))
        first, last = cols[0], cols[-1]
        expected = [[first, np.flatnonzero(sub[:, first])[0]],
                    [last, np.flatnonzero(sub[:, last])[-1]]]
        np.testing.assert_array_equal(_kernels.two_points(sub), expected)


def test_block_mask_is_the_majority_of_each_block():
    mask = np.zeros((8, 12), bool)
    mask[0:4, 0:2] = True        # block (0, 0): 8 of 16, half: True
    mask[0:3, 4:6] = True        # block (0, 1): 6 of 16: False
    mask[4:8, 8:12] = True       # block (1, 2): all: True
    mask[7, 0] = True            # block (1, 0): 1 of 16: False
    np.testing.assert_array_equal(_match_kernels.block_mask(mask, 0, 2, 0, 3, 4),
                                  [[True, False, False], [False, False, True]])
    # a window of it, and blocks past the image's edge (their pixels count as False)
    np.testing.assert_array_equal(_match_kernels.block_mask(mask, 1, 2, 2, 4, 4), [[True, False]])


def _blurred_disc(centre_uv, radius_px, hw=(80, 100)):
    """A bright disc on a dark ground, anti-aliased (its edge's true place is known)."""
    v, u = np.mgrid[:hw[0], :hw[1]].astype(float)
    r = np.hypot(u - centre_uv[0], v - centre_uv[1])
    grey = 0.1 + 0.7 * np.clip(radius_px + 0.5 - r, 0.0, 1.0)
    return cv2.GaussianBlur(grey.astype(np.float32), (5, 5), 0.7)


def test_snap_edges_moves_a_mask_one_pixel_short_onto_the_edge():
    centre, radius = (50.3, 40.6), 25.0
    grey = _blurred_disc(centre, radius)
    v, u = np.mgrid[:80, :100]
    short = np.hypot(u - centre[0], v - centre[1]) < radius - 1.0   # the mask a pixel inside
    points = _kernels.edge_points(short, 0.0, 0.0)

    def off_px(p):
        return np.median(np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]) - radius)

    snapped = _kernels.snap_edges(points, grey, 1)
    assert off_px(points) < -0.8 and abs(off_px(snapped)) < 0.25
    # each point moves along its own axis only, by at most a pixel and a half
    moved = snapped - points
    assert np.all(np.abs(moved).max(axis=1) <= 1.5 + 1e-9)
    assert np.all((moved == 0).any(axis=1))


def test_snap_edges_leaves_points_without_an_image_a_flat_one_or_a_border():
    mask = np.zeros((20, 20), bool)
    mask[5:15, 0:10] = True                                   # touches the left border
    points = _kernels.edge_points(mask, 0.0, 0.0)
    for grey in (np.zeros((0, 0), np.float32), np.full((20, 20), 0.4, np.float32)):
        np.testing.assert_array_equal(_kernels.snap_edges(points, grey, 1), points)
    grey = np.where(mask, 0.9, 0.1).astype(np.float32)
    grey[:, 1] = 0.1                                           # a stronger step beside the border
    snapped = _kernels.snap_edges(points, grey, 1)
    np.testing.assert_array_equal(snapped[points[:, 0] < 1.0], points[points[:, 0] < 1.0])


def test_the_snap_reads_uint8_bgr_or_grey_views_of_one_size_only():
    from fruitloc.stereo._localize import _NO_GREYS, _greys

    bgr = np.full((6, 8, 3), (10, 20, 30), np.uint8)
    left, right = _greys(bgr, bgr)
    assert left.shape == (6, 8) and left.dtype == np.uint8
    assert left[0, 0] == cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)[0, 0]
    assert _greys(bgr[..., 0], bgr[..., 0])[0].shape == (6, 8)
    for a, b in ((bgr, None), (bgr, bgr[:5]), (bgr.astype(np.float32), bgr),
                 (np.zeros((6, 8, 4), np.uint8), np.zeros((6, 8, 4), np.uint8))):
        assert _greys(a, b) is _NO_GREYS
