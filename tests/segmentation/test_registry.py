"""The segmenter registry, every registered segmenter end to end, and the default on real photos."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.metrics import DetectionCounts, box_iou
from fruitloc.segmentation import DEFAULT_SEGMENTER, SEGMENTERS, make_segmenter
from fruitloc.types import Instances

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "applebbch81"
NAMES = ["chromatic", "color", "hue", "otsu-a", "otsu-r"]


def red_disc_on_leaves(shape_hw=(80, 100), centre_uv=(50, 40), radius_px=20):
    image = np.zeros((*shape_hw, 3), np.uint8)
    image[:] = (40, 150, 60)  # leaf green (B, G, R)
    v, u = np.mgrid[: shape_hw[0], : shape_hw[1]]
    image[(u - centre_uv[0]) ** 2 + (v - centre_uv[1]) ** 2 <= radius_px**2] = (50, 30, 190)
    return image


def test_registry_names_and_default():
    assert set(NAMES) <= set(SEGMENTERS)
    assert DEFAULT_SEGMENTER == "yolo+refine"


def test_unknown_name_lists_valid_names():
    with pytest.raises(InputError) as info:
        make_segmenter("no-such-rule")
    assert "'no-such-rule'" in str(info.value)
    for name in SEGMENTERS:
        assert name in str(info.value)


def test_unknown_parameter_raises():
    with pytest.raises(InputError, match="min_ratio"):
        make_segmenter("hue", min_ratio=2.0)


def test_parameters_reach_rule_and_split():
    seg = make_segmenter("chromatic", min_ratio=3.0, min_area_px=10)
    assert seg.rule_params == {"min_ratio": 3.0}
    assert seg.split_params == {"min_area_px": 10}
    # (50, 30, 190): ratio 160 / 140 < 3, so nothing is found.
    assert len(seg(red_disc_on_leaves())) == 0


@pytest.mark.parametrize("name", NAMES)
def test_each_segmenter_finds_a_red_disc(name):
    found = make_segmenter(name)(red_disc_on_leaves())
    assert isinstance(found, Instances)
    assert len(found) == 1
    assert found.image_hw == (80, 100)
    assert box_iou(found.boxes_xyxy, np.array([[30, 20, 71, 61]])).item() > 0.9


@pytest.mark.parametrize("name", NAMES)
def test_each_segmenter_on_empty_scene(name):
    found = make_segmenter(name)(np.full((30, 40, 3), (40, 150, 60), np.uint8))
    assert len(found) == 0 and found.image_hw == (30, 40)


@pytest.mark.parametrize("bad", [np.zeros((8, 8, 3), np.float64), np.zeros((8, 8), np.uint8),
                                 np.zeros((8, 8, 4), np.uint8)], ids=["float", "2d", "4ch"])
def test_segmenter_rejects_bad_images(bad):
    with pytest.raises(InputError, match="expected"):
        make_segmenter()(bad)


# Real photos: the first three val tiles of one photo (12 labelled apples), picked by name, not
# by result. Over all of val the default finds 0.39 of the labelled apples at IoU 0.5
# (bench/results/segmentation.md), 6 of the 12 here; the bound is a floor well under that, so
# the test guards against regressions rather than being tuned to pass.
REAL_TILES = ["DSC_1048_17kv1r22k_10", "DSC_1048_17kv1r22k_11", "DSC_1048_17kv1r22k_12"]
REAL_MIN_RECALL = 0.25


def load_tile(name):
    image = cv2.imread(str(DATA / "images" / f"{name}.jpg"))
    rows = [line.split() for line in (DATA / "labels" / f"{name}.txt").read_text().splitlines()
            if line.strip()]
    cx, cy, w, h = np.array([[float(x) for x in r[1:5]] for r in rows]).T
    scale = np.array([image.shape[1], image.shape[0]] * 2)
    return image, np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1) * scale


@pytest.mark.skipif(not DATA.is_dir(), reason=f"applebbch81 photos not found at {DATA}")
def test_default_finds_labelled_apples_in_real_tiles():
    counts = DetectionCounts()
    segment = make_segmenter()
    for name in REAL_TILES:
        image, truth = load_tile(name)
        found = segment(image)
        assert found.image_hw == image.shape[:2]
        counts.update(found.boxes_xyxy, truth, 0.5)
    result = counts.compute()
    assert result["recall"] >= REAL_MIN_RECALL, result


def test_yolo_takes_a_model_after_a_colon(tmp_path):
    from fruitloc.errors import ModelError
    from fruitloc.segmentation import make_segmenter

    pytest.importorskip("onnxruntime")
    with pytest.raises(ModelError, match="missing.onnx"):
        make_segmenter(f"yolo:{tmp_path / 'missing.onnx'}")


def test_cli_refuses_an_unknown_segmenter_name(capsys):
    from fruitloc.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["segment", "--image", "x.png", "--out", "o", "--segmenter", "nope:model.onnx"])
    assert exc.value.code == 2 and "expected one of" in capsys.readouterr().err


def test_stereo_segmenter_runs_the_shipped_model_at_the_stereo_scale():
    from fruitloc.segmentation import (DEFAULT_YOLO_INPUT_SCALE, STEREO_INPUT_SCALE,
                                       stereo_segmenter)

    pytest.importorskip("onnxruntime")
    assert stereo_segmenter("yolo").input_scale == STEREO_INPUT_SCALE
    assert stereo_segmenter("yolo+refine").detector.input_scale == STEREO_INPUT_SCALE
    assert stereo_segmenter("yolo+color").detector.input_scale == STEREO_INPUT_SCALE
    assert make_segmenter("yolo").apples.input_scale == DEFAULT_YOLO_INPUT_SCALE  # tiles
    assert stereo_segmenter("yolo", input_scale=0.5).input_scale == 0.5


def test_rgbd_segmenter_runs_the_shipped_model_at_the_rgbd_scale(tmp_path):
    from fruitloc.segmentation import DEFAULT_YOLO_MODEL, RGBD_INPUT_SCALE, rgbd_segmenter

    pytest.importorskip("onnxruntime")
    assert rgbd_segmenter("yolo").apples.input_scale == RGBD_INPUT_SCALE
    detector = rgbd_segmenter("yolo+refine").detector
    assert getattr(detector, "apples", detector).input_scale == RGBD_INPUT_SCALE
    assert rgbd_segmenter("yolo", input_scale=0.5).apples.input_scale == 0.5
    own = tmp_path / "own.onnx"                # a user's model: its own default scale
    own.write_bytes(DEFAULT_YOLO_MODEL.read_bytes())
    assert rgbd_segmenter(f"yolo:{own}").input_scale != RGBD_INPUT_SCALE
    assert rgbd_segmenter("color") is not None  # no model: nothing to scale


def test_with_input_scale_puts_the_scale_on_the_yolo_model():
    from fruitloc.segmentation import with_input_scale

    assert with_input_scale("yolo", 0.5, {"conf": 0.1}) == {"conf": 0.1, "input_scale": 0.5}
    assert with_input_scale("yolo+refine", 0.5, {"detector_params": {"conf": 0.1}}) == {
        "detector_params": {"conf": 0.1, "input_scale": 0.5}}
    assert with_input_scale("yolo:own.onnx", 1, {}) == {"input_scale": 1.0}
    assert with_input_scale("color", None, {}) == {}
    with pytest.raises(InputError, match="runs a YOLO model"):
        with_input_scale("color", 0.5, {})
    assert with_input_scale("maskrcnn:w.pth", 0.65, {"score_threshold": 0.5}) == {
        "score_threshold": 0.5, "input_scale": 0.65}  # MaskRCNNSegmenter's own
    with pytest.raises(InputError, match="runs a YOLO model"):
        with_input_scale("kmeans", 0.5, {})
    with pytest.raises(InputError, match=r"in \(0, 4\]"):
        with_input_scale("yolo", 0, {})


def test_the_shipped_model_mirrors_photos_and_not_camera_frames(tmp_path):
    from fruitloc.segmentation import (DEFAULT_YOLO_MODEL, rgbd_segmenter, stereo_segmenter,
                                       with_augment)

    pytest.importorskip("onnxruntime")
    assert make_segmenter("yolo").apples.augment                        # photos
    assert make_segmenter("yolo+refine").detector.apples.augment
    assert not make_segmenter("yolo", augment=False).apples.augment
    assert not stereo_segmenter("yolo").augment                         # camera frames
    assert not stereo_segmenter("yolo+refine").detector.augment
    assert not rgbd_segmenter("yolo").apples.augment
    assert stereo_segmenter("yolo", augment=True).augment               # unless asked
    own = tmp_path / "own.onnx"                 # a user's model: one pass unless asked
    own.write_bytes(DEFAULT_YOLO_MODEL.read_bytes())
    assert not make_segmenter(f"yolo:{own}").augment
    assert make_segmenter(f"yolo:{own}", **with_augment("yolo", True, {})).augment
    assert with_augment("yolo+refine", False, {}) == {"detector_params": {"augment": False}}
    assert with_augment("color", None, {}) == {}
    assert with_augment("color", False, {}) == {}     # nothing to switch off
    with pytest.raises(InputError, match="runs a YOLO model"):
        with_augment("kmeans", True, {})


def test_stereo_segmenter_caps_the_models_threads():
    from fruitloc.pipeline import shared_apple_segmenter
    from fruitloc.segmentation import stereo_segmenter

    pytest.importorskip("onnxruntime")

    def threads(segmenter):
        return segmenter._session.get_session_options().intra_op_num_threads

    assert threads(stereo_segmenter("yolo", threads=1)) == 1
    assert threads(stereo_segmenter("yolo+refine", threads=1).detector) == 1
    assert threads(stereo_segmenter("boxes+color", threads=1).detector) == 1
    assert threads(stereo_segmenter("yolo")) == 0            # onnxruntime's default
    assert stereo_segmenter("color", threads=1) is not None  # no model: nothing to cap
    # the locator's shared segmenters: one per name and cap
    assert shared_apple_segmenter("yolo", 1) is shared_apple_segmenter("yolo", 1)
    assert shared_apple_segmenter("yolo", 1) is not shared_apple_segmenter("yolo")

