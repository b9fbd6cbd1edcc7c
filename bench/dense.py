"""Dense stereo benchmark (paper 003): the disparity maps themselves against the rendered truth,
and their time, for OpenCV's SGBM and BM at full and half resolution.

Usage (from the repository root; bench/stereo.py renders the set):

    .venv/bin/python bench/dense.py [--set bench/out/stereo_set] [--count 20] [--repeats 3]

For each scene of the stereo benchmark (1280x960; rectified and rotated + distorted rigs) the
rectified pair's whole-frame disparity map is computed over the disparities of 0.4 m to
infinity and scored by :func:`fruitloc.evaluation.disparity_errors` (end-point error, share
of pixels off by more than 1 and 3 px, coverage) inside the apples and over every surface;
times are medians over scenes of the median of ``--repeats`` runs. Then the matching as
``locate --points dense`` runs it (the band of rows the matched apples span, the disparities
their matches found; the true masks): the localize stage's time less that of ``--points
four``, which it starts from. The 3D positions of ``--points dense`` are in bench/stereo.py's
tables. Writes bench/results/dense.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from stamp import stamp_line, write_report

from stereo import ORACLE, segment_scene

from fruitloc.evaluation import disparity_errors, find_scene_dirs
from fruitloc.pipeline import StereoConfig, StereoLocator
from fruitloc.stereo import DenseConfig, disparity_px
from fruitloc.synth import load_scene

REPO = Path(__file__).resolve().parents[1]
NEAREST_M = 0.4
CONFIGS = {"sgbm, full resolution": DenseConfig(matcher="sgbm", scale=1.0),
           "sgbm, half resolution (default)": DenseConfig(matcher="sgbm", scale=0.5),
           "bm, full resolution": DenseConfig(matcher="bm", scale=1.0),
           "bm, half resolution": DenseConfig(matcher="bm", scale=0.5)}


def localize_ms(scene, views, points: str, config: DenseConfig, repeats: int) -> float:
    """Median ms of the localize stage of one pair with the segmentation ``views`` given."""
    locator = StereoLocator(scene.rig, StereoConfig(points=points, dense=config),
                            segmenter=views)
    return statistics.median(locator.locate(scene.left, scene.right).timing_ms["localize"]
                             for _ in range(repeats))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--set", type=Path, default=REPO / "bench" / "out" / "stereo_set")
    p.add_argument("--count", type=int, default=20)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--md", type=Path, default=REPO / "bench" / "results" / "dense.md")
    args = p.parse_args(argv)
    dirs = find_scene_dirs(args.set)[:args.count]
    rows = {name: {"ms": [], "apples": [], "all": []} for name in CONFIGS}
    in_locate = {name: [] for name in CONFIGS if name.startswith("sgbm")}
    for d in dirs:
        scene = load_scene(d)
        if scene.left_depth_m is None:
            raise SystemExit(f"{d} has no left_depth.png: re-render the set (bench/stereo.py)")
        rect = scene.rig.rectification
        left, right = scene.rig.rectify(scene.left, scene.right)
        nearest_px = rect.fx_px * rect.baseline_m / NEAREST_M
        # what --points dense adds to the localize stage (true masks): against four points
        views = segment_scene(ORACLE, scene, None)
        four_ms = localize_ms(scene, views, "four", DenseConfig(), args.repeats)
        for name, config in CONFIGS.items():
            times = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                disp = disparity_px(left, right, config, max_disparity_px=nearest_px)
                times.append((time.perf_counter() - start) * 1e3)
            rows[name]["ms"].append(statistics.median(times))
            errors = disparity_errors(scene, disp)
            rows[name]["apples"].append(errors["apples"])
            rows[name]["all"].append(errors["all"])
            if name in in_locate:
                in_locate[name].append(localize_ms(scene, views, "dense", config, args.repeats)
                                       - four_ms)

    def pooled(items: list[dict], key: str) -> str:
        # medians over scenes, weighted alike (each scene's own figure)
        values = [i[key] for i in items if i[key] is not None]
        return f"{np.median(values):.3f}" if values else "-"

    lines = ["# Dense stereo: disparity maps against the truth", "",
             f"Command: `.venv/bin/python bench/dense.py {' '.join(argv or sys.argv[1:])}`  ",
             stamp_line(),
             f"{len(dirs)} scenes of {args.set.name} (1280x960, the disparities of {NEAREST_M} m "
             "to infinity searched, the whole frame); medians over the scenes of each scene's "
             "figure. EPE: |estimate - truth| px over the pixels with both; bad1 / bad3: share "
             "of those off by more than 1 / 3 px; coverage: share of the truth's pixels with an "
             "estimate. Target (issue 20): SGBM at 1280x960 <= 120 ms.", "",
             "| matcher | ms per pair | apples: coverage | apples: EPE median px | apples: bad1 "
             "| apples: bad3 | all surfaces: coverage | all: EPE median px | all: bad3 |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, r in rows.items():
        lines.append(f"| {name} | {statistics.median(r['ms']):.0f} | {pooled(r['apples'], 'coverage')} "
                     f"| {pooled(r['apples'], 'epe_px_median')} | {pooled(r['apples'], 'bad1')} "
                     f"| {pooled(r['apples'], 'bad3')} | {pooled(r['all'], 'coverage')} "
                     f"| {pooled(r['all'], 'epe_px_median')} | {pooled(r['all'], 'bad3')} |")
    lines += ["", "As `locate --points dense` matches (the matched apples' rows and disparities, "
              "the true masks), ms per pair:", "", "| matcher | ms per pair in locate |",
              "|---|---:|"]
    lines += [f"| {name} | {statistics.median(ms):.0f} |" for name, ms in in_locate.items()]
    write_report(args.md, lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
