"""Why picking trials' targets are not found: each trial of the paper mix located once more,
outside the simulation, and its target's fate printed.

Usage (from the repository root):

    .venv/bin/python bench/picking_misses.py [--seed 0] [--trials 70] [--classes moderate,severe]

For every trial of those occlusion classes (``bench/picking.py``'s paper mix: the same seed,
trials and targets), the default :class:`~fruitloc.pipeline.StereoLocator` locates the rendered pair; a
target with no located apple within ``TARGET_GATE_M`` is put down to: not detected in a view
(no detection whose mask is mostly the target), refused by the template match (``left_only``),
matched where the right view has no detection (``unmatched``), not localized, or located
further off. Prints one line per miss (visible fractions left / right) and the counts.
"""

from __future__ import annotations

import argparse
import collections

import numpy as np
from stereo import rectify_labels

from fruitloc.pipeline import StereoConfig, StereoLocator
from fruitloc.sim._trials import TARGET_GATE_M, prepare_trial, trial_classes


def _rectified_labels(setup) -> tuple[np.ndarray, np.ndarray]:
    """The truth's visible label images (apple ``i`` is ``i + 1``) in the rectified views."""
    maps = setup.scene.rig.rectification.maps
    return (rectify_labels(setup.render.left_visible, maps, "left"),
            rectify_labels(setup.render.right_visible, maps, "right"))


def _detection_of(instances, labels: np.ndarray, label: int) -> int | None:
    """The detection whose mask is mostly this apple (its most common true label), if any."""
    for k, mask in enumerate(instances.masks):
        seen = np.bincount(labels[mask].ravel(), minlength=label + 1)[1:]
        if seen.any() and int(np.argmax(seen)) + 1 == label:
            return k
    return None


def why_missed(setup, result) -> str:
    """The reason a trial's target was not located within the gate."""
    label = setup.target_id + 1
    left_labels, right_labels = _rectified_labels(setup)
    left = _detection_of(result.left, left_labels, label)
    right = _detection_of(result.right, right_labels, label)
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
