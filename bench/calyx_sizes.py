"""Calyxes found by size: which true calyxes the `yolo` segmenter finds (mask IoU >= 0.5).

Usage (from the repository root; not run by CI)::

    .venv/bin/python bench/calyx_sizes.py [--data out/synth_test/images/train]

For each true calyx of a YOLO-format folder of rendered views (exact masks): its area in pixels
(rasterised as COCOeval does) and whether a predicted calyx overlaps it by mask IoU >= 0.5,
predictions taken highest score first, each used once (as COCO matches them). Prints, per size
class, the count, the share of all calyxes and the share found, and the mask AP50 a segmenter
would reach finding every calyx of that class and all larger ones and nothing else (with
precision 1 up to that recall, AP50 is the recall): where the 0.85 target is out of reach.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from fruitloc.datasets import read_dataset
from fruitloc.metrics import mask_iou, truth_mask
from fruitloc.segmentation import make_segmenter

SIZE_CLASSES_PX = ((120, None), (60, 120), (30, 60), (0, 30))  # largest first


def found_calyxes(truth: list[np.ndarray], predicted: list[tuple[float, np.ndarray]]
                  ) -> np.ndarray:
    """(N,) bool: which ``truth`` masks a prediction ``(score, mask)`` matches at IoU >= 0.5."""
    found = np.zeros(len(truth), bool)
    for _, mask in sorted(predicted, key=lambda p: -p[0]):
        ious = [(mask_iou(mask, t) if not found[k] else -1.0) for k, t in enumerate(truth)]
        if ious and max(ious) >= 0.5:
            found[int(np.argmax(ious))] = True
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="out/synth_test/images/train")
    args = parser.parse_args(argv)
    dataset = read_dataset("yolo", args.data)
    segmenter = make_segmenter("yolo")
    areas, found = [], []
    for item in dataset.images:
        truth = [truth_mask(a, item.size_wh) for a in item.annotations if a.label == "calyx"]
        if not truth:
            continue
        calyx = segmenter(cv2.imread(str(item.image_path))).of_label("calyx")
        predicted = list(zip(calyx.scores.tolist(), calyx.masks))
        areas += [int(t.sum()) for t in truth]
        found += found_calyxes(truth, predicted).tolist()
    areas_px, found = np.array(areas), np.array(found)
    print(f"{args.data}: {len(areas_px)} true calyxes, {found.mean():.3f} found at mask IoU >= 0.5")
    print("\n| calyx area, px | calyxes | share | found | AP50 if this and all larger were found |")
    print("|---|---:|---:|---:|---:|")
    larger = 0
    for lo, hi in SIZE_CLASSES_PX:
        inside = (areas_px >= lo) & (areas_px < (hi if hi is not None else np.inf))
        larger += inside.sum()
        label = f">= {lo}" if hi is None else f"{lo}-{hi}"
        rate = f"{found[inside].mean():.2f}" if inside.any() else "-"
        print(f"| {label} | {inside.sum()} | {inside.mean():.3f} | {rate} | "
              f"{larger / len(areas_px):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
