"""``fruitloc data convert | show``: annotation files between formats, drawn on their images."""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from fruitloc import _names
from fruitloc.cli._common import bar, report_skipped, warn
from fruitloc.errors import FruitlocError, InputError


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


def add_parser(sub) -> None:
    data = sub.add_parser("data", help="annotation files: convert between formats, draw them")
    data_sub = data.add_subparsers(dest="data_kind", required=True)
    dc = data_sub.add_parser("convert", help="convert annotations between formats")
    dc.add_argument("--from", dest="source_format", required=True, choices=_names.DATA_FORMATS)
    dc.add_argument("--to", dest="target_format", required=True, choices=_names.DATA_FORMATS)
    dc.add_argument("--input", type=Path, required=True, help="annotation file or folder")
    dc.add_argument("--output", type=Path, required=True,
                    help="output folder (coco/via: also a .json file path)")
    ds = data_sub.add_parser("show", help="draw the labels on the images (PNG per image)")
    ds.add_argument("--format", required=True, choices=_names.DATA_FORMATS)
    ds.add_argument("--input", type=Path, required=True, help="annotation file or folder")
    ds.add_argument("--out", type=Path, required=True, help="output folder (NAME.png each)")
    ds.add_argument("--limit", type=int, help="draw at most N images")


def run(args: argparse.Namespace) -> int:
    if args.data_kind == "convert":
        return run_convert(ConvertJob(args.source_format, args.target_format, args.input,
                                      args.output))
    if args.data_kind == "show":
        return run_show(ShowJob(args.format, args.input, args.out, args.limit))
    raise InputError(f"expected a data command among ['convert', 'show'], got {args.data_kind!r}")


def run_convert(job: ConvertJob) -> int:
    from fruitloc.datasets import read_dataset, write_dataset

    dataset = read_dataset(job.source_format, job.input)
    report_skipped(dataset)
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
    report_skipped(dataset)
    images = dataset.images[: job.limit] if job.limit else dataset.images
    sources: dict[str, set[Path]] = {}  # NAME.png -> the images that would be drawn into it
    for labelled in images:
        sources.setdefault(labelled.name, set()).add(labelled.image_path.resolve())
    written, failed = 0, 0
    for labelled in bar(images, "show", "image"):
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
            warn(f"fruitloc: skipped {labelled.image_path}: {exc}")
    print(f"drew {written} of {len(images)} images ({failed} failed, {len(dataset.skipped)} "
          f"annotation files skipped); wrote {job.out}")
    return 0 if written or not (failed or dataset.skipped) else 1
