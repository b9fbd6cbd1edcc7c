"""Paper 003's K-means segmenter: HSI features, adaptive centres and K-means on a hand-made
image with known regions, the GLCM against scikit-image, rendered red and green apples."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fruitloc.errors import ModelError
from fruitloc.segmentation import _kmeans as K
from fruitloc.segmentation import make_segmenter


def test_hsi_features_of_known_colours():
    bgr = np.array([[[0, 0, 255], [0, 255, 0], [128, 128, 128], [0, 0, 0]]], np.uint8)
    f = K.hsi_features(bgr)[0]
    assert f[0] == pytest.approx([1, 0, 1 / 3], abs=1e-6)          # red: H = 0, S = 1
    hue_green = np.arctan2(f[1, 1], f[1, 0])
    assert np.degrees(hue_green) == pytest.approx(120, abs=1e-4)     # Eq. 1 on the circle
    assert f[2, :2] == pytest.approx([0, 0]) and f[2, 2] == pytest.approx(128 / 255)
    assert np.isfinite(f[3]).all()                                   # black: no division by 0


def test_kmeans_recovers_the_regions_of_a_hand_made_image():
    rng = np.random.default_rng(0)
    img = np.zeros((60, 90, 3), np.uint8)
    img[:, :30] = (40, 60, 200)       # red
    img[:, 30:60] = (40, 160, 60)     # green
    img[:, 60:] = (200, 200, 200)     # grey-white
    noisy = np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)
    f = K.hsi_features(noisy) * np.asarray(K.FEATURE_WEIGHTS, np.float32)
    centres = K.initial_centres(f, k=3)
    assert len(centres) == 3
    labels, _ = K.kmeans(f.reshape(-1, 3), centres)
    labels = labels.reshape(60, 90)
    for part in (labels[:, :30], labels[:, 30:60], labels[:, 60:]):
        assert (part == np.bincount(part.ravel()).argmax()).mean() > 0.99
    assert len({np.bincount(p.ravel()).argmax() for p in (labels[:, :30], labels[:, 30:60],
                                                          labels[:, 60:])}) == 3


def test_glcm_matches_scikit_image():
    skimage = pytest.importorskip("skimage.feature")
    rng = np.random.default_rng(1)
    patch = rng.integers(0, K.GLCM_LEVELS, (24, 31))
    ours = K.glcm(patch)
    ref = skimage.graycomatrix(patch.astype(np.uint8), [1], list(K.GLCM_ANGLES),
                               levels=K.GLCM_LEVELS, symmetric=True, normed=True)
    np.testing.assert_allclose(ours, ref, atol=1e-12)
    props = K.glcm_props(ours)
    for name in ("contrast", "homogeneity", "energy", "correlation"):
        assert props[name] == pytest.approx(skimage.graycoprops(ref, name).mean(), abs=1e-9)


def test_glcm_in_a_region_counts_only_its_own_pairs():
    patch = np.arange(16).reshape(4, 4) % 4
    mask = np.zeros((4, 4), bool)
    mask[1:3, 1:3] = True
    P = K.glcm(patch, mask, levels=4, angles=(0.0,))[:, :, 0, 0]
    # the region's two horizontal pairs, (1, 2) twice, symmetric and normalised
    expected = np.zeros((4, 4))
    expected[1, 2] = expected[2, 1] = 0.5
    np.testing.assert_allclose(P, expected)


def test_parameters_file_errors(tmp_path):
    K.load_params.cache_clear()
    with pytest.raises(ModelError, match="parameters"):
        K.load_params(str(tmp_path / "none.json"))
    (tmp_path / "p.json").write_text(json.dumps({"weights": [1, 0, 0]}))
    with pytest.raises(ModelError, match="'apple'"):
        K.load_params(str(tmp_path / "p.json"))


# Found share floors: red apples are found; green ones among green leaves are the method's
# weak point (4 of these 12 when written; colour overlaps the leaves', docs/segmentation.md).
@pytest.mark.parametrize(("variety", "floor"), [("red", 0.6), ("green", 0.25)])
def test_rendered_apples_of_both_colours_are_found(variety, floor):
    """Rendered 640x480 views, overcast, apples 0.5-1 m away: apples found as instances (box
    IoU >= 0.5 with the truth's visible part), few false ones."""
    from fruitloc._geometry import box_iou
    from fruitloc.synth import render_stereo, sample_stereo_scene
    from fruitloc.types import boxes_from_masks

    found_all, true_all, reported = 0, 0, 0
    segmenter = make_segmenter("kmeans")
    for seed in (3, 4):
        scene = sample_stereo_scene(seed, image_wh=(640, 480), n_apples=6, lighting="overcast",
                                    variety=variety, rectified=True, distance_range_m=(0.5, 1.0))
        render = render_stereo(scene, seed)
        ids = [i for i in range(len(scene.apples)) if (render.left_visible == i + 1).sum() > 400]
        truth = boxes_from_masks(np.array([render.left_visible == i + 1 for i in ids]))
        found = segmenter(render.left)
        reported += len(found)
        iou = box_iou(truth, found.boxes_xyxy) if len(found) else np.zeros((len(ids), 0))
        found_all += int((iou.max(axis=1, initial=0) >= 0.5).sum())
        true_all += len(ids)
    assert found_all >= floor * true_all
    assert reported <= 2 * true_all


@pytest.mark.parametrize("variety", ["red", "green"])
def test_kmeans_refine_puts_the_outlines_on_the_edges(variety):
    """``kmeans+refine`` keeps K-means' apples and moves each outline onto the apple's edge:
    the found apples' median mask IoU with the truth rises (when written: red 0.88 -> 0.97,
    green 0.92 -> 0.99 on these renders) and is at least 0.95."""
    from fruitloc.synth import render_stereo, sample_stereo_scene

    medians = {}
    for name in ("kmeans", "kmeans+refine"):
        segmenter, ious = make_segmenter(name), []
        for seed in (3, 4):
            scene = sample_stereo_scene(seed, image_wh=(640, 480), n_apples=6,
                                        lighting="overcast", variety=variety, rectified=True,
                                        distance_range_m=(0.5, 1.0))
            render = render_stereo(scene, seed)
            found = segmenter(render.left)
            for i in range(len(scene.apples)):
                truth = render.left_visible == i + 1
                if truth.sum() > 400 and len(found):
                    best = ((found.masks & truth).sum(axis=(1, 2))
                            / (found.masks | truth).sum(axis=(1, 2))).max()
                    if best >= 0.5:
                        ious.append(best)
        assert ious
        medians[name] = float(np.median(ious))
    assert medians["kmeans+refine"] >= max(0.95, medians["kmeans"] + 0.03)


@pytest.mark.parametrize("image", [np.zeros((1, 1, 3), np.uint8), np.full((2, 3, 3), 200, np.uint8),
                                   np.zeros((480, 640, 3), np.uint8),
                                   np.full((120, 160, 3), 255, np.uint8)],
                         ids=["1x1", "2x3", "black", "white"])
def test_degenerate_images_give_no_apples(image):
    found = make_segmenter("kmeans")(image)
    assert len(found) == 0 and found.image_hw == image.shape[:2]


def test_bad_input_is_refused():
    from fruitloc.errors import InputError

    for bad in (np.zeros((10, 10), np.uint8), np.zeros((10, 10, 3), np.float32)):
        with pytest.raises(InputError):
            make_segmenter("kmeans")(bad)
