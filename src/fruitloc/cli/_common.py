"""What the command modules share: argument types, the shared stereo options, report output.

Light on purpose (no NumPy, OpenCV or numba at import): ``fruitloc --help`` and ``--version``
build every parser, so the parsers take their choices from :mod:`fruitloc._names`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fruitloc import _names
from fruitloc.errors import InputError, expect

EXIT_BAD_INPUT = 2
DEFAULT_SEGMENTER = _names.DEFAULT_SEGMENTER
SEGMENTER_HELP = (f"segmentation backend: {', '.join(_names.SEGMENTER_NAMES)}; yolo:MODEL.onnx, "
                  "yolo+refine:MODEL.onnx or maskrcnn:WEIGHTS.pth for your own model (default "
                  f"{DEFAULT_SEGMENTER})")
CONF_HELP = ("learned segmenters keep detections scoring above C (default: their operating "
             "threshold, 0.25 for the YOLO models)")
INPUT_SCALE_HELP = ("the segmenter's YOLO model (or Mask R-CNN) runs each image resized by "
                    "this fraction; pick it so that an apple is 30-60 px at the network "
                    "(default: the shipped model's scale for this kind of image, a model "
                    "file's own input size)")
AUGMENT_HELP = ("the segmenter's YOLO model also runs each image mirrored left to right and "
                "merges the two passes (test-time augmentation, flips only): more apples found "
                "for twice the model's time (default: on with the shipped model, off with a "
                "model file)")
DEFAULT_POINTS = _names.DEFAULT_POINTS
DEFAULT_MIN_DEPTH_M = _names.DEFAULT_MIN_DEPTH_M


def size_wh(text: str, form: str = "WIDTHxHEIGHT such as 1280x960") -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {form}, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive size, got {text!r}")
    return w, h


def board_size(text: str) -> tuple[int, int]:
    """``COLSxROWS`` of a calibration board."""
    return size_wh(text, "COLSxROWS such as 9x6")



def segmenter_name(text: str) -> str:
    """``NAME`` or ``NAME:MODEL_FILE`` with NAME registered (argparse ``type``)."""
    if text.partition(":")[0] not in _names.SEGMENTER_NAMES:
        raise argparse.ArgumentTypeError(f"expected one of {sorted(_names.SEGMENTER_NAMES)} "
                                         f"(yolo may be yolo:MODEL.onnx), got {text!r}")
    return text


#: ``--min-depth`` above this is a unit mistake: apples that far are no picking arm's.
MAX_MIN_DEPTH_M = 20.0


def min_depth_m(text: str) -> float | None:
    """``--min-depth``: metres > 0, or 0 for no bound (None)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected metres, got {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected metres >= 0, got {text!r}")
    if value > MAX_MIN_DEPTH_M:   # nothing an arm reaches would be searched for
        raise argparse.ArgumentTypeError(f"expected metres, at most {MAX_MIN_DEPTH_M:g}, got "
                                         f"{text!r} (the nearest depth searched for, in "
                                         "metres: millimetres?)")
    return value or None



def diameter_range_mm(text: str) -> tuple[float, float]:
    """``--diameter-mm MIN,MAX``: millimetres, 0 < MIN < MAX; returned in metres."""
    try:
        smallest, largest = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected MIN,MAX in millimetres (e.g. 55,95), got "
                                         f"{text!r}") from None
    if not 0 < smallest < largest <= 500:
        raise argparse.ArgumentTypeError(f"expected 0 < MIN < MAX <= 500 mm, got {text!r}")
    return smallest / 1e3, largest / 1e3


def diameter_option(p: argparse.ArgumentParser) -> None:
    """``--diameter-mm MIN,MAX`` (``locate``, ``pose``, ``serve`` and the others that locate)."""
    p.add_argument("--diameter-mm", type=diameter_range_mm, metavar="MIN,MAX",
                   help="your apples' diameters, millimetres (e.g. 55,95): apples located "
                   "outside them are dropped, counted as off_size (default: every apple the "
                   "fits accept, 40-110 mm)")


def segmenter_points_options(p: argparse.ArgumentParser, points_help: str | None = None) -> None:
    """``--segmenter``, ``--points`` (every command that locates stereo pairs)."""
    p.add_argument("--segmenter", default=DEFAULT_SEGMENTER, type=segmenter_name,
                   help=SEGMENTER_HELP)
    p.add_argument("--points", default=DEFAULT_POINTS, choices=sorted(_names.POINT_METHOD_NAMES),
                   help=points_help or f"centre method: the papers' feature points or a "
                   f"silhouette fit (default {DEFAULT_POINTS})")
    p.add_argument("--input-scale", type=float, metavar="S", help=INPUT_SCALE_HELP)


def stereo_options(p: argparse.ArgumentParser) -> None:
    """:func:`segmenter_points_options`, ``--min-depth``, ``--diameter-mm``, ``--dense-matcher``,
    ``--dense-scale``, ``--pose``, ``--pose-method`` (``locate``, ``demo``, ``eval stereo``)."""
    segmenter_points_options(p)
    p.add_argument("--min-depth", type=min_depth_m, default=DEFAULT_MIN_DEPTH_M,
                   metavar="M", help="nearest apple searched for, metres: bounds the "
                   f"matching band (default {DEFAULT_MIN_DEPTH_M}; 0 searches the whole "
                   "row, as the papers do)")
    diameter_option(p)
    p.add_argument("--dense-matcher", default=_names.DENSE_MATCHER_NAMES[0],
                   choices=_names.DENSE_MATCHER_NAMES, help="with --points dense: OpenCV's "
                   f"block matcher (default {_names.DENSE_MATCHER_NAMES[0]})")
    p.add_argument("--dense-scale", type=float, metavar="S",
                   help="with --points dense: match at this fraction of the image size "
                   "(default 0.5; 1 for full resolution)")
    p.add_argument("--pose", action="store_true", help="also each apple's pose (unit vector "
                   "centre -> calyx basin, \"pose\" in the JSON) where the calyx stage finds "
                   "the basin in both views")
    p.add_argument("--pose-method", default=_names.POSE_METHOD_NAMES[0],
                   choices=_names.POSE_METHOD_NAMES, help="with --pose: robust (default), the "
                   "plane of the basin's rim on the fitted sphere; paper004, its triangulated "
                   "centroid")


def base_option(p: argparse.ArgumentParser) -> None:
    """``--base-from-camera FILE`` (``locate``, ``pose``, ``serve``)."""
    p.add_argument("--base-from-camera", type=Path, metavar="FILE", help="the camera's pose in "
                   "the robot's base frame (YAML/JSON: translation + quaternion x y z w, a 4x4 "
                   "matrix, or a ROS TransformStamped): positions and poses are given in that "
                   "frame too (position_base_m, pose_base)")


def format_option(p: argparse.ArgumentParser) -> None:
    """``--format json|vision_msgs`` (``locate``, ``pose``)."""
    p.add_argument("--format", default="json", choices=("json", "vision_msgs"),
                   help="the result document: fruitloc's JSON (default), or vision_msgs: a JSON "
                   "whose fields map one to one onto ROS 2 vision_msgs/Detection3DArray")


def formatted(doc: dict, args: argparse.Namespace) -> dict:
    """``doc`` as ``--format`` asks."""
    if getattr(args, "format", "json") == "vision_msgs":
        from fruitloc.vision_msgs import to_vision_msgs
        return to_vision_msgs(doc)
    return doc


def load_base(args: argparse.Namespace):
    """The :class:`~fruitloc.camera.RigidTransform` of ``--base-from-camera``, or None."""
    path = getattr(args, "base_from_camera", None)
    if path is None:
        return None
    from fruitloc.camera import RigidTransform
    return RigidTransform.from_file(path)


def stereo_config(args: argparse.Namespace):
    """The :class:`~fruitloc.pipeline.StereoConfig` of :func:`stereo_options`' arguments."""
    from fruitloc.pipeline import StereoConfig
    from fruitloc.stereo import DenseConfig

    given = {"matcher": getattr(args, "dense_matcher", None),
             "scale": getattr(args, "dense_scale", None)}
    dense = DenseConfig(**{k: v for k, v in given.items() if v is not None})
    return StereoConfig(segmenter=args.segmenter, input_scale=args.input_scale,
                        points=args.points, min_depth_m=args.min_depth,
                        diameter_range_m=getattr(args, "diameter_mm", None),
                        dense=dense, pose=bool(getattr(args, "pose", False)),
                        pose_method=getattr(args, "pose_method", _names.POSE_METHOD_NAMES[0]))


def summary_line(text: str, json_out) -> None:
    """A single run's summary: on stdout, or on stderr when the JSON itself goes to stdout
    (``--json -``), so that stdout holds the JSON alone."""
    print(text, file=sys.stderr if str(json_out) == "-" else sys.stdout)


def report_skipped(dataset, *, files: bool = True) -> None:
    """A dataset reader's skipped files (``files``) and left-out boxes, one line each on
    stderr."""
    for s in dataset.skipped if files else ():
        print(f"fruitloc: skipped {s.path}: {s.error}", file=sys.stderr)
    for s in dataset.dropped_boxes:
        print(f"fruitloc: warning: left out a box of {s.path}: {s.error}", file=sys.stderr)



def bar(items, desc: str, unit: str):
    """A progress bar on a terminal (stderr), nothing otherwise."""
    from tqdm import tqdm
    return tqdm(items, desc=desc, unit=unit, disable=not sys.stderr.isatty())


def warn(text: str) -> None:
    """One line on stderr that does not break a progress bar."""
    from tqdm import tqdm
    tqdm.write(text, file=sys.stderr)


def finish_report(report: dict, item: str, n_key: str, paths: dict, text: str) -> int:
    """Report the skipped items on stderr, print the summary and the files written; the exit
    code is 1 only when every item failed (a batch with some failures still succeeds)."""
    for failure in report["failures"]:
        print(f"fruitloc: skipped {failure[item]}: {failure['error']}", file=sys.stderr)
    print(text)
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return 0 if report[n_key] or not report["n_failed"] else 1


#: NMS IoU of the YOLO models in ``--ap-conf`` runs: Ultralytics' validation default (its
#: ``cfg/default.yaml``, with conf 0.001), so that AP is measured as Ultralytics measures it.
#: The operating point keeps its 0.5. (Runs before this constant kept 0.5 for AP too: on the
#: rendered development views 0.5 / 0.6 / 0.7 gave apple box AP 0.735 / 0.739 / 0.742, mask
#: AP50 0.911 / 0.909 / 0.910.)
AP_NMS_IOU = 0.7


def threshold_params(segmenter: str, conf: float | None, nms_iou: float | None = None,
                     option: str = "--conf") -> dict:
    """The segmenter parameters that make a learned segmenter keep detections scoring above
    ``conf`` (the ``yolo`` entry's calyx stage too), with NMS at ``nms_iou`` (None: the
    segmenter's own); ``{}`` for ``conf`` None."""
    if conf is None:
        return {}
    name = segmenter.partition(":")[0]
    if name not in _names.LEARNED_SEGMENTERS:
        raise InputError(f"expected {option} with a learned segmenter {_names.LEARNED_SEGMENTERS}, got "
                         f"{name!r} (the colour rules have no score threshold)")
    expect(0 <= conf < 1, f"{option} in [0, 1)", conf)
    yolo = {"conf": conf, **({"iou": nms_iou} if nms_iou is not None else {})}
    return {"yolo": {**yolo, "calyx_conf": conf},
            "boxes+color": {"detector_params": yolo},
            "yolo+color": {"detector_params": yolo},
            "yolo+refine": {"detector_params": yolo},
            "maskrcnn": {"score_threshold": conf}}[name]


def photo_segmenter(segmenter: str, params: dict, input_scale: float | None,
                    augment: bool | None):
    """The ``segmenter`` of ``segment`` and ``eval detect``: ``params`` (say
    :func:`threshold_params`) with ``--input-scale`` and ``--augment`` on its YOLO model."""
    from fruitloc.segmentation import make_segmenter, with_augment, with_input_scale

    return make_segmenter(segmenter, **with_augment(
        segmenter, augment, with_input_scale(segmenter, input_scale, params)))


def check_single_outputs(json_out: Path, annotate: Path | None, inputs: tuple[Path, ...]) -> None:
    """Refuse, before anything is written, outputs of a single-item run (``locate``, ``pose``)
    that are folders, links or devices, that would overwrite an input, or that are one file
    twice. ``--json -`` is standard output."""
    from fruitloc._io import STDOUT, check_image_suffix, check_regular_target

    if annotate is not None:
        check_image_suffix(annotate, "--annotate PNG")
    resolved = {p.resolve() for p in inputs}
    for option, path in (("--json", json_out), ("--annotate", annotate)):
        if path is None or str(path) == STDOUT:
            continue
        if path.is_dir():
            raise InputError(f"expected {option} to be a file path, got a folder: {path}")
        check_regular_target(path, option)
        if path.resolve() in resolved:
            raise InputError(f"expected {option} apart from the inputs, got {path}, "
                             "which it would overwrite")
    if annotate is not None and str(json_out) != STDOUT and annotate.resolve() == json_out.resolve():
        raise InputError(f"expected --json and --annotate to differ, got {annotate} twice")
