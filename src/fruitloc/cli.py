"""Command line: ``fruitloc locate | synth stereo | demo | eval stereo|detect | data convert|show | segment | train``.

A thin layer: arguments become frozen config dataclasses at once and go to
:mod:`fruitloc.pipeline`. A :class:`~fruitloc.errors.FruitlocError` becomes one line on stderr
and exit code 2, never a traceback; in batch mode a bad pair is reported, skipped and counted.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fruitloc import __version__
from fruitloc.errors import FruitlocError, FruitlocWarning, InputError

EXIT_BAD_INPUT = 2
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


# ----------------------------------------------------------------------------- configs
@dataclass(frozen=True)
class LocateJob:
    """One ``fruitloc locate`` invocation (single pair or a folder of pairs)."""

    rig: Path | None
    left: Path | None
    right: Path | None
    json_out: Path | None
    annotate: Path | None
    pairs: Path | None
    out: Path | None
    annotate_batch: bool
    resume: bool = False  # --pairs: skip pairs whose outputs are complete and newer


def _size_wh(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT such as 1280x960, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive size, got {text!r}")
    return w, h


def _segmenter_name(text: str) -> str:
    """``NAME`` or ``NAME:MODEL_FILE`` with NAME registered (argparse ``type``)."""
    from fruitloc.segmentation import SEGMENTERS

    if text.partition(":")[0] not in SEGMENTERS:
        raise argparse.ArgumentTypeError(f"expected one of {sorted(SEGMENTERS)} (yolo may be "
                                         f"yolo:MODEL.onnx), got {text!r}")
    return text


# ----------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    from fruitloc.pipeline import DEFAULT_MIN_DEPTH_M, DEFAULT_POINTS
    from fruitloc.segmentation import DEFAULT_SEGMENTER, SEGMENTERS

    SEGMENTER_HELP = (f"segmentation backend: {', '.join(SEGMENTERS)}; yolo:MODEL.onnx or "
                      f"maskrcnn:WEIGHTS.pth for your own model (default {DEFAULT_SEGMENTER})")
    CONF_HELP = ("learned segmenters keep detections scoring above C (default: their operating "
                 "threshold, 0.25 for the YOLO models)")
    from fruitloc.stereo import POINT_METHODS

    DATA_FORMATS = ("labelme", "via", "voc", "coco", "yolo")  # = fruitloc.datasets.FORMATS

    parser = argparse.ArgumentParser(
        prog="fruitloc", description="3D apple positions for picking robots, from calibrated "
        "stereo pairs; with synthetic ground truth, evaluation, datasets and training.")
    parser.add_argument("--version", action="version", version=f"fruitloc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    def stereo_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--segmenter", default=DEFAULT_SEGMENTER, type=_segmenter_name,
                       help=SEGMENTER_HELP)
        p.add_argument("--points", default=DEFAULT_POINTS, choices=sorted(POINT_METHODS),
                       help=f"centre method: the papers' feature points or a silhouette fit "
                       f"(default {DEFAULT_POINTS})")
        p.add_argument("--min-depth", type=_min_depth_m, default=DEFAULT_MIN_DEPTH_M,
                       metavar="M", help="nearest apple searched for, metres: bounds the "
                       f"matching band (default {DEFAULT_MIN_DEPTH_M}; 0 searches the whole "
                       "row, as the papers do)")

    loc = sub.add_parser("locate", help="3D apple positions from a stereo pair or a folder of pairs",
                         description="Locate apples in a rectified or calibrated stereo pair. "
                         "Positions are metres in the physical left camera's optical frame.")
    loc.add_argument("--rig", type=Path, help="stereo rig file (OpenCV YAML/XML); in --pairs "
                     "mode a pair folder's own rig.yaml is used where there is one")
    loc.add_argument("--left", type=Path, help="left image")
    loc.add_argument("--right", type=Path, help="right image")
    loc.add_argument("--json", type=Path, dest="json_out", help="write the result JSON here")
    loc.add_argument("--annotate", nargs="?", const="", default=None, metavar="PNG",
                     help="write the annotated picture (single pair: to PNG; --pairs: as "
                     "NAME.png beside each NAME.json)")
    loc.add_argument("--pairs", type=Path, help="folder of pairs: NAME_left.EXT + NAME_right.EXT "
                     "files, or sub-folders holding left.EXT, right.EXT (and rig.yaml)")
    loc.add_argument("--out", type=Path, help="output folder for --pairs (NAME.json each, "
                     "summary.json)")
    loc.add_argument("--resume", action="store_true", help="--pairs: skip the pairs whose "
                     "NAME.json (and NAME.png) is complete and newer than their images and rig "
                     "(counted as resumed in summary.json)")
    stereo_options(loc)

    synth = sub.add_parser("synth", help="render synthetic scenes with exact ground truth")
    synth_sub = synth.add_subparsers(dest="synth_kind", required=True)
    st = synth_sub.add_parser("stereo", help="stereo orchard scenes (left/right, rig, truth, masks)")
    st.add_argument("--out", type=Path, required=True, help="output folder (scene_0000, ...)")
    st.add_argument("--count", type=int, default=1, help="number of scenes (default 1)")
    st.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    st.add_argument("--size", type=_size_wh, default=(1280, 960), metavar="WxH",
                    help="image size (default 1280x960)")

    cal = sub.add_parser("calibrate", help="stereo calibration from checkerboard pairs -> rig file")
    cal.add_argument("--left", required=True, help="left images, a glob such as 'calib/left*.jpg'")
    cal.add_argument("--right", required=True, help="right images, a glob (paired in sorted order)")
    cal.add_argument("--board", type=_size_wh, default=(9, 6), metavar="COLSxROWS",
                     help="inner corners of the checkerboard (default 9x6)")
    cal.add_argument("--square-m", type=float, required=True, help="square side in metres")
    cal.add_argument("--out", type=Path, required=True, help="rig file to write (.yaml or .xml)")

    demo = sub.add_parser("demo", help="render a scene, locate its apples, compare with the truth")
    demo.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder")
    demo.add_argument("--seed", type=int, default=3, help="scene seed (default 3)")
    stereo_options(demo)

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
    ed.add_argument("--format", required=True, choices=DATA_FORMATS, help="annotation format")
    ed.add_argument("--segmenter", default=DEFAULT_SEGMENTER, type=_segmenter_name,
                    help=SEGMENTER_HELP)
    ed.add_argument("--report", type=Path, default=Path("eval_detect"), metavar="OUT",
                    help="report path stem: writes OUT.json, OUT.md, OUT.png (default eval_detect)")
    ed.add_argument("--split", type=Path, help="image-list file (e.g. val.txt), relative to --data "
                    "or to the current folder")
    ed.add_argument("--conf", type=float, metavar="C", help=CONF_HELP)
    ed.add_argument("--ap-conf", type=float, metavar="C",
                    help="learned segmenters (yolo, boxes+color, yolo+color, maskrcnn) keep "
                         "detections scoring above C instead of their operating threshold, for "
                         "AP as the COCO tools and Ultralytics measure it (0.001; YOLO models use "
                         "Ultralytics' validation NMS IoU, 0.7); precision, recall and F1 then "
                         "count those detections too")

    data = sub.add_parser("data", help="annotation files: convert between formats, draw them")
    data_sub = data.add_subparsers(dest="data_kind", required=True)
    dc = data_sub.add_parser("convert", help="convert annotations between formats")
    dc.add_argument("--from", dest="source_format", required=True, choices=DATA_FORMATS)
    dc.add_argument("--to", dest="target_format", required=True, choices=DATA_FORMATS)
    dc.add_argument("--input", type=Path, required=True, help="annotation file or folder")
    dc.add_argument("--output", type=Path, required=True,
                    help="output folder (coco/via: also a .json file path)")
    ds = data_sub.add_parser("show", help="draw the labels on the images (PNG per image)")
    ds.add_argument("--format", required=True, choices=DATA_FORMATS)
    ds.add_argument("--input", type=Path, required=True, help="annotation file or folder")
    ds.add_argument("--out", type=Path, required=True, help="output folder (NAME.png each)")
    ds.add_argument("--limit", type=int, help="draw at most N images")

    seg = sub.add_parser("segment", help="apple instances of an image or a folder -> NAME.json "
                         "each (boxes, scores, COCO RLE masks)")
    seg.add_argument("--image", type=Path, required=True, help="image file or folder of images")
    seg.add_argument("--out", type=Path, required=True, help="output folder")
    seg.add_argument("--segmenter", default=DEFAULT_SEGMENTER, type=_segmenter_name,
                     help=SEGMENTER_HELP)
    seg.add_argument("--annotate", action="store_true",
                     help="also write NAME.png: each instance's mask, box and label drawn")
    seg.add_argument("--conf", type=float, metavar="C", help=CONF_HELP)
    seg.add_argument("--resume", action="store_true", help="a folder: skip the images whose "
                     "NAME.json (and NAME.png) is complete and newer than the image (counted "
                     "as resumed in summary.json)")

    from fruitloc.train._yolo import TrainBackend
    tr = sub.add_parser("train", help="train a segmentation model (needs the train extra)",
                        description="Train an instance segmenter (apple, calyx) offline from a "
                        "recipe, then export it to ONNX. Resumes from OUT's last checkpoint.")
    tr.add_argument("--backend", default=TrainBackend.YOLO.value,
                    choices=[b.value for b in TrainBackend],
                    help="training backend: yolo (Ultralytics YOLO-seg, exported to ONNX; "
                    "default) or maskrcnn (torchvision Mask R-CNN, a .pth state_dict)")
    tr.add_argument("--data", type=Path, required=True, metavar="CONFIG_OR_DIR",
                    help="recipe YAML (src/fruitloc/train/yolo_default.yaml or "
                    "maskrcnn_default.yaml), a built dataset (folder with data.yaml) or, for "
                    "yolo, a real set (folder with train.txt)")
    tr.add_argument("--out", type=Path, required=True, help="output folder (dataset, run, "
                    "model.onnx or model.pth, train.json)")
    tr.add_argument("--epochs", type=int, help="override the recipe's epochs")
    tr.add_argument("--imgsz", type=int, help="input size (default: recipe's imgsz on a GPU, "
                    "imgsz_cpu on the CPU)")
    tr.add_argument("--batch", type=int, help="override the recipe's batch size")
    tr.add_argument("--device", help="cpu or a CUDA index such as 0 (default: the GPU if any)")
    return parser


# ----------------------------------------------------------------------------- commands
def _locate_job(args: argparse.Namespace) -> LocateJob:
    batch = args.pairs is not None
    if batch:
        if args.left or args.right or args.json_out:
            raise InputError("expected either --pairs DIR --out DIR or --left/--right/--json, got both")
        if args.out is None:
            raise InputError("expected --out DIR with --pairs, got none")
        if not args.pairs.is_dir():
            raise InputError(f"expected a folder of pairs, got no folder at {args.pairs}")
        if args.out.exists() and not args.out.is_dir():
            raise InputError(f"expected --out to be a folder, got a file at {args.out}")
    else:
        missing = [f for f, v in (("--left", args.left), ("--right", args.right),
                                  ("--rig", args.rig), ("--json", args.json_out)) if v is None]
        if missing:
            raise InputError(f"expected {', '.join(missing)} (or --pairs DIR --out DIR), got none")
        if getattr(args, "resume", False):
            raise InputError("expected --resume with --pairs DIR --out DIR, got a single pair")
    annotate = Path(args.annotate) if (args.annotate and not batch) else None
    if not batch:  # every output checked now, not after the JSON is already written
        from fruitloc._io import check_image_suffix

        if annotate is not None:
            check_image_suffix(annotate, "--annotate PNG")
        inputs = {p.resolve() for p in (args.left, args.right, args.rig)}
        for option, path in (("--json", args.json_out), ("--annotate", annotate)):
            if path is not None and path.is_dir():
                raise InputError(f"expected {option} to be a file path, got a folder: {path}")
            if path is not None and path.resolve() in inputs:
                raise InputError(f"expected {option} apart from the inputs, got {path}, "
                                 "which it would overwrite")
        if annotate is not None and annotate.resolve() == args.json_out.resolve():
            raise InputError(f"expected --json and --annotate to differ, got {annotate} twice")
    return LocateJob(args.rig, args.left, args.right, args.json_out, annotate, args.pairs,
                     args.out, batch and args.annotate is not None,
                     bool(getattr(args, "resume", False)))


def _min_depth_m(text: str) -> float | None:
    """``--min-depth``: metres > 0, or 0 for no bound (None)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected metres, got {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected metres >= 0, got {text!r}")
    return value or None


def _stereo_config(args: argparse.Namespace):
    from fruitloc.pipeline import StereoConfig
    return StereoConfig(segmenter=args.segmenter, points=args.points, min_depth_m=args.min_depth)


def _locate_one(locator, config, left_path: Path, right_path: Path, json_out: Path,
                annotate: Path | None) -> dict:
    from fruitloc._io import read_image, write_image, write_json
    from fruitloc.schema import stereo_result_to_json

    result = locator.locate(read_image(left_path), read_image(right_path))
    doc = stereo_result_to_json(result, segmenter=config.segmenter, points=config.points)
    doc["left"], doc["right"] = str(left_path), str(right_path)
    write_json(json_out, doc)
    if annotate is not None:
        write_image(annotate, _annotated(result))
    return doc


def _annotated(result) -> np.ndarray:
    from fruitloc.viz import annotate_stereo
    return annotate_stereo(result.left_rect, result.right_rect, result.left, result.right,
                           result.fruits, left_only=result.left_only,
                           right_only=result.matches.right_only, unmatched=result.unmatched,
                           unlocalized=result.failed)


def find_pairs(folder: Path) -> list[tuple[str, Path, Path, Path | None]]:
    """``(name, left, right, rig or None)`` for every pair in ``folder``, sorted by name.

    Two layouts: files ``NAME_left.EXT`` + ``NAME_right.EXT``, and sub-folders ``NAME/`` with
    ``left.EXT``, ``right.EXT`` and optionally ``rig.yaml`` (what ``fruitloc synth`` writes).
    A left image whose right one is missing is still listed (with right None-like path) so
    the batch reports it instead of silently skipping it.
    """
    pairs = []
    for path in sorted(folder.iterdir()):
        if path.is_dir():
            lefts = [p for p in sorted(path.glob("left.*")) if p.suffix.lower() in IMAGE_SUFFIXES]
            if lefts:
                right = next((p for p in sorted(path.glob("right.*"))
                              if p.suffix.lower() in IMAGE_SUFFIXES), path / "right.png")
                rig = path / "rig.yaml"
                pairs.append((path.name, lefts[0], right, rig if rig.is_file() else None))
        elif path.suffix.lower() in IMAGE_SUFFIXES and path.stem.endswith("_left"):
            name = path.stem[: -len("_left")]
            right = next((p for p in sorted(folder.glob(f"{name}_right.*"))
                          if p.suffix.lower() in IMAGE_SUFFIXES), folder / f"{name}_right{path.suffix}")
            pairs.append((name, path, right, None))
    return pairs


def _locate_batch(job: LocateJob, config) -> int:
    from fruitloc._batch import Item, run_batch
    from fruitloc._io import write_json
    from fruitloc.camera import load_rig
    from fruitloc.pipeline import StereoLocator
    from fruitloc.schema import batch_summary

    pairs = find_pairs(job.pairs)
    if not pairs:
        raise InputError(f"expected pairs (NAME_left/NAME_right images or folders with left/right "
                         f"images) in {job.pairs}, got none")
    shared_rig = load_rig(job.rig) if job.rig else None
    items = []
    for name, left, right, rig_path in pairs:
        rig_used = rig_path if rig_path is not None else job.rig
        items.append(Item(
            name, name, (left, right) + ((rig_used,) if rig_used is not None else ()),
            (job.out / f"{name}.json",) + ((job.out / f"{name}.png",) if job.annotate_batch
                                           else ()),
            payload=(left, right, rig_path)))
    locators: dict[Path | None, object] = {}

    def process(item: Item) -> dict:
        left, right, rig_path = item.payload
        if rig_path is None and shared_rig is None:
            raise InputError("expected --rig or a rig.yaml beside the pair, got neither")
        if rig_path not in locators:
            rig = load_rig(rig_path) if rig_path is not None else shared_rig
            locators[rig_path] = StereoLocator(rig, config)
        doc = _locate_one(locators[rig_path], config, left, right, item.outputs[0],
                          item.outputs[1] if job.annotate_batch else None)
        return {"fruits": len(doc["fruits"])}

    def complete(item: Item) -> dict | None:
        left, right, _ = item.payload
        doc = _read_result(item.outputs[0])
        if (doc is None or doc.get("segmenter") != config.segmenter
                or doc.get("points") != config.points or doc.get("left") != str(left)
                or doc.get("right") != str(right) or not isinstance(doc.get("fruits"), list)):
            return None
        return {"fruits": len(doc["fruits"])}

    options = {"segmenter": config.segmenter, "points": config.points,
               "min_depth_m": config.min_depth_m, "annotate": job.annotate_batch,
               "rig": str(job.rig) if job.rig else None}

    def write_summary(result) -> None:
        write_json(job.out / "summary.json", batch_summary(
            "locate", result.records, item_key="pair", total_key="pairs",
            done_outcome="located", count_key="fruits", interrupted=result.interrupted,
            removed_temp_files=result.removed_temp_files, options=options))

    result = run_batch(items, job.out, done_outcome="located", options=options,
                       process=process, complete=complete, resume=job.resume, desc="locate",
                       unit="pair", write_summary=write_summary)
    located, failed, resumed = (result.count(k) for k in ("located", "failed",
                                                          "skipped-resumed"))
    n_fruits = sum(r.get("fruits", 0) for r in result.records if r["outcome"] == "located")
    print(f"located {located} of {len(pairs)} pairs, {n_fruits} apples, {failed} failed"
          + (f", {resumed} resumed" if job.resume else "") + f"; results in {job.out}")
    return 0 if located or resumed or not failed else 1


def _read_result(path: Path) -> dict | None:
    """A result JSON written by an earlier run (with a schema version), or None."""
    import json

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeError):
        return None
    return doc if isinstance(doc, dict) and "schema_version" in doc else None


def cmd_locate(args: argparse.Namespace) -> int:
    from fruitloc.camera import load_rig
    from fruitloc.pipeline import StereoLocator

    job = _locate_job(args)
    config = _stereo_config(args)
    if job.pairs is not None:
        return _locate_batch(job, config)
    doc = _locate_one(StereoLocator(load_rig(job.rig), config), config, job.left, job.right,
                      job.json_out, job.annotate)
    r = doc["rejected"]
    print(f"{len(doc['fruits'])} apples located ({r['left_only']} left only, {r['right_only']} "
          f"right only, {r['unmatched']} unmatched); wrote {job.json_out}")
    return 0


def cmd_synth(args: argparse.Namespace) -> int:
    from fruitloc.synth import synth_stereo

    paths = synth_stereo(args.out, args.count, args.seed, image_wh=args.size)
    print(f"wrote {len(paths)} scenes to {args.out}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    import glob

    from fruitloc.camera import calibrate_stereo

    lefts, rights = sorted(glob.glob(args.left)), sorted(glob.glob(args.right))
    rig, report = calibrate_stereo(lefts, rights, board_inner=args.board, square_m=args.square_m)
    rig.save(args.out)
    for pair in report.skipped:
        print(f"skipped (board not found in both views): {pair}", file=sys.stderr)
    rect = rig.rectification
    print(f"calibrated from {len(report.used)} pairs: RMS reprojection {report.rms_px:.3f} px, "
          f"baseline {rect.baseline_m * 1e3:.1f} mm, rectified f {rect.fx_px:.1f} px; wrote {args.out}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from fruitloc._io import write_image, write_json
    from fruitloc.metrics._localization import LOCALIZABLE_MIN_VISIBLE, match_to_truth
    from fruitloc.pipeline import StereoLocator
    from fruitloc.schema import stereo_result_to_json
    from fruitloc.synth import load_scene, synth_stereo

    config = _stereo_config(args)
    scene_dir = synth_stereo(args.out / "scenes", 1, args.seed, progress=False)[0]
    scene = load_scene(scene_dir)
    result = StereoLocator(scene.rig, config).locate(scene.left, scene.right)
    apples = scene.truth["apples"]
    truth_m = np.array([a["center_m"] for a in apples]).reshape(-1, 3)
    reported_m = np.array([f.position_m for f in result.fruits]).reshape(-1, 3)
    matched = {i: (j, d) for i, j, d in match_to_truth(reported_m, truth_m)}

    print(f"scene {scene_dir} ({scene.truth['lighting']}, "
          f"{'rectified' if scene.truth['rig_rectified'] else 'rotated + distorted'} rig, "
          f"{len(apples)} apples); segmenter {config.segmenter}, points {config.points}")
    print(f"{'id':>3} {'x_m':>8} {'y_m':>8} {'z_m':>7} {'diam_mm':>8} {'truth':>5} "
          f"{'occlusion':>9} {'err_mm':>7} {'dz_mm':>7}")
    errors = []
    for f in result.fruits:
        x, y, z = f.position_m
        if f.id in matched:
            j, dist = matched[f.id]
            errors.append(dist * 1e3)
            dz = (z - truth_m[j, 2]) * 1e3
            tail = f"{j:>5} {apples[j]['occlusion_class']:>9} {dist * 1e3:7.1f} {dz:7.1f}"
        else:
            tail = f"{'-':>5} {'-':>9} {'no truth within 30 mm':>15}"
        print(f"{f.id:>3} {x:8.3f} {y:8.3f} {z:7.3f} {f.diameter_m * 1e3:8.1f} {tail}")
    r = result.rejected
    print(f"dropped: {r['left_only']} left only, {r['right_only']} right only, "
          f"{r['unmatched']} matched but not detected on the right, {r['unlocalized']} pairs "
          "whose silhouettes are not one apple")
    found = {j for j, _ in matched.values()}
    localizable = [j for j, a in enumerate(apples)
                   if min(a["visible_fraction"].values()) >= LOCALIZABLE_MIN_VISIBLE]
    print(f"found {len(found & set(localizable))} of {len(localizable)} localizable apples "
          "(at least half visible in both views)")
    if errors:
        print(f"3D centre error: median {np.median(errors):.1f} mm, max {max(errors):.1f} mm "
              f"over {len(errors)} apples matched to truth")
    print("time per stage (ms): " + ", ".join(f"{k} {v:.1f}" for k, v in result.timing_ms.items()))
    write_json(args.out / "result.json",
               stereo_result_to_json(result, segmenter=config.segmenter, points=config.points))
    write_image(args.out / "annotated.png", _annotated(result))
    print(f"wrote {args.out / 'annotated.png'} and {args.out / 'result.json'}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from fruitloc.evaluation import evaluate_stereo, find_scene_dirs, write_eval_report
    from fruitloc.metrics import markdown

    if args.eval_kind == "stereo":
        scene_dirs = find_scene_dirs(args.data)
        report = evaluate_stereo(scene_dirs, _stereo_config(args))
        from fruitloc._cli_data import finish_report
        return finish_report(report, "scene", "n_scenes", write_eval_report(report, args.report),
                             markdown(report))
    if args.eval_kind == "detect":
        from fruitloc._cli_data import DetectEvalJob, run_eval_detect
        return run_eval_detect(DetectEvalJob(args.data, args.format, args.segmenter, args.report,
                                             args.split, args.ap_conf, args.conf))
    raise InputError(f"expected an eval kind among ['stereo', 'detect'], got {args.eval_kind!r}")


def cmd_data(args: argparse.Namespace) -> int:
    from fruitloc._cli_data import ConvertJob, ShowJob, run_convert, run_show

    if args.data_kind == "convert":
        return run_convert(ConvertJob(args.source_format, args.target_format, args.input,
                                      args.output))
    if args.data_kind == "show":
        return run_show(ShowJob(args.format, args.input, args.out, args.limit))
    raise InputError(f"expected a data command among ['convert', 'show'], got {args.data_kind!r}")


def cmd_segment(args: argparse.Namespace) -> int:
    from fruitloc._cli_data import SegmentJob, run_segment
    return run_segment(SegmentJob(args.image, args.out, args.segmenter, args.annotate, args.conf,
                                  args.resume))


def cmd_train(args: argparse.Namespace) -> int:
    import dataclasses

    from fruitloc.train._yolo import TrainBackend, recipe_for_data, train_yolo

    backend = TrainBackend.parse(args.backend, "backend")
    overrides = {k: v for k, v in (("epochs", args.epochs), ("batch", args.batch)) if v is not None}
    if backend is TrainBackend.MASKRCNN:
        from fruitloc.train._maskrcnn import load_recipe, train_maskrcnn

        config = dataclasses.replace(load_recipe(args.data), **overrides)
        result = train_maskrcnn(config, args.out, device=args.device, imgsz=args.imgsz)
        s = result.summary
        print(f"trained Mask R-CNN for {s['epochs_run']} epochs at {s['imgsz']} px on "
              f"{s['device']}; wrote {result.weights_path} (use --segmenter "
              f"maskrcnn:{result.weights_path})")
        return 0
    config = dataclasses.replace(recipe_for_data(args.data), **overrides)
    result = train_yolo(config, args.out, device=args.device, imgsz=args.imgsz)
    s = result.summary
    print(f"trained {s['model']} for {s['epochs_run']} epochs at {s['imgsz']} px on {s['device']}; "
          f"wrote {result.onnx_path} (from {result.best_pt})")
    return 0


COMMANDS = {"calibrate": cmd_calibrate, "locate": cmd_locate, "synth": cmd_synth, "demo": cmd_demo, "eval": cmd_eval,
            "data": cmd_data, "segment": cmd_segment, "train": cmd_train}


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that it unwinds as after Ctrl-C: temporary
    files removed, a batch's summary.json written."""


EXIT_INTERRUPTED = 130   # 128 + SIGINT
EXIT_TERMINATED = 143    # 128 + SIGTERM


@contextmanager
def _cli_signals_and_warnings(sigterm: bool = True) -> Iterator[None]:
    """SIGTERM raises :class:`Terminated` (with ``sigterm``); a
    :class:`~fruitloc.errors.FruitlocWarning` prints as one line ``fruitloc: warning: ...``.
    Both undone on the way out (main is called in tests, and by programs that embed the CLI)."""
    def on_sigterm(signum, frame):
        raise Terminated()

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, FruitlocWarning):
            print(f"fruitloc: warning: {message}", file=sys.stderr)
        else:
            default_show(message, category, filename, lineno, file, line)

    old_handler = None
    main_thread = sigterm and threading.current_thread() is threading.main_thread()
    if main_thread:
        old_handler = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        with warnings.catch_warnings():
            default_show = warnings.showwarning
            warnings.showwarning = show
            warnings.simplefilter("always", FruitlocWarning)
            yield
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, old_handler if old_handler is not None
                          else signal.SIG_DFL)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fruitloc`` command; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        # training keeps SIGTERM's default: its checkpoints are its own resume points, and
        # its data-loading workers must not inherit a handler
        with _cli_signals_and_warnings(sigterm=args.command != "train"):
            return COMMANDS[args.command](args)
    except FruitlocError as exc:
        print(f"fruitloc: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Terminated:
        print("fruitloc: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("fruitloc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:  # unwritable output folder, disk full, ...
        print(f"fruitloc: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
              file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    raise SystemExit(main())
