"""The JSON that ``fruitloc locate`` writes: the one place its schema lives (see README).

Version 1.0::

    {"schema_version": "1.0", "frame": "left_camera_optical", "units": "m",
     "image_wh": [w, h], "segmenter": str, "points": str,
     "fruits": [{"id", "position_m": [x, y, z], "diameter_m", "score",
                 "box_left", "box_right",            # [x1, y1, x2, y2], rectified pixels
                 "points_left", "points_right",      # [[u, v], ...], rectified pixels, paired
                 "depths_m", "sd_m", "lp", "cov", "pa", "match_cost"}],
     "rejected": {"left_only", "right_only", "unmatched"},
     "timing_ms": {stage: ms}}

Non-finite numbers (an undefined spread) are written as ``null``: JSON has no NaN.
Fields may be added in later versions; none is renamed or removed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fruitloc.types import Fruit

SCHEMA_VERSION = "1.0"
FRAME = "left_camera_optical"


def _num(value: float, digits: int = 6) -> float | None:
    value = float(value)
    return round(value, digits) if math.isfinite(value) else None


def _nums(values, digits: int = 6) -> list:
    arr = np.asarray(values, np.float64)
    if arr.ndim == 0:
        return _num(arr, digits)
    return [_nums(v, digits) for v in arr]


def fruit_to_json(fruit: Fruit) -> dict[str, Any]:
    """One :class:`~fruitloc.types.Fruit` as a JSON object (positions to the micrometre)."""
    out = {
        "id": int(fruit.id),
        "position_m": _nums(fruit.position_m),
        "diameter_m": _num(fruit.diameter_m),
        "score": _num(fruit.score, 4),
        "box_left": _nums(fruit.box_left, 2),
        "box_right": _nums(fruit.box_right, 2),
        "points_left": _nums(fruit.points_left, 2),
        "points_right": _nums(fruit.points_right, 2),
        "depths_m": _nums(fruit.depths_m),
        "sd_m": _num(fruit.sd_m),
        "lp": _num(fruit.lp),
        "cov": _num(fruit.cov),
        "pa": _num(fruit.pa),
        "match_cost": _num(fruit.match_cost, 5),
    }
    if fruit.pose is not None:
        out["pose"] = _nums(fruit.pose)
    return out


def stereo_result_to_json(result, *, segmenter: str, points: str) -> dict[str, Any]:
    """A :class:`~fruitloc.pipeline.StereoResult` as the ``locate`` JSON document."""
    h, w = result.left_rect.shape[:2]
    return {
        "schema_version": SCHEMA_VERSION,
        "frame": FRAME,
        "units": "m",
        "image_wh": [int(w), int(h)],
        "segmenter": segmenter,
        "points": points,
        "fruits": [fruit_to_json(f) for f in result.fruits],
        "rejected": result.rejected,
        "timing_ms": dict(result.timing_ms),
    }
