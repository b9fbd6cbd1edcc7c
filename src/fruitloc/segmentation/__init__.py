"""Segmentation: image -> :class:`~fruitloc.types.Instances`, and a registry of segmenters.

A *segmenter* is any callable ``(image_bgr) -> Instances`` taking a BGR ``uint8`` image of
shape (H, W, 3). Build one by name with :func:`make_segmenter`:

======================  ==========================================================
name                    rule (then :func:`split_instances`)
======================  ==========================================================
``color`` (default)     :func:`hsv_window_mask`, tuned on applebbch81 train
``hue``                 :func:`hue_mask`, paper 001 s2.3
``otsu-r``              :func:`otsu_r_mask`, paper 001 s2.3
``otsu-a``              :func:`otsu_a_mask`, paper 001 s2.3
``chromatic``           :func:`chromatic_mask`, paper 001 Eqs. 2, 3
``kmeans``              :func:`~._kmeans.kmeans_mask`, paper 003's enhanced K-means and
                        its colour + texture + shape score (Eq. 4), training-free at run
                        time (:mod:`._kmeans`)
``kmeans+refine``       ``kmeans``'s apples, each outline redrawn by GrabCut as
                        ``yolo+refine`` does (:mod:`._refine`): training-free, no
                        fixed colour window
``yolo``                YOLO-seg with onnxruntime (:mod:`._yolo_onnx`), the shipped
                        model or ``yolo:PATH.onnx`` (onnxruntime, a core dependency)
``boxes+color``         any detector's boxes (``detector="yolo"``), then a colour rule
                        inside each box (``rule="chromatic"``), paper 001 s2.2-2.3
                        (:mod:`._boxes_color`); ``boxes+color:PATH.onnx``
``yolo+color``          ``boxes+color`` with the ``color`` rule in each box and masks
                        nested in a larger one dropped; ``yolo+color:PATH.onnx``
``yolo+refine``         the YOLO model's apples, each outline redrawn at full
                        resolution by GrabCut from its own mask (:mod:`._refine`;
                        ``method="ring"``: per-apple colour histograms);
                        ``yolo+refine:PATH.onnx``
``maskrcnn``            torchvision Mask R-CNN, ``maskrcnn:WEIGHTS.pth`` (own or COCO
                        state_dict; :mod:`._maskrcnn`, ``pip install 'fruitloc[train]'``)
======================  ==========================================================

>>> seg = make_segmenter("chromatic", min_area_px=50)
>>> len(seg(np.zeros((32, 32, 3), np.uint8)))
0
"""

from __future__ import annotations

import functools
import inspect
from pathlib import Path
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fruitloc import _names
from fruitloc.errors import InputError, ModelError, expect
from fruitloc.segmentation._color import (
    check_image_bgr,
    chromatic_mask,
    hsv_window_mask,
    hue_mask,
    otsu_a_mask,
    otsu_r_mask,
    otsu_threshold,
)
from fruitloc.segmentation._instances import clean_mask, split_instances, split_instances_scaled
from fruitloc.segmentation._kmeans import kmeans_mask
from fruitloc.types import Instances

Segmenter = Callable[[np.ndarray], Instances]
"""A callable ``(image_bgr: ndarray (H, W, 3) uint8 BGR) -> Instances``."""

DEFAULT_SEGMENTER: str = _names.DEFAULT_SEGMENTER
# Cleaning and splitting run at this long side at most (the 640 px applebbch81 tiles the split
# parameters were tuned on); edges stay at full resolution. 4x faster on 1280x960 pairs.
WORK_SIDE_PX: int = 640

# Keyword parameters of split_instances; every rule uses its defaults unless overridden.
_SPLIT_PARAMS = tuple(inspect.signature(split_instances).parameters)[1:]


@dataclass(frozen=True)
class MaskSegmenter:
    """A per-pixel rule followed by :func:`split_instances`.

    Attributes
    ----------
    rule : callable ``(image_bgr, **rule_params) -> bool mask (H, W)``
    rule_params : dict, keyword arguments of ``rule``
    split_params : dict, keyword arguments of :func:`split_instances`
    work_scale : clean and split at this scale, edges at full resolution
        (:func:`split_instances_scaled`); 1 works at full resolution; None (default) works at
        ``WORK_SIDE_PX`` on the long side, the size of the tiles the parameters were tuned on
    """

    rule: Callable[..., np.ndarray]
    rule_params: dict[str, Any] = field(default_factory=dict)
    split_params: dict[str, Any] = field(default_factory=dict)
    work_scale: float | None = None

    def mask(self, image_bgr: np.ndarray) -> np.ndarray:
        """The rule's raw bool (H, W) mask, before cleaning and splitting.

        The rule validates the image (:func:`check_image_bgr`), once.
        """
        return self.rule(image_bgr, **self.rule_params)

    def __call__(self, image_bgr: np.ndarray) -> Instances:
        mask = self.mask(image_bgr)
        scale = self.work_scale or min(1.0, WORK_SIDE_PX / max(mask.shape))
        return split_instances_scaled(mask, scale, **self.split_params)


def _factory(rule: Callable[..., np.ndarray]) -> Callable[..., MaskSegmenter]:
    rule_names = [p.name for p in inspect.signature(rule).parameters.values()
                  if p.kind is inspect.Parameter.KEYWORD_ONLY]

    def make(**params: Any) -> MaskSegmenter:
        work_scale = params.pop("work_scale", None)
        unknown = sorted(set(params) - set(rule_names) - set(_SPLIT_PARAMS))
        if unknown:
            raise InputError(f"expected parameters among "
                             f"{sorted(rule_names + list(_SPLIT_PARAMS) + ['work_scale'])}"
                             f" for {rule.__name__}, got {unknown}")
        return MaskSegmenter(rule, {k: v for k, v in params.items() if k in rule_names},
                             {k: v for k, v in params.items() if k in _SPLIT_PARAMS}, work_scale)

    make.__doc__ = f"A :class:`MaskSegmenter` running :func:`{rule.__name__}`."
    return make


#: The model shipped inside the package (see README's model card); absent in a source tree
#: where it has not been trained yet.
DEFAULT_YOLO_MODEL = Path(__file__).resolve().parent.parent / "models" / "apple_yolo11n_seg.onnx"
# Its scale on photos: 512 px inputs for 640 px tiles (trained at 416; chosen on 100 train.txt
# tiles of each real set against 0.65 and 1.0: docs/tuning.md).
DEFAULT_YOLO_INPUT_SCALE = 0.8
# And the mirrored second pass (YoloOnnxSegmenter's augment; chosen on the same tiles, box AP50
# at the operating threshold: docs/tuning.md). Camera frames keep one pass for their time.
DEFAULT_YOLO_AUGMENT = True
#: The shipped calyx stage (:mod:`._calyx`), run on 128 px crops of the apples the shipped
#: model finds (src/fruitloc/train/yolo_calyx_crops.yaml).
DEFAULT_CALYX_MODEL = DEFAULT_YOLO_MODEL.with_name("calyx_crop128_yolo11n_seg.onnx")
DEFAULT_CALYX_CROP_PX = 128
# Its score threshold, chosen on rendered development views, seed 2000 (docs/tuning.md).
DEFAULT_CALYX_CONF = 0.1
# Its mask probability threshold, chosen on the same views (docs/tuning.md).
DEFAULT_CALYX_MASK_THRESHOLD = 0.6
_UNSET: Any = object()


def _yolo(*, calyx_model_path: Any = _UNSET, calyx_crop_px: int = DEFAULT_CALYX_CROP_PX,
          calyx_conf: float = DEFAULT_CALYX_CONF,
          calyx_mask_threshold: float = DEFAULT_CALYX_MASK_THRESHOLD, **params: Any) -> Segmenter:
    """YOLO-seg (:mod:`._yolo_onnx`), the shipped model unless ``model_path`` is given.

    ``calyx_model_path``: a calyx model run on each apple's crop (:mod:`._calyx`) of
    ``calyx_crop_px`` pixels, keeping calyxes scoring above ``calyx_conf``, their masks where
    the calyx model's mask probability is above ``calyx_mask_threshold``; by default the
    shipped one with the shipped apple model and none with a user's model; None turns it off.
    """
    from fruitloc.segmentation._yolo_onnx import make_yolo_segmenter

    shipped = "model_path" not in params
    if shipped:
        if not DEFAULT_YOLO_MODEL.is_file():
            raise ModelError(f"expected the shipped model at {DEFAULT_YOLO_MODEL}, got no file; "
                             "give your own as --segmenter yolo:PATH.onnx")
        # Photos at their scale, mirrored too; rgbd_segmenter and stereo_segmenter pass their own.
        params = {"model_path": DEFAULT_YOLO_MODEL, "input_scale": DEFAULT_YOLO_INPUT_SCALE,
                  "augment": DEFAULT_YOLO_AUGMENT, **params}
    if calyx_model_path is _UNSET:
        calyx_model_path = DEFAULT_CALYX_MODEL if shipped and DEFAULT_CALYX_MODEL.is_file() else None
    apples = make_yolo_segmenter(**params)
    if calyx_model_path is None:
        return apples
    from fruitloc.segmentation._calyx import CalyxCropSegmenter

    calyx = make_yolo_segmenter(model_path=calyx_model_path, imgsz=calyx_crop_px,
                                conf=calyx_conf, mask_threshold=calyx_mask_threshold,
                                threads=params.get("threads"))
    return CalyxCropSegmenter(apples, calyx, crop_px=calyx_crop_px)


def shipped_calyx_stage(apples: Callable[[np.ndarray], Instances]) -> Segmenter | None:
    """The shipped calyx stage (:class:`._calyx.CalyxCropSegmenter`) around ``apples``, a
    callable giving the apples of an image; None when the calyx model is not shipped. The
    stereo pose (:mod:`fruitloc.pipeline._pose`) gives it the apples it has located."""
    if not DEFAULT_CALYX_MODEL.is_file():
        return None
    from fruitloc.segmentation._calyx import CalyxCropSegmenter

    return CalyxCropSegmenter(apples, _shipped_calyx_model(), crop_px=DEFAULT_CALYX_CROP_PX)


@functools.lru_cache(maxsize=1)
def _shipped_calyx_model() -> Segmenter:
    """The shipped calyx model, loaded once (a locator per picking trial, say, shares it)."""
    from fruitloc.segmentation._yolo_onnx import make_yolo_segmenter

    return make_yolo_segmenter(model_path=DEFAULT_CALYX_MODEL, imgsz=DEFAULT_CALYX_CROP_PX,
                               conf=DEFAULT_CALYX_CONF,
                               mask_threshold=DEFAULT_CALYX_MASK_THRESHOLD)


def apple_segmenter(name: str, **params: Any) -> Segmenter:
    """:func:`make_segmenter` for stages that use apples only (stereo, ``boxes+color``'s
    detector): the ``yolo`` entry without its calyx stage, unless ``params`` ask for one."""
    base = name.partition(":")[0]
    if base in ("yolo", "yolo+refine") and _yolo_params(base, params) is not None:
        params = _on_yolo(base, params, {"calyx_model_path": None}, keep_given=True)
    return make_segmenter(name, **params)


#: The shipped apple model's input scale on stereo views (1280x960, fx 1000-1400 px, apples
#: 0.5-1.5 m away: 50-220 px across), so that their apples reach the network at about the size
#: it was trained on (30-90 px tiles at 0.65); chosen on the stereo development set against
#: 0.65 / 0.5 / 0.33 / 0.27 (docs/tuning.md). Another camera or range: pass ``input_scale``.
STEREO_INPUT_SCALE = 0.4
#: Its input scale on RGB-D colour frames (640x480, fx about 600 px, apples 0.4-1.2 m away:
#: 40-200 px across); chosen on the RGB-D development frames (seeds 1, 2) against 0.8
#: (docs/tuning.md).
RGBD_INPUT_SCALE = 0.65
#: The detector-based entries whose detector is the shipped model unless told otherwise.
_SHIPPED_DETECTOR_ENTRIES = ("yolo+refine", "yolo+color", "boxes+color")


def _yolo_params(base: str, params: dict[str, Any]) -> dict[str, Any] | None:
    """The keyword parameters of the YOLO model that entry ``base`` runs: ``params`` for
    ``yolo``, their ``detector_params`` for a detector-based entry whose detector is the YOLO
    model; None for an entry that runs none."""
    if base == "yolo":
        return params
    if base in _SHIPPED_DETECTOR_ENTRIES and params.get("detector", "yolo") == "yolo":
        return params.get("detector_params") or {}
    return None


def _on_yolo(base: str, params: dict[str, Any], values: dict[str, Any], *,
             keep_given: bool = False) -> dict[str, Any]:
    """``params`` with ``values`` among the YOLO model's parameters (:func:`_yolo_params`:
    ``base`` must run one); ``keep_given``: a value already there wins."""
    inner = _yolo_params(base, params)
    merged = {**values, **inner} if keep_given else {**inner, **values}
    return merged if base == "yolo" else {**params, "detector_params": merged}


def _set_on_yolo(name: str, params: dict[str, Any], what: str, values: dict[str, Any]
                 ) -> dict[str, Any]:
    """:func:`_on_yolo` for a caller's option (``what``), refused for an entry ``name`` that
    runs no YOLO model."""
    base = name.partition(":")[0]
    expect(_yolo_params(base, params) is not None, f"{what} with a segmenter that runs a YOLO "
           f"model (yolo, {', '.join(_SHIPPED_DETECTOR_ENTRIES)})", repr(name))
    return _on_yolo(base, params, values)


def with_input_scale(name: str, input_scale: float | None, params: dict[str, Any]
                     ) -> dict[str, Any]:
    """``params`` with the YOLO model of entry ``name`` (the shipped one or a model file), or
    its Mask R-CNN, run at ``input_scale`` (a fraction of each image's size; None: ``params``
    as they are).

    Raises
    ------
    InputError
        For a scale outside (0, 4], or an entry that runs no YOLO model or Mask R-CNN (the
        colour rules, ``kmeans``: their input size is their own).
    """
    if input_scale is None:
        return params
    expect(isinstance(input_scale, (int, float)) and 0 < input_scale <= 4,
           "an input scale in (0, 4]", input_scale)
    base = name.partition(":")[0]
    if base == "maskrcnn":  # MaskRCNNSegmenter's own input_scale
        return {**params, "input_scale": float(input_scale)}
    expect(_yolo_params(base, params) is not None, "an input scale with a segmenter that runs "
           f"a YOLO model (yolo, {', '.join(_SHIPPED_DETECTOR_ENTRIES)}) or maskrcnn:WEIGHTS",
           repr(name))
    return _on_yolo(base, params, {"input_scale": float(input_scale)})


def with_augment(name: str, augment: bool | None, params: dict[str, Any]) -> dict[str, Any]:
    """``params`` with the YOLO model of entry ``name`` run with (True) or without (False)
    its mirrored second pass (:class:`~._yolo_onnx.YoloOnnxSegmenter`'s ``augment``; None:
    ``params`` as they are, the shipped model's photo default :data:`DEFAULT_YOLO_AUGMENT`).

    Raises
    ------
    InputError
        For ``augment=True`` with an entry that runs no YOLO model (False leaves such an
        entry as it is: it has no second pass to switch off).
    """
    if augment is None or (not augment and _yolo_params(name.partition(":")[0], params) is None):
        return params
    return _set_on_yolo(name, params, "augment", {"augment": bool(augment)})


def _on_frames(name: str, input_scale: float, params: dict[str, Any]) -> dict[str, Any]:
    """``params`` for camera frames: where ``name`` runs the shipped YOLO model (no model
    file, no other detector), its ``input_scale`` unless one is given, and one pass (no
    ``augment``, which photos have) unless asked for."""
    base, _, model = name.partition(":")
    inner = _yolo_params(base, params)
    if model or inner is None or "model_path" in params or "model_path" in inner:
        return params
    if inner.get("input_scale") is None:
        params = with_input_scale(name, input_scale, params)
    return _on_yolo(base, params, {"augment": False}, keep_given=True)


def stereo_segmenter(name: str, *, threads: int | None = None,
                     input_scale: float | None = None, **params: Any) -> Segmenter:
    """:func:`apple_segmenter` for rectified stereo views (:mod:`fruitloc.pipeline`): the
    YOLO model runs at ``input_scale`` (:func:`with_input_scale`), the shipped one at
    :data:`STEREO_INPUT_SCALE` when none is given and in one pass unless ``augment=True`` is.
    ``threads`` caps the onnxruntime threads
    of the YOLO model an entry runs (None: one per core; the pipeline segments its two views
    side by side on half the cores each: docs/tuning.md, *Speed*); entries without one ignore
    it."""
    base = name.partition(":")[0]
    params = _on_frames(name, STEREO_INPUT_SCALE, with_input_scale(name, input_scale, params))
    if threads is not None and _yolo_params(base, params) is not None:
        params = _on_yolo(base, params, {"threads": threads}, keep_given=True)
    return apple_segmenter(name, **params)


def rgbd_segmenter(name: str = DEFAULT_SEGMENTER, *, input_scale: float | None = None,
                   **params: Any) -> Segmenter:
    """:func:`make_segmenter` for RGB-D colour frames (:mod:`fruitloc.rgbd`): the YOLO model
    runs at ``input_scale`` (:func:`with_input_scale`), the shipped one at
    :data:`RGBD_INPUT_SCALE` when none is given and in one pass unless ``augment=True`` is."""
    params = with_input_scale(name, input_scale, params)
    return make_segmenter(name, **_on_frames(name, RGBD_INPUT_SCALE, params))


#: The box detector of the registry's detector-based segmenters (the shipped YOLO model).
DEFAULT_DETECTOR: str = "yolo"


def _with_detector(params: dict[str, Any], known: tuple[str, ...], what: str,
                   calyx: bool = False) -> dict[str, Any]:
    """``params`` with ``detector`` (a registry name, default :data:`DEFAULT_DETECTOR`, or a
    callable ``(image_bgr) -> Instances`` used as is), ``detector_params`` (keyword parameters
    of a named detector) and ``model_path`` (the detector's model file, as in
    ``boxes+color:model.onnx``) replaced by the detector callable. ``calyx`` keeps the
    ``yolo`` detector's calyx stage."""
    params = dict(params)
    allowed = ("detector", "detector_params", "model_path", *known)
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise InputError(f"expected parameters among {list(allowed)} for the {what} "
                         f"segmenter, got {unknown}")
    detector = params.pop("detector", DEFAULT_DETECTOR)
    detector_params = dict(params.pop("detector_params", None) or {})
    if "model_path" in params:
        if "model_path" in detector_params or (isinstance(detector, str) and ":" in detector):
            raise InputError(f"expected one model file (in the spec, detector or "
                             f"detector_params), got {params['model_path']!r} and another")
        detector_params["model_path"] = params.pop("model_path")
    if isinstance(detector, str):
        build = make_segmenter if calyx else apple_segmenter
        detector = build(detector, **detector_params)
    elif detector_params:
        raise InputError(f"expected no detector parameters with a callable detector, got "
                         f"{sorted(detector_params)}")
    elif not callable(detector):
        raise InputError(f"expected a detector name or callable, got {type(detector).__name__}")
    return {"detector": detector, **params}


# The factories' names differ from their modules': importing ``._boxes_color`` rebinds the
# package attribute of that name to the module.
def _make_boxes_color(**params: Any) -> Segmenter:
    """Boxes of a detector, colour inside each box (:mod:`._boxes_color`): ``detector``
    (default ``"yolo"``), ``detector_params``, ``model_path``, and
    :class:`~._boxes_color.BoxesColorSegmenter`'s ``rule``, ``rule_params``,
    ``min_fraction``, ``nested_fraction``."""
    from fruitloc.segmentation._boxes_color import PARAMS, BoxesColorSegmenter

    return BoxesColorSegmenter(**_with_detector(params, PARAMS, "boxes+color"))


#: ``yolo+color``'s ``nested_fraction``, chosen on the stereo development set, seed 1
#: (docs/tuning.md).
YOLO_COLOR_NESTED_FRACTION = 0.8


def _yolo_color(**params: Any) -> Segmenter:
    """``boxes+color`` with fruitloc's ``color`` rule in each box instead of the paper's
    chromatic one, and masks nested in a larger one dropped: the detector's boxes, masks with
    pixel-exact edges for the stereo fits (README, *Localization accuracy*)."""
    return _make_boxes_color(**{"rule": "color", "nested_fraction": YOLO_COLOR_NESTED_FRACTION,
                                **params})


def _make_refined(**params: Any) -> Segmenter:
    """A detector's instances, apple outlines refined at full resolution (:mod:`._refine`):
    ``detector`` (default ``"yolo"`` with its calyx stage), ``detector_params``,
    ``model_path``, ``method`` (``grabcut``, the default, or ``ring``)."""
    from fruitloc.segmentation._refine import RefinedSegmenter

    return RefinedSegmenter(**_with_detector(params, ("method", "max_side_px"), "yolo+refine",
                                             calyx=True))


def _make_kmeans_refined(**params: Any) -> Segmenter:
    """``yolo+refine`` with paper 003's K-means as the detector (its regions' edges stop
    inside the apples, where shading splits them: docs/tuning.md, *K-means*); the same
    parameters, ``detector`` defaulting to ``"kmeans"``."""
    return _make_refined(**{"detector": "kmeans", **params})


def _make_maskrcnn(**params: Any) -> Segmenter:
    """torchvision Mask R-CNN from a local state_dict (:mod:`._maskrcnn`)."""
    from fruitloc.segmentation._maskrcnn import make_maskrcnn_segmenter

    return make_maskrcnn_segmenter(**params)


SEGMENTERS: dict[str, Callable[..., Segmenter]] = {
    "color": _factory(hsv_window_mask),
    "hue": _factory(hue_mask),
    "otsu-r": _factory(otsu_r_mask),
    "otsu-a": _factory(otsu_a_mask),
    "chromatic": _factory(chromatic_mask),
    "kmeans": _factory(kmeans_mask),
    "kmeans+refine": _make_kmeans_refined,
    "yolo": _yolo,
    "boxes+color": _make_boxes_color,
    "yolo+color": _yolo_color,
    "yolo+refine": _make_refined,
    "maskrcnn": _make_maskrcnn,
}
"""Segmenter name -> factory taking keyword parameters (the rule's and split_instances')."""


def make_segmenter(name: str = DEFAULT_SEGMENTER, **params: Any) -> Segmenter:
    """The segmenter registered as ``name``, built with keyword ``params``.

    ``name`` may carry a model file after a colon, ``"yolo:weights/apple.onnx"``, which is
    the same as ``make_segmenter("yolo", model_path="weights/apple.onnx")``; this is how the
    CLI's ``--segmenter`` takes a user's own model.

    Raises
    ------
    InputError
        If ``name`` is not registered (the message lists the valid names) or a parameter is
        not one the segmenter takes.
    """
    name, _, model_path = name.partition(":")
    if model_path:
        params["model_path"] = model_path
    if name not in SEGMENTERS:
        raise InputError(f"expected a segmenter name among {sorted(SEGMENTERS)}, got {name!r}")
    return SEGMENTERS[name](**params)


__all__ = [
    "DEFAULT_CALYX_MODEL",
    "DEFAULT_DETECTOR",
    "DEFAULT_SEGMENTER",
    "DEFAULT_YOLO_AUGMENT",
    "DEFAULT_YOLO_INPUT_SCALE",
    "DEFAULT_YOLO_MODEL",
    "RGBD_INPUT_SCALE",
    "STEREO_INPUT_SCALE",
    "MaskSegmenter",
    "SEGMENTERS",
    "Segmenter",
    "apple_segmenter",
    "rgbd_segmenter",
    "check_image_bgr",
    "chromatic_mask",
    "clean_mask",
    "hsv_window_mask",
    "hue_mask",
    "kmeans_mask",
    "make_segmenter",
    "otsu_a_mask",
    "otsu_r_mask",
    "otsu_threshold",
    "split_instances",
    "split_instances_scaled",
    "stereo_segmenter",
    "with_augment",
    "with_input_scale",
]
