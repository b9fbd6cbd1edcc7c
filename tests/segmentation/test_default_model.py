"""The shipped YOLO-seg model finds apples in real photos and in a rendered scene.

Skipped where the model is not in the package (a source tree before training), where
onnxruntime is missing, or (real photos) where ../shared/data is absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fruitloc.segmentation import DEFAULT_CALYX_MODEL, DEFAULT_YOLO_MODEL, make_segmenter

pytest.importorskip("onnxruntime")
pytestmark = pytest.mark.skipif(not DEFAULT_YOLO_MODEL.is_file(),
                                reason=f"no shipped model at {DEFAULT_YOLO_MODEL}")

DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "applebbch81"
# Three val tiles (never trained on) with several labelled apples each.
VAL_TILES = 3


def _yolo_boxes(label_path: Path, size_wh) -> np.ndarray:
    rows = [list(map(float, line.split()[1:])) for line in label_path.read_text().splitlines() if line.strip()]
    w, h = size_wh
    return np.array([[(cx - bw / 2) * w, (cy - bh / 2) * h, (cx + bw / 2) * w, (cy + bh / 2) * h]
                     for cx, cy, bw, bh in rows]).reshape(-1, 4)


@pytest.mark.skipif(not DATA.is_dir(), reason=f"real photos not found at {DATA}")
def test_finds_most_apples_in_real_val_photos():
    from fruitloc._io import read_image
    from fruitloc.metrics import DetectionCounts

    seg = make_segmenter("yolo")
    counts = DetectionCounts()
    names = [line for line in (DATA / "val.txt").read_text().split() if line]
    used = 0
    for name in names:
        image_path = DATA / name
        truth = _yolo_boxes(DATA / "labels" / (image_path.stem + ".txt"), (640, 640))
        if len(truth) < 5:
            continue
        instances = seg(read_image(image_path)).of_label("apple")
        counts.update(instances.boxes_xyxy, truth)
        used += 1
        if used == VAL_TILES:
            break
    # A bound well under the model's measured val recall (README model card), not tuned here.
    assert counts.compute()["recall"] >= 0.4


def test_finds_apples_in_a_rendered_scene(tmp_path):
    from fruitloc.metrics import DetectionCounts
    from fruitloc.synth import render_stereo, sample_stereo_scene

    scene = sample_stereo_scene(3, image_wh=(640, 640), n_apples=5, occluders=False,
                                lighting="overcast", distance_range_m=(0.6, 1.0))
    render = render_stereo(scene, 3)
    truth = np.array([a["box_left"] for a in render.truth["apples"] if a["box_left"]])
    counts = DetectionCounts()
    counts.update(make_segmenter("yolo")(render.left).of_label("apple").boxes_xyxy, truth)
    assert counts.compute()["recall"] >= 0.6


@pytest.mark.skipif(not DEFAULT_CALYX_MODEL.is_file(), reason=f"no calyx model at {DEFAULT_CALYX_MODEL}")
def test_finds_large_calyxes_in_rendered_scenes():
    from fruitloc.synth import render_stereo, sample_stereo_scene

    seg = make_segmenter("yolo")
    found = total = 0
    for seed in (7, 8, 9):
        scene = sample_stereo_scene(seed, image_wh=(640, 640), n_apples=6, occluders=False,
                                    lighting="day", distance_range_m=(0.5, 0.8))
        render = render_stereo(scene, seed)
        calyxes = seg(render.left).of_label("calyx").masks
        for i in range(len(scene.apples)):
            truth = render.left_calyx == i + 1
            if truth.sum() < 150:       # edge-on or hidden: README reports those separately
                continue
            total += 1
            found += any((c & truth).sum() / (c | truth).sum() >= 0.5 for c in calyxes)
    assert total >= 3
    # A bound well under the measured rate for calyxes this large (README model card).
    assert found >= 0.6 * total


def test_stereo_pipeline_runs_the_apple_model_without_the_calyx_stage():
    from fruitloc.pipeline import StereoLocator
    from fruitloc.segmentation import apple_segmenter
    from fruitloc.segmentation._calyx import CalyxCropSegmenter
    from fruitloc.synth import sample_stereo_scene
    from fruitloc.segmentation._yolo_onnx import YoloOnnxSegmenter

    assert isinstance(apple_segmenter("yolo"), YoloOnnxSegmenter)
    from fruitloc.pipeline import StereoConfig
    rig = sample_stereo_scene(0, image_wh=(320, 240)).rig
    assert isinstance(StereoLocator(rig, StereoConfig(segmenter="yolo")).segmenter,
                      YoloOnnxSegmenter)
    assert isinstance(make_segmenter("boxes+color").detector, YoloOnnxSegmenter)
    if DEFAULT_CALYX_MODEL.is_file():
        assert isinstance(make_segmenter("yolo"), CalyxCropSegmenter)


def test_yolo_color_edges_fit_a_rendered_scene_better_than_the_model_masks():
    from fruitloc.segmentation import apple_segmenter
    from fruitloc.synth import render_stereo, sample_stereo_scene

    scene = sample_stereo_scene(3, image_wh=(640, 640), n_apples=5, occluders=False,
                                lighting="overcast", distance_range_m=(0.6, 1.0))
    render = render_stereo(scene, 3)
    truth = [render.left_visible == i + 1 for i in range(len(scene.apples))]
    truth = [t for t in truth if t.any()]

    def mean_best_iou(name):
        masks = apple_segmenter(name)(render.left).of_label("apple").masks
        return np.mean([max(((m & t).sum() / (m | t).sum() for m in masks), default=0.0)
                        for t in truth])

    # yolo+color keeps yolo's boxes and takes the colour rule's exact edges inside them
    assert mean_best_iou("yolo+color") > mean_best_iou("yolo")
