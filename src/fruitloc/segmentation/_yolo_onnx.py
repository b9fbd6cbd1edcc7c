"""YOLO instance segmentation (Ultralytics YOLOv8/YOLO11-seg exports) run with onnxruntime.

Pre- and post-processing are fruitloc's own, written from the Ultralytics export contract, so
inference needs only ``onnxruntime`` (the ``deep`` extra), not torch or ultralytics:

1. :func:`letterbox`: resize keeping the aspect ratio, pad to the input size with grey 114,
   centred (Ultralytics ``LetterBox(auto=False)``); BGR -> RGB, ``x / 255``, NCHW float32.
2. The model: ``output0`` (1, 4 + nc + nm, A), per anchor ``cx, cy, w, h`` in input pixels,
   ``nc`` class scores and ``nm`` mask coefficients; ``output1`` (1, nm, mh, mw) prototypes
   (``mh = input_h / 4``). End-to-end exports (NMS inside the model) give ``output0``
   (1, K, 6 + nm): ``x1, y1, x2, y2, score, class`` and the coefficients.
3. :func:`select_detections`: best class per anchor, score > ``conf``, class-aware greedy NMS
   (suppress IoU > ``iou`` within a class), the ``max_det`` best.
4. Boxes back to image pixels (:meth:`Letterbox.image_from_input`), clipped; boxes with no area
   left are dropped.
5. :func:`masks_in_image`: the mask logits ``coeffs @ protos`` sampled bilinearly at every
   full-resolution pixel centre inside the box and thresholded at 0 (Ultralytics 8.4's
   ``process_mask_native``; :attr:`MaskInterpolation.PROBABILITY` samples ``sigmoid`` and
   thresholds at 0.5, as Ultralytics 8.0-8.3 did). One bilinear sample from the prototype grid
   is what "upsample to the letterboxed input, remove the padding, resize to the image" computes,
   without the full-size intermediates; cropping only at full resolution (not also in prototype
   space, as Ultralytics <= 8.3 did at 1/4 input resolution) keeps the mask's extreme points on
   the box edges exactly. A detection whose mask comes out empty is dropped. ``mask_threshold``
   moves the cut from probability 0.5 (the calyx stage uses 0.6).
6. ``augment`` (test-time augmentation): the mirrored image runs in the same batch, its
   detections are mirrored back (:func:`mirrored`) and the two passes merged
   (:func:`merge_mirrored`).

Checked against ultralytics 8.4.190 on one YOLO11n-seg export (boxes, scores, classes and
masks with either interpolation), and timed on a CPU: the figures are in docs/tuning.md.

A ``.pt`` checkpoint is run with ultralytics itself when it is installed (offline); otherwise
export it: ``yolo export model=best.pt format=onnx imgsz=640``.
"""

from __future__ import annotations

import ast
import enum
import importlib.util
import inspect
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.special import expit, logit

from fruitloc._geometry import box_iou
from fruitloc.errors import FruitlocWarning, InputError, ModelError, expect
from fruitloc.segmentation._color import check_image_bgr
from fruitloc.types import APPLE_LABEL_NAMES, Instances

PAD_VALUE: int = 114
"""Grey of the letterbox padding (Ultralytics ``LetterBox``)."""

MIN_USEFUL_INPUT_PX: int = 64
"""An ``input_scale`` that makes an image's long side shorter than this at the network gets a
warning: at 64 px a 1280 px view's 100 px apple is 5 px, under the network's 8 px stride."""

PIXEL_SCALE: float = 1.0 / 255.0
"""Input normalisation: RGB ``x / 255`` (Ultralytics ``preprocess``), no mean or std."""

DEFAULT_IMGSZ: int = 640
"""Input size when neither the graph, the metadata nor the caller gives one (Ultralytics')."""

PROTO_STRIDE: int = 4
"""Input pixels per prototype pixel in YOLOv8/YOLO11-seg (``Proto`` upsamples P3 by 2)."""

MAX_NMS_CANDIDATES: int = 30000
"""Most boxes entering NMS, highest scores first (Ultralytics ``max_nms``)."""

MASK_THRESHOLD: float = 0.5
"""Probability above which a pixel belongs to the mask (Ultralytics ``masks.gt_(0.5)``); the
same as mask logit > 0."""

DEEP_HINT = "pip install 'fruitloc[deep]'"
EXPORT_HINT = ("export it to ONNX with ultralytics (`yolo export model=best.pt format=onnx "
               "imgsz=640`) and pass the .onnx file, or install ultralytics to run .pt files")


class OutputLayout(enum.Enum):
    """How ``output0`` of a segmentation export is laid out."""

    RAW = "raw"
    """(1, 4 + nc + nm, A): ``cx, cy, w, h``, class scores, coefficients; NMS not yet applied."""
    END2END = "end2end"
    """(1, K, 6 + nm): ``x1, y1, x2, y2, score, class``, coefficients; NMS done in the model."""
    AUTO = "auto"
    """Not known from the graph's static shapes; told apart on each call from the shapes."""


class MaskInterpolation(enum.Enum):
    """What is interpolated from the prototype grid to full resolution before thresholding."""

    LOGIT = "logit"
    """``coeffs @ protos``, then > 0 (Ultralytics >= 8.4)."""
    PROBABILITY = "probability"
    """``sigmoid(coeffs @ protos)``, then > 0.5 (Ultralytics 8.0-8.3)."""


@dataclass(frozen=True)
class ModelSpec:
    """What a YOLO-seg ONNX file expects and returns (its I/O contract).

    Attributes
    ----------
    path : Path, the ``.onnx`` file
    input_hw : (int, int), network input height and width, pixels
    class_names : tuple of str, class index -> name (the ``label_names`` of the results)
    channel_order : str, ``"RGB"``: the BGR image is swapped before the network
    pixel_scale : float, multiplier of the uint8 pixel values (1 / 255)
    pad_value : int, letterbox grey
    stride : int, the model's largest stride (from the metadata; 32 when absent)
    layout : OutputLayout of ``output0``
    """

    path: Path
    input_hw: tuple[int, int] = (DEFAULT_IMGSZ, DEFAULT_IMGSZ)
    class_names: tuple[str, ...] = APPLE_LABEL_NAMES
    channel_order: str = "RGB"
    pixel_scale: float = PIXEL_SCALE
    pad_value: int = PAD_VALUE
    stride: int = 32
    layout: OutputLayout = OutputLayout.AUTO


# ---------------------------------------------------------------------------------------------
# Pre-processing


@dataclass(frozen=True)
class Letterbox:
    """Geometry of a letterboxed image: the resized image sits at ``(pad_left, pad_top)``.

    Attributes
    ----------
    image_hw : (int, int), the original image's height and width
    input_hw : (int, int), the network input's height and width
    resized_hw : (int, int), size of the resized image inside the input
    pad_top, pad_left : int, padding above and left of it, input pixels

    An image pixel edge ``u`` sits at input ``u * scale_x + pad_left`` (cv2.resize's half-pixel
    convention, so pixel centres map to pixel centres).

    >>> lb = Letterbox((960, 1280), (640, 640), (480, 640), 80, 0)
    >>> lb.image_from_input(np.array([[0.0, 80.0, 640.0, 560.0]])).tolist()
    [[0.0, 0.0, 1280.0, 960.0]]
    """

    image_hw: tuple[int, int]
    input_hw: tuple[int, int]
    resized_hw: tuple[int, int]
    pad_top: int
    pad_left: int

    @property
    def scale_xy(self) -> tuple[float, float]:
        """Input pixels per image pixel along x and y (equal up to rounding of the size)."""
        return (self.resized_hw[1] / self.image_hw[1], self.resized_hw[0] / self.image_hw[0])

    def image_from_input(self, boxes_in_input: np.ndarray) -> np.ndarray:
        """Boxes ``(x1, y1, x2, y2)`` (N, 4) in input pixels -> image pixels, clipped to the image."""
        sx, sy = self.scale_xy
        h, w = self.image_hw
        boxes = np.asarray(boxes_in_input, np.float64).reshape(-1, 4)
        out = (boxes - [self.pad_left, self.pad_top, self.pad_left, self.pad_top]) / [sx, sy, sx, sy]
        return np.clip(out, 0.0, [w, h, w, h])


def letterbox_geometry(image_hw: tuple[int, int], input_hw: tuple[int, int]) -> Letterbox:
    """Where an image of ``image_hw`` lands in a centred letterbox of ``input_hw``.

    Follows Ultralytics ``LetterBox(auto=False, scaleup=True, center=True)``: scale
    ``r = min(in_h / h, in_w / w)``, resized size rounded, padding split with the odd pixel at
    the bottom / right.

    >>> letterbox_geometry((960, 1280), (640, 640))
    Letterbox(image_hw=(960, 1280), input_hw=(640, 640), resized_hw=(480, 640), pad_top=80, pad_left=0)
    """
    h, w = image_hw
    in_h, in_w = input_hw
    r = min(in_h / h, in_w / w)
    new_h, new_w = round(h * r), round(w * r)
    pad_top = round((in_h - new_h) / 2 - 0.1)
    pad_left = round((in_w - new_w) / 2 - 0.1)
    return Letterbox((h, w), (in_h, in_w), (new_h, new_w), pad_top, pad_left)


def letterbox(image_bgr: np.ndarray, input_hw: tuple[int, int], pad_value: int = PAD_VALUE
              ) -> tuple[np.ndarray, Letterbox]:
    """Resize keeping the aspect ratio and pad to ``input_hw`` with grey ``pad_value``.

    Parameters
    ----------
    image_bgr : ndarray of shape (H, W, 3), uint8
    input_hw : (int, int), target height and width

    Returns
    -------
    padded : ndarray of shape (in_h, in_w, 3), uint8, same channel order as the input
    geometry : Letterbox
    """
    lb = letterbox_geometry(image_bgr.shape[:2], input_hw)
    new_h, new_w = lb.resized_hw
    resized = image_bgr
    if (new_h, new_w) != image_bgr.shape[:2]:
        resized = cv2.resize(image_bgr, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    bottom = input_hw[0] - new_h - lb.pad_top
    right = input_hw[1] - new_w - lb.pad_left
    padded = cv2.copyMakeBorder(resized, lb.pad_top, bottom, lb.pad_left, right,
                                cv2.BORDER_CONSTANT, value=(pad_value,) * 3)
    return padded, lb


def input_blob(padded_bgr: np.ndarray, pixel_scale: float = PIXEL_SCALE) -> np.ndarray:
    """Letterboxed BGR uint8 (h, w, 3) -> network input (1, 3, h, w) float32 RGB ``x * scale``."""
    return cv2.dnn.blobFromImage(padded_bgr, scalefactor=pixel_scale, swapRB=True)


# ---------------------------------------------------------------------------------------------
# Post-processing (pure functions on numpy arrays)


def nms(boxes: np.ndarray, scores: np.ndarray, labels: np.ndarray, iou: float,
        max_keep: int | None = None) -> np.ndarray:
    """Class-aware greedy non-maximum suppression.

    Going down the scores, a box is kept unless a kept box *of the same label* overlaps it with
    IoU > ``iou`` (torchvision ``batched_nms`` semantics).

    Returns
    -------
    ndarray of int64, indices of the kept boxes, highest score first (at most ``max_keep``).

    >>> b = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [1, 0, 11, 10.]])
    >>> nms(b, np.array([0.9, 0.8, 0.7]), np.array([0, 0, 1]), 0.5).tolist()
    [0, 2]
    """
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    while len(order) and (max_keep is None or len(keep) < max_keep):
        i = int(order[0])
        keep.append(i)
        rest = order[1:]
        overlap = (box_iou(boxes[i], boxes[rest])[0] > iou) & (labels[rest] == labels[i])
        order = rest[~overlap]
    return np.asarray(keep, np.int64)


@dataclass(frozen=True)
class Detections:
    """Candidate detections in network input pixels (before mapping to the image).

    Attributes
    ----------
    boxes_in_input : ndarray (N, 4), float64, ``(x1, y1, x2, y2)`` input pixels
    scores : ndarray (N,), float64
    labels : ndarray (N,), int64
    coeffs : ndarray (N, nm), float32 mask coefficients
    """

    boxes_in_input: np.ndarray
    scores: np.ndarray
    labels: np.ndarray
    coeffs: np.ndarray

    def select(self, index: np.ndarray) -> Detections:
        return Detections(self.boxes_in_input[index], self.scores[index], self.labels[index],
                          self.coeffs[index])


def decode_raw(output0: np.ndarray, num_classes: int) -> Detections:
    """Raw YOLO-seg head (1, 4 + nc + nm, A) -> one candidate per anchor with its best class.

    Boxes ``cx, cy, w, h`` become ``x1, y1, x2, y2``; the score is the best class score.
    """
    pred = np.asarray(output0[0], np.float32).T  # (A, 4 + nc + nm)
    cls = pred[:, 4:4 + num_classes]
    labels = cls.argmax(axis=1) if num_classes else np.zeros(len(pred), np.int64)
    scores = cls[np.arange(len(pred)), labels] if num_classes else np.zeros(len(pred))
    cxcy, wh = pred[:, 0:2].astype(np.float64), pred[:, 2:4].astype(np.float64)
    boxes = np.concatenate([cxcy - wh / 2, cxcy + wh / 2], axis=1)
    return Detections(boxes, scores.astype(np.float64), labels.astype(np.int64),
                      np.ascontiguousarray(pred[:, 4 + num_classes:]))


def decode_end2end(output0: np.ndarray) -> Detections:
    """End-to-end head (1, K, 6 + nm): ``x1, y1, x2, y2, score, class, coeffs``."""
    pred = np.asarray(output0[0], np.float32)
    return Detections(pred[:, :4].astype(np.float64), pred[:, 4].astype(np.float64),
                      np.rint(pred[:, 5]).astype(np.int64), np.ascontiguousarray(pred[:, 6:]))


def select_detections(det: Detections, *, conf: float, iou: float | None, max_det: int
                      ) -> Detections:
    """Score > ``conf``, then (unless ``iou`` is None) class-aware NMS, then the ``max_det`` best.

    At most :data:`MAX_NMS_CANDIDATES` boxes, the best, enter NMS.
    """
    idx = np.flatnonzero(det.scores > conf)
    idx = idx[np.argsort(-det.scores[idx], kind="stable")][:MAX_NMS_CANDIDATES]
    det = det.select(idx)
    if iou is None:
        return det.select(np.arange(min(max_det, len(idx))))
    return det.select(nms(det.boxes_in_input, det.scores, det.labels, iou, max_keep=max_det))


def _bilinear_taps(pos: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Left/right sample indices and right weight for positions on a grid of ``size`` samples
    (pixel-centre coordinates; clamped at the borders like cv2's replicate)."""
    i0 = np.floor(pos)
    frac = (pos - i0).astype(np.float32)
    i0 = i0.astype(np.int64)
    return np.clip(i0, 0, size - 1), np.clip(i0 + 1, 0, size - 1), frac


def masks_in_image(coeffs: np.ndarray, protos: np.ndarray, boxes_in_image: np.ndarray,
                   lb: Letterbox,
                   interpolation: MaskInterpolation = MaskInterpolation.LOGIT,
                   threshold: float = MASK_THRESHOLD) -> np.ndarray:
    """Full-resolution masks of detections from their coefficients and the prototypes.

    Parameters
    ----------
    coeffs : ndarray (N, nm), float, mask coefficients
    protos : ndarray (nm, mh, mw), float, prototypes over the whole letterboxed input
    boxes_in_image : ndarray (N, 4), ``(x1, y1, x2, y2)`` image pixels (clipped)
    lb : Letterbox, geometry of the input
    interpolation : MaskInterpolation, sample the logits or the probabilities
    threshold : float in (0, 1), the probability above which a pixel is in the mask (the logit
        is compared with its logit)

    Returns
    -------
    ndarray (N, H, W), bool: pixel ``(v, u)`` is set when its centre lies in the box
    (``x1 <= u + 0.5 < x2``, likewise v) and the mask logit ``coeffs @ protos`` (or its
    sigmoid), sampled bilinearly at the centre's place in the prototype grid, is above
    ``logit(threshold)`` (above ``threshold``).
    """
    h, w = lb.image_hw
    nm, mh, mw = protos.shape
    masks = np.zeros((len(coeffs), h, w), bool)
    if not len(coeffs):
        return masks
    # einsum, not @: a product this size wakes OpenBLAS's threads, which then spin idle for a
    # while, taking the other core from the stereo pipeline's second view (docs/tuning.md, *Speed*)
    prob = np.einsum("nk,kp->np", np.asarray(coeffs, np.float32),
                     protos.reshape(nm, -1).astype(np.float32))
    if interpolation is MaskInterpolation.PROBABILITY:
        prob = expit(prob)
    else:
        threshold = float(logit(threshold))
    prob = prob.reshape(-1, mh, mw)
    sx, sy = lb.scale_xy
    # prototype pixels per input pixel (mh = input_h / 4 in every Ultralytics export)
    px, py = mw / lb.input_hw[1], mh / lb.input_hw[0]
    for k, (x1, y1, x2, y2) in enumerate(boxes_in_image):
        c0, c1 = (int(np.clip(np.ceil(x - 0.5), 0, w)) for x in (x1, x2))
        r0, r1 = (int(np.clip(np.ceil(y - 0.5), 0, h)) for y in (y1, y2))
        if c0 >= c1 or r0 >= r1:
            continue
        xp = ((np.arange(c0, c1) + 0.5) * sx + lb.pad_left) * px - 0.5
        yp = ((np.arange(r0, r1) + 0.5) * sy + lb.pad_top) * py - 0.5
        xa, xb, fx = _bilinear_taps(xp, mw)
        ya, yb, fy = _bilinear_taps(yp, mh)
        cols = prob[k][:, xa] * (1 - fx) + prob[k][:, xb] * fx  # (mh, box width)
        roi = cols[ya] * (1 - fy)[:, None] + cols[yb] * fy[:, None]
        masks[k, r0:r1, c0:c1] = roi > threshold
    return masks


def _detect_layout(shape0: tuple, num_classes: int, nm: int) -> OutputLayout:
    if len(shape0) == 3 and shape0[1] == 4 + num_classes + nm:
        return OutputLayout.RAW
    if len(shape0) == 3 and shape0[2] == 6 + nm:
        return OutputLayout.END2END
    return OutputLayout.AUTO


def instances_from_outputs(output0: np.ndarray, protos: np.ndarray, lb: Letterbox,
                           spec: ModelSpec, *, conf: float, iou: float, max_det: int,
                           interpolation: MaskInterpolation = MaskInterpolation.LOGIT,
                           mask_threshold: float = MASK_THRESHOLD) -> Instances:
    """Turn the two outputs of a YOLO-seg export into :class:`Instances` in image pixels.

    ``protos`` is ``output1`` (1, nm, mh, mw). Raises :class:`ModelError` when the shapes do not
    fit ``spec`` (e.g. its class names are not one per class score).
    """
    nc, nm = len(spec.class_names), protos.shape[1]
    layout = spec.layout
    if layout is OutputLayout.AUTO:
        layout = _detect_layout(output0.shape, nc, nm)
    expect(layout is not OutputLayout.AUTO and output0.shape[0] == 1,
           f"output0 of shape (1, 4 + {nc} classes + {nm}, anchors) or (1, K, 6 + {nm})",
           f"shape {output0.shape} (are the {nc} class names {spec.class_names} right?)",
           ModelError)
    if layout is OutputLayout.RAW:
        expect(output0.shape[1] == 4 + nc + nm, f"output0 with 4 + {nc} + {nm} channels",
               f"shape {output0.shape}", ModelError)
        det = select_detections(decode_raw(output0, nc), conf=conf, iou=iou, max_det=max_det)
    else:
        det = select_detections(decode_end2end(output0), conf=conf, iou=None, max_det=max_det)
        expect(bool(((det.labels >= 0) & (det.labels < nc)).all()),
               f"class ids in [0, {nc})", det.labels.tolist(), ModelError)
    boxes = lb.image_from_input(det.boxes_in_input)
    keep = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
    det, boxes = det.select(np.flatnonzero(keep)), boxes[keep]
    masks = masks_in_image(det.coeffs, protos[0], boxes, lb, interpolation, mask_threshold)
    keep = masks.any(axis=(1, 2))
    return Instances(boxes[keep], masks[keep], det.scores[keep], det.labels[keep],
                     spec.class_names)


def scaled_side(side_px: int, input_scale: float) -> int:
    """An image side at ``input_scale``, rounded up to the 32 px stride (at least 32).

    >>> scaled_side(960, 0.4), scaled_side(640, 0.8), scaled_side(10, 0.5)
    (384, 512, 32)
    """
    return max(32, int(np.ceil(input_scale * side_px / 32)) * 32)


#: Two passes' detections of one class overlapping by more than this are one apple (the
#: photos' NMS IoU; chosen against 0.7, Ultralytics' validation IoU: docs/tuning.md).
MIRROR_MERGE_IOU = 0.5


def mirrored(instances: Instances) -> Instances:
    """``instances`` of an image mirrored left to right, put back on the image itself."""
    w = instances.masks.shape[2]
    boxes = instances.boxes_xyxy.copy()
    boxes[:, [0, 2]] = w - instances.boxes_xyxy[:, [2, 0]]
    return Instances(boxes, np.ascontiguousarray(instances.masks[:, :, ::-1]), instances.scores,
                     instances.labels, instances.label_names)


def merge_mirrored(a: Instances, b: Instances, *, iou: float, max_det: int) -> Instances:
    """One image's detections from two passes (``b``: of the mirrored image, mirrored back):
    class-aware NMS over both (:func:`nms`, IoU > ``iou``); a kept detection's box is the
    score-weighted mean of its own and the other pass's box of its class that overlaps it
    most (above ``iou``), its mask and score its own. An apple either pass finds stays, and
    one both find gets a box from two looks.

    >>> one = Instances(np.array([[10., 10, 30, 30]]), np.ones((1, 40, 40), bool), [0.8], [0])
    >>> two = Instances(np.array([[12., 10, 32, 30]]), np.ones((1, 40, 40), bool), [0.8], [0])
    >>> merge_mirrored(one, two, iou=0.5, max_det=10).boxes_xyxy.tolist()
    [[11.0, 10.0, 31.0, 30.0]]
    """
    boxes = np.concatenate([a.boxes_xyxy, b.boxes_xyxy])
    scores = np.concatenate([a.scores, b.scores])
    labels = np.concatenate([a.labels, b.labels])
    second = np.arange(len(boxes)) >= len(a)
    keep = nms(boxes, scores, labels, iou, max_det)
    fused = boxes[keep].copy()
    if len(keep):
        overlap = box_iou(boxes[keep], boxes)
        overlap[(second[None, :] == second[keep][:, None])
                | (labels[None, :] != labels[keep][:, None])] = 0.0
        partner = overlap.argmax(axis=1)
        has = overlap[np.arange(len(keep)), partner] > iou
        wi, wj = scores[keep][has, None], scores[partner[has], None]
        fused[has] = (fused[has] * wi + boxes[partner[has]] * wj) / (wi + wj)
    return Instances(fused, np.concatenate([a.masks, b.masks])[keep], scores[keep], labels[keep],
                     a.label_names)


# ---------------------------------------------------------------------------------------------
# Model loading


def _import_onnxruntime() -> Any:
    try:
        import onnxruntime
    except ImportError as exc:
        raise ModelError(f"onnxruntime is needed to run ONNX models: {DEEP_HINT}") from exc
    return onnxruntime


def _parse_metadata(meta: dict[str, str]) -> dict[str, Any]:
    """Ultralytics writes ``names`` ("{0: 'apple', ...}"), ``imgsz`` ("[640, 640]"), ``stride``,
    ``task`` and (8.4) ``end2end`` as Python literals in the ONNX metadata_props."""
    out: dict[str, Any] = {}
    for key in ("names", "imgsz", "stride", "task", "end2end"):
        if key in meta:
            try:
                out[key] = ast.literal_eval(meta[key])
            except (ValueError, SyntaxError):
                out[key] = meta[key]
    return out


def _as_hw(imgsz: object, what: str) -> tuple[int, int]:
    if isinstance(imgsz, (int, np.integer)) and not isinstance(imgsz, bool):
        hw = (int(imgsz), int(imgsz))
    elif isinstance(imgsz, (list, tuple)) and len(imgsz) == 2:
        hw = (int(imgsz[0]), int(imgsz[1]))
    else:
        raise InputError(f"expected {what} as an int or (height, width), got {imgsz!r}")
    expect(min(hw) >= PROTO_STRIDE, f"{what} of at least {PROTO_STRIDE} pixels", imgsz)
    return hw


def _names_tuple(names: object) -> tuple[str, ...]:
    if isinstance(names, dict):
        return tuple(str(names[k]) for k in sorted(names))
    return tuple(str(n) for n in names)  # type: ignore[union-attr]


def model_spec_from_session(session: Any, path: Path, *, imgsz: int | tuple[int, int] | None,
                            class_names: tuple[str, ...] | None) -> ModelSpec:
    """Read a :class:`ModelSpec` from an onnxruntime session and its Ultralytics metadata.

    Input size: the graph's static input shape; else ``imgsz``; else the metadata's ``imgsz``;
    else 640. Class names: ``class_names`` when given (to rename classes), else the metadata's
    ``names``, else ("apple", "calyx").
    """
    meta = _parse_metadata(session.get_modelmeta().custom_metadata_map)
    task = meta.get("task")
    expect(task in (None, "segment"), "a segmentation model (task 'segment')",
           f"task {task!r} in {path}", ModelError)
    inputs, outputs = session.get_inputs(), session.get_outputs()
    expect(len(inputs) == 1 and len(outputs) == 2,
           "one input and two outputs (detections, prototypes)",
           f"{len(inputs)} inputs, {len(outputs)} outputs in {path}", ModelError)
    shape = inputs[0].shape
    static_hw = tuple(shape[2:4]) if len(shape) == 4 and all(
        isinstance(s, int) for s in shape[2:4]) else None
    if static_hw is not None:
        input_hw = (int(static_hw[0]), int(static_hw[1]))
        if imgsz is not None:
            expect(_as_hw(imgsz, "imgsz") == input_hw, f"imgsz matching the model's fixed "
                   f"input {input_hw}", imgsz, ModelError)
    elif imgsz is not None:
        input_hw = _as_hw(imgsz, "imgsz")
    elif "imgsz" in meta:
        input_hw = _as_hw(meta["imgsz"], "metadata imgsz")
    else:
        input_hw = (DEFAULT_IMGSZ, DEFAULT_IMGSZ)
    if class_names is not None:
        names = _names_tuple(class_names)
    elif "names" in meta:
        names = _names_tuple(meta["names"])
    else:
        names = APPLE_LABEL_NAMES
    expect(len(names) >= 1, "at least one class name", names)
    out_shapes = {len(o.shape): o.shape for o in outputs}
    expect(set(out_shapes) == {3, 4}, "a 3-D detection output and a 4-D prototype output",
           [o.shape for o in outputs], ModelError)
    nm = out_shapes[4][1]
    layout = (_detect_layout(tuple(out_shapes[3]), len(names), nm) if isinstance(nm, int)
              else OutputLayout.AUTO)
    if layout is OutputLayout.AUTO and isinstance(meta.get("end2end"), bool):
        layout = OutputLayout.END2END if meta["end2end"] else OutputLayout.RAW
    shape0 = tuple(out_shapes[3])
    expect(layout is not OutputLayout.AUTO or not all(isinstance(s, int) for s in (*shape0, nm)),
           f"output0 of shape (1, 4 + {len(names)} classes + {nm}, anchors) or (1, K, 6 + {nm})",
           f"shape {list(shape0)} in {path} (are the class names {names} right?)", ModelError)
    stride = meta.get("stride", 32)
    stride = int(stride) if isinstance(stride, int) and stride > 0 else 32
    if static_hw is None:
        expect(input_hw[0] % stride == 0 and input_hw[1] % stride == 0,
               f"an input size (h, w) in multiples of the model's stride {stride}", input_hw)
    return ModelSpec(path=path, input_hw=input_hw, class_names=names,
                     stride=stride, layout=layout)


class YoloOnnxSegmenter:
    """A YOLOv8/YOLO11-seg ONNX export run with onnxruntime: ``image_bgr -> Instances``.

    Parameters
    ----------
    model_path : path of the ``.onnx`` file (Ultralytics ``format=onnx`` export, any input size,
        static or dynamic)
    conf : float, keep detections whose best class score is > ``conf``
    iou : float, class-aware NMS suppresses IoU > ``iou`` within a class
    max_det : int, most instances returned (highest scores)
    imgsz : int or (h, w), input size for a model with a dynamic input (else read from the graph
        or the metadata; 640 when neither says)
    class_names : names of the classes in order; default the metadata's ``names``
    providers : onnxruntime execution providers, in order of preference
    threads : onnxruntime intra-op threads (None: onnxruntime's default, all cores)
    mask_interpolation : MaskInterpolation or its value (``"logit"``, ``"probability"``)
    mask_threshold : float in (0, 1), the mask probability above which a pixel is in the mask
        (Ultralytics: 0.5)
    input_scale : for a model with a dynamic input: run each image resized by this fraction
        (each side rounded up to 32 px) instead of at a fixed ``imgsz``, so a model trained
        at some scale sees apples at that scale whatever the image size (the shipped model:
        0.8 on photos, ``fruitloc.segmentation.DEFAULT_YOLO_INPUT_SCALE``: docs/model-cards.md)
    augment : also run the image mirrored left to right, in the same batch, and merge the two
        passes (:func:`merge_mirrored`): more apples found and steadier boxes for twice the
        model's time (the shipped model does so on photos,
        ``fruitloc.segmentation.DEFAULT_YOLO_AUGMENT``; test-time augmentation like the
        ``augment`` of Ultralytics' detection models, flips only)

    I/O contract: ``__call__(image_bgr)`` takes a uint8 BGR (H, W, 3) image and returns
    :class:`Instances` with boxes from the model in image pixels (clipped), masks (N, H, W) cut
    to the boxes, scores in [0, 1] and ``label_names == spec.class_names``. Detections whose
    mask is empty are dropped.

    Raises
    ------
    ModelError
        If onnxruntime is missing, the file is missing, corrupt, not a segmentation export or a
        ``.pt`` checkpoint (use :func:`make_yolo_segmenter` for those).
    """

    def __init__(self, model_path: str | os.PathLike, *, conf: float = 0.25, iou: float = 0.5,
                 max_det: int = 100, imgsz: int | tuple[int, int] | None = None,
                 class_names: tuple[str, ...] | list[str] | None = None,
                 providers: tuple[str, ...] | list[str] = ("CPUExecutionProvider",),
                 threads: int | None = None,
                 mask_interpolation: MaskInterpolation | str = MaskInterpolation.LOGIT,
                 mask_threshold: float = MASK_THRESHOLD,
                 input_scale: float | None = None, augment: bool = False) -> None:
        valid = [m.value for m in MaskInterpolation]
        expect(isinstance(augment, (bool, np.bool_)), "augment as True or False", repr(augment))
        self.augment = bool(augment)
        expect(input_scale is None or 0 < input_scale <= 4, "input_scale in (0, 4] or None",
               input_scale)
        self.input_scale = input_scale
        self._warned_small = False
        expect(isinstance(mask_interpolation, MaskInterpolation) or mask_interpolation in valid,
               f"mask_interpolation among {valid}", repr(mask_interpolation))
        self.mask_interpolation = MaskInterpolation(mask_interpolation)
        expect(0.0 < mask_threshold < 1.0, "mask_threshold in (0, 1)", mask_threshold)
        self.mask_threshold = float(mask_threshold)
        expect(0.0 <= conf <= 1.0, "conf in [0, 1]", conf)
        expect(0.0 <= iou <= 1.0, "iou in [0, 1]", iou)
        expect(int(max_det) >= 1, "max_det >= 1", max_det)
        expect(threads is None or int(threads) >= 1, "threads >= 1 or None", threads)
        path = Path(model_path)
        expect(path.suffix.lower() != ".pt", f"an ONNX model; {EXPORT_HINT}", str(path),
               ModelError)
        expect(path.is_file(), "an existing ONNX model file", f"{str(path)!r} (not found)",
               ModelError)
        ort = _import_onnxruntime()
        available = ort.get_available_providers()
        providers = tuple(providers)
        expect(len(providers) >= 1 and set(providers) <= set(available),
               f"onnxruntime providers among {available}", list(providers), ModelError)
        options = ort.SessionOptions()
        if threads is not None:
            options.intra_op_num_threads = int(threads)
            options.inter_op_num_threads = 1
        # no busy-waiting after a run: it takes the cores from the numpy post-processing
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        options.log_severity_level = 3  # errors only; nothing below cli/ prints
        try:
            session = ort.InferenceSession(str(path), sess_options=options,
                                           providers=list(providers))
        except Exception as exc:  # onnxruntime raises its own pybind exception types
            raise ModelError(f"expected a valid ONNX model, got {str(path)!r} which onnxruntime "
                             f"cannot load: {str(exc).strip().splitlines()[0][:300]}") from exc
        self.spec = model_spec_from_session(
            session, path, imgsz=imgsz,
            class_names=None if class_names is None else tuple(class_names))
        self.conf, self.iou, self.max_det = float(conf), float(iou), int(max_det)
        self._session = session
        self._input_name = session.get_inputs()[0].name
        dynamic = not all(isinstance(d, int) for d in session.get_inputs()[0].shape[2:4])
        expect(input_scale is None or dynamic, "a model with a dynamic input size for "
               "input_scale (export with dynamic=True)", str(path), ModelError)
        self._proto_index = [len(o.shape) for o in session.get_outputs()].index(4)

    def __repr__(self) -> str:
        return (f"YoloOnnxSegmenter({str(self.spec.path)!r}, conf={self.conf}, iou={self.iou}, "
                f"max_det={self.max_det}, input_hw={self.spec.input_hw}, augment={self.augment}, "
                f"class_names={self.spec.class_names})")

    def __call__(self, image_bgr: np.ndarray) -> Instances:
        return self.run_batch([image_bgr])[0]

    def run_batch(self, images_bgr: list[np.ndarray]) -> list[Instances]:
        """:meth:`__call__` on several images in one onnxruntime run (one batch; the model's
        batch dimension must be dynamic for more than one image, as Ultralytics' ``dynamic``
        exports are). Images of different sizes are letterboxed to the largest input."""
        images = [check_image_bgr(im) for im in images_bgr]
        if not images:
            return []
        n = len(images)
        if self.augment:
            images += [np.ascontiguousarray(im[:, ::-1]) for im in images]
        input_hw = self.spec.input_hw
        if self.input_scale is not None:
            # The same scale for every image size: the apples' size in pixels at the input
            # stays what the model was trained on. Each side is rounded up to the 32 px
            # stride, not padded to a square (Ultralytics' rect inference): a 1280x960 view
            # at 0.4 runs at 512x384, a quarter less work than 512x512 for the same boxes.
            input_hw = tuple(max(scaled_side(im.shape[k], self.input_scale) for im in images)
                             for k in (0, 1))
            long_px = self.input_scale * max(max(im.shape[:2]) for im in images)
            if long_px < MIN_USEFUL_INPUT_PX and not self._warned_small:
                self._warned_small = True
                warnings.warn(f"input_scale {self.input_scale:g} runs a {images[0].shape[1]}x"
                              f"{images[0].shape[0]} image at {input_hw[1]}x{input_hw[0]} px: "
                              "apples that small are not found (pick the scale so that an "
                              "apple is 30-60 px at the network)", FruitlocWarning,
                              stacklevel=3)
        boxes = [letterbox(im, input_hw, self.spec.pad_value) for im in images]
        blob = np.concatenate([input_blob(padded, self.spec.pixel_scale) for padded, _ in boxes])
        try:
            outputs = self._session.run(None, {self._input_name: blob})
        except Exception as exc:
            raise ModelError(f"onnxruntime failed on {self.spec.path}: {exc}") from exc
        protos = np.asarray(outputs[self._proto_index])
        output0 = np.asarray(outputs[1 - self._proto_index])
        found = [instances_from_outputs(output0[k:k + 1], protos[k:k + 1], lb, self.spec,
                                        conf=self.conf, iou=self.iou, max_det=self.max_det,
                                        interpolation=self.mask_interpolation,
                                        mask_threshold=self.mask_threshold)
                 for k, (_, lb) in enumerate(boxes)]
        if self.augment:
            found = [merge_mirrored(found[k], mirrored(found[n + k]), iou=MIRROR_MERGE_IOU,
                                    max_det=self.max_det) for k in range(n)]
        return found


# ---------------------------------------------------------------------------------------------
# Ultralytics .pt checkpoints (optional, the `train` extra)


def _import_ultralytics_offline() -> Any:
    """Import ultralytics with downloads, auto-installs and telemetry off (DESIGN.md)."""
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_AUTOINSTALL", "False")
    os.environ.setdefault("YOLO_CONFIG_DIR",
                          str(Path.home() / ".cache" / "fruitloc" / "ultralytics"))
    import ultralytics

    ultralytics.settings.update({"sync": False})
    return ultralytics


class UltralyticsSegmenter:
    """A ``.pt`` YOLO-seg checkpoint run with ultralytics itself: ``image_bgr -> Instances``.

    Same parameters and contract as :class:`YoloOnnxSegmenter` (``providers``, ``threads``,
    ``mask_interpolation`` and ``mask_threshold`` do not apply; ``augment`` runs the mirrored
    image as a second call, since Ultralytics' own ``augment`` is for detection models only).
    Masks are Ultralytics' ``retina_masks`` (at image resolution).
    """

    def __init__(self, model_path: str | os.PathLike, *, conf: float = 0.25, iou: float = 0.5,
                 max_det: int = 100, imgsz: int | tuple[int, int] | None = None,
                 class_names: tuple[str, ...] | list[str] | None = None,
                 input_scale: float | None = None, augment: bool = False) -> None:
        expect(input_scale is None or 0 < input_scale <= 4, "input_scale in (0, 4] or None",
               input_scale)
        expect(isinstance(augment, (bool, np.bool_)), "augment as True or False", repr(augment))
        path = Path(model_path)
        expect(path.is_file(), "an existing model file", f"{str(path)!r} (not found)",
               ModelError)
        ultralytics = _import_ultralytics_offline()
        try:
            self._model = ultralytics.YOLO(str(path), task="segment")
        except Exception as exc:
            raise ModelError(f"ultralytics cannot load {str(path)!r}: {exc}") from exc
        names = class_names if class_names is not None else _names_tuple(self._model.names)
        self.class_names = tuple(names)
        self.conf, self.iou, self.max_det = float(conf), float(iou), int(max_det)
        self.imgsz = DEFAULT_IMGSZ if imgsz is None else imgsz
        self.input_scale, self.augment = input_scale, bool(augment)

    def __call__(self, image_bgr: np.ndarray) -> Instances:
        image_bgr = check_image_bgr(image_bgr)
        found = self._one(image_bgr)
        if not self.augment:
            return found
        return merge_mirrored(found, mirrored(self._one(np.ascontiguousarray(image_bgr[:, ::-1]))),
                              iou=MIRROR_MERGE_IOU, max_det=self.max_det)

    def _one(self, image_bgr: np.ndarray) -> Instances:
        h, w = image_bgr.shape[:2]
        imgsz = self.imgsz if self.input_scale is None else [
            scaled_side(side, self.input_scale) for side in (h, w)]
        result = self._model.predict(image_bgr, conf=self.conf, iou=self.iou,
                                     max_det=self.max_det, imgsz=imgsz, retina_masks=True,
                                     verbose=False)[0]
        if result.masks is None or not len(result.boxes):
            return Instances.empty((h, w), self.class_names)
        boxes = np.clip(result.boxes.xyxy.cpu().numpy().astype(np.float64), 0, [w, h, w, h])
        masks = result.masks.data.cpu().numpy() > MASK_THRESHOLD
        keep = ((boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
                & masks.any(axis=(1, 2)))
        return Instances(boxes[keep], masks[keep], result.boxes.conf.cpu().numpy()[keep],
                         result.boxes.cls.cpu().numpy().astype(np.int64)[keep],
                         self.class_names)


_PARAMS = tuple(inspect.signature(YoloOnnxSegmenter.__init__).parameters)[1:]


def make_yolo_segmenter(**params: Any) -> YoloOnnxSegmenter | UltralyticsSegmenter:
    """A YOLO-seg segmenter from keyword parameters (the registry's ``yolo`` factory).

    Takes the parameters of :class:`YoloOnnxSegmenter` (``model_path`` required). A ``.onnx``
    file runs with onnxruntime; a ``.pt`` file runs with ultralytics when it is installed.

    Raises
    ------
    InputError
        If ``model_path`` is missing or a parameter is unknown.
    ModelError
        If the model cannot be loaded (see :class:`YoloOnnxSegmenter`), or a ``.pt`` file is
        given without ultralytics installed (the message says how to export to ONNX).
    """
    unknown = sorted(set(params) - set(_PARAMS))
    expect(not unknown, f"parameters among {list(_PARAMS)} for the yolo segmenter", unknown)
    expect("model_path" in params, "a model_path parameter (an .onnx file) for the yolo "
           "segmenter", sorted(params))
    path = Path(params.pop("model_path"))
    if path.suffix.lower() == ".pt":
        if importlib.util.find_spec("ultralytics") is None:
            raise ModelError(f"{str(path)!r} is a PyTorch checkpoint and ultralytics is not "
                             f"installed: {EXPORT_HINT}")
        for key in ("providers", "threads", "mask_interpolation", "mask_threshold"):
            params.pop(key, None)
        return UltralyticsSegmenter(path, **params)
    return YoloOnnxSegmenter(path, **params)


__all__ = [
    "Letterbox",
    "MaskInterpolation",
    "ModelSpec",
    "OutputLayout",
    "UltralyticsSegmenter",
    "YoloOnnxSegmenter",
    "instances_from_outputs",
    "letterbox",
    "letterbox_geometry",
    "make_yolo_segmenter",
    "masks_in_image",
    "merge_mirrored",
    "mirrored",
    "nms",
    "select_detections",
]
