"""``fruitloc segment``: apple instances of an image, or of a folder of images (a batch)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from fruitloc._names import IMAGE_SUFFIXES
from fruitloc.cli._common import (AUGMENT_HELP, CONF_HELP, DEFAULT_SEGMENTER, INPUT_SCALE_HELP,
                                  SEGMENTER_HELP, photo_segmenter, segmenter_name,
                                  threshold_params)
from fruitloc.errors import InputError, expect


@dataclass(frozen=True)
class SegmentJob:
    image: Path
    out: Path
    segmenter: str
    annotate: bool = False  # also NAME.png: the instances drawn on the image
    conf: float | None = None  # score threshold of a learned segmenter (None: its own)
    resume: bool = False  # a folder: skip images whose outputs are complete and newer
    input_scale: float | None = None  # the YOLO model's input scale (None: the photo scale)
    augment: bool | None = None  # the YOLO model's mirrored pass (None: the model's default)


def add_parser(sub) -> None:
    seg = sub.add_parser("segment", help="apple instances of an image or a folder -> NAME.json "
                         "each (boxes, scores, COCO RLE masks)")
    seg.add_argument("--image", type=Path, required=True, help="image file or folder of images")
    seg.add_argument("--out", type=Path, required=True, help="output folder")
    seg.add_argument("--segmenter", default=DEFAULT_SEGMENTER, type=segmenter_name,
                     help=SEGMENTER_HELP)
    seg.add_argument("--annotate", action="store_true",
                     help="also write NAME.png: each instance's mask, box and label drawn")
    seg.add_argument("--conf", type=float, metavar="C", help=CONF_HELP)
    seg.add_argument("--input-scale", type=float, metavar="S", help=INPUT_SCALE_HELP)
    seg.add_argument("--augment", action=argparse.BooleanOptionalAction, help=AUGMENT_HELP)
    seg.add_argument("--resume", action="store_true", help="a folder: skip the images whose "
                     "NAME.json (and NAME.png) is complete and newer than the image (counted "
                     "as resumed in summary.json)")


def run(args: argparse.Namespace) -> int:
    return run_segment(SegmentJob(args.image, args.out, args.segmenter, args.annotate, args.conf,
                                  args.resume, args.input_scale, args.augment))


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

    segmenter = photo_segmenter(job.segmenter, threshold_params(job.segmenter, job.conf),
                                job.input_scale, job.augment)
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
