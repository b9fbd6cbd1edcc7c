"""Boxes from a detector, colour inside each box (paper 001 s2.2-2.3): drawn discs, known boxes."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.errors import InputError, ModelError
from fruitloc.segmentation import SEGMENTERS, make_segmenter
from fruitloc.segmentation._boxes_color import (
    BoxesColorSegmenter,
    box_pixel_range,
    inscribed_ellipse,
    largest_component,
    nested,
)
from fruitloc.types import Instances

LEAF_BGR = (40, 150, 60)
APPLE_BGR = (50, 30, 190)
SHAPE_HW = (120, 160)
DISCS = [((45, 50), 22), ((115, 70), 18)]  # ((u, v) centre, radius) in pixels
RULES = ["chromatic", "hue", "otsu-r", "otsu-a", "color"]


def disc_mask(centre_uv, radius_px, shape_hw=SHAPE_HW):
    v, u = np.mgrid[: shape_hw[0], : shape_hw[1]]
    return (u - centre_uv[0]) ** 2 + (v - centre_uv[1]) ** 2 <= radius_px**2


def scene(discs=DISCS):
    image = np.zeros((*SHAPE_HW, 3), np.uint8)
    image[:] = LEAF_BGR
    for centre, radius in discs:
        image[disc_mask(centre, radius)] = APPLE_BGR
    return image


def box_around(centre_uv, radius_px, margin_px=6):
    u, v = centre_uv
    return [u - radius_px - margin_px, v - radius_px - margin_px,
            u + radius_px + margin_px + 1, v + radius_px + margin_px + 1]


class BoxDetector:
    """A stand-in detector: fixed boxes, scores 0.9, 0.8, ..., masks all False (ignored)."""

    def __init__(self, boxes):
        self.boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
        self.calls = 0

    def __call__(self, image_bgr):
        self.calls += 1
        n = len(self.boxes)
        return Instances(self.boxes, np.zeros((n, *image_bgr.shape[:2]), bool),
                         0.9 - 0.1 * np.arange(n), np.zeros(n, np.int64))


def disc_detector(discs=DISCS, margin_px=6):
    return BoxDetector([box_around(c, r, margin_px) for c, r in discs])


@pytest.mark.parametrize("rule", RULES)
def test_masks_equal_the_discs(rule):
    found = BoxesColorSegmenter(disc_detector(), rule=rule)(scene())
    assert len(found) == 2 and found.image_hw == SHAPE_HW
    for mask, (centre, radius) in zip(found.masks, DISCS):
        truth = disc_mask(centre, radius)
        assert np.count_nonzero(mask ^ truth) == 0  # flat colours: exact
    np.testing.assert_allclose(found.scores, [0.9, 0.8])
    np.testing.assert_array_equal(found.labels, [0, 0])


def test_boxes_scores_labels_are_the_detectors():
    boxes = [box_around(c, r) for c, r in DISCS]
    found = BoxesColorSegmenter(BoxDetector(boxes))(scene())
    np.testing.assert_allclose(found.boxes_xyxy, boxes)
    assert found.label_names == ("apple", "calyx")


def test_calyx_detections_are_not_taken_for_apples():
    boxes = [box_around(c, r) for c, r in DISCS]

    def apples_and_a_calyx(image_bgr):
        found = BoxDetector(boxes + [[40, 40, 50, 50]])(image_bgr)
        return Instances(found.boxes_xyxy, found.masks, found.scores, [0, 0, 1])

    found = BoxesColorSegmenter(apples_and_a_calyx)(scene())
    np.testing.assert_allclose(found.boxes_xyxy, boxes)


def test_mask_stays_inside_a_tight_box_and_keeps_the_largest_component():
    # a box cutting the first disc and grazing the second: only the larger piece is kept
    box = [40.0, 20.0, 100.0, 80.0]
    found = BoxesColorSegmenter(BoxDetector([box]))(scene())
    r0, r1, c0, c1 = box_pixel_range(np.array(box), SHAPE_HW)
    inside = np.zeros(SHAPE_HW, bool)
    inside[r0:r1, c0:c1] = True
    first = disc_mask(*DISCS[0]) & inside
    np.testing.assert_array_equal(found.masks[0], first)
    assert not (found.masks[0] & disc_mask(*DISCS[1])).any()


def test_holes_are_filled():
    image = scene()
    image[47:54, 42:49] = (250, 250, 250)  # a specular highlight inside the first disc
    found = BoxesColorSegmenter(disc_detector(), rule="chromatic")(image)
    assert np.count_nonzero(found.masks[0] ^ disc_mask(*DISCS[0])) == 0


def test_otsu_threshold_is_computed_per_box():
    # left disc bright red on dark leaves, right disc dull red on bright leaves: one global
    # threshold on R separates neither background from both discs; per box each is exact.
    image = np.zeros((*SHAPE_HW, 3), np.uint8)
    image[:, :80] = (20, 60, 30)  # R = 30
    image[:, 80:] = (40, 200, 160)  # R = 160
    (c1, r1), (c2, r2) = DISCS
    image[disc_mask(c1, r1)] = (40, 30, 120)  # R = 120 < 160
    image[disc_mask(c2, r2)] = (40, 30, 230)  # R = 230
    found = BoxesColorSegmenter(disc_detector(), rule="otsu-r")(image)
    for mask, (centre, radius) in zip(found.masks, DISCS):
        assert np.count_nonzero(mask ^ disc_mask(centre, radius)) == 0
    # the whole-image rule, for contrast, takes the bright leaves for apple
    assert make_segmenter("otsu-r").mask(image)[:, 80:].mean() > 0.5


def test_empty_box_falls_back_to_the_inscribed_ellipse():
    box = [10.0, 80.0, 40.0, 100.0]  # leaves only
    seg = BoxesColorSegmenter(BoxDetector([box, box_around(*DISCS[0])]))
    found = seg(scene())
    expected = np.zeros(SHAPE_HW, bool)
    expected[80:100, 10:40] = inscribed_ellipse(20, 30)
    np.testing.assert_array_equal(found.masks[0], expected)
    assert seg.last_fallbacks.tolist() == [True, False]
    area = np.pi * 15 * 10
    assert abs(found.masks[0].sum() - area) / area < 0.05


def test_min_fraction_sends_small_pieces_to_the_ellipse():
    box = [0.0, 0.0, 100.0, 110.0]  # the first disc covers 14 % of this box
    seg = BoxesColorSegmenter(BoxDetector([box]), min_fraction=0.2)
    seg(scene())
    assert seg.last_fallbacks.tolist() == [True]
    seg = BoxesColorSegmenter(BoxDetector([box]), min_fraction=0.1)
    seg(scene())
    assert seg.last_fallbacks.tolist() == [False]


def test_boxes_without_a_pixel_centre_are_dropped():
    boxes = [[0.0, 0.0, 30.0, 30.0], [150.0, 10.0, 150.4, 20.0], box_around(*DISCS[1])]
    seg = BoxesColorSegmenter(BoxDetector(boxes))
    found = seg(scene())
    assert len(found) == 2 and seg.last_fallbacks.tolist() == [True, False]
    np.testing.assert_allclose(found.boxes_xyxy[0], [0, 0, 30, 30])
    np.testing.assert_allclose(found.scores, [0.9, 0.7])


def test_no_detections_gives_empty_instances():
    for nested_fraction in (None, 0.8):
        found = BoxesColorSegmenter(BoxDetector(np.empty((0, 4))),
                                    nested_fraction=nested_fraction)(scene())
        assert len(found) == 0 and found.image_hw == SHAPE_HW


def test_helpers():
    assert box_pixel_range(np.array([0.4, 0.6, 2.6, 3.4]), (10, 10)) == (1, 3, 0, 3)
    assert inscribed_ellipse(1, 1).tolist() == [[True]]
    two = np.zeros((5, 9), bool)
    two[1:3, 0:2] = True
    two[1:4, 5:9] = True
    assert largest_component(two).sum() == 12
    assert not largest_component(np.zeros((3, 3), bool)).any()


@pytest.mark.parametrize("kwargs", [{"rule": "kmeans"}, {"min_fraction": 1.0},
                                    {"rule_params": {"min_ratio": 2.0}, "rule": "hue"}],
                         ids=["rule", "fraction", "rule-param"])
def test_bad_parameters_raise(kwargs):
    with pytest.raises(InputError, match="expected"):
        BoxesColorSegmenter(disc_detector(), **kwargs)


def test_bad_image_raises_before_the_detector_runs():
    detector = disc_detector()
    with pytest.raises(InputError, match="uint8"):
        BoxesColorSegmenter(detector)(np.zeros((8, 8, 3), np.float32))
    assert detector.calls == 0


def test_registry_builds_boxes_color_with_a_callable_detector():
    assert "boxes+color" in SEGMENTERS
    seg = make_segmenter("boxes+color", detector=disc_detector(), rule="otsu-a")
    assert isinstance(seg, BoxesColorSegmenter) and seg.rule.value == "otsu-a"
    found = seg(scene())
    assert np.count_nonzero(found.masks[1] ^ disc_mask(*DISCS[1])) == 0
    assert make_segmenter("boxes+color", detector=disc_detector()).rule.value == "chromatic"
    # yolo+color: the same with fruitloc's colour rule, unless a rule is given
    assert make_segmenter("yolo+color", detector=disc_detector()).rule.value == "color"
    assert make_segmenter("yolo+color", detector=disc_detector(), rule="hue").rule.value == "hue"


def test_registry_builds_the_detector_by_name():
    # any registered segmenter can be the detector; here the colour rule's own instances
    seg = make_segmenter("boxes+color", detector="chromatic",
                         detector_params={"min_area_px": 50})
    found = seg(scene())
    assert len(found) == 2
    for mask in found.masks:  # boxes from the cleaned masks: the discs within a pixel or two
        truth = max((disc_mask(c, r) for c, r in DISCS), key=lambda d: (d & mask).sum())
        assert (mask & truth).sum() / (mask | truth).sum() > 0.95


@pytest.mark.parametrize("kwargs", [{"colour": "red"},
                                    {"detector": disc_detector(), "detector_params": {"a": 1}},
                                    {"detector": "yolo:a.onnx", "model_path": "b.onnx"}],
                         ids=["unknown", "params-with-callable", "two-models"])
def test_registry_rejects_bad_parameters(kwargs):
    with pytest.raises(InputError, match="expected"):
        make_segmenter("boxes+color", **kwargs)


def test_spec_model_goes_to_the_yolo_detector(tmp_path):
    # "boxes+color:PATH" is detector="yolo" with that model: a missing file is a ModelError
    with pytest.raises(ModelError):
        make_segmenter("boxes+color:" + str(tmp_path / "absent.onnx"))


def test_nested_masks_are_dropped_largest_first():
    masks = np.zeros((4, 20, 20), bool)
    masks[0, 2:12, 2:12] = True      # 100 px
    masks[1, 4:10, 4:10] = True      # inside 0: dropped
    masks[2, 8:14, 8:14] = True      # 16 of 36 px inside 0: kept at 0.8
    masks[3, 15:18, 15:18] = True    # apart
    boxes = np.array([[2, 2, 12, 12], [4, 4, 10, 10], [8, 8, 14, 14], [15, 15, 18, 18.]])
    assert nested(masks, boxes, np.ones(4, bool), 0.8).tolist() == [False, True, False, False]
    assert nested(masks, boxes, np.ones(4, bool), 0.4).tolist() == [False, True, True, False]
    # a mask that is not a candidate (no pixel in its box) cannot hide another
    assert not nested(masks, boxes, np.array([False, True, True, True]), 0.8).any()
    assert nested(np.zeros((0, 20, 20), bool), np.zeros((0, 4)), np.zeros(0, bool),
                  0.8).shape == (0,)


def test_yolo_color_drops_a_second_box_on_the_same_apple():
    detector = disc_detector()
    found = detector(scene())
    # the first disc again, as a box a little inside it: same colour component, or a part
    inner = found.boxes_xyxy[:1] + np.array([[2.0, 2.0, -2.0, -2.0]])
    twice = Instances(np.concatenate([found.boxes_xyxy, inner]),
                      np.concatenate([found.masks, found.masks[:1]]),
                      np.r_[found.scores, 0.5], np.r_[found.labels, 0], found.label_names)
    paper = make_segmenter("boxes+color", detector=lambda image: twice, rule="color")
    ours = make_segmenter("yolo+color", detector=lambda image: twice)
    assert len(paper(scene())) == len(twice) and len(ours(scene())) == len(found)
