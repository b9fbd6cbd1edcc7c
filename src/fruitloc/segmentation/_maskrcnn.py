"""Mask R-CNN (torchvision's, or with paper 002's ResNet-DenseNet backbone) with local
weights: paper 002 s2.3.

Paper 002 segments apples with Mask R-CNN whose RPN uses three anchor scales (16, 64, 128 px)
and three aspect ratios (1:1, 1:2, 2:1). This module runs torchvision's ResNet-50-FPN Mask R-CNN
on a BGR image and returns :class:`~fruitloc.types.Instances`. Nothing downloads: the network
is built with ``weights=None, weights_backbone=None`` and its weights come from a local file,
either

- **your own**: a ``state_dict`` saved with ``torch.save(model.state_dict(), "apple.pth")``
  (or a torchvision-references checkpoint ``{"model": state_dict, ...}``); the number of
  classes is read from the file, and ``class_names`` (default ``("background", "apple",
  "calyx")``) name its class indices; classes named ``apple`` or ``calyx`` become fruitloc's
  labels, any other class is dropped; or
- **COCO-trained**: torchvision's ``maskrcnn_resnet50_fpn_coco`` file (91 classes) copied to
  disk; only the COCO ``apple`` category (id :data:`COCO_APPLE_ID`) is kept, as "apple".

Anchors (:class:`AnchorPreset`): ``default`` is torchvision's (sizes 32, 64, 128, 256, 512 on
the FPN levels P2-P6, ratios 0.5, 1, 2). ``paper002`` is paper 002's. The paper puts its 3
scales x 3 ratios = 9 anchors on one feature map; an FPN has 5 levels and torchvision's RPN head
shares one set of weights over them, so each level takes one size: **16, 32, 64, 128, 256 px on
P2 (stride 4) .. P6**, i.e. the paper's 16, 64 and 128 on P2, P4 and P5, with 32 and 256 filling
the gaps at the same doubling per level as torchvision's default (half its sizes). Ratios (h/w)
are 0.5, 1, 2, the paper's 1:2, 1:1, 2:1. That keeps 3 anchors per location, so the RPN head has
the same shape as with the default anchors and a COCO file still loads (its RPN was trained on
the default sizes, so fine-tune before relying on it).

Backbones (:class:`Backbone`): ``resnet50-fpn`` is torchvision's. ``resnet-densenet`` is paper
002 s2.3.1's hybrid: after each of ResNet-50's four stages (C2-C5) a 3-layer dense block
(each layer BN + ReLU + Conv 3x3 with growth rate k = 4 channels, fed the concatenation of the
stage's output and every earlier layer's) and a transition (a 1x1 convolution); the FPN then
reads the transitions' outputs. Where the paper leaves it open, fruitloc chooses and says so
here: the blocks sit after every stage, so that each FPN level gets the densely reused
features (the paper gives no position); the transition maps back to the stage's own width
(256, 512, 1024, 2048), so the FPN, the heads and their shapes are torchvision's (the paper's
"1x1 convolution with 4k channels" would leave 16 channels for a pyramid of 256: read here as
DenseNet-B's bottleneck width, which a 3-layer block of k = 4 does not need); and the
transition is zero-initialised and added to the stage's output, so that an untrained block
starts as the identity and ResNet weights (a COCO file's) still start the network sensibly.
Paper 002's single class (its classification branch removed) is ``num_classes=2``: background
and apple, whose box score is then the apple's confidence; its 512 x 512 input is
``min_size=max_size=512``.

Input size: torchvision resizes every image so that its short side is 800 px (capped at 1333 px
on the long side), which makes small images about 4x slower on a CPU. A file written by
``fruitloc train --backend maskrcnn`` records the size it was trained at (``imgsz``), and by
default every image is resized as in its training (``min_size = max_size = imgsz``: the long
side to ``imgsz``), as a YOLO file runs at its own input size. For other files ``min_size=None``
(default) runs each image at its own size, only shrunk when it is bigger than that (short side
over 800 or long side over 1333); give ``min_size`` (and ``max_size``) to resize as torchvision
does, or ``input_scale``. Boxes and masks come back at the image's full resolution
(torchvision pastes the 28 x 28 mask probabilities into the box), and masks are thresholded
at :data:`MASK_THRESHOLD`.

torch and torchvision are imported when a segmenter is built, not when fruitloc is: they are
the ``train`` extra (``pip install 'fruitloc[train]'`` or ``make train-venv``).
"""

from __future__ import annotations

import inspect
import os
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fruitloc.errors import InputError, ModelError, expect
from fruitloc.segmentation._color import check_image_bgr
from fruitloc.types import APPLE_LABEL_NAMES, Choice, Instances

TRAIN_HINT = "install the train extra: pip install 'fruitloc[train]' (or make train-venv)"

COCO_NUM_CLASSES: int = 91
"""Class indices of torchvision's COCO detection models (background + 90 category ids)."""
COCO_APPLE_ID: int = 53
"""COCO category id of ``apple`` (torchvision's ``_COCO_CATEGORIES[53]``)."""

DEFAULT_CLASS_NAMES: tuple[str, ...] = ("background", "apple", "calyx")
"""Class index -> name of user weights unless ``class_names`` says otherwise."""

MASK_THRESHOLD: float = 0.5
"""Mask probability above which a pixel belongs to the instance (torchvision's references)."""

TORCHVISION_MIN_SIZE: int = 800
"""torchvision's default short side; ``min_size=None`` never upsamples, shrinks above it."""
TORCHVISION_MAX_SIZE: int = 1333
"""torchvision's default cap on the long side."""
TORCHVISION_PROPOSALS: int = 1000
"""torchvision's RPN proposals per image at inference; the box head's cost grows with them
(1000 proposals are most of a 128 x 96 image's CPU time)."""

_NUM_CLASSES_KEY = "roi_heads.box_predictor.cls_score.weight"


class AnchorPreset(Choice):
    """RPN anchor sizes (px, one per FPN level P2..P6) and aspect ratios (h / w)."""

    DEFAULT = "default"
    """torchvision's: sizes 32, 64, 128, 256, 512; ratios 0.5, 1, 2."""
    PAPER002 = "paper002"
    """Paper 002 s2.3: scales 16, 64, 128 (on P2, P4, P5; 32, 256 fill P3, P6); ratios 1:2,
    1:1, 2:1."""

    @property
    def sizes(self) -> tuple[tuple[int, ...], ...]:
        if self is AnchorPreset.PAPER002:
            return ((16,), (32,), (64,), (128,), (256,))
        return ((32,), (64,), (128,), (256,), (512,))

    @property
    def aspect_ratios(self) -> tuple[tuple[float, ...], ...]:
        return ((0.5, 1.0, 2.0),) * len(self.sizes)


class Backbone(Choice):
    """The feature extractor under the FPN."""

    RESNET50_FPN = "resnet50-fpn"
    """torchvision's ``maskrcnn_resnet50_fpn``."""
    RESNET_DENSENET = "resnet-densenet"
    """Paper 002 s2.3.1: ResNet-50 with a dense block and transition after each stage."""


#: Paper 002 s2.3.1: 3-layer dense blocks, growth rate k = 4.
DENSE_LAYERS = 3
DENSE_GROWTH = 4
#: ResNet-50's stage widths (C2..C5), the FPN's inputs.
RESNET50_STAGE_CHANNELS = (256, 512, 1024, 2048)


def _dense_unit(torch: Any, channels: int) -> Any:
    """A dense block of :data:`DENSE_LAYERS` BN + ReLU + Conv 3x3 layers (growth
    :data:`DENSE_GROWTH`) and its 1x1 transition back to ``channels``, added to the input."""
    nn = torch.nn

    class DenseUnit(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.layers = nn.ModuleList(
                nn.Sequential(nn.BatchNorm2d(channels + i * DENSE_GROWTH), nn.ReLU(inplace=False),
                              nn.Conv2d(channels + i * DENSE_GROWTH, DENSE_GROWTH, 3, padding=1,
                                        bias=False))
                for i in range(DENSE_LAYERS))
            self.transition = nn.Conv2d(channels + DENSE_LAYERS * DENSE_GROWTH, channels, 1)
            nn.init.zeros_(self.transition.weight)
            nn.init.zeros_(self.transition.bias)

        def forward(self, x):
            features = [x]
            for layer in self.layers:
                features.append(layer(torch.cat(features, 1)))
            return x + self.transition(torch.cat(features, 1))

    return DenseUnit()


def _resnet_densenet_fpn(torch: Any) -> Any:
    """ResNet-50 (random weights) with a :func:`_dense_unit` after each stage, under an FPN
    (torchvision's ``BackboneWithFPN``: 256 channels, levels '0'-'3' and 'pool')."""
    from torchvision.models import resnet50
    from torchvision.models.detection.backbone_utils import BackboneWithFPN

    resnet = resnet50(weights=None)
    # The stages keep ResNet's names (layer1-4), the units sit beside them (dense1-4), so that
    # a ResNet or torchvision Mask R-CNN state_dict's tensors load by name.
    parts = [(name, getattr(resnet, name)) for name in ("conv1", "bn1", "relu", "maxpool")]
    for k, channels in enumerate(RESNET50_STAGE_CHANNELS, start=1):
        parts += [(f"layer{k}", getattr(resnet, f"layer{k}")),
                  (f"dense{k}", _dense_unit(torch, channels))]
    body = torch.nn.Sequential(OrderedDict(parts))
    return BackboneWithFPN(body, return_layers={f"dense{k}": str(k - 1) for k in range(1, 5)},
                           in_channels_list=list(RESNET50_STAGE_CHANNELS), out_channels=256)


def _import_torchvision() -> tuple[Any, Any]:
    try:
        import torch
        import torchvision
    except ImportError as exc:
        raise ModelError(f"torch and torchvision are needed for Mask R-CNN: {TRAIN_HINT}") from exc
    return torch, torchvision


def build_maskrcnn(*, num_classes: int, anchors: AnchorPreset | str = AnchorPreset.DEFAULT,
                   min_size: int = TORCHVISION_MIN_SIZE, max_size: int = TORCHVISION_MAX_SIZE,
                   score_threshold: float = 0.05, nms_iou: float = 0.5,
                   max_det: int = 100, max_proposals: int = TORCHVISION_PROPOSALS,
                   backbone: Backbone | str = Backbone.RESNET50_FPN) -> Any:
    """A randomly initialised torchvision Mask R-CNN (nothing downloads).

    Parameters
    ----------
    num_classes : int, including the background (3 for background, apple, calyx; 2 for paper
        002's single class)
    anchors : AnchorPreset or its value (``"default"``, ``"paper002"``)
    backbone : Backbone or its value (``"resnet50-fpn"``, ``"resnet-densenet"``)
    min_size, max_size : int, pixels, torchvision's ``GeneralizedRCNNTransform`` resize
    score_threshold : float, ``box_score_thresh``
    nms_iou : float, ``box_nms_thresh`` (per class)
    max_det : int, ``box_detections_per_img``
    max_proposals : int, RPN proposals kept after NMS at inference (``rpn_post_nms_top_n_test``)

    Returns
    -------
    torch.nn.Module in train mode (call ``.eval()`` for inference), for training or loading.
    """
    preset = AnchorPreset.parse(anchors, "anchors")
    backbone = Backbone.parse(backbone, "backbone")
    expect(int(num_classes) >= 2, "num_classes >= 2 (background and at least one class)",
           num_classes)
    torch, _ = _import_torchvision()
    from torchvision.models.detection import MaskRCNN, maskrcnn_resnet50_fpn
    from torchvision.models.detection.anchor_utils import AnchorGenerator

    generator = AnchorGenerator(sizes=preset.sizes, aspect_ratios=preset.aspect_ratios)
    options = dict(num_classes=int(num_classes), rpn_anchor_generator=generator,
                   min_size=min_size, max_size=max_size, box_score_thresh=float(score_threshold),
                   box_nms_thresh=float(nms_iou), box_detections_per_img=int(max_det),
                   rpn_post_nms_top_n_test=int(max_proposals))
    if backbone is Backbone.RESNET_DENSENET:
        return MaskRCNN(_resnet_densenet_fpn(torch), **options)
    return maskrcnn_resnet50_fpn(weights=None, weights_backbone=None, **options)


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, Any], dict[str, Any]]:
    """The state_dict in a ``.pt``/``.pth`` file (plain, or under ``"model"``/``"state_dict"``)
    and the file's other entries (``fruitloc train --backend maskrcnn`` records ``anchors``
    and ``class_names`` there; empty for a plain state_dict).

    Raises
    ------
    ModelError
        If the file is missing, not a torch file, or holds no Mask R-CNN state_dict.
    """
    path = Path(path)
    expect(path.is_file(), "an existing Mask R-CNN weights file (.pt/.pth state_dict)",
           f"{str(path)!r} ({'a directory' if path.is_dir() else 'not found'})", ModelError)
    torch, _ = _import_torchvision()
    expect(path.stat().st_size > 0, "a torch state_dict file", f"{str(path)!r} (empty file)",
           ModelError)
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # pickle, zip and torch errors alike
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:300]
        raise ModelError(f"expected a torch state_dict file, got {str(path)!r} which torch "
                         f"cannot load: {reason}") from exc
    meta: dict[str, Any] = {}
    if isinstance(obj, dict):
        for key in ("model", "state_dict"):
            if key in obj and isinstance(obj[key], dict):
                meta = {k: v for k, v in obj.items() if k != key}
                obj = obj[key]
                break
    expect(isinstance(obj, dict) and _NUM_CLASSES_KEY in obj,
           f"a Mask R-CNN state_dict (with {_NUM_CLASSES_KEY!r})",
           f"{type(obj).__name__} in {str(path)!r}", ModelError)
    return obj, meta


def load_state_dict(path: str | os.PathLike) -> dict[str, Any]:
    """The state_dict of :func:`load_checkpoint`."""
    return load_checkpoint(path)[0]


class MaskRCNNSegmenter:
    """torchvision Mask R-CNN (either :class:`Backbone`) from a local weights file:
    ``image_bgr -> Instances``.

    Parameters
    ----------
    model_path : path of a ``state_dict`` file (``.pt``/``.pth``): your own weights or
        torchvision's COCO-trained ones
    num_classes : int, including the background; default: read from the file (an explicit
        value must agree with it)
    class_names : class index -> name, one per class; default ``("background", "apple",
        "calyx")``, or COCO's (only ``apple`` kept) for a 91-class file. Classes named like a
        fruitloc label (``"apple"``, ``"calyx"``) are returned, others dropped.
    coco : bool or None, the file is torchvision's COCO model: keep only category 53 (apple).
        None (default): when the file has 91 classes and no ``class_names`` are given.
    anchors : AnchorPreset or its value, ``"default"`` (torchvision's) or ``"paper002"``; None:
        the file's own (``fruitloc train`` records them), else ``"default"``
    backbone : Backbone or its value, ``"resnet50-fpn"`` or ``"resnet-densenet"``; None: the
        file's own (``fruitloc train`` records it), else ``"resnet50-fpn"``
    score_threshold : float in [0, 1], keep detections scoring at least this
    nms_iou : float in [0, 1], per-class NMS IoU of the box head
    max_det : int, most detections per image
    max_proposals : int, RPN proposals per image (torchvision's 1000); fewer is faster, and
        ample for a few dozen apples
    min_size, max_size : int, pixels; None (default): as the file was trained (its ``imgsz``,
        for both) or, for a file that does not record it, each image at its own size, shrunk
        only past torchvision's 800 / 1333 (see the module docstring)
    input_scale : float in (0, 4] or None; given, every image is resized by this fraction
        (``min_size`` and ``max_size`` unused), as the YOLO segmenter's ``input_scale``: a
        model trained on 640 px tiles at ``imgsz`` 416 sees its training scale at 0.65
    device : str, torch device (``"cpu"``, ``"cuda"``)

    I/O contract: ``__call__(image_bgr)`` takes a uint8 BGR (H, W, 3) image (converted to RGB
    in [0, 1]; the model normalises with ImageNet mean/std) and returns :class:`Instances`
    with ``label_names == ("apple", "calyx")``: boxes in image pixels (clipped), full-resolution
    masks (probability > 0.5), scores in [0, 1], highest first. Detections of other classes,
    with no box area or with an empty mask are dropped.

    Raises
    ------
    ModelError
        If torch/torchvision are missing, the file is missing or not a matching state_dict.
    InputError
        If a parameter is out of range or the class names do not fit the classes.
    """

    def __init__(self, model_path: str | os.PathLike, *, num_classes: int | None = None,
                 class_names: Sequence[str] | None = None, coco: bool | None = None,
                 anchors: AnchorPreset | str | None = None,
                 backbone: Backbone | str | None = None, score_threshold: float = 0.5, nms_iou: float = 0.5, max_det: int = 100,
                 max_proposals: int = TORCHVISION_PROPOSALS, min_size: int | None = None,
                 max_size: int | None = None, input_scale: float | None = None,
                 device: str = "cpu") -> None:
        expect(0.0 <= score_threshold <= 1.0, "score_threshold in [0, 1]", score_threshold)
        expect(0.0 <= nms_iou <= 1.0, "nms_iou in [0, 1]", nms_iou)
        expect(int(max_det) >= 1, "max_det >= 1", max_det)
        expect(int(max_proposals) >= 1, "max_proposals >= 1", max_proposals)
        expect(min_size is None or int(min_size) >= 1, "min_size >= 1 or None", min_size)
        expect(max_size is None or int(max_size) >= 1, "max_size >= 1 or None", max_size)
        expect(input_scale is None or (isinstance(input_scale, (int, float))
                                       and 0 < input_scale <= 4),
               "input_scale in (0, 4] or None", input_scale)
        state, meta = load_checkpoint(model_path)
        if anchors is None:
            anchors = meta.get("anchors", AnchorPreset.DEFAULT.value)
        if backbone is None:
            backbone = meta.get("backbone", Backbone.RESNET50_FPN.value)
        file_classes = int(state[_NUM_CLASSES_KEY].shape[0])
        expect(num_classes is None or int(num_classes) == file_classes,
               f"num_classes matching the {file_classes} classes in {str(model_path)!r}",
               num_classes, ModelError)
        if class_names is None and "class_names" in meta:
            class_names = tuple(meta["class_names"])
        if coco is None:
            coco = class_names is None and file_classes == COCO_NUM_CLASSES
        if coco:
            expect(file_classes == COCO_NUM_CLASSES, f"{COCO_NUM_CLASSES} classes in a COCO "
                   "model file", f"{file_classes} in {str(model_path)!r}", ModelError)
            names = tuple("apple" if k == COCO_APPLE_ID else f"coco-{k}"
                          for k in range(COCO_NUM_CLASSES))
        else:
            names = tuple(DEFAULT_CLASS_NAMES if class_names is None else class_names)
            expect(len(names) == file_classes, f"{file_classes} class names (one per class in "
                   f"{str(model_path)!r}, background first)", list(names))
        self.model_path = Path(model_path)
        self.class_names = names
        # model class index -> fruitloc label index, -1 where dropped
        self._label_of_class = np.array(
            [APPLE_LABEL_NAMES.index(n) if n in APPLE_LABEL_NAMES else -1 for n in names])
        if min_size is None and max_size is None and input_scale is None and "imgsz" in meta:
            min_size = max_size = meta["imgsz"]  # the size it was trained at
            expect(isinstance(min_size, int) and min_size >= 1,
                   f"a recorded imgsz >= 1 in {str(model_path)!r}", min_size, ModelError)
        self.min_size = None if min_size is None else int(min_size)
        self.max_size = TORCHVISION_MAX_SIZE if max_size is None else int(max_size)
        self.input_scale = None if input_scale is None else float(input_scale)
        torch, _ = _import_torchvision()
        # Built on the meta device (no random init, no memory) and given the file's tensors.
        with torch.device("meta"):
            model = build_maskrcnn(num_classes=file_classes, anchors=anchors,
                                   min_size=self.min_size or TORCHVISION_MIN_SIZE,
                                   max_size=self.max_size, score_threshold=score_threshold,
                                   nms_iou=nms_iou, max_det=max_det, max_proposals=max_proposals,
                                   backbone=backbone)
        # torchvision's COCO file comes from a FrozenBatchNorm2d model, which has no
        # num_batches_tracked; the BatchNorm2d built here (weights_backbone=None) needs one
        # (unused in eval mode).
        for key in model.state_dict():
            if key.endswith(".num_batches_tracked") and key not in state:
                state[key] = torch.tensor(0, dtype=torch.long)
        try:
            model.load_state_dict(state, strict=True, assign=True)
        except RuntimeError as exc:
            raise ModelError(f"expected a state_dict of a {Backbone(backbone).value} Mask "
                             f"R-CNN with {file_classes} classes and "
                             f"{AnchorPreset(anchors).value!r} anchors, got {str(model_path)!r}: "
                             f"{str(exc).strip().splitlines()[0][:300]}") from exc
        self.anchors = AnchorPreset(anchors)
        self.backbone = Backbone(backbone)
        self.device = torch.device(device)
        self.model = model.eval().to(self.device)
        self._torch = torch

    def __repr__(self) -> str:
        return (f"MaskRCNNSegmenter({str(self.model_path)!r}, class_names={self.class_names[:4]}"
                f"{'...' if len(self.class_names) > 4 else ''}, anchors={self.anchors.value!r}, "
                f"backbone={self.backbone.value!r}, "
                f"min_size={self.min_size}, max_size={self.max_size}, "
                f"input_scale={self.input_scale})")

    def _set_input_size(self, image_hw: tuple[int, int]) -> None:
        transform = self.model.transform
        short, long = min(image_hw), max(image_hw)
        if self.input_scale is not None:
            transform.min_size, transform.max_size = ((short * self.input_scale,),
                                                      long * self.input_scale)
            return
        if self.min_size is not None:
            transform.min_size, transform.max_size = (self.min_size,), self.max_size
            return
        scale = min(1.0, TORCHVISION_MIN_SIZE / short, self.max_size / long)
        # torchvision scales by min(min_size / short, max_size / long): both are `scale` here
        transform.min_size, transform.max_size = (short * scale,), long * scale

    def __call__(self, image_bgr: np.ndarray) -> Instances:
        image_bgr = check_image_bgr(image_bgr)
        h, w = image_bgr.shape[:2]
        torch = self._torch
        rgb = np.ascontiguousarray(image_bgr[..., ::-1].transpose(2, 0, 1))
        tensor = torch.from_numpy(rgb).to(self.device, torch.float32).div_(255.0)
        self._set_input_size((h, w))
        try:
            with torch.inference_mode():
                out = self.model([tensor])[0]
        except RuntimeError as exc:
            raise ModelError(f"Mask R-CNN failed on an image of shape {image_bgr.shape}: "
                             f"{str(exc).strip().splitlines()[0][:300]}") from exc
        classes = out["labels"].cpu().numpy().astype(np.int64)
        labels = self._label_of_class[classes]  # torchvision's labels are in [1, classes)
        boxes = np.clip(out["boxes"].cpu().numpy().astype(np.float64), 0.0, [w, h, w, h])
        masks = (out["masks"][:, 0] > MASK_THRESHOLD).cpu().numpy().reshape(-1, h, w)
        scores = out["scores"].cpu().numpy().astype(np.float64)
        keep = ((labels >= 0) & (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
                & masks.any(axis=(1, 2)))
        return Instances(boxes[keep], masks[keep], scores[keep], labels[keep], APPLE_LABEL_NAMES)


_PARAMS = tuple(inspect.signature(MaskRCNNSegmenter.__init__).parameters)[1:]


def make_maskrcnn_segmenter(**params: Any) -> MaskRCNNSegmenter:
    """A :class:`MaskRCNNSegmenter` from keyword parameters (the registry's ``maskrcnn``).

    Takes the parameters of :class:`MaskRCNNSegmenter`; ``model_path`` is required (the spec
    ``maskrcnn:weights.pth`` gives it).

    Raises
    ------
    InputError
        If ``model_path`` is missing or a parameter is unknown.
    ModelError
        See :class:`MaskRCNNSegmenter`.
    """
    unknown = sorted(set(params) - set(_PARAMS))
    expect(not unknown, f"parameters among {list(_PARAMS)} for the maskrcnn segmenter", unknown)
    if "model_path" not in params:
        raise InputError("expected a model_path parameter (a .pth state_dict; spec "
                         f"'maskrcnn:PATH') for the maskrcnn segmenter, got {sorted(params)}")
    return MaskRCNNSegmenter(params.pop("model_path"), **params)


__all__ = ["AnchorPreset", "Backbone", "COCO_APPLE_ID", "DEFAULT_CLASS_NAMES", "MASK_THRESHOLD",
           "MaskRCNNSegmenter", "build_maskrcnn", "load_checkpoint", "load_state_dict",
           "make_maskrcnn_segmenter"]
