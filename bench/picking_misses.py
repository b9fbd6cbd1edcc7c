"""Why picking trials' targets are not found: each trial of the paper mix located once more,
outside the simulation, and its target's fate printed.

Usage (from the repository root):

    .venv/bin/python bench/picking_misses.py [--seed 0] [--trials 70] [--classes moderate,severe]

For every trial of those occlusion classes (``bench/picking.py``'s paper mix: the same seed,
trials and targets), the default :class:`~fruitloc.pipeline.StereoLocator` locates the rendered pair; a
target with no located apple within ``TARGET_GATE_M`` is put down to: not detected in a view
(no box around its projected true centre), refused by the template match (``left_only``),
matched where the right view has no detection (``unmatched``), not localized, or located
further off. Prints one line per miss (visible fractions left / right) and the counts.
"""

from __future__ import annotations

import argparse
import collections

import numpy as np

from fruitloc.pipeline import StereoConfig, StereoLocator
from fruitloc.sim._trials import TARGET_GATE_M, prepare_trial, trial_classes


def _box_around(instances, uv) -> int | None:
    for k, (x1, y1, x2, y2) in enumerate(instances.boxes_xyxy):
        if x1 <= uv[0] <= x2 and y1 <= uv[1] <= y2:
            return k
    return None


def why_missed(setup, result) -> str:
    """The reason a trial's target was not located within the gate."""
    rect = setup.scene.rig.rectification
    p = rect.left_from_rect.T @ setup.scene.apples[setup.target_id].center_m
    uv_left = (rect.fx_px * p[0] / p[2] + rect.cx_px, rect.fy_px * p[1] / p[2] + rect.cy_px)
    uv_right = (uv_left[0] - rect.fx_px * rect.baseline_m / p[2], uv_left[1])
    left, right = _box_around(result.left, uv_left), _box_around(result.right, uv_right)
    if left is None or right is None:
        return "not detected in " + " and ".join(
            v for v, k in (("left", left), ("right", right)) if k is None)
    for reason, indices in (("left_only", result.left_only), ("unmatched", result.unmatched),
                            ("unlocalized", result.failed), ("duplicate", result.duplicates)):
        if left in indices:
            return reason
    return "located further off"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trials", type=int, default=70)
    p.add_argument("--classes", default="moderate,severe")
    args = p.parse_args()
    classes = args.classes.split(",")
    counts: collections.Counter = collections.Counter()
    for index, occlusion in enumerate(trial_classes(args.trials, "paper")):
        if occlusion not in classes:
            continue
        setup = prepare_trial(args.seed, index, occlusion)
        if setup is None:
            continue
        result = StereoLocator(setup.scene.rig, StereoConfig()).locate(setup.render.left,
                                                                       setup.render.right)
        true_m = setup.scene.apples[setup.target_id].center_m
        errors_mm = [1e3 * np.linalg.norm(f.position_m - true_m) for f in result.fruits]
        if errors_mm and min(errors_mm) <= TARGET_GATE_M * 1e3:
            counts[occlusion, "found"] += 1
            continue
        reason = why_missed(setup, result)
        counts[occlusion, reason] += 1
        seen = setup.render.truth["apples"][setup.target_id]["visible_fraction"]
        nearest = f"{min(errors_mm):.0f} mm" if errors_mm else "-"
        print(f"trial {index:2d} {occlusion:8s} visible {seen['left']:.2f} / {seen['right']:.2f}"
              f"  {reason} (nearest located apple {nearest})")
    for (occlusion, reason), n in sorted(counts.items()):
        print(f"{occlusion:8s} {reason}: {n}")


if __name__ == "__main__":
    main()
