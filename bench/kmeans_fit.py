"""Fit the ``kmeans`` segmenter's parameters (paper 003 Eq. 4) on training tiles only.

Usage (from the repository root; needs ../shared/data):

    .venv/bin/python bench/kmeans_fit.py [--tiles 120] [--renders 10] [--out src/fruitloc/models/kmeans_003.json]

Sources: ``--tiles`` tiles of each of applebbch81 ``train.txt`` (red apples) and applebbch76
``train.txt`` (green), evenly spread through each list; and ``--renders`` rendered 640x480
views of each variety (light cycled; scene seeds from :data:`RENDER_SEED`, which neither the
stereo benchmark, seed 0, nor its development set, seed 1, uses), whose apple masks are exact.

1. the colour model: the features of :func:`fruitloc.segmentation._kmeans.hsi_features` (after
   the segmenter's own filtering, at its work resolution) of the apple pixels (a real tile's:
   the inner ellipse of each labelled box, half its size, not the leaves at its corners; a
   render's: its apple masks eroded) and of the background's (a real tile's: outside every box
   grown by a quarter; a render's: no apple within 3 px); one Gaussian (mean, covariance) per
   source and class, the classes' mixtures;
2. the K-means regions of every tile and view (:func:`candidate_regions`), each labelled apple
   when at least 70 % of it lies on apples (labelled boxes; a render's masks), with Eq. 4's
   three terms;
3. ``a1-a3`` (on the simplex, steps of 0.1) and the threshold (0.30-0.95, steps of 0.01) that
   give the regions' best F1 (apple regions kept against background regions dropped).

``val.txt`` is never read. Writes the JSON the segmenter loads, with these figures in it.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from fruitloc.datasets import read_yolo
from fruitloc.segmentation import _kmeans as K

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
SETS = ("applebbch81", "applebbch76")
VARIETIES = ("red", "bicolour", "yellow", "green")
LIGHTINGS = ("day", "overcast", "night", "sun", "backlight")
RENDER_SEED = 3000
INSIDE_FRACTION = 0.7


def _boxes_mask(shape, boxes, grow: float = 0.0, ellipse: float | None = None) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    for x1, y1, x2, y2 in boxes:
        cx, cy, w, h = (x1 + x2) / 2, (y1 + y2) / 2, (x2 - x1) * (1 + grow), (y2 - y1) * (1 + grow)
        if ellipse is None:
            cv2.rectangle(m, (int(cx - w / 2), int(cy - h / 2)), (int(cx + w / 2), int(cy + h / 2)),
                          1, -1)
        else:
            cv2.ellipse(m, (int(cx), int(cy)), (max(1, int(w * ellipse / 2)),
                                               max(1, int(h * ellipse / 2))), 0, 0, 360, 1, -1)
    return m.astype(bool)


def tiles(count: int):
    """(source, image, apple mask or None, boxes or None) of the real training tiles."""
    for name in SETS:
        ds = read_yolo(DATA / name / "train.txt")
        step = max(1, len(ds.images) // count)
        for labelled in ds.images[::step][:count]:
            boxes = np.array([a.box_xyxy for a in labelled.annotations]).reshape(-1, 4)
            yield name, cv2.imread(str(labelled.image_path)), None, boxes


def renders(count: int):
    """(source, image, apple mask, None) of rendered views of each variety."""
    from fruitloc.synth import render_stereo, sample_stereo_scene

    for v, variety in enumerate(VARIETIES):
        for k in range(count):
            seed = RENDER_SEED + 100 * v + k
            scene = sample_stereo_scene(seed, image_wh=(640, 480), variety=variety,
                                        lighting=LIGHTINGS[k % len(LIGHTINGS)], rectified=True,
                                        distance_range_m=(0.5, 1.5))
            render = render_stereo(scene, seed)
            yield f"render-{variety}", render.left, render.left_visible > 0, None


def _gaussian(x: np.ndarray, source: str) -> dict:
    return {"source": source, "mean": x.mean(0).tolist(), "cov": np.cov(x.T).tolist()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tiles", type=int, default=120)
    p.add_argument("--renders", type=int, default=10)
    p.add_argument("--out", type=Path, default=K.PARAMS_PATH)
    args = p.parse_args(argv)
    rng = np.random.default_rng(0)
    pixels: dict[tuple[str, str], list] = {}
    samples = []
    sources = [*tiles(args.tiles), *renders(args.renders)]
    for source, image, apple_mask, boxes in sources:
        regions, features, levels, scale = K.candidate_regions(image)
        shape = features.shape[:2]
        if apple_mask is None:
            boxes = boxes * scale
            inner = _boxes_mask(shape, boxes, ellipse=0.5)
            outside = ~_boxes_mask(shape, boxes, grow=0.25)
            on_apples = _boxes_mask(shape, boxes)
        else:
            small = cv2.resize(apple_mask.astype(np.uint8), shape[::-1],
                               interpolation=cv2.INTER_NEAREST)
            kernel = np.ones((7, 7), np.uint8)
            inner = cv2.erode(small, kernel).astype(bool)
            outside = ~cv2.dilate(small, kernel).astype(bool)
            on_apples = small.astype(bool)
        group = "render" if source.startswith("render") else source
        for cls, mask, key in (("apple", inner, source), ("background", outside, group)):
            px = features[mask]
            if len(px):
                pixels.setdefault((cls, key), []).append(
                    px[rng.choice(len(px), min(len(px), 400), replace=False)])
        samples.append((regions, features, levels, on_apples))
    params = {cls: [_gaussian(np.concatenate(v), key) for (c, key), v in pixels.items()
                    if c == cls] for cls in ("apple", "background")}
    params.update(weights=[1, 0, 0], threshold=0.5)
    terms, labels = [], []
    for regions, features, levels, in_boxes in samples:
        p_colour = K.colour_probability(features, params)
        for region in regions:
            terms.append(K.region_terms(region, p_colour, levels))
            labels.append(in_boxes[region].mean() >= INSIDE_FRACTION)
    terms, labels = np.array(terms), np.array(labels)
    best = (-1.0, None, None)
    grid = [(a / 10, b / 10, (10 - a - b) / 10) for a in range(11) for b in range(11 - a)]
    for w in grid:
        score = terms @ np.array(w)
        for t in np.arange(0.30, 0.96, 0.01):
            kept = score > t
            tp = (kept & labels).sum()
            f1 = 2 * tp / max(1, kept.sum() + labels.sum())
            if f1 > best[0]:
                best = (float(f1), list(w), float(round(t, 2)))
    f1, weights, threshold = best
    params.update(weights=weights, threshold=threshold, fit={
        "command": "bench/kmeans_fit.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "date": datetime.date.today().isoformat(),
        "data": f"{args.tiles} tiles each of {', '.join(f'{s}/train.txt' for s in SETS)}; "
                f"{args.renders} rendered 640x480 views of each of {', '.join(VARIETIES)} "
                f"(seeds from {RENDER_SEED})",
        "regions": int(len(labels)), "apple_regions": int(labels.sum()), "region_f1": f1})
    args.out.write_text(json.dumps(params, indent=1) + "\n")
    print(json.dumps(params["fit"], indent=1), "\nweights", weights, "threshold", threshold)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
