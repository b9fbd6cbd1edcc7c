"""Paper 003's figures (its s2.3 and Eq. 5): recognition accuracy RA, correct recognition rate
CRR, mean coordinate deviation MCD, positioning error E, depth error at 800-1100 mm and FPS.

The paper names these but defines most of them only in its supplement, which its text does
not include; fruitloc's definitions (docs/results.md states them too):

- ``RA = TP / (TP + FP + FN)``: detection has no true negatives, so accuracy counts both the
  misses and the false detections. Stereo: TP = reported apples matched to a true one, FP =
  reported apples matched to none, FN = localizable apples not matched. Detection: the box
  matches at IoU 0.5.
- ``CRR = correct / localizable``, an apple recognised *correctly* when it is matched and its
  positioning error ``E`` is at most :data:`CRR_TOLERANCE_MM`. Detection: TP / (TP + FN).
- ``MCD``: the mean over matched apples of the coordinate deviation ``(|dX| + |dY| + |dZ|) / 3``
  in mm (stereo); the mean distance between the matched boxes' centres in pixels (detection).
- ``E`` (Eq. 5) ``= sqrt(dX^2 + dY^2 + dZ^2)`` per matched apple, its mean and median in mm.
- depth error: the median of ``|z_reported - z_true| / ||p_true||`` in %, of the matched
  apples whose true distance lies in :data:`DEPTH_RANGE_M` (the paper's 800-1100 mm).
- ``FPS = 1000 / median ms`` per stereo pair (whole pipeline) or per image (segmenter).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

#: A matched apple is a correct recognition within this 3D error: a soft gripper closing on a
#: 60-90 mm apple takes it when its centre is off by under about a seventh of its diameter.
CRR_TOLERANCE_MM = 10.0
DEPTH_RANGE_M = (0.8, 1.1)


def _ratio(num: float, den: float) -> float | None:
    return round(float(num) / den, 4) if den else None


def _mean(values: Sequence[float]) -> float | None:
    return round(float(np.mean(values)), 4) if len(values) else None


def _fps(ms: Sequence[float]) -> float | None:
    ms = [m for m in ms if m is not None]
    return round(1000.0 / float(np.median(ms)), 2) if ms and np.median(ms) > 0 else None


def paper003_stereo(apples: Sequence[Mapping[str, Any]], n_reported: int, n_matched_reported: int,
                    pair_ms: Sequence[float]) -> dict[str, Any]:
    """The figures of one group of per-apple rows of :class:`LocalizationEval` (each with
    ``matched``, ``localizable``, ``distance_m``, ``error_3d_mm``, ``deviation_mm`` (dX, dY, dZ)
    and ``depth_error_pct``), with the group's reported and matched-reported counts and the
    total milliseconds per pair.

    >>> row = {"matched": True, "localizable": True, "distance_m": 1.0, "error_3d_mm": 5.0,
    ...        "deviation_mm": [3.0, 0.0, 4.0], "depth_error_pct": 0.4}
    >>> r = paper003_stereo([row, {**row, "matched": False}], 2, 1, [50.0])
    >>> r["ra"], r["crr"], r["mcd_mm"], r["e_mm"]["mean"], r["depth_error_pct_800_1100"], r["fps"]
    (0.3333, 0.5, 2.3333, 5.0, 0.4, 20.0)
    """
    matched = [r for r in apples if r["matched"]]
    n_localizable = sum(bool(r["localizable"]) for r in apples)
    fn = sum(bool(r["localizable"]) and not r["matched"] for r in apples)
    fp = n_reported - n_matched_reported
    correct = sum(bool(r["localizable"]) and r["error_3d_mm"] <= CRR_TOLERANCE_MM
                  for r in matched)
    errors = [r["error_3d_mm"] for r in matched]
    lo, hi = DEPTH_RANGE_M
    depth = [abs(r["depth_error_pct"]) for r in matched if lo <= r["distance_m"] <= hi]
    return {
        "ra": _ratio(n_matched_reported, n_matched_reported + fp + fn),
        "crr": _ratio(correct, n_localizable),
        "mcd_mm": _mean([float(np.mean(np.abs(r["deviation_mm"]))) for r in matched]),
        "e_mm": {"n": len(errors), "mean": _mean(errors),
                 "median": round(float(np.median(errors)), 4) if errors else None},
        "depth_error_pct_800_1100": round(float(np.median(depth)), 4) if depth else None,
        "n_800_1100": len(depth),
        "fps": _fps(pair_ms),
    }


def paper003_detection(tp: int, fp: int, fn: int, centre_deviation_px: Sequence[float],
                       image_ms: Sequence[float]) -> dict[str, Any]:
    """The detection figures: RA, CRR, MCD in pixels (matched boxes' centres), FPS.

    >>> paper003_detection(9, 1, 2, [1.0, 3.0], [100.0])
    {'ra': 0.75, 'crr': 0.8182, 'mcd_px': 2.0, 'fps': 10.0}
    """
    return {"ra": _ratio(tp, tp + fp + fn), "crr": _ratio(tp, tp + fn),
            "mcd_px": _mean(centre_deviation_px), "fps": _fps(image_ms)}


def markdown_paper003(block: Mapping[str, Any], groups: Mapping[str, Mapping] | None = None
                      ) -> list[str]:
    """Markdown lines of a stereo report's ``paper003`` block (and its ``by_occlusion``)."""
    def f(v, fmt=".3f"):
        return "-" if v is None else format(v, fmt)

    lines = ["## Paper 003's figures", "",
             f"| group | RA | CRR (E <= {CRR_TOLERANCE_MM:g} mm) | MCD mm | E mm mean / median "
             "| depth error % at 0.8-1.1 m (n) | FPS |", "|---|---:|---:|---:|---:|---:|---:|"]
    for name, b in {"all": block, **(groups or {})}.items():
        lines.append(f"| {name} | {f(b['ra'])} | {f(b['crr'])} | {f(b['mcd_mm'], '.2f')} | "
                     f"{f(b['e_mm']['mean'], '.2f')} / {f(b['e_mm']['median'], '.2f')} | "
                     f"{f(b['depth_error_pct_800_1100'], '.2f')} ({b['n_800_1100']}) | "
                     f"{f(b['fps'], '.1f')} |")
    return lines + [""]


__all__ = ["CRR_TOLERANCE_MM", "DEPTH_RANGE_M", "markdown_paper003", "paper003_detection",
           "paper003_stereo"]
