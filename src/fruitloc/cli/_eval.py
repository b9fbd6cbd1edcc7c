"""``fruitloc eval stereo | detect``: the pipelines against truth, written as reports."""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

from fruitloc import _names
from fruitloc.cli._common import (AP_NMS_IOU, AUGMENT_HELP, CONF_HELP, DEFAULT_SEGMENTER,
                                  INPUT_SCALE_HELP, SEGMENTER_HELP, finish_report,
                                  photo_segmenter, report_skipped, segmenter_name, stereo_config,
                                  stereo_options, threshold_params)
from fruitloc.errors import InputError, expect


@dataclass(frozen=True)
class DetectEvalJob:
    data: Path
    format: str
    segmenter: str
    report: Path
    split: Path | None
    ap_conf: float | None = None  # score threshold of learned segmenters (None: their own)
    conf: float | None = None     # the same at the segmenter's own NMS IoU
    input_scale: float | None = None  # the YOLO model's input scale (None: the photo scale)
    augment: bool | None = None  # the YOLO model's mirrored pass (None: the model's default)


def add_parser(sub) -> None:
    ev = sub.add_parser("eval", help="evaluate against ground truth (synthetic scenes)")
    eval_sub = ev.add_subparsers(dest="eval_kind", required=True)
    es = eval_sub.add_parser("stereo", help="3D localization accuracy on scene folders",
                             description="Run the stereo locator on every scene folder of --data "
                             "and compare with its truth.json: recall, precision, 3D and depth "
                             "errors by distance and occlusion class, drops, time per stage.")
    es.add_argument("--data", type=Path, required=True,
                    help="folder of scene folders (scene_*/ with truth.json, as synth writes)")
    es.add_argument("--report", type=Path, required=True, metavar="OUT",
                    help="report path stem (or OUT.json): writes OUT.json, OUT.md, OUT.png")
    stereo_options(es)
    ed = eval_sub.add_parser("detect", help="COCO AP, P/R/F1, IoU and time of a segmenter on "
                             "labelled images", description="Run a segmenter on every image of "
                             "a labelled dataset and compare with its annotations: COCO AP, AP50, "
                             "AP75 (boxes; masks where the data has polygons or masks), precision, "
                             "recall and F1 at IoU 0.5, mean IoU of matches, ms per image.")
    ed.add_argument("--data", type=Path, required=True, help="dataset folder or file")
    ed.add_argument("--format", required=True, choices=_names.DATA_FORMATS, help="annotation format")
    ed.add_argument("--segmenter", default=DEFAULT_SEGMENTER, type=segmenter_name,
                    help=SEGMENTER_HELP)
    ed.add_argument("--report", type=Path, default=Path("eval_detect"), metavar="OUT",
                    help="report path stem: writes OUT.json, OUT.md, OUT.png (default eval_detect)")
    ed.add_argument("--split", type=Path, help="image-list file (e.g. val.txt), relative to --data "
                    "or to the current folder")
    ed.add_argument("--conf", type=float, metavar="C", help=CONF_HELP)
    ed.add_argument("--input-scale", type=float, metavar="S", help=INPUT_SCALE_HELP)
    ed.add_argument("--augment", action=argparse.BooleanOptionalAction, help=AUGMENT_HELP)
    ed.add_argument("--ap-conf", type=float, metavar="C",
                    help="learned segmenters (yolo, boxes+color, yolo+color, maskrcnn) keep "
                         "detections scoring above C instead of their operating threshold, for "
                         "AP as the COCO tools and Ultralytics measure it (0.001; YOLO models use "
                         "Ultralytics' validation NMS IoU, 0.7); precision, recall and F1 then "
                         "count those detections too")


    ep = eval_sub.add_parser("pose", help="RGB-D pose accuracy on rendered frame folders",
                             description="Run the RGB-D pose pipeline on every frame folder of "
                             "--data (as `fruitloc synth rgbd` writes) and compare with its "
                             "truth.json: angle error (paper 004's formula; mean, median, min, "
                             "max, 5-degree histogram, by calyx visibility), centre and diameter "
                             "errors, recall, time.")
    ep.add_argument("--data", type=Path, required=True, help="folder of frame folders")
    ep.add_argument("--report", type=Path, required=True, metavar="OUT",
                    help="report path stem (or OUT.json): writes OUT.json, OUT.md, OUT.png")
    ep.add_argument("--segmenter", default=DEFAULT_SEGMENTER,
                    type=lambda t: t if t == "oracle" else segmenter_name(t),
                    help=SEGMENTER_HELP + "; oracle: the truth's own masks")
    ep.add_argument("--method", default=_names.POSE_METHOD_NAMES[0],
                    choices=_names.POSE_METHOD_NAMES, help="pose method (default robust)")


def run(args: argparse.Namespace) -> int:
    if args.eval_kind == "pose":
        from fruitloc.evaluation import evaluate_pose, find_frame_dirs, write_pose_report
        from fruitloc.metrics._pose import markdown_pose
        from fruitloc.rgbd import PoseConfig

        report = evaluate_pose(find_frame_dirs(args.data), PoseConfig(method=args.method),
                               segmenter=args.segmenter)
        return finish_report(report, "frame", "n_frames", write_pose_report(report, args.report),
                             markdown_pose(report))
    if args.eval_kind == "stereo":
        from fruitloc.evaluation import evaluate_stereo, find_scene_dirs, write_eval_report
        from fruitloc.metrics import markdown

        scene_dirs = find_scene_dirs(args.data)
        report = evaluate_stereo(scene_dirs, stereo_config(args))
        return finish_report(report, "scene", "n_scenes", write_eval_report(report, args.report),
                             markdown(report))
    if args.eval_kind == "detect":
        return run_eval_detect(DetectEvalJob(args.data, args.format, args.segmenter, args.report,
                                             args.split, args.ap_conf, args.conf,
                                             args.input_scale, args.augment))
    raise InputError(f"expected an eval kind among ['stereo', 'detect', 'pose'], got "
                     f"{args.eval_kind!r}")


def _split_path(data: Path, split: Path) -> Path:
    inside = data / split
    return inside if inside.is_file() or not split.is_file() else split


def run_eval_detect(job: DetectEvalJob) -> int:
    from fruitloc.datasets import read_dataset, read_image_list
    from fruitloc.evaluation import (evaluate_detection, markdown_detection,
                                     write_detection_report)
    expect(job.conf is None or job.ap_conf is None, "--conf or --ap-conf, not both",
           f"--conf {job.conf} --ap-conf {job.ap_conf}")
    params = (threshold_params(job.segmenter, job.ap_conf, AP_NMS_IOU, "--ap-conf")
              if job.ap_conf is not None else threshold_params(job.segmenter, job.conf))
    segmenter = photo_segmenter(job.segmenter, params, job.input_scale, job.augment)
    split = _split_path(job.data, job.split) if job.split is not None else None
    if split is not None and job.format == "yolo":
        dataset = read_dataset("yolo", split)
    else:
        if not job.data.exists():
            raise InputError(f"expected a dataset folder or file, got no file at {job.data}")
        dataset = read_dataset(job.format, job.data)
        if split is not None:
            dataset = dataset.subset(read_image_list(split))
    if not dataset.images:
        raise InputError(f"expected labelled images in {split or job.data} ({job.format}), got "
                         f"none ({len(dataset.skipped)} skipped)")
    report_skipped(dataset, files=False)   # skipped images are reported with the failures
    t0 = time.perf_counter()
    report = evaluate_detection(dataset, segmenter, segmenter_name=job.segmenter)
    report["config"].update({"data": str(job.data), "format": job.format,
                             "split": str(split) if split else None, "ap_conf": job.ap_conf,
                             "conf": job.conf,
                             "ap_nms_iou": AP_NMS_IOU if job.ap_conf is not None else None,
                             "dropped_boxes": [{"image": d.path, "error": d.error}
                                               for d in dataset.dropped_boxes],
                             "wall_s": round(time.perf_counter() - t0, 2)})
    return finish_report(report, "image", "n_images", write_detection_report(report, job.report),
                         markdown_detection(report))
