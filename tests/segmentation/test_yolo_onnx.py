"""YOLO-seg ONNX backend: pre/post-processing against hand-worked answers.

The models are tiny ONNX graphs that ignore their input and emit recorded tensors (Constant
nodes), so every box, score, coefficient and prototype is known.
"""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest

ort = pytest.importorskip("onnxruntime", reason="onnxruntime not installed (fruitloc[deep])")
onnx = pytest.importorskip("onnx", reason="onnx not installed (needed to build test models)")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402 - after the importorskips

from fruitloc.errors import FruitlocWarning, InputError, ModelError  # noqa: E402
from fruitloc.segmentation._yolo_onnx import (  # noqa: E402
    Letterbox,
    MaskInterpolation,
    ModelSpec,
    OutputLayout,
    YoloOnnxSegmenter,
    instances_from_outputs,
    letterbox,
    letterbox_geometry,
    make_yolo_segmenter,
    masks_in_image,
    nms,
)

BIG = 20.0  # sigmoid(20) = 1 - 2e-9: a prototype value that means "surely inside"
NC = 2  # apple, calyx
IMAGE_HW = (960, 1280)  # -> scale 0.5, padding 80 above and below at 640
META = {"names": "{0: 'apple', 1: 'calyx'}", "imgsz": "[640, 640]", "stride": "32",
        "task": "segment"}


def save_model(path, output0, protos, *, input_hw=(640, 640), metadata=None, dynamic=False,
               per_image=False):
    """Write an ONNX model whose outputs are the constants ``output0`` and ``protos``; with
    ``per_image`` (a dynamic input) they repeat once per image of the batch (Shape -> Slice ->
    Tile), as a real export's do."""
    dynamic = dynamic or per_image
    in_shape = ["batch", 3, "height", "width"] if dynamic else [1, 3, *input_hw]

    def ints(name, v):
        return helper.make_node("Constant", [], [name], value=numpy_helper.from_array(
            np.asarray(v, np.int64), name + "_v"))

    nodes, outs = [], []
    if per_image:
        nodes += [helper.make_node("Shape", ["images"], ["shape"]), ints("zero", [0]),
                  ints("one", [1]), helper.make_node("Slice", ["shape", "zero", "one"], ["batch"])]
    for name, value in (("output0", output0), ("output1", protos)):
        value = np.asarray(value, np.float32)
        const = name + "_c" if per_image else name
        nodes.append(helper.make_node("Constant", [], [const],
                                      value=numpy_helper.from_array(value, name + "_value")))
        shape = list(value.shape)
        if per_image:
            nodes += [ints(name + "_ones", [1] * (value.ndim - 1)),
                      helper.make_node("Concat", ["batch", name + "_ones"], [name + "_reps"],
                                       axis=0),
                      helper.make_node("Tile", [const, name + "_reps"], [name])]
            shape[0] = "batch"
        outs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, shape))
    graph = helper.make_graph(
        nodes, "recorded", [helper.make_tensor_value_info("images", TensorProto.FLOAT, in_shape)],
        outs)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    if metadata:
        helper.set_model_props(model, metadata)
    onnx.save(model, str(path))
    return path


def raw_head(rows, nm=1, anchors=None):
    """output0 (1, 4 + NC + nm, A) from rows ``(cx, cy, w, h, score0, score1, coeffs...)``;
    missing anchors are zero (score 0)."""
    rows = np.asarray(rows, np.float32).reshape(-1, 4 + NC + nm)
    a = anchors or len(rows)
    out = np.zeros((1, 4 + NC + nm, a), np.float32)
    out[0, :, :len(rows)] = rows.T
    return out


def full_protos(nm=1, hw=(160, 160)):
    """Prototypes whose channel 0 is BIG everywhere: coefficient 1 gives a box-filled mask."""
    p = np.zeros((1, nm, *hw), np.float32)
    p[0, 0] = BIG
    return p


@pytest.fixture
def image():
    return np.full((*IMAGE_HW, 3), 90, np.uint8)


# --- letterbox ---------------------------------------------------------------------------------


def test_letterbox_geometry_known_answer():
    lb = letterbox_geometry(IMAGE_HW, (640, 640))
    assert lb.resized_hw == (480, 640) and lb.pad_top == 80 and lb.pad_left == 0
    assert lb.scale_xy == (0.5, 0.5)


def test_letterbox_pads_grey_and_resizes(image):
    image[:, :640] = (10, 20, 30)
    padded, _ = letterbox(image, (640, 640))
    assert padded.shape == (640, 640, 3) and padded.dtype == np.uint8
    assert (padded[:80] == 114).all() and (padded[560:] == 114).all()
    expected = cv2.resize(image, (640, 480), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_array_equal(padded[80:560], expected)


def test_letterbox_odd_padding_goes_bottom_right():
    lb = letterbox_geometry((100, 201), (64, 64))  # resized 32 x 64: 32 rows of padding
    assert lb.resized_hw == (32, 64) and lb.pad_top == 16
    lb = letterbox_geometry((63, 64), (64, 64))  # resized 63 x 64: one row, at the bottom
    assert lb.resized_hw == (63, 64) and lb.pad_top == 0


def test_boxes_round_trip_input_to_image():
    lb = letterbox_geometry(IMAGE_HW, (640, 640))
    boxes = lb.image_from_input(np.array([[220.0, 270.0, 420.0, 370.0], [-10, 0, 700, 700]]))
    np.testing.assert_allclose(boxes, [[440, 380, 840, 580], [0, 0, 1280, 960]])


# --- end to end through onnxruntime ------------------------------------------------------------


def test_box_mapped_back_with_box_filled_mask(tmp_path, image):
    path = save_model(tmp_path / "m.onnx", raw_head([[320, 320, 200, 100, 0.9, 0.1, 1]],
                                                    anchors=5), full_protos(), metadata=META)
    seg = YoloOnnxSegmenter(path)
    assert seg.spec.input_hw == (640, 640) and seg.spec.class_names == ("apple", "calyx")
    assert seg.spec.layout is OutputLayout.RAW
    inst = seg(image)
    assert len(inst) == 1 and inst.image_hw == IMAGE_HW
    np.testing.assert_allclose(inst.boxes_xyxy, [[440, 380, 840, 580]])
    np.testing.assert_allclose(inst.scores, [0.9], atol=1e-6)
    assert inst.labels.tolist() == [0] and inst.label_names == ("apple", "calyx")
    expected = np.zeros(IMAGE_HW, bool)
    expected[380:580, 440:840] = True
    np.testing.assert_array_equal(inst.masks[0], expected)


@pytest.mark.parametrize("interpolation", ["logit", "probability"])
def test_mask_region_at_full_resolution(tmp_path, image, interpolation):
    # Prototype rows 30..49, cols 10..29 (of 160) = input y 120..200, x 40..120 = image
    # y (120 - 80) / 0.5 = 80 .. 240, x 80 .. 240: exact pixel edges at full resolution.
    protos = np.full((1, 1, 160, 160), -BIG, np.float32)
    protos[0, 0, 30:50, 10:30] = BIG
    path = save_model(tmp_path / "m.onnx", raw_head([[320, 320, 640, 480, 0.8, 0, 1]]), protos)
    inst = YoloOnnxSegmenter(path, mask_interpolation=interpolation)(image)
    np.testing.assert_allclose(inst.boxes_xyxy, [[0, 0, 1280, 960]])
    expected = np.zeros(IMAGE_HW, bool)
    expected[80:240, 80:240] = True
    mask = inst.masks[0]
    # edges exact: full rows 80 and 239 and columns 80 and 239 away from the corners
    assert mask[80, 84:236].all() and mask[239, 84:236].all()
    assert mask[84:236, 80].all() and mask[84:236, 239].all()
    assert not mask[79].any() and not mask[240].any()
    assert not mask[:, 79].any() and not mask[:, 240].any()
    # bilinear rounds each corner by a pixel or two (wx * wy < 0.5 there); nothing else differs
    wrong = np.argwhere(mask != expected)
    corners = np.array([[80, 80], [80, 239], [239, 80], [239, 239]])
    assert len(wrong) and (np.abs(wrong[:, None] - corners).max(axis=2).min(axis=1) <= 2).all()


def test_mask_cut_to_box_by_pixel_centres(tmp_path, image):
    # input box x 100.3..200.1, y 150..250.6 -> image x 200.6..400.2, y 140..341.2
    row = [150.2, 200.3, 99.8, 100.6, 0.7, 0, 1]
    path = save_model(tmp_path / "m.onnx", raw_head([row]), full_protos())
    inst = YoloOnnxSegmenter(path)(image)
    np.testing.assert_allclose(inst.boxes_xyxy, [[200.6, 140, 400.2, 341.2]], atol=1e-3)
    rows, cols = np.nonzero(inst.masks[0])
    # pixel centre u + 0.5 in [x1, x2): u from 201 (201.5 >= 200.6) to 399 (399.5 < 400.2)
    assert (cols.min(), cols.max(), rows.min(), rows.max()) == (201, 399, 140, 340)


@pytest.mark.parametrize("interpolation", list(MaskInterpolation))
@pytest.mark.parametrize("probability", [0.5, 0.2, 0.8])
def test_masks_in_image_matches_two_resizes(interpolation, probability):
    """One bilinear sample equals upsample-to-input, unpad, resize to the image (away from
    ties), here on a smooth random prototype map; the threshold is a probability."""
    rng = np.random.default_rng(0)
    protos = cv2.resize(rng.normal(0, 3, (1, 8, 8)).astype(np.float32)[0], (16, 16))[None]
    lb = letterbox_geometry((30, 50), (64, 64))
    mask = masks_in_image(np.ones((1, 1)), protos, np.array([[0.0, 0, 50, 30]]), lb,
                          interpolation, probability)[0]
    # logits span about +-6 here
    prob, threshold, tie = protos[0], np.log(probability / (1 - probability)), 0.1
    if interpolation is MaskInterpolation.PROBABILITY:
        prob, threshold, tie = 1 / (1 + np.exp(-protos[0])), probability, 0.02
    up = cv2.resize(prob, (64, 64), interpolation=cv2.INTER_LINEAR)
    crop = up[lb.pad_top:lb.pad_top + lb.resized_hw[0], lb.pad_left:lb.pad_left + 64]
    ref = cv2.resize(crop, (50, 30), interpolation=cv2.INTER_LINEAR)
    clear = np.abs(ref - threshold) > tie
    assert clear.mean() > 0.8
    np.testing.assert_array_equal(mask[clear], (ref > threshold)[clear])


def test_nms_suppresses_duplicate_of_same_class(tmp_path, image):
    rows = [[320, 320, 100, 100, 0.6, 0, 1], [322, 320, 100, 100, 0.9, 0, 1],
            [100, 200, 50, 50, 0.5, 0, 1]]
    path = save_model(tmp_path / "m.onnx", raw_head(rows), full_protos())
    inst = YoloOnnxSegmenter(path)(image)
    np.testing.assert_allclose(inst.scores, [0.9, 0.5], atol=1e-6)
    np.testing.assert_allclose(inst.boxes_xyxy[0], [544, 380, 744, 580])


def test_class_aware_nms_keeps_overlapping_boxes_of_other_class(tmp_path, image):
    rows = [[320, 320, 100, 100, 0.9, 0, 1], [322, 320, 100, 100, 0, 0.8, 1]]
    path = save_model(tmp_path / "m.onnx", raw_head(rows), full_protos(), metadata=META)
    inst = YoloOnnxSegmenter(path)(image)
    assert inst.labels.tolist() == [0, 1]
    assert len(inst.of_label("calyx")) == 1


def test_nms_iou_threshold_is_strict():
    boxes = np.array([[0, 0, 10, 10], [5, 0, 15, 10.0]])  # IoU 1/3
    assert nms(boxes, np.array([0.9, 0.8]), np.zeros(2, int), 1 / 3).tolist() == [0, 1]
    assert nms(boxes, np.array([0.9, 0.8]), np.zeros(2, int), 0.3).tolist() == [0]


def test_conf_threshold_and_max_det(tmp_path, image):
    rows = [[100 + 60 * k, 320, 40, 40, s, 0, 1] for k, s in enumerate([0.2, 0.3, 0.5, 0.7])]
    path = save_model(tmp_path / "m.onnx", raw_head(rows), full_protos())
    assert np.allclose(YoloOnnxSegmenter(path)(image).scores, [0.7, 0.5, 0.3])
    assert np.allclose(YoloOnnxSegmenter(path, conf=0.4)(image).scores, [0.7, 0.5])
    assert np.allclose(YoloOnnxSegmenter(path, max_det=1)(image).scores, [0.7])


def test_empty_output_gives_empty_instances(tmp_path, image):
    path = save_model(tmp_path / "m.onnx", raw_head([[320, 320, 100, 100, 0.1, 0.1, 1]],
                                                    anchors=8), full_protos(), metadata=META)
    inst = YoloOnnxSegmenter(path)(image)
    assert len(inst) == 0 and inst.masks.shape == (0, *IMAGE_HW)
    assert inst.boxes_xyxy.shape == (0, 4) and inst.label_names == ("apple", "calyx")


def test_empty_mask_and_outside_box_dropped(tmp_path, image):
    protos = np.full((1, 1, 160, 160), -BIG, np.float32)  # nothing anywhere
    rows = [[320, 320, 100, 100, 0.9, 0, 1], [320, 20, 100, 20, 0.9, 0, -1]]
    path = save_model(tmp_path / "m.onnx", raw_head(rows), protos)
    # first: mask empty; second: box wholly in the top padding (y 10..30 < 80)
    assert len(YoloOnnxSegmenter(path)(image)) == 0


def test_realistic_shapes_32_coefficients_8400_anchors(tmp_path):
    rng = np.random.default_rng(1)
    head = np.zeros((1, 4 + NC + 32, 8400), np.float32)
    head[0, 0:2] = rng.uniform(50, 590, (2, 8400))
    head[0, 2:4] = rng.uniform(10, 60, (2, 8400))
    head[0, 4] = rng.uniform(0, 0.5, 8400)
    head[0, 6:] = rng.normal(0, 1, (32, 8400))
    protos = rng.normal(0, 1, (1, 32, 160, 160)).astype(np.float32)
    path = save_model(tmp_path / "m.onnx", head, protos, metadata=META)
    inst = YoloOnnxSegmenter(path, threads=1, max_det=50)(np.zeros((480, 640, 3), np.uint8))
    assert 0 < len(inst) <= 50 and inst.masks.shape[1:] == (480, 640)
    assert (np.diff(inst.scores) <= 0).all() and (inst.scores > 0.25).all()


def test_end2end_layout(tmp_path, image):
    out = np.zeros((1, 3, 7), np.float32)  # x1 y1 x2 y2 score class coeff
    out[0, 0] = [220, 270, 420, 370, 0.9, 1, 1]
    out[0, 1] = [222, 270, 422, 370, 0.8, 1, 1]  # overlapping: kept (NMS done in the model)
    path = save_model(tmp_path / "m.onnx", out, full_protos(), metadata=META)
    seg = YoloOnnxSegmenter(path)
    assert seg.spec.layout is OutputLayout.END2END
    inst = seg(image)
    assert inst.labels.tolist() == [1, 1]
    np.testing.assert_allclose(inst.boxes_xyxy[0], [440, 380, 840, 580])


# --- model spec from metadata and arguments ----------------------------------------------------


def test_dynamic_input_size_from_metadata_then_argument(tmp_path, image):
    meta = dict(META, imgsz="[320, 320]", names="{0: 'Apple', 1: 'Calyx'}")
    path = save_model(tmp_path / "m.onnx", raw_head([[160, 160, 100, 50, 0.9, 0, 1]]),
                      full_protos(hw=(80, 80)), metadata=meta, dynamic=True)
    seg = YoloOnnxSegmenter(path)
    assert seg.spec.input_hw == (320, 320) and seg.spec.class_names == ("Apple", "Calyx")
    np.testing.assert_allclose(seg(image).boxes_xyxy, [[440, 380, 840, 580]])
    renamed = YoloOnnxSegmenter(path, imgsz=640, class_names=["apple", "calyx"])
    assert renamed.spec.input_hw == (640, 640) and renamed.spec.class_names == ("apple", "calyx")
    with pytest.raises(InputError, match="stride 32"):
        YoloOnnxSegmenter(path, imgsz=(480, 630))


def test_defaults_without_metadata(tmp_path):
    path = save_model(tmp_path / "m.onnx", raw_head([[1, 1, 1, 1, 0, 0, 0]]), full_protos())
    seg = YoloOnnxSegmenter(path)
    assert seg.spec.class_names == ("apple", "calyx") and seg.spec.stride == 32


def test_wrong_class_count_raises_model_error(tmp_path, image):
    path = save_model(tmp_path / "m.onnx", raw_head([[320, 320, 10, 10, 0.9, 0, 1]]),
                      full_protos())
    with pytest.raises(ModelError, match="class names"):
        YoloOnnxSegmenter(path, class_names=("apple",))
    # a graph whose output shapes are only known at run time fails on the first call
    spec = ModelSpec(path, class_names=("apple",))
    lb = letterbox_geometry(IMAGE_HW, (640, 640))
    with pytest.raises(ModelError, match="class names"):
        instances_from_outputs(raw_head([[320, 320, 10, 10, 0.9, 0, 1]]), full_protos(), lb,
                               spec, conf=0.25, iou=0.5, max_det=10)


def test_static_input_size_mismatch_raises(tmp_path):
    path = save_model(tmp_path / "m.onnx", raw_head([[1, 1, 1, 1, 0, 0, 0]]), full_protos())
    with pytest.raises(ModelError, match="fixed input"):
        YoloOnnxSegmenter(path, imgsz=320)


def test_detect_model_rejected(tmp_path):
    path = save_model(tmp_path / "m.onnx", raw_head([[1, 1, 1, 1, 0, 0, 0]]), full_protos(),
                      metadata=dict(META, task="detect"))
    with pytest.raises(ModelError, match="segmentation model"):
        YoloOnnxSegmenter(path)


# --- errors ------------------------------------------------------------------------------------


def test_missing_model_raises_model_error(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        YoloOnnxSegmenter(tmp_path / "nope.onnx")


def test_corrupt_model_raises_model_error(tmp_path):
    path = tmp_path / "bad.onnx"
    path.write_bytes(b"this is not a protobuf")
    with pytest.raises(ModelError, match="cannot load"):
        YoloOnnxSegmenter(path)


def test_pt_without_ultralytics_explains_export(tmp_path, monkeypatch):
    import importlib.util

    path = tmp_path / "best.pt"
    path.write_bytes(b"\0")
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "ultralytics" else real(name, *a))
    with pytest.raises(ModelError, match="export it to ONNX"):
        make_yolo_segmenter(model_path=path)
    with pytest.raises(ModelError, match="export it to ONNX"):
        YoloOnnxSegmenter(path)


def test_missing_onnxruntime_says_how_to_install(tmp_path, monkeypatch):
    import builtins

    path = save_model(tmp_path / "m.onnx", raw_head([[1, 1, 1, 1, 0, 0, 0]]), full_protos())
    real_import = builtins.__import__

    def no_ort(name, *args, **kwargs):
        if name == "onnxruntime":
            raise ImportError("No module named 'onnxruntime'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ort)
    with pytest.raises(ModelError, match=r"fruitloc\[deep\]"):
        YoloOnnxSegmenter(path)


def test_factory_validates_parameters(tmp_path, image):
    path = save_model(tmp_path / "m.onnx", raw_head([[320, 320, 200, 100, 0.9, 0, 1]]),
                      full_protos())
    seg = make_yolo_segmenter(model_path=str(path), conf=0.5, threads=1)
    assert isinstance(seg, YoloOnnxSegmenter) and len(seg(image)) == 1
    with pytest.raises(InputError, match="model_path"):
        make_yolo_segmenter(conf=0.5)
    with pytest.raises(InputError, match="confidence"):
        make_yolo_segmenter(model_path=str(path), confidence=0.5)
    with pytest.raises(InputError, match="conf in"):
        YoloOnnxSegmenter(path, conf=2)
    with pytest.raises(InputError, match="mask_interpolation"):
        YoloOnnxSegmenter(path, mask_interpolation="nearest")
    for bad in (0.0, 1.0):
        with pytest.raises(InputError, match="mask_threshold"):
            YoloOnnxSegmenter(path, mask_threshold=bad)
    with pytest.raises(ModelError, match="providers"):
        YoloOnnxSegmenter(path, providers=("NoSuchExecutionProvider",))


def test_bad_image_raises_input_error(tmp_path):
    path = save_model(tmp_path / "m.onnx", raw_head([[1, 1, 1, 1, 0, 0, 0]]), full_protos())
    with pytest.raises(InputError):
        YoloOnnxSegmenter(path)(np.zeros((10, 10), np.uint8))


def test_letterbox_dataclass_is_frozen():
    lb = Letterbox((10, 10), (16, 16), (16, 16), 0, 0)
    with pytest.raises(AttributeError):
        lb.pad_top = 3  # type: ignore[misc]


def test_input_scale_sets_a_rectangular_input_from_the_image_size(tmp_path, image):
    # a recorded box at (160, 160) +- (50, 25) in input pixels, whatever the input size
    meta = dict(META, imgsz="[320, 320]")
    path = save_model(tmp_path / "m.onnx", raw_head([[160, 160, 100, 50, 0.9, 0, 1]]),
                      full_protos(hw=(80, 80)), metadata=meta, dynamic=True)
    quarter = YoloOnnxSegmenter(path, input_scale=0.25)   # 1280x960 -> 320x256 input: 8 pad rows
    np.testing.assert_allclose(quarter(image).boxes_xyxy, [[440, 508, 840, 708]])
    half = YoloOnnxSegmenter(path, input_scale=0.5)       # -> 640x480 input, scale 0.5
    np.testing.assert_allclose(half(image).boxes_xyxy, [[220, 270, 420, 370]])
    odd = YoloOnnxSegmenter(path, input_scale=0.3)        # 384 x 288 -> 384 x 288 (x 32)
    np.testing.assert_allclose(odd(image).boxes_xyxy, [[160 / 0.3 - 50 / 0.3, 160 / 0.3 - 25 / 0.3,
                                                        160 / 0.3 + 50 / 0.3, 160 / 0.3 + 25 / 0.3]])
    static = save_model(tmp_path / "s.onnx", raw_head([[1, 1, 1, 1, 0, 0, 0]]), full_protos())
    with pytest.raises(ModelError, match="dynamic input"):
        YoloOnnxSegmenter(static, input_scale=0.5)
    # a scale that leaves the network a few pixels says so, once
    tiny = YoloOnnxSegmenter(path, input_scale=0.01)      # 1280 px -> 12.8 px (32 px input)
    with pytest.warns(FruitlocWarning, match="input_scale 0.01 runs a 1280x960 image at 32x32"):
        tiny(image)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tiny(image)


def test_yolo_with_a_calyx_model_runs_the_crop_stage(tmp_path, image):
    from fruitloc.segmentation import make_segmenter
    from fruitloc.segmentation._calyx import CalyxCropSegmenter

    apples = save_model(tmp_path / "apples.onnx", raw_head([[320, 320, 100, 100, 0.9, 0.0, 1]],
                                                           anchors=5), full_protos(),
                        metadata=META)
    # the crop model: one calyx (class 1) 20 px square in the middle of its 128 px input
    calyx = save_model(tmp_path / "calyx.onnx", raw_head([[64, 64, 20, 20, 0.0, 0.8, 1]],
                                                         anchors=5), full_protos(hw=(32, 32)),
                       input_hw=(128, 128), metadata={**META, "imgsz": "[128, 128]"})
    seg = make_segmenter(f"yolo:{apples}", calyx_model_path=str(calyx), calyx_conf=0.25)
    assert isinstance(seg, CalyxCropSegmenter)
    out = seg(image)
    assert out.labels.tolist() == [0, 1] and out.label_names == ("apple", "calyx")
    # apple box 200 px -> crop side 260 px -> the 20 crop px calyx is about 41 image px
    ys, xs = np.nonzero(out.masks[1])
    assert abs(xs.mean() - 640) < 2 and abs(ys.mean() - 480) < 2
    assert 36 <= xs.max() - xs.min() + 1 <= 46
    assert out.scores[1] == pytest.approx(0.8, abs=1e-6)
    plain = make_segmenter(f"yolo:{apples}")        # a user's model: no calyx stage by default
    assert not isinstance(plain, CalyxCropSegmenter)


def test_run_batch_of_one_is_the_call_and_of_none_is_empty(tmp_path, image):
    path = save_model(tmp_path / "m.onnx", raw_head([[320, 320, 200, 100, 0.9, 0.1, 1]],
                                                    anchors=5), full_protos(), metadata=META)
    seg = YoloOnnxSegmenter(path)
    assert seg.run_batch([]) == []
    (batched,) = seg.run_batch([image])
    np.testing.assert_array_equal(batched.masks, seg(image).masks)
    with pytest.raises(InputError):
        seg.run_batch([image, np.zeros((4, 4), np.uint8)])


# --- augment (the mirrored second pass) --------------------------------------------------------


def test_augment_adds_the_mirrored_pass_and_merges_what_both_find(tmp_path, image):
    # A recorded model answers every image alike, so on the mirrored image its box lands at the
    # mirror position: an off-centre box comes back twice (a second apple, to the model), a
    # centred one once, with the two looks' boxes averaged.
    off = save_model(tmp_path / "off.onnx", raw_head([[200, 320, 100, 100, 0.9, 0, 1]],
                                                      anchors=5), full_protos(), metadata=META,
                     per_image=True)
    plain = YoloOnnxSegmenter(off)(image)
    both = YoloOnnxSegmenter(off, augment=True)(image)
    np.testing.assert_allclose(plain.boxes_xyxy, [[300, 380, 500, 580]])
    np.testing.assert_allclose(both.boxes_xyxy, [[300, 380, 500, 580], [780, 380, 980, 580]])
    np.testing.assert_array_equal(both.masks[1], both.masks[0][:, ::-1])
    centred = save_model(tmp_path / "mid.onnx", raw_head([[322, 320, 100, 100, 0.9, 0, 1]],
                                                         anchors=5), full_protos(), metadata=META,
                         per_image=True)
    one = YoloOnnxSegmenter(centred, augment=True)(image)
    # 644 +- 100 px and its mirror 636 +- 100: IoU 0.96, one apple at the mean, 640 +- 100
    np.testing.assert_allclose(one.boxes_xyxy, [[540, 380, 740, 580]])
    assert one.scores.tolist() == pytest.approx([0.9])
    with pytest.raises(InputError, match="augment"):
        YoloOnnxSegmenter(off, augment="yes")
    from fruitloc.segmentation._yolo_onnx import UltralyticsSegmenter
    with pytest.raises(InputError, match="augment"):   # before the checkpoint is looked at
        UltralyticsSegmenter(tmp_path / "none.pt", augment="yes")


def test_merge_mirrored_keeps_either_pass_and_fuses_boxes_by_score():
    from fruitloc.segmentation._yolo_onnx import merge_mirrored, mirrored
    from fruitloc.types import Instances

    masks = np.zeros((3, 40, 100), bool)
    masks[0, 10:30, 10:30] = masks[1, 10:30, 60:80] = masks[2, 10:30, 12:32] = True
    a = Instances(np.array([[10., 10, 30, 30], [60, 10, 80, 30]]), masks[:2], [0.9, 0.3], [0, 0])
    b = Instances(np.array([[12., 10, 32, 30]]), masks[2:], [0.6], [0])
    out = merge_mirrored(a, b, iou=0.5, max_det=10)
    # a's first apple and b's overlap (IoU 0.82): one apple, its box 0.9 : 0.6 of the two
    np.testing.assert_allclose(out.boxes_xyxy, [[10.8, 10, 30.8, 30], [60, 10, 80, 30]])
    assert out.scores.tolist() == [0.9, 0.3]
    np.testing.assert_array_equal(out.masks, masks[:2])
    # of another class, the same box is another detection
    calyx = Instances(b.boxes_xyxy, b.masks, [0.6], [1])
    assert len(merge_mirrored(a, calyx, iou=0.5, max_det=10)) == 3
    assert len(merge_mirrored(a, b, iou=0.5, max_det=1)) == 1
    empty = Instances.empty((40, 100))
    assert len(merge_mirrored(empty, empty, iou=0.5, max_det=10)) == 0
    back = mirrored(mirrored(a))
    np.testing.assert_allclose(back.boxes_xyxy, a.boxes_xyxy)
    np.testing.assert_array_equal(back.masks, a.masks)
    np.testing.assert_allclose(mirrored(b).boxes_xyxy, [[68, 10, 88, 30]])
