"""Benchmark box-to-mask pseudo-labels against exact synthetic truth.

Not run by CI. Renders ``--count`` synthetic scenes (left view only is used, 640x480 by
default, default sampler: 3-12 apples at 0.5-1.5 m, leaves and branches occluding, lighting
cycling day / overcast / night), takes each apple's truth visible box (``box_left``), makes
pseudo-masks from the boxes exactly as the real applebbch81 boxes get them
(:func:`fruitloc.datasets._pseudo_masks.pseudo_masks`) and reports the mean mask IoU against the
truth visible masks, per method (``ellipse``, ``colour``, ``grabcut``) and per occlusion class,
and the mean IoU of each pseudo-mask's own box with the box it was made from (what a detector
trained on the masks learns as its boxes).
Apples with fewer than ``--min-pixels`` visible pixels are left out (annotators box what they
can see). Writes ``bench/results/pseudo_masks.md``.

Usage (from the repository root)::

    .venv/bin/python bench/pseudo_masks.py                 # 40 scenes, about a minute
    .venv/bin/python bench/pseudo_masks.py --count 10
    .venv/bin/python bench/pseudo_masks.py --dataset out/yolo_s3/dataset   # training boxes
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from fruitloc.datasets import PseudoMaskMethod, pseudo_masks
from fruitloc.metrics import box_iou
from fruitloc.synth import OCCLUSION_CLASSES, render_stereo, sample_stereo_scene, scene_seed

LIGHTINGS = ("day", "overcast", "night")


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 0.0


def _mask_box_iou(mask: np.ndarray, box) -> float:
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if not len(rows):
        return 0.0
    return float(box_iou([cols[0], rows[0], cols[-1] + 1, rows[-1] + 1], box)[0, 0])


def labelled_box_ious(dataset: Path, real_root: Path) -> np.ndarray:
    """IoU of each real training polygon's extent (the box Ultralytics trains on) in a built
    ``dataset`` (``labels/train/real_NAME.txt``) with the labelled box of ``real_root``
    (``labels/NAME.txt``), each polygon against its best-overlapping label."""
    ious = []
    for path in sorted((dataset / "labels" / "train").glob("real_*.txt")):
        rows = (real_root / "labels" / path.name[len("real_"):]).read_text().split("\n")
        label = np.array([r.split() for r in rows if r.strip()], np.float64).reshape(-1, 5)
        boxes = np.c_[label[:, 1:3] - label[:, 3:5] / 2, label[:, 1:3] + label[:, 3:5] / 2]
        for line in path.read_text().splitlines():
            xy = np.array(line.split()[1:], np.float64).reshape(-1, 2)
            ious.append(box_iou(np.r_[xy.min(axis=0), xy.max(axis=0)], boxes).max())
    return np.array(ious)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=40)
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--size", default="640x480", help="WIDTHxHEIGHT of the rendered views")
    parser.add_argument("--min-pixels", type=int, default=100)
    parser.add_argument("--out", type=Path, default=Path("bench/results/pseudo_masks.md"))
    parser.add_argument("--dataset", type=Path, help="instead: a built training dataset "
                        "(OUT/dataset of fruitloc train), whose real polygons' extents are "
                        "compared with the labelled boxes of --real")
    parser.add_argument("--real", type=Path, default=Path("../shared/data/applebbch81"))
    args = parser.parse_args(argv)
    if args.dataset is not None:
        ious = labelled_box_ious(args.dataset, args.real)
        print(f"{len(ious)} real training boxes: IoU with their labels mean {ious.mean():.3f}, "
              f"median {np.median(ious):.3f}, >= 0.75 for {(ious >= 0.75).mean():.1%}")
        return 0
    w, h = (int(v) for v in args.size.split("x"))
    methods = list(PseudoMaskMethod)
    ious: dict[PseudoMaskMethod, list[float]] = {m: [] for m in methods}
    box_ious: dict[PseudoMaskMethod, list[float]] = {m: [] for m in methods}
    classes: list[str] = []
    seconds = dict.fromkeys(methods, 0.0)
    for k in range(args.count):
        s = scene_seed(args.seed, k)
        scene = sample_stereo_scene(s, image_wh=(w, h), lighting=LIGHTINGS[k % 3])
        render = render_stereo(scene, s)
        keep = [a for a in render.truth["apples"]
                if a["box_left"] and a["visible_pixels_left"] >= args.min_pixels]
        if not keep:
            continue
        boxes = np.array([a["box_left"] for a in keep], np.float64)
        truth = np.stack([render.left_visible == a["id"] + 1 for a in keep])
        classes += [a["occlusion"]["left"] for a in keep]
        for m in methods:
            t0 = time.perf_counter()
            masks = pseudo_masks(render.left, boxes, method=m)
            seconds[m] += time.perf_counter() - t0
            ious[m] += [_iou(p, t) for p, t in zip(masks, truth)]
            box_ious[m] += [_mask_box_iou(p, b) for p, b in zip(masks, boxes)]
    n = len(classes)
    cls = np.array(classes)
    lines = ["# Pseudo-masks from boxes vs synthetic truth", "",
             f"`{shlex.join(['bench/pseudo_masks.py', *(argv if argv is not None else sys.argv[1:])])}`"
             f": {args.count} scenes {w}x{h}, {n} apples with >= {args.min_pixels} visible px; "
             "mean mask IoU of the pseudo-mask made from the truth visible box against the "
             "truth visible mask; box IoU: the pseudo-mask's own box against the box.", "",
             "| method | mean IoU | " + " | ".join(OCCLUSION_CLASSES) + " | box IoU | ms / box |",
             "|---|---|" + "---|" * len(OCCLUSION_CLASSES) + "---|---|"]
    for m in methods:
        v = np.array(ious[m])
        per = [f"{v[cls == c].mean():.3f} ({(cls == c).sum()})" if (cls == c).any() else "-"
               for c in OCCLUSION_CLASSES]
        lines.append(f"| {m.value} | {v.mean():.3f} | " + " | ".join(per)
                     + f" | {np.mean(box_ious[m]):.3f} | {1000 * seconds[m] / max(n, 1):.1f} |")
    text = "\n".join(lines) + "\n"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
