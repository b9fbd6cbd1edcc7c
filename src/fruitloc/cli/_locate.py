"""``fruitloc locate``: 3D apples of one stereo pair, or of a folder of pairs (a batch)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from fruitloc._pairs import find_pairs
from fruitloc.cli._common import (base_option, check_single_outputs, format_option, formatted,
                                  load_base, stereo_config, stereo_options, summary_line)
from fruitloc.errors import InputError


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


def add_parser(sub) -> None:
    loc = sub.add_parser("locate", help="3D apple positions from a stereo pair or a folder of pairs",
                         description="Locate apples in a rectified or calibrated stereo pair. "
                         "Positions are metres in the physical left camera's optical frame.")
    loc.add_argument("--rig", type=Path, help="stereo rig file (OpenCV YAML/XML); in --pairs "
                     "mode a pair folder's own rig.yaml is used where there is one")
    loc.add_argument("--left", type=Path, help="left image")
    loc.add_argument("--right", type=Path, help="right image")
    loc.add_argument("--json", type=Path, dest="json_out", help="write the result JSON here "
                     "('-': to stdout)")
    loc.add_argument("--annotate", nargs="?", const="", default=None, metavar="PNG",
                     help="write the annotated picture (single pair: to PNG, or with no "
                     "PNG beside the --json file as NAME.png; --pairs: as NAME.png beside each "
                     "NAME.json)")
    loc.add_argument("--pairs", type=Path, help="folder of pairs: NAME_left.EXT + NAME_right.EXT "
                     "files, or sub-folders holding left.EXT, right.EXT (and rig.yaml)")
    loc.add_argument("--out", type=Path, help="output folder for --pairs (NAME.json each, "
                     "summary.json)")
    loc.add_argument("--source", help="pairs as they come: a folder of pairs, a side-by-side "
                     "stereo video file, or a UVC side-by-side camera (index or /dev/videoN); "
                     "one JSON document per pair, as a line, to --json (- for stdout)")
    loc.add_argument("--max-frames", type=int, metavar="N", help="--source: stop after N pairs")
    loc.add_argument("--resume", action="store_true", help="--pairs: skip the pairs whose "
                     "NAME.json (and NAME.png) is complete and newer than their images and rig "
                     "(counted as resumed in summary.json)")
    stereo_options(loc)
    base_option(loc)
    format_option(loc)


def _locate_stream(args: argparse.Namespace, config) -> int:
    """``--source``: one compact JSON document per pair, a line each, to ``--json`` (``-``:
    stdout) as soon as it is located; the count on stderr at the end."""
    import json
    import sys

    from fruitloc._io import STDOUT, check_regular_target
    from fruitloc.camera import load_rig
    from fruitloc.pipeline import StereoLocator
    from fruitloc.schema import stereo_result_to_json, with_base_frame

    if args.rig is None or args.json_out is None:
        raise InputError("expected --rig and --json (- for stdout) with --source, got "
                         + ("neither" if args.rig is None and args.json_out is None else
                            "no --rig" if args.rig is None else "no --json"))
    if args.left or args.right or args.pairs or args.out or args.annotate is not None:
        raise InputError("expected --source with --rig and --json only, got --left/--right/"
                         "--pairs/--out/--annotate too")
    if args.max_frames is not None and args.max_frames < 0:
        raise InputError(f"expected --max-frames >= 0, got {args.max_frames}")
    to_stdout = str(args.json_out) == STDOUT
    if not to_stdout:
        check_regular_target(args.json_out, "--json")
    base = load_base(args)
    locator = StereoLocator(load_rig(args.rig), config)
    if Path(args.source).is_dir():
        own = [p[0] for p in find_pairs(Path(args.source)) if p[3] is not None]
        if own:   # a stream has one rig; --pairs reads each folder's own
            print(f"fruitloc locate: warning: --source uses --rig for every pair; the rig.yaml "
                  f"of {len(own)} pair folders (such as {own[0]}) is not read (--pairs DIR "
                  "--out DIR reads them)", file=sys.stderr)
    n_pairs = n_fruits = 0
    out = sys.stdout if to_stdout else open(args.json_out, "w", encoding="utf-8")
    try:
        for name, result in locator.stream(args.source, max_frames=args.max_frames):
            doc = with_base_frame(stereo_result_to_json(
                result, segmenter=config.segmenter, points=config.points), base)
            doc.update(source=str(args.source), name=name)
            out.write(json.dumps(formatted(doc, args)) + "\n")
            out.flush()
            n_pairs += 1
            n_fruits += len(doc["fruits"])
    finally:
        if not to_stdout:
            out.close()
    print(f"located {n_pairs} pairs of {args.source}, {n_fruits} apples; wrote {args.json_out}",
          file=sys.stderr)
    return 0


def _locate_job(args: argparse.Namespace) -> LocateJob:
    if args.max_frames is not None:
        raise InputError("expected --max-frames with --source, got it without")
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
    if args.annotate == "" and not batch:
        if str(args.json_out) == "-":
            raise InputError("expected --annotate PNG with --json - (no file to put the "
                             "picture beside), got --annotate without a file name")
        annotate = args.json_out.with_suffix(".png")
    if not batch:  # every output checked now, not after the JSON is already written
        check_single_outputs(args.json_out, annotate, (args.left, args.right, args.rig))
    return LocateJob(args.rig, args.left, args.right, args.json_out, annotate, args.pairs,
                     args.out, batch and args.annotate is not None,
                     bool(getattr(args, "resume", False)))


def _locate_one(locator, config, left_path: Path, right_path: Path, json_out: Path,
                annotate: Path | None, base=None, args=None) -> dict:
    from fruitloc._io import read_image, write_image, write_json
    from fruitloc.schema import stereo_result_to_json, with_base_frame

    result = locator.locate(read_image(left_path), read_image(right_path))
    doc = with_base_frame(stereo_result_to_json(result, segmenter=config.segmenter,
                                                points=config.points), base)
    doc["left"], doc["right"] = str(left_path), str(right_path)
    write_json(json_out, formatted(doc, args))
    if annotate is not None:
        write_image(annotate, annotated(result))
    return doc


def annotated(result):
    """The annotated picture of a stereo result (both rectified views)."""
    from fruitloc.viz import annotate_stereo
    return annotate_stereo(result.left_rect, result.right_rect, result.left, result.right,
                           result.fruits, left_only=result.left_only,
                           right_only=result.matches.right_only, unmatched=result.unmatched,
                           unlocalized=result.failed)


def _locate_batch(job: LocateJob, config, base=None, job_args=None) -> int:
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
                          item.outputs[1] if job.annotate_batch else None, base, job_args)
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
    if config.diameter_range_m is not None:   # only when given: earlier batches resume as they are
        options["diameter_range_m"] = list(config.diameter_range_m)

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


def run(args: argparse.Namespace) -> int:
    from fruitloc.camera import load_rig
    from fruitloc.pipeline import StereoLocator

    config = stereo_config(args)
    if args.source is not None:
        return _locate_stream(args, config)
    job = _locate_job(args)
    base = load_base(args)
    if job.pairs is not None:
        return _locate_batch(job, config, base, args)
    doc = _locate_one(StereoLocator(load_rig(job.rig), config), config, job.left, job.right,
                      job.json_out, job.annotate, base, args)
    r = doc["rejected"]
    summary_line(f"{len(doc['fruits'])} apples located ({r['left_only']} left only, "
                 f"{r['right_only']} right only, {r['unmatched']} unmatched); wrote "
                 f"{job.json_out}", job.json_out)
    return 0
