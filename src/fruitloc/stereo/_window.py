"""The stereo stage's second looks at a pair: apples matched but not paired, fitted in a window
of the right view, and apples reported twice."""

from __future__ import annotations

import dataclasses

import numpy as np

from fruitloc.stereo._localize import localize_pairs
from fruitloc.stereo._match import DEFAULT_RELAXED_MAX_COST, StereoMatches, StereoPair
from fruitloc.stereo._points import SILHOUETTE_METHODS
from fruitloc.types import Fruit, Instances

# The window_fallback's window: the matched box grown by this fraction of its size each side,
# chosen on the stereo development set (docs/tuning.md).
WINDOW_MARGIN = 0.1
#: Two reported apples whose centres are closer than this fraction of the sum of their radii
#: are one apple reported twice (split into two instances in both views: both halves' outlines
#: fit the same sphere, a few mm apart). Any fraction under 1 is physical (solid apples cannot
#: interpenetrate); a quarter, about 20 mm for two 80 mm apples (docs/tuning.md).
DUPLICATE_FRACTION = 0.25


def drop_duplicates(fruits: list[Fruit]) -> tuple[list[Fruit], list[Fruit]]:
    """``(kept, dropped)``: of two fruits closer than :data:`DUPLICATE_FRACTION` x the sum of
    their radii, the one with the smaller left box (less of the apple seen) is dropped; kept
    fruits are renumbered ``0..``."""
    def area(f: Fruit) -> float:
        return (f.box_left[2] - f.box_left[0]) * (f.box_left[3] - f.box_left[1])

    kept: list[Fruit] = []
    dropped: list[Fruit] = []
    for f in sorted(fruits, key=area, reverse=True):
        near = any(np.linalg.norm(f.position_m - k.position_m)
                   < DUPLICATE_FRACTION * 0.5 * (f.diameter_m + k.diameter_m) for k in kept)
        (dropped if near else kept).append(f)
    kept.sort(key=lambda f: f.id)
    return [dataclasses.replace(f, id=i) for i, f in enumerate(kept)], dropped


def located_in_window(left: Instances, right: Instances, matches: StereoMatches, rect,
                      first_id: int, left_rect: np.ndarray, right_rect: np.ndarray,
                      points: str) -> list[Fruit]:
    """Fruits for left apples matched in the right image but not paired: ``unmatched`` ones
    (no right detection overlaps the matched box enough) and ``left_only`` ones refused by
    a cost up to ``DEFAULT_RELAXED_MAX_COST``. Each is fitted (silhouette methods only) to
    the outline of the right detections inside its matched box grown by
    :data:`WINDOW_MARGIN`: a right mask that merges the apple with a neighbour, or splits
    it, still shows the apple's outline there. ``right_index`` is -1, ``box_right`` the
    window, and ``method`` ends in ``(window)``. All windows are fitted in one
    :func:`~fruitloc.stereo.localize_pairs` call (the images' greys computed once)."""
    candidates = set(matches.unmatched) | {
        i for i in matches.left_only if matches.costs[i] <= DEFAULT_RELAXED_MAX_COST}
    if not len(right):
        return []
    h, w = right.image_hw
    pairs, windows, window_masks = [], [], []
    for i in sorted(candidates):
        box = matches.matched_boxes_xyxy[i]
        if not np.isfinite(box).all():
            continue
        size = np.tile(box[2:] - box[:2], 2)
        window = np.clip(box + WINDOW_MARGIN * size * [-1, -1, 1, 1], 0, [w, h, w, h])
        # the detections' union a little beyond the window, so that its edge is no outline
        x0, y0 = np.floor(window[:2]).astype(int) - 2
        x1, y1 = np.ceil(window[2:]).astype(int) + 2
        x0, y0 = max(x0, 0), max(y0, 0)
        right_any = np.zeros((h, w), bool)
        right_any[y0:y1, x0:x1] = right.masks[:, y0:y1, x0:x1].any(axis=0)
        if not right_any[y0 + 2:y1 - 2, x0 + 2:x1 - 2].any():
            continue
        # paired with its own window (index into window_masks), the match's disparity as hint
        pairs.append(StereoPair(i, len(windows), tuple(float(v) for v in box),
                                float(matches.costs[i]), 0.0,
                                float(left.boxes_xyxy[i, 0] - box[0])))
        windows.append(window)
        window_masks.append(right_any)
    if not pairs:
        return []
    located = localize_pairs(pairs, left.masks, np.stack(window_masks), left.boxes_xyxy,
                             np.array(windows), rect, method=points, left_image=left_rect,
                             right_image=right_rect)
    silhouettes = {m.value for m in SILHOUETTE_METHODS}
    fruits: list[Fruit] = []
    for pair, window, loc in zip(pairs, windows, located):
        if not loc or loc.method not in silhouettes:  # no four-point fallback on a window
            continue
        fruit = loc.to_fruit(first_id + len(fruits), score=float(left.scores[pair.left]),
                             box_left=left.boxes_xyxy[pair.left], box_right=window,
                             left_index=pair.left, right_index=-1)
        fruits.append(dataclasses.replace(fruit, method=f"{loc.method} (window)"))
    return fruits
