"""``fruitloc pose``: apple centres, radii and calyx directions from an RGB-D frame, or from a
folder of frames (a batch)."""

from __future__ import annotations

import argparse
from pathlib import Path

from fruitloc._names import DEFAULT_SEGMENTER, POSE_METHOD_NAMES
from fruitloc.cli._common import (INPUT_SCALE_HELP, base_option, check_single_outputs,
                                  diameter_option, format_option, formatted, load_base,
                                  segmenter_name, summary_line)
from fruitloc.errors import InputError

#: Points on each fitted sphere in a ``--clouds`` PLY (a Fibonacci lattice).
SPHERE_PLY_POINTS = 400
CLOUD_RGB, CALYX_RGB, SPHERE_RGB = (40, 200, 60), (230, 40, 40), (160, 160, 160)


def add_parser(sub) -> None:
    p = sub.add_parser("pose", help="apple centres and calyx directions from an RGB-D frame "
                       "or a folder of frames",
                       description="Apple pose from a colour image and an aligned depth image "
                       "(paper 004). Positions are metres in the colour camera's optical frame; "
                       "pose is the unit vector from the apple's centre to its calyx basin.")
    p.add_argument("--color", type=Path, help="colour image")
    p.add_argument("--depth", type=Path, help="aligned depth: 16-bit PNG (units of depth_scale) "
                   "or float32 .npy in metres; 0 or NaN = no measurement")
    p.add_argument("--intrinsics", type=Path, help="YAML/JSON (width, height, fx, fy, cx, cy, "
                   "depth_scale) or a ROS camera_info YAML; in --frames mode a frame's own "
                   "intrinsics file wins")
    p.add_argument("--json", type=Path, dest="json_out", help="write the result JSON here ('-': to stdout)")
    p.add_argument("--annotate", nargs="?", const="", default=None, metavar="PNG",
                   help="write the annotated picture (single frame: to PNG; --frames: as "
                   "NAME.png beside each NAME.json)")
    p.add_argument("--clouds", type=Path, metavar="DIR", help="single frame: write one PLY per "
                   "apple (the cloud used, its calyx basin and the fitted sphere) into DIR")
    p.add_argument("--frames", type=Path, help="folder of frames: NAME_color.EXT + "
                   "NAME_depth.png|npy (+ one intrinsics file), or a folder per frame")
    p.add_argument("--out", type=Path, help="output folder for --frames (NAME.json each, "
                   "summary.json)")
    p.add_argument("--segmenter", default=DEFAULT_SEGMENTER, type=segmenter_name,
                   help=f"apple + calyx segmenter (default {DEFAULT_SEGMENTER})")
    p.add_argument("--input-scale", type=float, metavar="S", help=INPUT_SCALE_HELP)
    p.add_argument("--method", default=POSE_METHOD_NAMES[0], choices=POSE_METHOD_NAMES,
                   help="robust (default: edges left out, RANSAC sphere with a radius prior) "
                   "or paper004 (the paper's steps: linear least-squares sphere)")
    diameter_option(p)
    base_option(p)
    format_option(p)


def _check_single(args: argparse.Namespace) -> Path | None:
    missing = [f for f, v in (("--color", args.color), ("--depth", args.depth),
                              ("--intrinsics", args.intrinsics), ("--json", args.json_out))
               if v is None]
    if missing:
        raise InputError(f"expected {', '.join(missing)} (or --frames DIR --out DIR), got none")
    annotate = Path(args.annotate) if args.annotate else None
    check_single_outputs(args.json_out, annotate, (args.color, args.depth, args.intrinsics))
    if args.clouds is not None and args.clouds.exists() and not args.clouds.is_dir():
        raise InputError(f"expected --clouds to be a folder, got a file at {args.clouds}")
    return annotate


def _sphere_points(centre_m, radius_m: float, n: int = SPHERE_PLY_POINTS):
    import numpy as np

    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5 ** 0.5) * k
    r = np.sqrt(1 - z * z)
    return centre_m + radius_m * np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def write_clouds(folder: Path, apples) -> None:
    """``apple_ID.ply`` per apple: its cloud (green), its basin's (red), its sphere (grey)."""
    import numpy as np

    from fruitloc._io import write_ply

    folder.mkdir(parents=True, exist_ok=True)
    for a in apples:
        parts = [(a.cloud_m, CLOUD_RGB)]
        if a.calyx_cloud_m is not None:
            parts.append((a.calyx_cloud_m, CALYX_RGB))
        parts.append((_sphere_points(a.position_m, a.radius_m), SPHERE_RGB))
        points = np.concatenate([p for p, _ in parts])
        colours = np.concatenate([np.tile(c, (len(p), 1)) for p, c in parts])
        write_ply(folder / f"apple_{a.id:03d}.ply", points, colours)


def _pose_one(locator, args, frame, json_out: Path, annotate: Path | None,
              clouds: Path | None = None, base=None) -> dict:
    from fruitloc._io import write_image, write_json
    from fruitloc.schema import pose_result_to_json, with_base_frame
    from fruitloc.viz import annotate_pose

    result = locator.locate(frame.color_bgr, frame.depth_m)
    doc = with_base_frame(pose_result_to_json(result, segmenter=args.segmenter,
                                              method=args.method), base)
    write_json(json_out, formatted(doc, args))
    if annotate is not None:
        write_image(annotate, annotate_pose(frame.color_bgr, result.instances, result.apples,
                                            frame.intrinsics.K))
    if clouds is not None:
        write_clouds(clouds, result.apples)
    return doc


def _locator(args, intrinsics, segmenter=None):
    from fruitloc.rgbd import PoseConfig, PoseLocator
    from fruitloc.segmentation import rgbd_segmenter

    return PoseLocator(intrinsics, PoseConfig(method=args.method,
                                              diameter_range_m=args.diameter_mm),
                       segmenter=segmenter or rgbd_segmenter(args.segmenter,
                                                             input_scale=args.input_scale))


def _pose_batch(args: argparse.Namespace) -> int:
    from fruitloc._batch import Item, run_batch
    from fruitloc._io import write_json
    from fruitloc.rgbd import discover_frames, load_frame_files, load_intrinsics
    from fruitloc.schema import batch_summary
    from fruitloc.segmentation import rgbd_segmenter

    single = [flag for flag, v in (("--color", args.color), ("--depth", args.depth),
                                   ("--json", args.json_out), ("--clouds", args.clouds)) if v]
    if single:
        raise InputError("expected either --frames DIR --out DIR or a single frame's "
                         f"--color/--depth/--json/--clouds, got --frames with {', '.join(single)}")
    if args.out is None:
        raise InputError("expected --out DIR with --frames, got none")
    if args.out.exists() and not args.out.is_dir():
        raise InputError(f"expected --out to be a folder, got a file at {args.out}")
    frames = discover_frames(args.frames)
    shared = load_intrinsics(args.intrinsics) if args.intrinsics else None
    annotate = args.annotate is not None
    items = [Item(f.name, f.name, f.inputs + ((args.intrinsics,) if args.intrinsics else ()),
                  (args.out / f"{f.name}.json",) + ((args.out / f"{f.name}.png",) if annotate
                                                     else ()),
                  error=f.error, payload=f) for f in frames]
    segmenter = rgbd_segmenter(args.segmenter, input_scale=args.input_scale)  # one for every frame
    base = load_base(args)
    locators: dict = {}

    def process(item: Item) -> dict:
        frame = load_frame_files(item.payload, shared)
        key = frame.intrinsics
        if key not in locators:
            locators[key] = _locator(args, frame.intrinsics, segmenter)
        doc = _pose_one(locators[key], args, frame, item.outputs[0],
                        item.outputs[1] if annotate else None, base=base)
        return {"fruits": len(doc["fruits"])}

    options = {"segmenter": args.segmenter, "method": args.method, "annotate": annotate,
               "intrinsics": str(args.intrinsics) if args.intrinsics else None}
    if args.diameter_mm is not None:   # only when given: earlier batches resume as they are
        options["diameter_range_m"] = list(args.diameter_mm)

    def write_summary(result) -> None:
        write_json(args.out / "summary.json", batch_summary(
            "pose", result.records, item_key="frame", total_key="frames",
            done_outcome="posed", count_key="fruits", interrupted=result.interrupted,
            removed_temp_files=result.removed_temp_files, options=options))

    result = run_batch(items, args.out, done_outcome="posed", options=options, process=process,
                       complete=lambda item: None, resume=False, desc="pose", unit="frame",
                       write_summary=write_summary)
    posed, failed = result.count("posed"), result.count("failed")
    n = sum(r.get("fruits", 0) for r in result.records if r["outcome"] == "posed")
    print(f"posed {posed} of {len(frames)} frames, {n} apples, {failed} failed; results in "
          f"{args.out}")
    return 0 if posed or not failed else 1


def run(args: argparse.Namespace) -> int:
    from fruitloc.rgbd import load_frame

    if args.frames is not None:
        return _pose_batch(args)
    annotate = _check_single(args)
    base = load_base(args)
    frame = load_frame(args.color, args.depth, args.intrinsics)
    doc = _pose_one(_locator(args, frame.intrinsics), args, frame, args.json_out, annotate,
                    args.clouds, base)
    with_pose = sum(f["pose"] is not None for f in doc["fruits"])
    summary_line(f"{len(doc['fruits'])} apples, {with_pose} with a pose (calyx visible); wrote "
                 f"{args.json_out}", args.json_out)
    return 0
