"""Template matching on the epipolar band and IoU association (paper 000 s2.5)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.stereo import DEFAULT_MAX_COST, associate, match_apples, search_band
from fruitloc.stereo._match import shrink

APPLES = [(60, 60, 20, 12), (160, 120, 25, 20), (250, 180, 18, 30)]   # (u, v, radius, disparity)


# --- search_band -------------------------------------------------------------------------------

def test_search_band_known_answer():
    # box (100, 50.5, 140, 90.2): columns [0, ceil(140) - 1) = [0, 139), so that the template
    # lies at least 1 px of disparity away; rows floor(50.5) - 2 = 48 to ceil(90.2) + 2 = 93
    assert search_band((100.0, 50.5, 140.0, 90.2), (640, 480), 2) == (0, 139, 48, 93)
    assert search_band((100.0, 50.0, 140.0, 90.0), (640, 480), 0) == (0, 139, 50, 90)


def test_search_band_is_clipped_to_the_image():
    # top box with slack 3: 0 - 3 clipped to 0; bottom box: 480 + 3 clipped to 480
    assert search_band((10, 0, 30, 20), (640, 480), 3) == (0, 29, 0, 23)
    assert search_band((600, 460, 640, 480), (640, 480), 3) == (0, 639, 457, 480)


def test_search_band_max_disparity():
    # X1 = 100, at most 30 px of disparity: the band starts at column 70; 500 px: at 0
    assert search_band((100, 50, 140, 90), (640, 480), 2, max_disparity_px=30) == (70, 139, 48, 92)
    assert search_band((100, 50, 140, 90), (640, 480), 2, max_disparity_px=500)[0] == 0
    with pytest.raises(InputError, match="slack_px"):
        search_band((100, 50, 140, 90), (640, 480), -1)


def test_search_band_rightward():
    # a right box (100..140) matched into the left image: the apple lies right of it, columns
    # [X1 + 1, W) = [101, 640), or [101, ceil(140 + 30)) = [101, 170) within 30 px of disparity
    assert search_band((100, 50, 140, 90), (640, 480), 2, rightward=True) == (101, 640, 48, 92)
    assert search_band((100, 50, 140, 90), (640, 480), 2, 30, rightward=True) == (101, 170, 48, 92)
    assert search_band((100, 50, 140, 90), (150, 480), 2, 30, rightward=True)[1] == 150


def test_shrink_is_the_area_mean():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (96, 128, 3), dtype=np.uint8)
    block_mean = image.reshape(24, 4, 32, 4, 3).mean(axis=(1, 3))
    assert np.abs(shrink(image, 4) - block_mean).max() <= 1.0  # two halvings, each rounded
    # not a power of two, or sides it does not divide: one INTER_AREA resize to (W // f, H // f)
    assert shrink(image, 3).shape == (32, 42, 3)
    assert shrink(image[:95], 4).shape == (23, 32, 3)


# --- associate ---------------------------------------------------------------------------------

def test_associate_largest_iou():
    # matched [0,0,10,10] vs right [0,0,10,10] (IoU 1) and [5,0,15,10] (IoU 50 / 150 = 0.333)
    pairs, unmatched, right_only = associate(np.array([[0, 0, 10, 10.0]]),
                                             np.array([[5, 0, 15, 10.0], [0, 0, 10, 10.0]]),
                                             np.array([True]), np.array([0.1]))
    assert pairs == [(0, 1, 1.0)] and unmatched == [] and right_only == [0]


def test_associate_min_iou():
    # matched [0,0,10,10] vs right [6,0,16,10]: IoU 40 / 160 = 0.25 < 0.3: unmatched
    args = (np.array([[0, 0, 10, 10.0]]), np.array([[6, 0, 16, 10.0]]), np.array([True]),
            np.array([0.1]))
    assert associate(*args, min_iou=0.3) == ([], [0], [0])
    assert associate(*args, min_iou=0.2) == ([(0, 0, 0.25)], [], [])


@pytest.mark.parametrize("order", [(0, 1), (1, 0)])
def test_associate_one_to_one_keeps_larger_iou(order):
    # both pick right [0,0,10,10]: [0,0,10,10] has IoU 1, [2,0,12,10] has 80 / 120 = 0.667;
    # the IoU-1 box keeps it whatever the order, the other is unmatched
    boxes = np.array([[0, 0, 10, 10.0], [2, 0, 12, 10.0]])[list(order)]
    pairs, unmatched, right_only = associate(boxes, np.array([[0, 0, 10, 10.0]]),
                                             np.array([True, True]), np.array([0.1, 0.1]))
    winner = order.index(0)
    assert pairs == [(winner, 0, 1.0)] and unmatched == [1 - winner] and right_only == []


def test_associate_tie_goes_to_lower_cost_and_skips_non_candidates():
    # equal IoU (1): left 1 has the lower cost and wins; left 2 is not a candidate (refused)
    boxes = np.array([[0, 0, 10, 10.0]] * 3)
    pairs, unmatched, right_only = associate(boxes, np.array([[0, 0, 10, 10.0]]),
                                             np.array([True, True, False]),
                                             np.array([0.2, 0.1, 0.0]))
    assert pairs == [(1, 0, 1.0)] and unmatched == [0] and right_only == []


# --- match_apples on synthetic pairs ------------------------------------------------------------

def test_synthetic_pair_matches_exactly(synth_pair):
    p = synth_pair(APPLES)
    m = match_apples(p.left, p.right, p.left_boxes, p.right_boxes, downscale=1)
    assert [(q.left, q.right) for q in m.pairs] == [(0, 0), (1, 1), (2, 2)]
    assert (m.n_left_only, m.n_right_only, m.n_unmatched) == (0, 0, 0)
    # the matched box is the left box moved left by the disparity: exactly the right box
    np.testing.assert_array_equal(m.matched_boxes_xyxy, p.right_boxes)
    np.testing.assert_array_equal(p.left_boxes[:, 0] - m.matched_boxes_xyxy[:, 0], p.disparities)
    assert all(q.iou == 1.0 and 0 <= q.cost < DEFAULT_MAX_COST for q in m.pairs)


def test_coarse_search_finds_the_same_pairs_to_within_its_pixel(synth_pair):
    p = synth_pair(APPLES, image_wh=(480, 320), seed=5)
    full = match_apples(p.left, p.right, p.left_boxes, p.right_boxes, downscale=1)
    coarse = match_apples(p.left, p.right, p.left_boxes, p.right_boxes, downscale=4)
    assert [(q.left, q.right) for q in coarse.pairs] == [(q.left, q.right) for q in full.pairs]
    # A quarter-size search knows the position to 4 px: within 2 px of the full search's.
    assert np.abs(coarse.matched_boxes_xyxy - full.matched_boxes_xyxy).max() <= 2
    assert (coarse.costs < DEFAULT_MAX_COST).all() and all(q.iou > 0.85 for q in coarse.pairs)


def test_vertical_slack_finds_a_row_offset(synth_pair):
    # shift the right image down 2 rows (imperfect rectification): slack 2 finds it
    p = synth_pair(APPLES)
    right = np.roll(p.right, 2, axis=0)
    m = match_apples(p.left, right, p.left_boxes, p.right_boxes + [0, 2, 0, 2], band_slack_px=2,
                     downscale=1)
    np.testing.assert_array_equal(m.matched_boxes_xyxy, p.right_boxes + [0, 2, 0, 2])
    m0 = match_apples(p.left, right, p.left_boxes, p.right_boxes, band_slack_px=0, downscale=1)
    assert np.all(m0.matched_boxes_xyxy[:, 1] == p.left_boxes[:, 1])   # one row of positions


def test_hidden_apple_is_refused_above_max_cost(synth_pair):
    # apple 1 is hidden in the right image: its template lands on foliage, cost > max_cost
    p = synth_pair(APPLES, hidden_right=(1,))
    m = match_apples(p.left, p.right, p.left_boxes, p.right_boxes)
    assert m.left_only == (1,) and m.costs[1] > DEFAULT_MAX_COST
    assert [(q.left, q.right) for q in m.pairs] == [(0, 0), (2, 1)]
    # max_cost = 0 refuses every match (noise keeps every cost above 0) ...
    m0 = match_apples(p.left, p.right, p.left_boxes, p.right_boxes, max_cost=0.0,
                      relaxed_max_cost=0.0)
    assert m0.left_only == (0, 1, 2) and m0.pairs == () and m0.right_only == (0, 1)
    # ... but the second chance pairs the two whose matched box lands on a right detection
    relaxed = match_apples(p.left, p.right, p.left_boxes, p.right_boxes, max_cost=0.0)
    assert [(q.left, q.right) for q in relaxed.pairs] == [(0, 0), (2, 1)]
    assert relaxed.left_only == (1,) and relaxed.right_only == ()
    assert all(q.iou >= 0.7 for q in relaxed.pairs)


def test_undetected_on_the_right_is_unmatched_and_extra_detection_is_right_only(synth_pair):
    # right detections: apple 0's box and a box over bare foliage; apples 1 and 2 match in the
    # image but nothing was detected there -> unmatched; the foliage box -> right_only
    p = synth_pair(APPLES)
    right_boxes = np.array([p.right_boxes[0], [280, 10, 310, 40]])
    m = match_apples(p.left, p.right, p.left_boxes, right_boxes)
    assert [(q.left, q.right) for q in m.pairs] == [(0, 0)]
    assert m.unmatched == (1, 2) and m.right_only == (1,) and m.left_only == ()


def test_two_left_apples_on_one_right_detection(synth_pair):
    # left box 0 twice: both match the same place; one keeps the detection, the other is unmatched
    p = synth_pair(APPLES)
    m = match_apples(p.left, p.right, p.left_boxes[[0, 0]], p.right_boxes[:1])
    assert [(q.left, q.right) for q in m.pairs] == [(0, 0)] and m.unmatched == (1,)


def test_empty_sides(synth_pair):
    p = synth_pair(APPLES)
    m = match_apples(p.left, p.right, np.empty((0, 4)), p.right_boxes)
    assert m.pairs == () and m.right_only == (0, 1, 2) and m.left_only == m.unmatched == ()
    assert m.matched_boxes_xyxy.shape == (0, 4) and m.costs.shape == (0,)
    m = match_apples(p.left, p.right, p.left_boxes, np.empty((0, 4)))
    # nothing detected on the right: every apple matched in the image is unmatched
    assert m.pairs == () and m.unmatched == (0, 1, 2) and m.right_only == ()
    m = match_apples(p.left, p.right, [], [])
    assert (m.n_pairs, m.n_left_only, m.n_right_only, m.n_unmatched) == (0, 0, 0, 0)


def test_grey_images_are_accepted(synth_pair):
    p = synth_pair(APPLES)
    m = match_apples(p.left[..., 2], p.right[..., 2], p.left_boxes, p.right_boxes)
    assert [(q.left, q.right) for q in m.pairs] == [(0, 0), (1, 1), (2, 2)]


def test_bad_inputs_raise(synth_pair):
    p = synth_pair(APPLES)
    with pytest.raises(InputError, match="same shape"):
        match_apples(p.left, p.right[:-1], p.left_boxes, p.right_boxes)
    with pytest.raises(InputError, match="uint8 or float32"):
        match_apples(p.left.astype(np.float64), p.right, p.left_boxes, p.right_boxes)
    with pytest.raises(InputError, match=r"left_boxes_xyxy of shape \(N, 4\)"):
        match_apples(p.left, p.right, np.zeros((2, 3)), p.right_boxes)
    with pytest.raises(InputError, match="right_boxes_xyxy with 0 <= x1"):
        match_apples(p.left, p.right, p.left_boxes, [[0, 0, 400, 10]])
    with pytest.raises(InputError, match="downscale"):
        match_apples(p.left, p.right, p.left_boxes, p.right_boxes, downscale=0)


# --- beyond the paper: masked templates and the right-to-left pass ------------------------------

def _leaf(image, box, colour=(40, 160, 60)):
    """Paint a flat green leaf over the left third of a box."""
    x1, y1, x2, y2 = (int(v) for v in box)
    image[y1:y2, x1:x1 + (x2 - x1) // 3] = colour


def test_masked_template_ignores_a_leaf_inside_the_box(synth_pair):
    p = synth_pair(APPLES)
    left = p.left.copy()
    _leaf(left, p.left_boxes[1])
    masks = p.left_masks.copy()
    x1, y1, x2, y2 = (int(v) for v in p.left_boxes[1])
    masks[1][:, x1:x1 + (x2 - x1) // 3] = False   # the segmenter sees the apple without the leaf
    plain = match_apples(left, p.right, p.left_boxes, p.right_boxes)
    masked = match_apples(left, p.right, p.left_boxes, p.right_boxes, left_masks=masks)
    assert masked.costs[1] < plain.costs[1]
    assert masked.costs[1] < 0.05
    assert p.left_boxes[1, 0] - masked.matched_boxes_xyxy[1, 0] == p.disparities[1]


def test_two_way_recovers_an_apple_partly_hidden_in_the_right_view(synth_pair):
    p = synth_pair(APPLES)
    right = p.right.copy()
    right_masks = p.right_masks.copy()
    # a leaf hides the right half of apple 1 in the right view only
    x1, y1, x2, y2 = (int(v) for v in p.right_boxes[1])
    xm = (x1 + x2) // 2
    right[y1:y2, xm:x2] = (40, 160, 60)
    right_masks[1][:, xm:x2] = False
    from fruitloc.types import boxes_from_masks
    right_boxes = boxes_from_masks(right_masks)
    one_way = match_apples(p.left, right, p.left_boxes, right_boxes, left_masks=p.left_masks)
    assert 1 in one_way.left_only and 1 in one_way.right_only
    two_way = match_apples(p.left, right, p.left_boxes, right_boxes, left_masks=p.left_masks,
                           right_masks=right_masks, two_way=True)
    assert [(q.left, q.right) for q in two_way.pairs] == [(0, 0), (1, 1), (2, 2)]
    assert (two_way.n_left_only, two_way.n_right_only, two_way.n_unmatched) == (0, 0, 0)
    q = two_way.pairs[1]
    assert p.left_boxes[1, 0] - q.matched_box_xyxy[0] == p.disparities[1]


def test_two_way_does_not_pair_an_apple_missing_from_the_left_view(synth_pair):
    p = synth_pair(APPLES, hidden_right=(1,))
    # drop apple 1 from the left side instead: the right detection of it has no left partner
    m = match_apples(p.left, p.right, p.left_boxes[[0, 2]], p.right_boxes, left_masks=p.left_masks[[0, 2]],
                     right_masks=p.right_masks[[0, 2]], two_way=True)
    assert [(q.left, q.right) for q in m.pairs] == [(0, 0), (1, 1)]


def test_border_cut_iou_cuts_the_other_views_boxes_at_the_border_side_only():
    from fruitloc._geometry import box_iou
    from fruitloc.stereo import border_cut_iou

    others = np.array([[300, 0, 340, 40.], [0, 50, 40, 90.]])
    # a left box at the right border (x2 = 640), matched 40 px into the right view: the
    # right view shows the whole apple, 300-340; the matched box covers its left 20 px
    moved, source = np.array([[300, 0, 320, 40.]]), np.array([[620, 0, 640, 40.]])
    assert border_cut_iou(moved, source, others, 640).tolist() == [[1.0, 0.0]]
    # away from the border it is the plain IoU
    inside = np.array([[500, 0, 520, 40.]])
    assert border_cut_iou(moved, inside, others, 640).tolist() == box_iou(moved, others).tolist()


def test_an_apple_the_right_image_border_cuts_is_paired_back(synth_pair):
    # apple 0 is whole in the left view (6-55) and 42 px left in the right one, where the
    # image border leaves its right quarter: its template finds no match there, and its right
    # box matched back into the left image covers a quarter of the left box
    p = synth_pair([(30, 120, 24, 42), (200, 120, 25, 20)])
    assert p.right_boxes[0, 0] == 0
    m = match_apples(p.left, p.right, p.left_boxes, p.right_boxes, left_masks=p.left_masks,
                     right_masks=p.right_masks, two_way=True)
    assert [(q.left, q.right) for q in m.pairs] == [(0, 0), (1, 1)]
    assert m.pairs[0].disparity_px == pytest.approx(42, abs=4)   # the coarse search's pixels


def test_an_apple_the_left_image_border_cuts_is_paired(synth_pair):
    # apple 0 shows its left 10 px at the left image's right border and is whole 45 px
    # further left in the right view: its matched box is a quarter of the right box
    p = synth_pair([(330, 120, 20, 45), (150, 120, 25, 20)])
    assert p.left_boxes[0, 2] == 320
    m = match_apples(p.left, p.right, p.left_boxes, p.right_boxes, left_masks=p.left_masks)
    assert [(q.left, q.right) for q in m.pairs] == [(0, 0), (1, 1)]
    plain = match_apples(p.left, p.right, p.left_boxes, p.right_boxes, left_masks=p.left_masks,
                         border_cut=False)
    assert [(q.left, q.right) for q in plain.pairs] == [(1, 1)] and plain.unmatched == (0,)


def test_coarse_to_fine_finds_the_full_search_minimum():
    # a smooth texture (so that the halved image still tells places apart), a masked template
    # cut from it: searched on the halved image first, then at full resolution around the best
    # two places, the minimum is the full search's (OpenCV's masked matchTemplate)
    from fruitloc.stereo import _match_kernels as _kernels
    from fruitloc.stereo._match import _C2F_CANDIDATES, _C2F_WINDOW_PX, _best_position

    rng = np.random.default_rng(6)
    image = cv2.GaussianBlur(rng.integers(0, 256, (40, 240, 3), dtype=np.uint8), (0, 0), 2.0)
    template = image[10:34, 131:159].copy()
    v, u = np.mgrid[:24, :28]
    mask = ((u - 13.5) / 14) ** 2 + ((v - 11.5) / 12) ** 2 < 1
    full = _best_position(image, template, 0, 240 - 28, 8, 12, mask.view(np.uint8))
    fine = _kernels.coarse_to_fine(image, shrink(image, 2), template, mask, 0, 240 - 28, 8, 12,
                                   _C2F_CANDIDATES, _C2F_WINDOW_PX)
    assert full[:2] == tuple(fine[:2]) == (131, 10)
    assert fine[2] == pytest.approx(full[2], abs=1e-5)


def test_masked_templates_on_the_coarse_pair_all_at_once_are_each_alone(synth_pair):
    # match_apples searches its masked templates in one compiled call, split over two threads;
    # each template's result is match_template_in_band's of it alone
    from fruitloc.stereo import match_template_in_band
    from fruitloc.stereo._match import _match_templates

    p = synth_pair([(60 + 95 * k, 60 + 110 * (k % 2), 40, 10 + 3 * k) for k in range(6)],
                   image_wh=(640, 240))
    coarse = (*(shrink(i, 4) for i in (p.left, p.right)), 4,
              *(shrink(shrink(i, 4), 2) for i in (p.left, p.right)))
    rows = np.arange(len(p.left_boxes))
    found, costs = _match_templates(p.left, p.right, p.left_boxes, p.left_masks, rows, 2, None,
                                    coarse)
    for i in rows:
        box, cost = match_template_in_band(p.left, p.right, p.left_boxes[i], 2, None, coarse,
                                           p.left_masks[i])
        np.testing.assert_array_equal(found[i], box)
        assert costs[i] == cost


# --- beyond the paper: the pixels both masks cover (mask_overlap) -------------------------------

def _each_view_hides_a_side(seed=0, disparity=20, hidden=0.4):
    """One strongly textured apple (radius 25 px) on textured foliage, with a leaf over its left
    ``hidden`` in the left view and over its right ``hidden`` in the right view: the pair, and
    the masks and boxes each view's segmenter would give (the part of the apple it sees)."""
    from fruitloc.types import boxes_from_masks

    rng = np.random.default_rng(seed)
    h, w = 240, 320
    bg = cv2.GaussianBlur(rng.normal(0, 1, (h, w + 4, 3)).astype(np.float32), (0, 0), 3)
    bg = np.clip(100 + 45 * bg / bg.std(), 0, 255)
    views = [bg[:, 4:].copy(), bg[:, :w].copy()]    # the background 4 px of disparity
    tex = cv2.GaussianBlur(rng.normal(0, 1, (51, 51, 3)).astype(np.float32), (0, 0), 1.5)
    skin = np.clip(np.array([40.0, 50.0, 190.0]) + 60 * tex / tex.std(), 0, 255)
    yy, xx = np.mgrid[0:h, 0:w]
    cut = round(hidden * 51)
    masks = []
    for image, u, cols in ((views[0], 160, slice(135, 135 + cut)),
                           (views[1], 160 - disparity, slice(186 - disparity - cut,
                                                              186 - disparity))):
        mask = (xx - u) ** 2 + (yy - 120) ** 2 <= 25 * 25
        ys, xs = np.nonzero(mask)
        image[ys, xs] = skin[ys - 95, xs - u + 25]
        image[95:146, cols] = (40, 160, 60)
        mask[:, cols] = False
        masks.append(mask[None])
    left, right = (np.clip(v + rng.normal(0, 2, v.shape), 0, 255).astype(np.uint8) for v in views)
    return left, right, masks[0], masks[1], boxes_from_masks(masks[0]), boxes_from_masks(masks[1])


def test_overlap_cost_finds_the_disparity_on_the_part_both_views_see():
    from fruitloc.stereo import overlap_cost

    left, right, lm, rm, lb, rb = _each_view_hides_a_side()
    cost, d = overlap_cost(left, right, lm[0], rm[0], lb[0], rb[0])
    assert d == 20 and cost < 0.01
    # the common part (a fifth of the apple's width) is under 0.9 of either mask
    assert np.isnan(overlap_cost(left, right, lm[0], rm[0], lb[0], rb[0], min_overlap=0.9)[0])
    # with the true 20 px out of reach (at most 15), the best is far worse
    worse, at = overlap_cost(left, right, lm[0], rm[0], lb[0], rb[0], 15, min_overlap=0.1)
    assert at == 15 and worse > 100 * cost


def test_mask_overlap_pairs_an_apple_each_view_sees_a_different_part_of():
    left, right, lm, rm, lb, rb = _each_view_hides_a_side()
    kwargs = dict(left_masks=lm, right_masks=rm, two_way=True, relaxed_max_cost=0.0)
    before = match_apples(left, right, lb, rb, **kwargs)
    assert before.left_only == (0,) and before.right_only == (0,)
    m = match_apples(left, right, lb, rb, mask_overlap=True, **kwargs)
    assert [(q.left, q.right) for q in m.pairs] == [(0, 0)]
    assert (m.n_left_only, m.n_right_only, m.n_unmatched) == (0, 0, 0)
    assert m.pairs[0].disparity_px == 20 and m.pairs[0].cost < 0.01
    # without the right masks there is no common part to compare: the apple stays refused
    assert match_apples(left, right, lb, rb, left_masks=lm, mask_overlap=True,
                        relaxed_max_cost=0.0).left_only == (0,)

def test_a_template_match_never_lands_at_zero_disparity():
    # a left apple at the left image's left border: the only place left for its template in
    # the right view is the same columns (zero disparity, an apple at infinity), so the band
    # is empty and the apple is refused instead of taking the right detection there
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (240, 320, 3), np.uint8)
    box = np.array([[0.0, 100, 40, 140]])
    m = match_apples(image, image.copy(), box, box)
    assert m.left_only == (0,) and m.right_only == (0,) and np.isnan(m.costs[0])


def _overlap_cost_by_loop(left, right, lm, rm, lbox, rbox, min_overlap):
    """overlap_cost's definition, shift by shift (the reference for its FFT sums)."""
    lx1, ly1, lx2, ly2 = (int(v) for v in lbox)
    rx1, ry1, rx2, ry2 = (int(v) for v in rbox)
    y0, y1 = max(ly1, ry1), min(ly2, ry2)
    need = max(min_overlap * min(lm.sum(), rm.sum()), 1)
    best = (np.inf, np.nan)
    for d in range(1, lx2 - rx1):
        common = lm[y0:y1] & np.roll(rm, d, axis=1)[y0:y1]     # right column c at left c + d
        common[:, :d] = False                                   # nothing rolled in from the end
        if common.sum() < need:
            continue
        a = left[y0:y1][common].astype(float)
        b = np.roll(right, d, axis=1)[y0:y1][common].astype(float)
        cost = ((a - b) ** 2).sum() / np.sqrt((a ** 2).sum() * (b ** 2).sum())
        best = min(best, (cost, float(d)))
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_overlap_cost_is_its_definition_at_every_shift(seed):
    from fruitloc.stereo import overlap_cost
    from fruitloc.types import boxes_from_masks

    rng = np.random.default_rng(seed)
    left = rng.integers(0, 255, (60, 120, 3), np.uint8)
    right = rng.integers(0, 255, (60, 120, 3), np.uint8)
    yy, xx = np.mgrid[0:60, 0:120]
    lm = (xx - rng.integers(50, 90)) ** 2 + (yy - 30) ** 2 <= 15 ** 2
    rm = (xx - rng.integers(30, 60)) ** 2 + (yy - rng.integers(25, 35)) ** 2 <= 14 ** 2
    lm &= rng.random(lm.shape) > 0.2                    # ragged masks, as occluders leave them
    rm &= rng.random(rm.shape) > 0.2
    lb, rb = boxes_from_masks(lm[None])[0], boxes_from_masks(rm[None])[0]
    cost, d = overlap_cost(left, right, lm, rm, lb, rb, min_overlap=0.2)
    want_cost, want_d = _overlap_cost_by_loop(left, right, lm, rm, lb, rb, 0.2)
    assert d == want_d and cost == pytest.approx(want_cost, rel=1e-9)
