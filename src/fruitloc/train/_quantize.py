"""Static int8 quantization of a YOLO-seg ONNX model with onnxruntime (QDQ, per channel).

:func:`quantize_yolo_onnx` writes ``out_path``, the model with int8 weights and uint8
activations whose ranges were calibrated on ``calibration`` images (letterboxed as
:mod:`fruitloc.segmentation._yolo_onnx` feeds them, at the model's input size). It runs with
the same :class:`~fruitloc.segmentation._yolo_onnx.YoloOnnxSegmenter` as the float model.
Measured speed and accuracy of each choice: docs/tuning.md, *Speed*.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fruitloc.errors import InputError, ModelError, expect

#: Calibration images used at most (more costs time, not accuracy, past a few dozen).
MAX_CALIBRATION_IMAGES = 64


def _blobs(model_path: Path, images: Sequence[Path], imgsz: int | None):
    from fruitloc._io import read_image
    from fruitloc.segmentation._yolo_onnx import input_blob, letterbox, make_yolo_segmenter

    seg = make_yolo_segmenter(model_path=model_path, imgsz=imgsz)
    for path in images[:MAX_CALIBRATION_IMAGES]:
        padded, _ = letterbox(read_image(path), seg.spec.input_hw)
        yield input_blob(padded)


def quantize_yolo_onnx(model_path: str | os.PathLike, out_path: str | os.PathLike,
                       calibration: Sequence[str | os.PathLike], *,
                       imgsz: int | None = None) -> Path:
    """Quantize ``model_path`` to int8 into ``out_path`` (written atomically), calibrated on
    the ``calibration`` image files at input size ``imgsz`` (None: the model's own).

    Raises InputError without calibration images, ModelError when onnxruntime cannot
    quantize the model."""
    from onnxruntime.quantization import (CalibrationDataReader, QuantFormat, QuantType,
                                          quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    model_path, out_path = Path(model_path), Path(out_path)
    images = [Path(p) for p in calibration]
    expect(len(images) > 0, "calibration images", "none", InputError)
    import onnxruntime as ort

    input_name = ort.InferenceSession(str(model_path), providers=[
        "CPUExecutionProvider"]).get_inputs()[0].name
    batches = iter(_blobs(model_path, images, imgsz))

    class Reader(CalibrationDataReader):
        def get_next(self):
            blob = next(batches, None)
            return None if blob is None else {input_name: blob.astype(np.float32)}

    with tempfile.TemporaryDirectory() as tmp:
        pre = Path(tmp) / "pre.onnx"
        tmp_out = out_path.with_name(f".{out_path.name}.tmp")
        try:
            quant_pre_process(str(model_path), str(pre), skip_symbolic_shape=True)
            quantize_static(str(pre), str(tmp_out), Reader(), quant_format=QuantFormat.QDQ,
                            per_channel=True, activation_type=QuantType.QUInt8,
                            weight_type=QuantType.QInt8,
                            nodes_to_exclude=_head_nodes(pre))
        except Exception as exc:  # noqa: BLE001 - any failure of the quantizer is a model error
            tmp_out.unlink(missing_ok=True)
            raise ModelError(f"expected an int8 quantization of {model_path}, got "
                             f"{type(exc).__name__}: {exc}") from None
    _copy_metadata(model_path, tmp_out)
    os.replace(tmp_out, out_path)
    return out_path


def _head_nodes(model_path: Path) -> list[str]:
    """The decoding nodes of the Ultralytics head (everything of its last module that is not a
    convolution): its output concatenates box coordinates in pixels with class scores in
    [0, 1], and one uint8 range over both leaves the scores at zero."""
    import onnx

    graph = onnx.load(str(model_path)).graph
    convs = [n.name for n in graph.node if n.op_type == "Conv" and n.name.startswith("/model.")]
    head = max((n.split("/")[1] for n in convs), key=lambda m: int(m.split(".")[1]), default="")
    return [n.name for n in graph.node
            if n.name.startswith(f"/{head}/") and n.op_type != "Conv"] if head else []


def _copy_metadata(source: Path, target: Path) -> None:
    """The source model's metadata (class names, stride, image size) on the quantized one,
    which the quantizer drops."""
    import onnx

    src, dst = onnx.load(str(source)), onnx.load(str(target))
    have = {p.key for p in dst.metadata_props}
    for prop in src.metadata_props:
        if prop.key not in have:
            dst.metadata_props.add(key=prop.key, value=prop.value)
    onnx.save(dst, str(target))
