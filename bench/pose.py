"""RGB-D pose benchmark: ``fruitloc eval pose`` on rendered frames, every variety and light.

Usage (from the repository root):

    .venv/bin/python bench/pose.py [--count 40] [--seed 0] [--md bench/results/pose.md]

Renders ``--count`` 640x480 frames (``fruitloc.synth.synth_rgbd``'s seeding, apples 0.4-1.2 m,
the D435-like depth error model on) into ``bench/out/pose_set`` (``pose_dev`` for the
development seed 1, the only set parameters are chosen on), cycling lighting (day, overcast,
night, sun, backlight) and variety (red, bicolour, yellow, green) frame by frame, and camera
effects on every other block of 20. Then evaluates the ``robust`` and ``paper004`` methods
with the default segmenter and with the truth's own masks (``oracle``: the geometry alone),
and writes a Markdown table of paper 004's figures (and the issue's targets) with the
per-method reports beside it; then the speed targets as medians of ``--repeats`` runs, and
the stereo pose (both methods) on the stereo benchmark's scenes (``bench/stereo.py``'s set).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from stamp import stamp_line, write_report

from fruitloc.evaluation import evaluate_pose, find_frame_dirs, write_pose_report
from fruitloc.rgbd import PoseConfig
from fruitloc.segmentation import DEFAULT_SEGMENTER, rgbd_segmenter
from fruitloc.synth import D435, render_rgbd, sample_rgbd_scene, scene_seed, write_rgbd_frame

REPO = Path(__file__).resolve().parent.parent
LIGHTINGS = ("day", "overcast", "night", "sun", "backlight")
VARIETIES = ("red", "bicolour", "yellow", "green")
BENCH_SEED, DEV_SEED = 0, 1


def frame_options(k: int) -> dict:
    return {"lighting": LIGHTINGS[k % 5], "variety": VARIETIES[(k // 5) % 4],
            "camera_effects": (k // 20) % 2 == 1}


def ensure_frames(folder: Path, count: int, seed: int) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    for k in range(count):
        d = folder / f"frame_{k:04d}"
        if (d / "truth.json").is_file():
            continue
        s = scene_seed(seed, k)
        scene = sample_rgbd_scene(s, **frame_options(k))
        write_rgbd_frame(render_rgbd(scene, np.random.default_rng([s, 1]), depth_model=D435),
                         scene, d)
    return find_frame_dirs(folder)[:count]


def row(name: str, r: dict) -> str:
    b = r["by_calyx_visibility"]

    def f(v, fmt=".1f"):
        return "-" if v is None else format(v, fmt)

    return (f"| {name} | {f(r['recall'], '.3f')} | {f(r['precision'], '.3f')} "
            f"| {f(r['centre_error_mm']['median'], '.2f')} / {f(r['centre_error_mm']['p95'], '.1f')} "
            f"| {f(r['diameter_error_mm']['median'], '.2f')} "
            f"| {f(b['full']['angle_error_deg']['mean'])} ({b['full']['n_with_pose']}/{b['full']['n_matched']}) "
            f"| {f(b['partial']['angle_error_deg']['mean'])} ({b['partial']['n_with_pose']}/{b['partial']['n_matched']}) "
            f"| {f(r['angle_error_deg']['median'])} | {r['false_poses']} "
            f"| {f(r['ms_per_apple_after_segmentation'], '.2f')} "
            f"| {f(r['timing_ms']['total']['median'], '.0f')} |")


def stereo_pose_lines(stereo_set: Path) -> list[str]:
    """The stereo pose (``locate --pose``, both methods) on the stereo benchmark's scenes: angle
    errors by the truth's calyx visibility in both views."""
    from fruitloc.evaluation import evaluate_stereo, find_scene_dirs
    from fruitloc.pipeline import StereoConfig

    if not stereo_set.is_dir():
        return ["", f"(no stereo pose: {stereo_set} is absent; bench/stereo.py renders it)"]
    dirs = find_scene_dirs(stereo_set)

    def f(v):
        return "-" if v is None else f"{v:.1f}"

    lines = ["", f"Stereo pose (`locate --pose`, default segmenter, `sphere` centres) on the "
             f"{len(dirs)} pairs of the stereo benchmark ({stereo_set.name}); angle error mean "
             "(median) in degrees, (apples with a pose / matched apples) by the truth's calyx "
             "visibility in both views; false poses: a pose where the truth sees no calyx in "
             "one view or both.", "",
             "| method | full | partial | false poses | all poses: mean / median |",
             "|---|---:|---:|---:|---:|"]
    for method in ("robust", "paper004"):
        p = evaluate_stereo(dirs, StereoConfig(pose=True, pose_method=method),
                            progress=False)["pose"]
        by, every = p["by_calyx_visibility"], p["angle_error_deg"]
        cells = [f"{f(by[c]['angle_error_deg']['mean'])} ({f(by[c]['angle_error_deg']['median'])}) "
                 f"({by[c]['n_with_pose']}/{by[c]['n_matched']})" for c in ("full", "partial")]
        lines.append(f"| {method} | {cells[0]} | {cells[1]} | {by['none']['n_with_pose']} "
                     f"| {f(every['mean'])} / {f(every['median'])} |")
    return lines


def timing_lines(dirs: list[Path], segmenter, repeats: int) -> list[str]:
    """The speed targets, as medians of ``repeats`` runs over the frames: the default
    ``robust`` pose after segmentation (the segmenter's output of each frame computed once and
    replayed), per apple; and the whole call, segmentation included, per frame."""
    from fruitloc.rgbd import PoseLocator, load_frame

    frames = [load_frame(d / "color.png", d / "depth.png", d / "intrinsics.yaml") for d in dirs]
    found = [segmenter(f.color_bgr) for f in frames]
    per_apple, per_frame = [], []
    for _ in range(repeats):
        pose_ms, n = 0.0, 0
        for frame, inst in zip(frames, found):
            r = PoseLocator(frame.intrinsics, segmenter=lambda _image, i=inst: i).locate(
                frame.color_bgr, frame.depth_m)
            pose_ms += r.timing_ms["pose"]
            n += len(r.apples)
        per_apple.append(pose_ms / max(n, 1))
        per_frame.append(float(np.median([
            PoseLocator(f.intrinsics, segmenter=segmenter).locate(f.color_bgr, f.depth_m)
            .timing_ms["total"] for f in frames])))
    return ["", f"Speed ({repeats} runs over the {len(frames)} frames, median of the runs; "
            f"`{DEFAULT_SEGMENTER}` / `robust`): {np.median(per_apple):.2f} ms per apple after "
            f"segmentation (runs {min(per_apple):.2f}-{max(per_apple):.2f}), "
            f"{np.median(per_frame):.0f} ms per frame, segmentation included (medians over "
            f"the frames {min(per_frame):.0f}-{max(per_frame):.0f})."]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=40)
    p.add_argument("--seed", type=int, default=BENCH_SEED)
    p.add_argument("--md", type=Path, default=REPO / "bench" / "results" / "pose.md")
    p.add_argument("--stereo-set", type=Path, default=REPO / "bench" / "out" / "stereo_set",
                   help="stereo scenes for the stereo pose (bench/stereo.py's set; skipped "
                   "where absent)")
    p.add_argument("--repeats", type=int, default=5, help="runs of the speed measurement")
    args = p.parse_args(argv)
    name = "pose_set" if args.seed == BENCH_SEED else ("pose_dev" if args.seed == DEV_SEED
                                                       else f"pose_seed{args.seed}")
    dirs = ensure_frames(REPO / "bench" / "out" / name, args.count, args.seed)
    seg = rgbd_segmenter(DEFAULT_SEGMENTER)
    seg(np.zeros((480, 640, 3), np.uint8))                   # load the models before timing
    lines = [
        "# RGB-D pose benchmark", "",
        f"Command: `.venv/bin/python bench/pose.py --count {args.count} --seed {args.seed}`  ",
        stamp_line(), "",
        f"{len(dirs)} rendered 640x480 frames (seed {args.seed}; apples 0.4-1.2 m; lighting and "
        "variety cycled frame by frame; D435-like depth errors). Recall: of the apples at least "
        "70 % visible; angle error: paper 004's arccos formula, mean (apples with a pose / "
        "matched) by the truth's calyx visibility; false poses: a pose given where the calyx "
        "is not visible. Targets (issue 18): full <= 6 deg, partial <= 12 deg mean; centre "
        "median <= 3 mm; diameter median <= 2 mm; recall >= 0.95; <= 5 ms per apple after "
        "segmentation; the whole frame <= 150 ms.", "",
        "| segmenter / method | recall | precision | centre error median / p95 mm "
        "| diameter error median mm | angle full (deg) | angle partial (deg) "
        "| angle median, all (deg) | false poses | ms per apple after segmentation "
        "| ms per frame |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    reports = {}
    for segname, segmenter in ((DEFAULT_SEGMENTER, seg), ("oracle", "oracle")):
        for method in ("robust", "paper004"):
            start = time.perf_counter()
            r = evaluate_pose(dirs, PoseConfig(method=method), segmenter=segmenter)
            key = f"{segname} / {method}"
            reports[key] = r
            lines.append(row(key, r))
            print(f"{key}: {time.perf_counter() - start:.0f} s", file=sys.stderr)
            stem = args.md.with_name(f"{args.md.stem}_{segname.replace('+', '_')}_{method}")
            write_pose_report(r, stem)
    n_apples = sum(r["n_true"] for r in reports.values()) // len(reports)
    lines += ["", f"True apples: {n_apples}. ms per frame: median over frames of the whole "
              "call, segmentation included, on this machine's 2 cores. Full reports (JSON, "
              "Markdown, plot) beside this file: pose_<segmenter>_<method>.*"]
    lines += timing_lines(dirs, seg, args.repeats)
    lines += stereo_pose_lines(args.stereo_set)
    write_report(args.md, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
