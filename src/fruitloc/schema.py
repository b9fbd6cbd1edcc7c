"""The JSON that ``fruitloc locate`` writes: the one place its schema lives (see README).

Version 1.0::

    {"schema_version": "1.0", "frame": "left_camera_optical", "units": "m",
     "image_wh": [w, h], "segmenter": str, "points": str,
     "fruits": [{"id", "position_m": [x, y, z], "diameter_m", "score",
                 "box_left", "box_right",            # [x1, y1, x2, y2], rectified pixels
                 "points_left", "points_right",      # [[u, v], ...], rectified pixels, paired
                 "depths_m", "sd_m", "lp", "cov", "pa", "match_cost",
                 "method",                           # added in 1.0: the centre method used
                 "pose",                             # with --pose where the calyx is seen
                                                     # in both views: unit vector centre ->
                                                     # calyx, same frame
                 "position_cov_m2",                  # 3x3 covariance of position_m, m^2
                 "confidence"}],                     # P(true centre within 5 mm)
     "rejected": {"left_only", "right_only", "unmatched", "unlocalized",
                  "duplicates",                      # added in 1.0: one apple reported twice
                  "off_size"},                       # added in 1.0: outside --diameter-mm
     "timing_ms": {stage: ms},
     "stamp": unix seconds,                          # when the result was made
     "fruitloc_version": str}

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


def _provenance() -> dict[str, Any]:
    """``stamp`` (unix seconds, when the result was made) and ``fruitloc_version``."""
    import time

    from fruitloc import __version__
    return {"stamp": round(time.time(), 6), "fruitloc_version": __version__}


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
        "method": fruit.method,
    }
    if fruit.pose is not None:
        out["pose"] = _nums(fruit.pose)
    if fruit.position_cov_m2 is not None:
        out["position_cov_m2"] = _significant(fruit.position_cov_m2)
        out["confidence"] = _num(fruit.confidence, 3)
    return out


def _significant(values, digits: int = 4) -> list:
    """Nested lists of ``values`` to ``digits`` significant digits (a covariance's entries
    are 1e-8-1e-4 m^2: fixed decimals would zero them); non-finite as None."""
    arr = np.asarray(values, np.float64)
    if arr.ndim == 0:
        v = float(arr)
        return float(f"{v:.{digits}g}") if math.isfinite(v) else None
    return [_significant(v, digits) for v in arr]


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
        **_provenance(),
    }


def with_base_frame(doc: dict[str, Any], base_from_camera) -> dict[str, Any]:
    """``doc`` (a ``locate`` or ``pose`` document) with the robot's base frame added: the
    document's ``base_frame`` (its name) and ``base_from_camera`` (the 4x4 matrix, row by
    row), each fruit's ``position_base_m`` (and ``position_base_cov_m2``, its covariance
    rotated) and, where it has a pose, ``pose_base``
    (:class:`~fruitloc.camera.RigidTransform`; the camera-frame fields stay as they are)."""
    if base_from_camera is None:
        return doc
    doc["base_frame"] = base_from_camera.parent_frame
    doc["base_from_camera"] = [_nums(row) for row in base_from_camera.matrix]
    for fruit in doc["fruits"]:
        fruit["position_base_m"] = _nums(base_from_camera.apply(fruit["position_m"]))
        cov = fruit.get("position_cov_m2")
        if cov is not None and all(v is not None for row in cov for v in row):
            fruit["position_base_cov_m2"] = _significant(base_from_camera.rotate_covariance(cov))
        if fruit.get("pose") is not None:
            fruit["pose_base"] = _nums(base_from_camera.rotate(fruit["pose"]))
    return doc


# ----------------------------------------------------------------------------- pose JSON
POSE_FRAME = "color_camera_optical"
"""The frame of ``fruitloc pose``'s positions: the RGB-D camera's colour camera (x right,
y down, z forward), to which its depth image is aligned."""


def apple_pose_to_json(apple) -> dict[str, Any]:
    """One :class:`~fruitloc.rgbd.ApplePose` as a ``fruits`` entry of the pose JSON: the
    locate fields that apply to one camera, plus the pose's own."""
    return {
        "id": int(apple.id),
        "position_m": _nums(apple.position_m),
        "diameter_m": _num(apple.diameter_m),
        "radius_m": _num(apple.radius_m),
        "score": _num(apple.score, 4),
        "box": _nums(apple.box, 2),
        "pose": None if apple.pose is None else _nums(apple.pose),
        "calyx_visible": bool(apple.calyx_visible),
        "calyx_m": None if apple.calyx_m is None else _nums(apple.calyx_m),
        "fit_rms_m": _num(apple.rms_m),
        "fit_inliers": int(apple.n_inliers),
        "fit_points": int(apple.n_points),
        "fit_method": apple.fit_method,
        "method": apple.method,
    }


def pose_result_to_json(result, *, segmenter: str, method: str) -> dict[str, Any]:
    """A :class:`~fruitloc.rgbd.PoseResult` as the ``pose`` JSON document (version
    :data:`SCHEMA_VERSION`, the rules of ``locate``'s)::

        {"schema_version": "1.0", "frame": "color_camera_optical", "units": "m",
         "image_wh": [w, h], "segmenter": str, "method": "robust" | "paper004",
         "fruits": [{"id", "position_m", "diameter_m", "radius_m", "score", "box",
                     "pose": [x, y, z] unit or null, "calyx_visible", "calyx_m",
                     "fit_rms_m", "fit_inliers", "fit_points", "fit_method", "method"}],
         "rejected": {"no_depth", "unfitted", "flat", "off_size"}, "timing_ms": {stage: ms}}
    """
    w, h = result.image_wh
    return {
        "schema_version": SCHEMA_VERSION,
        "frame": POSE_FRAME,
        "units": "m",
        "image_wh": [int(w), int(h)],
        "segmenter": segmenter,
        "method": method,
        "fruits": [apple_pose_to_json(a) for a in result.apples],
        "rejected": dict(result.rejected),
        "timing_ms": {k: round(float(v), 3) for k, v in result.timing_ms.items()},
        **_provenance(),
    }


# ----------------------------------------------------------------------------- segment JSON
SEGMENT_SCHEMA_VERSION = "1.0"
"""Version of the JSON ``fruitloc segment`` writes per image (NAME.json)::

    {"schema_version": "1.0", "image": str, "size_wh": [w, h], "segmenter": str,
     "instances": [{"label": str, "score": float,
                    "box_xyxy": [x1, y1, x2, y2],                 # pixel edges
                    "mask_rle": {"size": [h, w], "counts": str}}]} # COCO compressed RLE

``mask_rle`` is what ``pycocotools.mask.encode`` gives (``counts`` decoded to str), so
``pycocotools.mask.decode({"size": ..., "counts": counts.encode()})`` reads it back.
Fields may be added in later versions; none is renamed or removed.
"""


def segment_result_to_json(instances, *, image: str, segmenter: str) -> dict[str, Any]:
    """An :class:`~fruitloc.types.Instances` as the ``segment`` JSON document."""
    from fruitloc.datasets import rle_encode

    h, w = instances.image_hw
    return {
        "schema_version": SEGMENT_SCHEMA_VERSION,
        "image": image,
        "size_wh": [int(w), int(h)],
        "segmenter": segmenter,
        "instances": [
            {"label": instances.label_names[int(label)],
             "score": _num(score, 4),
             "box_xyxy": _nums(box, 2),
             "mask_rle": rle_encode(mask)}
            for box, mask, score, label in zip(instances.boxes_xyxy, instances.masks,
                                               instances.scores, instances.labels)],
    }


def instances_from_segment_json(doc: dict[str, Any]):
    """The :class:`~fruitloc.types.Instances` of a ``segment`` JSON document (masks decoded)."""
    from fruitloc.datasets import rle_decode
    from fruitloc.errors import InputError
    from fruitloc.types import APPLE_LABEL_NAMES, Instances

    try:
        w, h = (int(v) for v in doc["size_wh"])
        items = doc["instances"]
        names = tuple(APPLE_LABEL_NAMES) + tuple(sorted({i["label"] for i in items}
                                                        - set(APPLE_LABEL_NAMES)))
        masks = np.array([rle_decode(i["mask_rle"]) for i in items], bool).reshape(-1, h, w)
        return Instances(np.array([i["box_xyxy"] for i in items], np.float64).reshape(-1, 4),
                         masks, np.array([i["score"] for i in items], np.float64),
                         np.array([names.index(i["label"]) for i in items], np.int64), names)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"expected a segment JSON document (schema {SEGMENT_SCHEMA_VERSION}), "
                         f"got {type(exc).__name__}: {exc}") from None


# ----------------------------------------------------------------------------- batch summary
BATCH_SUMMARY_VERSION = "1.0"
"""Version of the ``summary.json`` that ``locate --pairs`` and ``segment DIR`` write::

    {"schema_version": "1.0", "command": "locate" | "segment",
     "pairs" | "images": N,                  # items found
     "located" | "segmented": n,             # done in this run
     "failed": n, "resumed": n, "not_run": n,
     "fruits" | "instances": n,              # in the results of the done and resumed items
     "failures": [{"pair" | "image": str, "error": str}],
     "segmenter": str,                       # segment only
     "interrupted": bool,                    # Ctrl-C or SIGTERM: the rest are "not-run"
     "removed_temp_files": n,                # left in the output folder by a killed run
     "options": {...},                       # what --resume compares with the next run's
     "items": [{"pair" | "image": str, "name": str, "outputs": [str],
                "outcome": "located" | "segmented" | "failed" | "skipped-resumed" | "not-run",
                "fruits" | "instances": n,   # done and resumed items
                "error": str,                # failed items
                "removed_stale": [str],      # a failed item's outputs from an earlier run
                "warnings": [str]}]}         # e.g. a greyscale image

Every item found has one entry in ``items``, in the order they were found. The counts before
``resumed`` were written before this version too (without ``schema_version``).
Fields may be added in later versions; none is renamed or removed.
"""


def batch_summary(command: str, records: list[dict], *, item_key: str, total_key: str,
                  done_outcome: str, count_key: str, interrupted: bool,
                  removed_temp_files: int, options: dict,
                  extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``summary.json`` document of a batch from its item records (each with ``name``,
    ``label``, ``outcome`` and the outcome's fields); see :data:`BATCH_SUMMARY_VERSION`."""
    def n(outcome: str) -> int:
        return sum(r["outcome"] == outcome for r in records)

    items = []
    for r in records:
        item = {item_key: r["label"], "name": r["name"], "outcome": r["outcome"],
                "outputs": r.get("outputs", [])}
        item.update({k: v for k, v in r.items()
                     if k not in ("label", "name", "outcome", "outputs")})
        items.append(item)
    return {
        "schema_version": BATCH_SUMMARY_VERSION,
        "command": command,
        total_key: len(records),
        done_outcome: n(done_outcome),
        "failed": n("failed"),
        count_key: int(sum(r.get(count_key, 0) for r in records
                           if r["outcome"] in (done_outcome, "skipped-resumed"))),
        "failures": [{item_key: r["label"], "error": r["error"]} for r in records
                     if r["outcome"] == "failed"],
        **(extra or {}),
        "resumed": n("skipped-resumed"),
        "not_run": n("not-run"),
        "interrupted": bool(interrupted),
        "removed_temp_files": int(removed_temp_files),
        "options": options,
        "items": items,
    }
