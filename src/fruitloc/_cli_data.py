"""The ``data convert``, ``data show``, ``segment`` and ``eval detect`` commands.

Part of the CLI layer (it prints): :mod:`fruitloc.cli` parses the arguments into the frozen
jobs below and calls ``run_*``, which return the exit code. Batch rule (DESIGN.md): a bad
file or image is reported on stderr, skipped and counted, and the rest go on; a run where
everything failed exits 1.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from fruitloc.datasets._types import IMAGE_SUFFIXES
from fruitloc.errors import FruitlocError, InputError, expect

DEFAULT_DETECT_REPORT = Path("eval_detect")


@dataclass(frozen=True)
class ConvertJob:
    source_format: str
    target_format: str
    input: Path
    output: Path


@dataclass(frozen=True)
class ShowJob:
    format: str
    input: Path
    out: Path
    limit: int | None


@dataclass(frozen=True)
class SegmentJob:
    image: Path
    out: Path
    segmenter: str
    annotate: bool = False  # also NAME.png: the instances drawn on the image
    conf: float | None = None  # score threshold of a learned segmenter (None: its own)
    resume: bool = False  # a folder: skip images whose outputs are complete and newer


@dataclass(frozen=True)
class DetectEvalJob:
    data: Path
    format: str
    segmenter: str
    report: Path
    split: Path | None
    ap_conf: float | None = None  # score threshold of learned segmenters (None: their own)
    conf: float | None = None     # the same at the segmenter's own NMS IoU


def _report_skipped(dataset) -> None:
    for s in dataset.skipped:
        print(f"fruitloc: skipped {s.path}: {s.error}", file=sys.stderr)
    for s in dataset.dropped_boxes:
        print(f"fruitloc: warning: left out a box of {s.path}: {s.error}", file=sys.stderr)


def _bar(items, desc: str, unit: str):
    from tqdm import tqdm
    return tqdm(items, desc=desc, unit=unit, disable=not sys.stderr.isatty())


def _warn(text: str) -> None:
    from tqdm import tqdm
    tqdm.write(text, file=sys.stderr)


def run_convert(job: ConvertJob) -> int:
    from fruitloc.datasets import read_dataset, write_dataset

    dataset = read_dataset(job.source_format, job.input)
    _report_skipped(dataset)
    if not dataset.images:
        print(f"fruitloc: error: no readable {job.source_format} annotations in {job.input} "
              f"({len(dataset.skipped)} skipped)", file=sys.stderr)
        return 1
    write_dataset(job.target_format, dataset, job.output)
    print(f"converted {len(dataset)} images ({dataset.n_annotations} objects, classes "
          f"{list(dataset.class_names)}) from {job.source_format} to {job.target_format}; "
          f"{len(dataset.skipped)} skipped; wrote {job.output}")
    return 0


def run_show(job: ShowJob) -> int:
    from fruitloc._io import read_image, write_image
    from fruitloc.datasets import read_dataset
    from fruitloc.viz import draw_labels

    if job.limit is not None and job.limit < 1:
        raise InputError(f"expected --limit >= 1, got {job.limit}")
    dataset = read_dataset(job.format, job.input)
    _report_skipped(dataset)
    images = dataset.images[: job.limit] if job.limit else dataset.images
    sources: dict[str, set[Path]] = {}  # NAME.png -> the images that would be drawn into it
    for labelled in images:
        sources.setdefault(labelled.name, set()).add(labelled.image_path.resolve())
    written, failed = 0, 0
    for labelled in _bar(images, "show", "image"):
        try:
            if len(sources[labelled.name]) > 1:
                raise InputError(f"expected one image per output name, got "
                                 f"{len(sources[labelled.name])} images all drawn into "
                                 f"{labelled.name}.png")
            picture = draw_labels(read_image(labelled.image_path), labelled, dataset.class_names)
            write_image(job.out / f"{labelled.name}.png", picture)
            written += 1
        except FruitlocError as exc:
            failed += 1
            _warn(f"fruitloc: skipped {labelled.image_path}: {exc}")
    print(f"drew {written} of {len(images)} images ({failed} failed, {len(dataset.skipped)} "
          f"annotation files skipped); wrote {job.out}")
    return 0 if written or not (failed or dataset.skipped) else 1


def _images_of(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise InputError(f"expected an image file or a folder of images, got no file at {path}")
    images = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES
                    and p.is_file())
    if not images:
        raise InputError(f"expected images ({', '.join(IMAGE_SUFFIXES)}) in {path}, got none")
    return images


def _segment_one(segmenter, path: Path, job: SegmentJob):
    """Segment one image, write its NAME.json (and NAME.png with ``job.annotate``)."""
    from fruitloc._io import read_image, write_image, write_json
    from fruitloc.datasets import Annotation, LabelledImage
    from fruitloc.schema import segment_result_to_json
    from fruitloc.viz import draw_labels

    image = read_image(path)
    instances = segmenter(image)
    write_json(job.out / f"{path.stem}.json",
               segment_result_to_json(instances, image=str(path), segmenter=job.segmenter))
    if job.annotate:
        drawn = LabelledImage(path, image.shape[1::-1], tuple(
            Annotation(instances.label_names[k], tuple(float(v) for v in box), mask=mask)
            for box, mask, k in zip(instances.boxes_xyxy, instances.masks, instances.labels)))
        write_image(job.out / f"{path.stem}.png",
                    draw_labels(image, drawn, instances.label_names))
    return instances


def run_segment(job: SegmentJob) -> int:
    from fruitloc._batch import Item, run_batch
    from fruitloc._io import write_json
    from fruitloc.schema import batch_summary
    from fruitloc.segmentation import make_segmenter

    segmenter = make_segmenter(job.segmenter, **threshold_params(job.segmenter, job.conf))
    images = _images_of(job.image)
    if job.out.exists() and not job.out.is_dir():
        raise InputError(f"expected --out to be a folder, got a file at {job.out}")
    if job.image.is_file():  # one image: an error is the command's error (exit 2)
        expect(not job.resume, "--resume with a folder of images", f"one image {job.image}")
        if job.annotate and (job.out / f"{job.image.stem}.png").resolve() == job.image.resolve():
            raise InputError(f"expected --out apart from the image's folder with --annotate, got "
                             f"{job.out}, where NAME.png would overwrite {job.image}")
        instances = _segment_one(segmenter, job.image, job)
        print(f"{len(instances)} instances in {job.image}; wrote {job.out / job.image.stem}.json"
              + (" and .png" if job.annotate else ""))
        return 0
    items = [Item(path.stem, str(path), (path,),
                  (job.out / f"{path.stem}.json",) + ((job.out / f"{path.stem}.png",)
                                                      if job.annotate else ()), payload=path)
             for path in images]

    def process(item: Item) -> dict:
        return {"instances": len(_segment_one(segmenter, item.payload, job))}

    def complete(item: Item) -> dict | None:
        import json

        try:
            doc = json.loads(item.outputs[0].read_text(encoding="utf-8"))
        except (OSError, ValueError, UnicodeError):
            return None
        if (not isinstance(doc, dict) or "schema_version" not in doc
                or doc.get("segmenter") != job.segmenter or doc.get("image") != item.label
                or not isinstance(doc.get("instances"), list)):
            return None
        return {"instances": len(doc["instances"])}

    options = {"segmenter": job.segmenter, "conf": job.conf, "annotate": job.annotate}

    def write_summary(result) -> None:
        write_json(job.out / "summary.json", batch_summary(
            "segment", result.records, item_key="image", total_key="images",
            done_outcome="segmented", count_key="instances", interrupted=result.interrupted,
            removed_temp_files=result.removed_temp_files, options=options,
            extra={"segmenter": job.segmenter}))

    result = run_batch(items, job.out, done_outcome="segmented", options=options,
                       process=process, complete=complete, resume=job.resume,
                       desc=f"segment {job.segmenter}", unit="image",
                       write_summary=write_summary)
    done, failed, resumed = (result.count(k) for k in ("segmented", "failed",
                                                       "skipped-resumed"))
    n_instances = sum(r.get("instances", 0) for r in result.records
                      if r["outcome"] == "segmented")
    print(f"segmented {done} of {len(images)} images, {n_instances} instances, {failed} failed"
          + (f", {resumed} resumed" if job.resume else "") + f"; results in {job.out}")
    return 0 if done or resumed or not failed else 1


def _split_path(data: Path, split: Path) -> Path:
    inside = data / split
    return inside if inside.is_file() or not split.is_file() else split


#: NMS IoU of the YOLO models in ``--ap-conf`` runs: Ultralytics' validation default (its
#: ``cfg/default.yaml``, with conf 0.001), so that AP is measured as Ultralytics measures it.
#: The operating point keeps its 0.5. (Runs before this constant kept 0.5 for AP too: on the
#: rendered development views 0.5 / 0.6 / 0.7 gave apple box AP 0.735 / 0.739 / 0.742, mask
#: AP50 0.911 / 0.909 / 0.910.)
AP_NMS_IOU = 0.7


#: Segmenters with a score threshold (``--conf``, ``--ap-conf``).
LEARNED_SEGMENTERS = ("yolo", "boxes+color", "yolo+color", "yolo+refine", "maskrcnn")


def threshold_params(segmenter: str, conf: float | None, nms_iou: float | None = None,
                     option: str = "--conf") -> dict:
    """The segmenter parameters that make a learned segmenter keep detections scoring above
    ``conf`` (the ``yolo`` entry's calyx stage too), with NMS at ``nms_iou`` (None: the
    segmenter's own); ``{}`` for ``conf`` None."""
    if conf is None:
        return {}
    name = segmenter.partition(":")[0]
    if name not in LEARNED_SEGMENTERS:
        raise InputError(f"expected {option} with a learned segmenter {LEARNED_SEGMENTERS}, got "
                         f"{name!r} (the colour rules have no score threshold)")
    expect(0 <= conf < 1, f"{option} in [0, 1)", conf)
    yolo = {"conf": conf, **({"iou": nms_iou} if nms_iou is not None else {})}
    return {"yolo": {**yolo, "calyx_conf": conf},
            "boxes+color": {"detector_params": yolo},
            "yolo+color": {"detector_params": yolo},
            "yolo+refine": {"detector_params": yolo},
            "maskrcnn": {"score_threshold": conf}}[name]


def run_eval_detect(job: DetectEvalJob) -> int:
    from fruitloc.datasets import read_dataset, read_image_list
    from fruitloc.evaluation import (evaluate_detection, markdown_detection,
                                     write_detection_report)
    from fruitloc.segmentation import make_segmenter

    expect(job.conf is None or job.ap_conf is None, "--conf or --ap-conf, not both",
           f"--conf {job.conf} --ap-conf {job.ap_conf}")
    params = (threshold_params(job.segmenter, job.ap_conf, AP_NMS_IOU, "--ap-conf")
              if job.ap_conf is not None else threshold_params(job.segmenter, job.conf))
    segmenter = make_segmenter(job.segmenter, **params)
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
    for s in dataset.dropped_boxes:    # skipped images are reported with the failures
        print(f"fruitloc: warning: left out a box of {s.path}: {s.error}", file=sys.stderr)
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


def finish_report(report: dict, item: str, n_key: str, paths: dict, text: str) -> int:
    """Report the skipped items on stderr, print the summary and the files written; the exit
    code is 1 only when every item failed (a batch with some failures still succeeds)."""
    for failure in report["failures"]:
        print(f"fruitloc: skipped {failure[item]}: {failure['error']}", file=sys.stderr)
    print(text)
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return 0 if report[n_key] or not report["n_failed"] else 1

