"""Outline refinement (yolo+refine): a coarse mask moved onto the apple's true edge, for every
variety, with no colour window."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.segmentation import make_segmenter
from fruitloc.segmentation._refine import (RefinedSegmenter, RefineMethod, band_px,
                                           refine_masks)
from fruitloc.synth import Variety, render_stereo, sample_stereo_scene
from fruitloc.types import Instances

#: Median outline IoU with the truth that refining a coarse mask must reach, per variety; the
#: coarse masks (a quarter-resolution, shifted copy of the truth, as a YOLO mask at 1280x960
#: is) start at about 0.9.
MIN_REFINED_IOU = {RefineMethod.GRABCUT: 0.95, RefineMethod.RING: 0.9}


def _iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


def _coarse(mask, rng, factor=6):
    h, w = mask.shape
    small = cv2.resize(mask.astype(np.float32), (w // factor, h // factor),
                       interpolation=cv2.INTER_AREA)
    big = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR) > 0.5
    dx, dy = rng.integers(-3, 4, 2)
    return np.roll(np.roll(big, dx, 1), dy, 0)


@pytest.fixture(scope="module")
def views():
    """One rendered view per variety, apples 60-150 px across, with their true masks."""
    out = {}
    for k, variety in enumerate(Variety):
        scene = sample_stereo_scene(40 + k, image_wh=(640, 480), n_apples=5, variety=variety,
                                    lighting="overcast", rectified=True,
                                    distance_range_m=(0.35, 0.6))
        r = render_stereo(scene, k)
        ids = [i for i in np.unique(r.left_visible) if i > 0 and (r.left_visible == i).sum() > 800]
        out[variety] = (r.left, np.array([r.left_visible == i for i in ids]))
    return out


@pytest.mark.parametrize("method", list(RefineMethod))
@pytest.mark.parametrize("variety", list(Variety))
def test_refined_outline_is_close_to_the_truth(views, variety, method):
    image, truth = views[variety]
    assert len(truth) >= 2
    rng = np.random.default_rng(0)
    coarse = np.array([_coarse(m, rng) for m in truth])
    refined = refine_masks(image, coarse, method)
    before = np.median([_iou(c, t) for c, t in zip(coarse, truth)])
    after = np.median([_iou(r, t) for r, t in zip(refined, truth)])
    assert after >= MIN_REFINED_IOU[method], (variety, method, before, after)
    assert after > before


def test_dark_windows_are_lifted_and_night_outlines_keep_the_limb(monkeypatch):
    """A flash at night leaves each apple's limb nearly black: GrabCut on the lifted window
    keeps more of it than on the raw one (the limb goes to the black background there)."""
    import fruitloc.segmentation._refine as refine

    rng = np.random.default_rng(1)
    images, truths = [], []
    for k, variety in enumerate(Variety):
        scene = sample_stereo_scene(60 + k, image_wh=(640, 480), n_apples=5, variety=variety,
                                    lighting="night", rectified=True,
                                    distance_range_m=(0.35, 0.6))
        r = render_stereo(scene, k)
        ids = [i for i in np.unique(r.left_visible) if i > 0 and (r.left_visible == i).sum() > 800]
        images.append(r.left)
        truths.append(np.array([r.left_visible == i for i in ids]))
    coarse = [np.array([_coarse(m, rng) for m in t]) for t in truths]

    def median_iou():
        return np.median([_iou(a, b) for img, c, t in zip(images, coarse, truths)
                          for a, b in zip(refine_masks(img, c), t)])

    lifted = median_iou()
    monkeypatch.setattr(refine, "DARK_WINDOW_MEAN", 0.0)       # never lift
    raw = median_iou()
    assert lifted >= MIN_REFINED_IOU[RefineMethod.GRABCUT] and lifted > raw, (lifted, raw)


def test_small_or_empty_masks_are_kept_as_they_are():
    image = np.full((40, 40, 3), 90, np.uint8)
    masks = np.zeros((2, 40, 40), bool)
    masks[1, 10:14, 10:14] = True                      # 16 px: too small to learn from
    assert np.array_equal(refine_masks(image, masks), masks)
    assert refine_masks(image, np.zeros((0, 40, 40), bool)).shape == (0, 40, 40)


def test_band_grows_with_the_apple():
    assert band_px(10) == 3 and band_px(int(np.pi * 50 ** 2)) == 10


def test_segmenter_refines_apples_and_keeps_calyxes():
    image = np.zeros((60, 60, 3), np.uint8)
    image[15:45, 15:45] = (40, 200, 120)
    coarse = np.zeros((2, 60, 60), bool)
    coarse[0, 18:48, 12:42] = True
    coarse[1, 25:29, 25:29] = True
    found = Instances(np.array([[12.0, 18, 42, 48], [25, 25, 29, 29]]), coarse, [0.9, 0.8],
                      [0, 1], ("apple", "calyx"))
    out = RefinedSegmenter(lambda im: found)(image)
    assert out.boxes_xyxy[0].tolist() == [15, 15, 45, 45] and out.masks[0].sum() >= 880
    assert np.array_equal(out.masks[1], coarse[1]) and out.label_names == ("apple", "calyx")
    assert out.scores.tolist() == pytest.approx([0.9, 0.8])
    assert len(RefinedSegmenter(lambda im: Instances.from_masks(coarse[:0]))(image)) == 0


def test_bad_input():
    with pytest.raises(InputError, match="method among"):
        RefinedSegmenter(lambda im: None, method="snap")
    with pytest.raises(InputError, match="detector callable"):
        RefinedSegmenter("yolo")
    with pytest.raises(InputError, match="parameters among"):
        make_segmenter("yolo+refine", colour="green")
    with pytest.raises(InputError, match="BGR"):
        RefinedSegmenter(lambda im: None)(np.zeros((4, 4), np.uint8))


def test_grabcut_gives_one_outline_whatever_ran_before(views):
    import cv2

    image, truth = views[Variety.GREEN]
    coarse = np.array([_coarse(m, np.random.default_rng(1)) for m in truth])
    first = refine_masks(image, coarse)
    cv2.setRNGSeed(12345)
    cv2.randu(np.zeros((4, 4)), 0, 1)          # other OpenCV work moves the random state
    assert np.array_equal(refine_masks(image, coarse), first)


@pytest.mark.parametrize("variety", list(Variety))
def test_grabcut_started_on_a_sample_gives_the_outline_of_a_full_start(views, variety,
                                                                       monkeypatch):
    import fruitloc.segmentation._refine as refine

    image, truth = views[variety]
    coarse = np.array([_coarse(m, np.random.default_rng(2)) for m in truth])
    sampled = refine_masks(image, coarse)
    monkeypatch.setattr(refine, "GMM_INIT_STEP", 10**6)   # a one-pixel sample: a full start
    full = refine_masks(image, coarse)
    assert not np.array_equal(sampled, full)              # the two routes did run
    assert min(_iou(a, b) for a, b in zip(sampled, full)) > 0.97
