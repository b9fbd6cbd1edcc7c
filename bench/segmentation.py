"""Benchmark the registered segmenters: box precision / recall / F1 at IoU >= 0.5, ms per image.

Not run by CI. Real photos: applebbch81 ``val.txt`` (AppleBBCH81, LatHort / CC BY 4.0); boxes
hug the visible apple parts and include partly hidden apples. Synthetic scenes: the left images
of ``fruitloc.synth.synth_stereo`` when that module exists.

Usage (from the repository root)::

    .venv/bin/python bench/segmentation.py         # tables -> bench/results/segmentation.md
    .venv/bin/python bench/segmentation.py --tune  # tune the default on a train subsample

``--tune`` searches the ``color`` rule's thresholds (and ``min_area_px``) on a seeded random
subsample of ``train.txt`` only, never on val, and prints the best settings by box F1; the
chosen values are the ``TUNED_*`` constants in ``fruitloc/segmentation/_color.py``.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from fruitloc.metrics import DetectionCounts
from fruitloc.errors import FruitlocError
from fruitloc.segmentation import (
    DEFAULT_SEGMENTER,
    SEGMENTERS,
    apple_segmenter,
    hsv_window_mask,
    make_segmenter,
    split_instances,
)

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data"
DEFAULT_OUT = REPO / "bench" / "results" / "segmentation.md"
IOU_THRESHOLD = 0.5
TUNE_TILES = 100  # train tiles in the tuning subsample (2 shared cores: keep it short)
TUNE_SEED = 0
SYNTH_SCENES = 20
SYNTH_SEED = 0

# Values tried by --tune: the color rule's keyword parameters and split_instances'.
TUNE_GRID: dict[str, tuple] = {
    "hue_low_max": (8, 10, 12, 15),
    "hue_high_min": (130, 140, 150, 160),
    "saturation_min": (20, 30, 40, 60, 80, 100),
    "value_min": (20, 40, 60, 90),
    "open_radius_px": (1, 2, 3, 4, 5),
    "close_radius_px": (3, 5, 7, 9, 11),
    "saddle_fraction": (0.5, 0.6, 0.7, 0.8, 0.9, 1.0),
    "min_area_px": (300, 450, 600, 800, 1000, 1300),
}
TUNE_PASSES = 2  # coordinate-descent sweeps over TUNE_GRID


# The paragraph proposed for README beside the tables (numbers from the tuning run, which
# reads train only; the val and synthetic numbers are in the tables above it).
README_TEXT = """\
### Classical segmentation: which rule is the default, and why

`fruitloc.segmentation` implements the four colour rules of paper 001 s2.3 exactly as the
paper states them (`hue`: H in [0, 20] or [160, 179]; `otsu-r`: Otsu on R; `otsu-a`: Otsu
on Lab a; `chromatic`: R - G > 0 and (R - G) / (R - B) > 1), each followed by the same
instance split (`split_instances`: open, close, fill holes, distance-transform seeds that
must be separated by a dip, watershed by steepest ascent, drop pieces under `min_area_px`,
score = circularity). The default, `color`, is an HSV window: H <= 10 or H >= 150,
S >= 40, V >= 20. Its four thresholds and the split settings (open radius 3 px, close
radius 7 px, saddle fraction 0.8, min area 1000 px) were chosen by coordinate descent on box
F1 at IoU 0.5 over 100 seeded tiles of applebbch81 `train.txt` only
(`.venv/bin/python bench/segmentation.py --tune`: F1 0.607, recall 0.471, precision 0.850
on those tiles; on a second 100-tile train sample min areas 600 and 1000 tie at F1 0.569,
and 1000 was kept for its precision, 0.80 against 0.66). The paper's rules use the same split.

On the real photos the paper's own choice, `chromatic`, is precise but finds few apples:
with the paper's thresholds its two equations amount to R > G, R >= B and B > G, and sunlit
apples with yellow flanks have G >= B. `hue` and `otsu-a` find more apples but also grey
sky and bark (OpenCV gives grey hue 0; Otsu always splits off a class, apple or not, and
grey has a higher a than leaves), and `otsu-r` mostly picks bright sky. The saturation
floor of `color` removes the grey and brown background that defeats `hue`, hence the
default. Limits: boxes hug visible apple
parts and include partly hidden apples, which a colour rule splits into fragments or misses
(recall stays below one half); `min_area_px` is in pixels for 640 x 640 tiles and should
scale with image area; on the synthetic scenes (1280 x 960, saturated red apples on green)
`hue` and `color` do about equally well.
"""


@dataclass(frozen=True)
class Item:
    image_path: Path
    boxes_xyxy: np.ndarray  # (N, 4) float, pixels, or fractions of the image when normalised
    normalised: bool = False


def load_yolo_split(root: Path, split: str) -> list[Item]:
    """Items of ``root/split`` (a list of image paths); YOLO labels ``0 cx cy w h`` normalised."""
    items = []
    for rel in (root / split).read_text().split():
        image_path = root / rel
        label_path = root / "labels" / (Path(rel).stem + ".txt")
        rows = [line.split() for line in label_path.read_text().splitlines() if line.strip()]
        boxes = np.zeros((0, 4))
        if rows:
            cx, cy, w, h = np.array([[float(v) for v in r[1:5]] for r in rows]).T
            boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
        items.append(Item(image_path, boxes, normalised=True))
    return items


def evaluate(segmenter, items: list[Item], images: dict[Path, np.ndarray] | None = None
             ) -> tuple[dict[str, float], float]:
    """Box counts at IoU >= 0.5 and the median milliseconds per image of ``segmenter``."""
    counts = DetectionCounts()
    times_ms = []
    for item in items:
        image = images[item.image_path] if images is not None else cv2.imread(str(item.image_path))
        if image is None:
            raise SystemExit(f"cannot read {item.image_path}")
        h, w = image.shape[:2]
        truth = item.boxes_xyxy * np.array([w, h, w, h]) if item.normalised else item.boxes_xyxy
        start = time.perf_counter()
        found = segmenter(image)
        times_ms.append(1000 * (time.perf_counter() - start))
        if "apple" in found.label_names:
            found = found.of_label("apple")
        counts.update(found.boxes_xyxy, truth, IOU_THRESHOLD)
    return counts.compute(), float(np.median(times_ms)) if times_ms else float("nan")


def synth_items(out_dir: Path) -> list[Item] | None:
    """Left images and visible ``box_left`` truths of synthetic scenes (None without synth)."""
    try:
        from fruitloc.synth import synth_stereo  # written in parallel; guarded
    except ImportError:
        return None
    items = []
    for folder in synth_stereo(out_dir, SYNTH_SCENES, SYNTH_SEED, progress=False):
        truth = json.loads((folder / "truth.json").read_text())
        boxes = [a["box_left"] for a in truth["apples"] if a.get("box_left") is not None]
        items.append(Item(folder / "left.png", np.array(boxes, np.float64).reshape(-1, 4)))
    return items


def table(rows: list[tuple[str, dict[str, float], float]]) -> str:
    lines = ["| segmenter | recall | precision | F1 | TP | FP | FN | ms / image (median) |",
             "|---|---|---|---|---|---|---|---|"]
    for name, m, ms in rows:
        label = f"`{name}`" + (" (default)" if name == DEFAULT_SEGMENTER else "")
        lines.append(f"| {label} | {m['recall']:.3f} | {m['precision']:.3f} | {m['f1']:.3f} | "
                     f"{m['tp']} | {m['fp']} | {m['fn']} | {ms:.1f} |")
    return "\n".join(lines)


def tune(root: Path) -> None:
    """Coordinate descent on box F1 over TUNE_GRID, on TUNE_TILES seeded train tiles."""
    items = load_yolo_split(root, "train.txt")
    rng = np.random.default_rng(TUNE_SEED)
    items = [items[i] for i in sorted(rng.choice(len(items), TUNE_TILES, replace=False))]
    images = {it.image_path: cv2.imread(str(it.image_path)) for it in items}
    params = {p.name: p.default
              for fn in (hsv_window_mask, split_instances)
              for p in inspect.signature(fn).parameters.values() if p.name in TUNE_GRID}
    cache: dict[tuple, dict[str, float]] = {}

    def score(trial: dict) -> dict[str, float]:
        key = tuple(sorted(trial.items()))
        if key not in cache:
            cache[key] = evaluate(make_segmenter("color", **trial), items, images)[0]
            m = cache[key]
            print(f"f1 {m['f1']:.3f} r {m['recall']:.3f} p {m['precision']:.3f} {trial}",
                  flush=True)
        return cache[key]

    best = score(params)
    for _ in range(TUNE_PASSES):
        for name, values in TUNE_GRID.items():
            for value in values:
                trial = {**params, name: value}
                if score(trial)["f1"] > best["f1"]:
                    params, best = trial, score(trial)
    print(f"\nbest on {TUNE_TILES} train tiles (seed {TUNE_SEED}): f1 {best['f1']:.3f} "
          f"recall {best['recall']:.3f} precision {best['precision']:.3f}\n  {params}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA,
                        help="folder holding applebbch81/ (default: ../shared/data)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--tune", action="store_true",
                        help="grid-search the color rule on a train subsample instead")
    args = parser.parse_args(argv)
    root = args.data / "applebbch81"
    if not (root / "val.txt").is_file():
        print(f"applebbch81 not found at {root} (pass --data FOLDER holding applebbch81/)",
              file=sys.stderr)
        return 1
    if args.tune:
        tune(root)
        return 0

    command = ".venv/bin/python bench/segmentation.py" + (
        f" --data {args.data}" if args.data != DEFAULT_DATA else "")
    val = load_yolo_split(root, "val.txt")
    n_boxes = sum(len(it.boxes_xyxy) for it in val)
    rows = []
    built = {}
    for name in SEGMENTERS:
        try:
            built[name] = apple_segmenter(name)   # apples only (no calyx stage)
        except FruitlocError as exc:  # a backend without a default model (maskrcnn)
            print(f"{name}: skipped ({exc})", file=sys.stderr)
    for name, segmenter in built.items():
        metrics, ms = evaluate(segmenter, val)
        rows.append((name, metrics, ms))
        print(f"{name}: {metrics} {ms:.1f} ms", file=sys.stderr, flush=True)
    parts = [f"### applebbch81 val ({len(val)} tiles of 640x640, {n_boxes} labelled apples; "
             f"box IoU >= {IOU_THRESHOLD})", "", table(rows), ""]

    with tempfile.TemporaryDirectory() as tmp:
        synth = synth_items(Path(tmp))
        if synth is None:
            parts += ["Synthetic scenes: skipped (`fruitloc.synth` not available).", ""]
        else:
            synth_rows = [(name, *evaluate(segmenter, synth)) for name, segmenter in built.items()]
            n_synth = sum(len(it.boxes_xyxy) for it in synth)
            parts += [f"### Synthetic scenes ({len(synth)} left images, seed {SYNTH_SEED}, "
                      f"{n_synth} apples)", "", table(synth_rows), ""]
    parts += [f"Made by `{command}` (from the repository root) on {time.strftime('%Y-%m-%d')}, "
              f"{os.cpu_count()} CPU cores. Data: AppleBBCH81, LatHort / CC BY 4.0.", "", README_TEXT]
    text = "\n".join(parts) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = args.out.with_suffix(".md.tmp")
    tmp_out.write_text(text)
    tmp_out.replace(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
