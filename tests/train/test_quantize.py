"""int8 quantization of the shipped YOLO-seg model: it runs, keeps its metadata, finds what the
float model finds."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("onnxruntime.quantization", reason="onnxruntime not installed")
pytest.importorskip("onnx", reason="onnx not installed")

from fruitloc.errors import InputError  # noqa: E402
from fruitloc.segmentation import DEFAULT_YOLO_MODEL  # noqa: E402
from fruitloc.segmentation._yolo_onnx import make_yolo_segmenter  # noqa: E402
from fruitloc.synth import render_stereo, sample_stereo_scene  # noqa: E402
from fruitloc.train._quantize import quantize_yolo_onnx  # noqa: E402


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    import cv2

    folder = tmp_path_factory.mktemp("calib")
    paths = []
    for k in range(3):
        scene = sample_stereo_scene(70 + k, image_wh=(320, 320), n_apples=6, lighting="overcast",
                                    distance_range_m=(0.5, 0.8), rectified=True)
        paths.append(folder / f"{k}.png")
        cv2.imwrite(str(paths[-1]), render_stereo(scene, k).left)
    return paths


def test_int8_model_runs_and_agrees_with_the_float_one(tmp_path, views):
    import cv2

    out = quantize_yolo_onnx(DEFAULT_YOLO_MODEL, tmp_path / "q.onnx", views[:2], imgsz=320)
    assert out.is_file() and out.stat().st_size < DEFAULT_YOLO_MODEL.stat().st_size / 2
    image = cv2.imread(str(views[2]))
    found = {name: make_yolo_segmenter(model_path=path, imgsz=320).__call__(image)
             for name, path in (("float", DEFAULT_YOLO_MODEL), ("int8", out))}
    assert found["int8"].label_names == found["float"].label_names   # the metadata came along
    apples = {k: v.of_label("apple") for k, v in found.items()}
    assert len(apples["float"]) >= 2
    assert abs(len(apples["int8"]) - len(apples["float"])) <= 1
    from fruitloc.metrics import box_iou

    iou = box_iou(apples["float"].boxes_xyxy, apples["int8"].boxes_xyxy).max(axis=1)
    assert np.median(iou) > 0.8


def test_needs_calibration_images(tmp_path):
    with pytest.raises(InputError, match="calibration images"):
        quantize_yolo_onnx(DEFAULT_YOLO_MODEL, tmp_path / "q.onnx", [])
