"""Per-stage time of `fruitloc locate` on 1280x960 pairs (median over pairs and repeats).

Usage (from the repository root, on a quiet machine):

    .venv/bin/python bench/timing.py [--pairs 12] [--repeats 5] [--segmenters yolo,yolo+color]

Times each StereoLocator stage on the first ``--pairs`` scenes of the stereo benchmark set
(bench/out/stereo_set, rendered by bench/stereo.py) for the colour segmenter's route (the
classical one, with the default centre method and with the papers' four points), and the matching + localization stages alone on one scene with 20
apples (the issue's "20 apples" budget). ``--segmenters`` times those segmenters (with the
default centre method) instead of the configurations and skips the 20 apples. Writes
bench/results/timing.md (or ``--md``) and prints it.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from stamp import stamp_line

from fruitloc.pipeline import DEFAULT_MIN_DEPTH_M, StereoConfig, StereoLocator
from fruitloc.stereo import localize_pairs, match_apples
from fruitloc.synth import load_scene, render_stereo, sample_stereo_scene

ROOT = Path(__file__).resolve().parent
SET = ROOT / "out" / "stereo_set"
OUT = ROOT / "results" / "timing.md"
STAGES = ("rectify", "segment", "match", "localize", "total")


def host_speed_ms(runs: int = 5) -> float:
    """Median time of a fixed pure-Python loop (3 million additions): a yardstick for comparing
    this table with one made on another host, or on this one while it was busier."""
    times = []
    for _ in range(runs):
        start, total = time.perf_counter(), 0
        for i in range(3_000_000):
            total += i
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def stage_medians(scene_dirs, configs: dict[str, StereoConfig], repeats: int
                  ) -> dict[str, dict[str, float]]:
    """Median stage times of each configuration. The configurations take turns on each pair
    (one run of each, ``repeats`` times), so a host whose speed drifts slows them alike."""
    samples = {name: {k: [] for k in STAGES} for name in configs}
    for d in scene_dirs:
        scene = load_scene(d)
        locators = {name: StereoLocator(scene.rig, c) for name, c in configs.items()}
        for locator in locators.values():
            locator.wait_ready(60)
            locator.locate(scene.left, scene.right)  # warm-up: remap tables, first-call costs
        for _ in range(repeats):
            for name, locator in locators.items():
                timing = locator.locate(scene.left, scene.right).timing_ms
                for k in STAGES:
                    samples[name][k].append(timing.get(k, 0.0))
    return {name: {k: statistics.median(v) for k, v in stages.items()}
            for name, stages in samples.items()}


def twenty_apples(repeats: int) -> dict[str, tuple[int, float, float]]:
    """match + localize of 20 unoccluded apples with their true masks (segmentation excluded)."""
    scene = sample_stereo_scene(20, image_wh=(1280, 960), n_apples=20, occluders=False,
                                rectified=True, lighting="overcast", distance_range_m=(0.9, 1.5))
    render = render_stereo(scene, 20)
    rect = scene.rig.rectification
    from fruitloc.types import Instances
    views = [Instances.from_masks(np.array([labels == i + 1 for i in range(len(scene.apples))]))
             for labels in (render.left_visible, render.right_visible)]
    max_disparity_px = rect.fx_px * rect.baseline_m / DEFAULT_MIN_DEPTH_M
    methods = ("four", "sphere", "sphere+texture")
    times = {method: ([], []) for method in methods}  # match ms, localize ms
    for repeat in range(repeats + 1):  # the first round is a warm-up
        for method in methods:  # taking turns, as in stage_medians
            t0 = time.perf_counter()
            m = match_apples(render.left, render.right, views[0].boxes_xyxy, views[1].boxes_xyxy,
                             left_masks=views[0].masks, right_masks=views[1].masks, two_way=True,
                             max_disparity_px=max_disparity_px)
            t1 = time.perf_counter()
            localize_pairs(m.pairs, views[0].masks, views[1].masks, views[0].boxes_xyxy,
                           views[1].boxes_xyxy, rect, method=method, left_image=render.left,
                           right_image=render.right)
            t2 = time.perf_counter()
            if repeat:
                times[method][0].append((t1 - t0) * 1e3)
                times[method][1].append((t2 - t1) * 1e3)
    return {method: (len(m.pairs), statistics.median(match_ms), statistics.median(localize_ms))
            for method, (match_ms, localize_ms) in times.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=12)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--segmenters", help="comma-separated segmenter names to time instead")
    parser.add_argument("--md", type=Path, default=OUT, help="table to write")
    args = parser.parse_args(argv)
    dirs = sorted(SET.glob("scene_*"))[: args.pairs]
    if len(dirs) < args.pairs:
        print(f"expected {args.pairs} scenes in {SET} (run bench/stereo.py first), got {len(dirs)}",
              file=sys.stderr)
        return 2
    before_ms = host_speed_ms()
    configs = {
        "color + sphere (default points)": StereoConfig(segmenter="color"),
        "color + sphere+texture": StereoConfig(segmenter="color", points="sphere+texture"),
        "color + four (paper 000)": StereoConfig(segmenter="color", points="four"),
        "color + four, paper's matching (whole box, one way, whole row)":
            StereoConfig(segmenter="color", points="four", masked_template=False,
                         two_way=False, second_chance=False, border_cut=False,
                         mask_overlap=False, min_depth_m=None),
        "color + sphere, views one after the other":
            StereoConfig(segmenter="color", parallel_views=False)}
    options = ""
    if args.segmenters:
        names = [n.strip() for n in args.segmenters.split(",") if n.strip()]
        configs = {f"{n} + sphere": StereoConfig(segmenter=n) for n in names}
        options = f" --segmenters {','.join(names)} --md {args.md}"
    stages = stage_medians(dirs, configs, args.repeats)
    twenty = {} if args.segmenters else twenty_apples(args.repeats)
    lines = ["# Per-stage time per pair", "",
             f"Command: `.venv/bin/python bench/timing.py --pairs {args.pairs} --repeats "
             f"{args.repeats}{options}`  ", stamp_line(),
             f"{args.pairs} benchmark pairs (1280x960) x {args.repeats} runs each, medians in ms; "
             f"{os.cpu_count()} CPU cores, {platform.processor() or platform.machine()}, "
             f"Python {platform.python_version()}; host yardstick (a 3-million-addition Python "
             f"loop, `host_speed_ms`): {before_ms:.0f} ms before, {host_speed_ms():.0f} ms after.",
             "", "| configuration | " + " | ".join(STAGES) + " |", "|---|" + "---:|" * len(STAGES)]
    for name, med in stages.items():
        lines.append(f"| {name} | " + " | ".join(f"{med[k]:.1f}" for k in STAGES) + " |")
    if twenty:
        lines += ["", "Matching and localization alone, 20 unoccluded apples with true masks "
                  f"(median of {args.repeats} runs):", "",
                  "| centre method | pairs | match ms | localize ms | together ms |",
                  "|---|---:|---:|---:|---:|"]
    for method, (n, match_ms, loc_ms) in twenty.items():
        lines.append(f"| {method} | {n} | {match_ms:.1f} | {loc_ms:.1f} | {match_ms + loc_ms:.1f} |")
    text = "\n".join(lines) + "\n"
    args.md.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
