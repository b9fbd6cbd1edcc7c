"""Picking trials in simulation (issue 21): success per occlusion class for the default centre
method and for the papers' four points, on the same trials, with paper 002's class mix and a
uniform one, with one look (paper 002's protocol) and with the default number of looks;
APF-A* against the straight baseline on the paper mix.

Usage (from the repository root):

    .venv/bin/python bench/picking.py [--trials 70] [--segmenter yolo+refine] [--image-size 640x480]
        [--looks 5] [--md bench/results/picking.md]

Each trial is prepared once (scene, render, target: :func:`fruitloc.sim.prepare_trial`) and
run for every configuration, so the rows of a table differ only in what the configuration
changes. The paper mix runs from seed 0, the uniform mix from seed 1.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

import numpy as np
from stamp import stamp_line, write_report

from fruitloc._names import DEFAULT_SEGMENTER
from fruitloc.cli._common import size_wh
from fruitloc.pipeline import StereoConfig, StereoLocator
from fruitloc.sim import (PickingWorld, Planner, TrialOptions, prepare_trial, run_trial,
                          summarize, summary_markdown, trial_classes)

REPO = Path(__file__).resolve().parents[1]
TARGETS = "success >= 95 % for slight and moderate, >= 80 % for severe (default method)"


class _LocateOnce:
    """A locator that locates each pair it is shown once and hands the result to every run
    after: the configurations that differ only in planner or looks share the localisations."""

    def __init__(self, locator) -> None:
        self.locator, self.results = locator, {}

    def locate(self, left, right):
        key = hashlib.blake2b(np.ascontiguousarray(left)).digest()
        if key not in self.results:
            self.results[key] = self.locator.locate(left, right)
        return self.results[key]


def run_mix(world, mix: str, seed: int, n: int, segmenter: str, baseline: bool,
            image_wh: tuple[int, int], looks: int) -> dict:
    """Rows per configuration name for ``n`` trials of ``mix``: each centre method with one
    look and with ``looks``, and (``baseline``) the straight planner."""
    configs = {p: StereoConfig(segmenter=segmenter, points=p, pose=True, parallel_views=False)
               for p in ("sphere", "four")}
    runs = {f"points={p}, looks={k}": (p, TrialOptions(looks=k))
            for k in dict.fromkeys((1, looks)) for p in configs}
    if baseline:
        runs[f"points=sphere, looks={looks}, planner=straight"] = (
            "sphere", TrialOptions(looks=looks, planner=Planner.STRAIGHT))
    rows: dict[str, list[dict]] = {name: [] for name in runs}
    for i, occlusion in enumerate(trial_classes(n, mix)):
        setup = prepare_trial(seed, i, occlusion, image_wh=image_wh)
        if setup is None:
            continue
        locators = {p: _LocateOnce(StereoLocator(setup.scene.rig, c)) for p, c in configs.items()}
        for name, (points, options) in runs.items():
            rows[name].append(run_trial(world, locators[points], setup, options))
        print(f"{mix} {i + 1}/{n}", file=sys.stderr, flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=70)
    p.add_argument("--segmenter", default=DEFAULT_SEGMENTER)
    p.add_argument("--image-size", type=size_wh, default=(640, 480),
                   help="rendered WxH (default 640x480)")
    p.add_argument("--looks", type=int, default=TrialOptions().looks,
                   help="looks at a target not found, the first included (rows with 1 and with "
                   "this many)")
    p.add_argument("--md", type=Path, default=REPO / "bench" / "results" / "picking.md")
    args = p.parse_args(argv)
    image_wh = args.image_size
    size = f"{image_wh[0]}x{image_wh[1]}"
    t0 = time.perf_counter()
    sections = []
    with PickingWorld() as world:
        for mix, seed, baseline in (("paper", 0, True), ("uniform", 1, False)):
            rows = run_mix(world, mix, seed, args.trials, args.segmenter, baseline,
                           image_wh, args.looks)
            for name, rs in rows.items():
                sections += summary_markdown(summarize(rs), f"{mix} mix (seed {seed}), {name}")
                sections.append("")
    minutes = (time.perf_counter() - t0) / 60
    lines = ["# Picking trials in simulation", "",
             f"Command: `.venv/bin/python bench/picking.py --trials {args.trials} --segmenter "
             f"{args.segmenter} --image-size {size} --looks {args.looks}`  ", stamp_line(), "",
             f"{args.trials} trials per mix, images {size}, pose on, APF-A* unless named; "
             f"{minutes:.1f} min in all. Targets (issue 21): {TARGETS}. Definitions: "
             "docs/simulation.md.", "", *sections]
    write_report(args.md, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
