"""split_instances: cleaning, splitting touching apples, dropping specks, scores, errors."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.metrics import box_iou
from fruitloc.segmentation import clean_mask, split_instances
from fruitloc.segmentation._instances import find_circles
from fruitloc.types import Instances


def disc(shape_hw, centre_uv, radius_px):
    v, u = np.mgrid[: shape_hw[0], : shape_hw[1]]
    return (u - centre_uv[0]) ** 2 + (v - centre_uv[1]) ** 2 <= radius_px**2


def disc_box(centre_uv, radius_px):
    u, v = centre_uv
    return [u - radius_px, v - radius_px, u + radius_px + 1, v + radius_px + 1]


def matched_ious(found: Instances, truth_xyxy):
    iou = box_iou(found.boxes_xyxy, np.array(truth_xyxy, float))
    return iou.max(axis=0)


def test_two_touching_discs_become_two_instances():
    shape, r = (60, 100), 20
    centres = [(30, 30), (70, 30)]  # touching at u = 50
    mask = disc(shape, centres[0], r) | disc(shape, centres[1], r)
    found = split_instances(mask, min_area_px=50)
    assert len(found) == 2
    assert matched_ious(found, [disc_box(c, r) for c in centres]).min() > 0.85
    # The instances tile the cleaned mask exactly: edges kept, nothing lost on seams.
    np.testing.assert_array_equal(found.masks.any(axis=0), clean_mask(mask))
    assert found.masks.sum(axis=0).max() == 1


def test_overlapping_discs_of_unequal_size_split():
    shape = (80, 120)
    big, small = ((40, 40), 25), ((82, 44), 17)  # centres 42 px apart: overlap 0
    mask = disc(shape, *big) | disc(shape, *small)
    mask |= disc(shape, (62, 42), 8)  # a fat neck between them
    found = split_instances(mask, min_area_px=50)
    assert len(found) == 2
    assert matched_ious(found, [disc_box(*big), disc_box(*small)]).min() > 0.7


def test_elongated_blob_stays_one_instance():
    v, u = np.mgrid[:60, :140]
    ellipse = ((u - 70) / 55.0) ** 2 + ((v - 30) / 18.0) ** 2 <= 1
    assert len(split_instances(ellipse, min_area_px=50)) == 1


def test_single_disc_box_score_and_label():
    found = split_instances(disc((50, 50), (25, 20), 12), min_area_px=50)
    assert len(found) == 1
    # The opening trims the one-pixel nubs a rasterised disc has at its four extremes.
    np.testing.assert_allclose(found.boxes_xyxy[0], disc_box((25, 20), 12), atol=1)
    assert found.labels.tolist() == [0] and found.label_names[0] == "apple"
    assert 0.8 < found.scores[0] <= 1.0


def test_sliver_scores_below_disc():
    sliver = np.zeros((60, 80), bool)
    sliver[25:35, 10:70] = True  # 10 x 60 px: circularity about 4 pi 600 / 140^2 = 0.38
    found = split_instances(sliver, min_area_px=50)
    smooth = split_instances(disc((60, 60), (30, 30), 20), min_area_px=50)
    assert len(found) == 1
    assert found.scores[0] < 0.5 < 0.8 < smooth.scores[0]


def test_holes_filled_and_specks_dropped():
    mask = disc((60, 60), (30, 30), 15) & ~disc((60, 60), (30, 30), 5)
    mask[2:5, 50:53] = True  # 9-pixel speck
    found = split_instances(mask, min_area_px=50)
    assert len(found) == 1
    assert found.masks[0][30, 30]  # hole filled
    assert not found.masks[0][3, 51]


def test_disc_cut_by_image_border():
    found = split_instances(disc((40, 40), (0, 20), 15), min_area_px=50)
    assert len(found) == 1
    assert found.boxes_xyxy[0, 0] == 0


def test_empty_mask_gives_empty_instances():
    found = split_instances(np.zeros((30, 40), bool))
    assert len(found) == 0
    assert found.image_hw == (30, 40)
    assert found.boxes_xyxy.shape == (0, 4)


def test_only_specks_gives_empty_instances():
    mask = np.zeros((30, 40), bool)
    mask[5:8, 5:8] = True
    found = split_instances(mask, min_area_px=50)
    assert len(found) == 0 and found.image_hw == (30, 40)


@pytest.mark.parametrize(("bad", "kwargs"), [
    (np.zeros((5, 5), np.uint8), {}),
    (np.zeros((5, 5, 1), bool), {}),
    (np.zeros((5, 5), bool), {"min_area_px": -1}),
    (np.zeros((5, 5), bool), {"saddle_fraction": 0.0}),
    (np.zeros((5, 5), bool), {"open_radius_px": -1}),
])
def test_bad_input_raises(bad, kwargs):
    from fruitloc.segmentation import split_instances_scaled

    with pytest.raises(InputError, match="expected"):
        split_instances(bad, **kwargs)
    with pytest.raises(InputError, match="expected"):  # the coarse path checks them too
        split_instances_scaled(bad, 0.5, **kwargs)


def test_scaled_split_keeps_full_resolution_edges():
    from fruitloc.segmentation import split_instances_scaled

    yy, xx = np.mgrid[:480, :640]
    discs = [((yy - 240) ** 2 + (xx - 200) ** 2 <= 90 ** 2), ((yy - 240) ** 2 + (xx - 370) ** 2 <= 90 ** 2)]
    mask = discs[0] | discs[1]
    full = split_instances(mask)
    half = split_instances_scaled(mask, 0.5)
    assert len(full) == len(half) == 2
    for inst in half.masks:
        j = max(range(2), key=lambda k: (inst & discs[k]).sum())
        far = np.abs(xx - 285) > 40  # away from the neck, the outline is the full-resolution disc's
        assert ((inst ^ discs[j]) & far).sum() == 0
    assert len(split_instances_scaled(np.zeros((480, 640), bool), 0.5)) == 0


def test_apple_in_front_of_another_split_by_circles():
    # Centres 35 px apart, radii 28 and 24: no neck for the distance-transform split, but both
    # rims stay on the outline.
    shape = (100, 130)
    near, far = ((45, 50), 28), ((80, 55), 24)
    mask = disc(shape, *near) | disc(shape, *far)
    assert len(split_instances(mask, min_area_px=300, split_circles=False)) == 1
    found = split_instances(mask, min_area_px=300)
    assert len(found) == 2
    # The cut runs along the radical line, so each box is its disc's box up to the overlap.
    assert matched_ious(found, [disc_box(*near), disc_box(*far)]).min() > 0.6
    np.testing.assert_array_equal(found.masks.any(axis=0), clean_mask(mask))


def test_find_circles_recovers_the_rims():
    shape = (100, 130)
    mask = disc(shape, (45, 50), 28) | disc(shape, (80, 55), 24)
    circles = find_circles(mask, 10, 40)
    assert circles.shape == (2, 3)
    np.testing.assert_allclose(circles[np.argsort(circles[:, 0])],
                               [[45, 50, 28], [80, 55, 24]], atol=1.0)
    # One disc is one circle; a disc cut by the image border is still found from its rim.
    assert len(find_circles(disc(shape, (45, 50), 28), 10, 40)) == 1
    cut = find_circles(disc(shape, (10, 50), 28), 10, 40)
    assert len(cut) == 1 and abs(cut[0, 0] - 10) < 1.5
