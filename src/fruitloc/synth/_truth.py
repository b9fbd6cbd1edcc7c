"""Truth of a rendered scene: occlusion classes, boxes and the ``truth.json`` content
(:func:`build_truth`). Writing and reading scene folders is :mod:`._folder`."""

from __future__ import annotations

import numpy as np

from fruitloc._names import OCCLUSION_CLASSES
from fruitloc.synth._basin import calyx_visibility_class
from fruitloc.synth._scene import StereoScene

SCHEMA_VERSION = 1
_HIDDEN_UPPER = (0.30, 0.60, 0.90)
VIEWS = ("left", "right")


def occlusion_class(visible_fraction: float) -> str:
    """Paper 002's class of an apple whose ``visible_fraction`` (0..1) shows.

    >>> occlusion_class(0.8), occlusion_class(0.5), occlusion_class(0.2), occlusion_class(0.0)
    ('slight', 'moderate', 'severe', 'complete')
    """
    hidden = 1.0 - float(visible_fraction)
    for name, upper in zip(OCCLUSION_CLASSES, _HIDDEN_UPPER):
        if hidden < upper:
            return name
    return "complete" if hidden > 0.90 else "severe"


def _box(mask: np.ndarray) -> list[int] | None:
    rows = np.flatnonzero(mask.any(axis=1))
    if not len(rows):
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return [int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1]


def silhouette_area_px(center_in_cam_m: np.ndarray, radius_m: float, K: np.ndarray) -> float:
    """Area in pixels of a sphere's whole image through a pinhole camera, inside the image or not.

    The silhouette is the conic ``x^T M x = 0`` with ``M = p p^T - (|p|^2 - r^2) I`` in normalised
    coordinates ``x = (x, y, 1)``; an ellipse ``(x - x0)^T A (x - x0) = k`` has area
    ``pi k / sqrt(det A)``. Lens distortion is ignored (it changes the area by a few per cent at
    the image corners at most).
    """
    p = np.asarray(center_in_cam_m, np.float64)
    M = np.outer(p, p) - (p @ p - radius_m**2) * np.eye(3)
    A, b, c = M[:2, :2], M[:2, 2], M[2, 2]
    det = np.linalg.det(A)
    if p[2] <= radius_m or det <= 0:  # the camera is inside or beside the sphere: no ellipse
        return float("inf")
    k = b @ np.linalg.solve(A, b) - c
    return float(np.pi * abs(k) / np.sqrt(det) * K[0, 0] * K[1, 1])


def build_truth(scene: StereoScene, left_visible: np.ndarray, right_visible: np.ndarray,
                left_amodal: np.ndarray, right_amodal: np.ndarray,
                calyx_seen: dict | None = None) -> dict:
    """The ``truth.json`` dictionary of a rendered scene; ``calyx_seen`` {view: [(rim, area)
    seen shares of each apple's calyx basin]} (:func:`._basin.calyx_visibility`)."""
    visible = {"left": left_visible, "right": right_visible}
    amodal = {"left": left_amodal, "right": right_amodal}
    rig = scene.rig
    cameras = {"left": (np.eye(3), np.zeros(3), rig.K1), "right": (rig.R, rig.T, rig.K2)}
    apples = []
    for i, apple in enumerate(scene.apples):
        entry: dict = {"id": i, "center_m": [float(v) for v in apple.center_m],
                       "radius_m": float(apple.radius_m),
                       "calyx_axis": [float(v) for v in apple.calyx_axis]}
        fractions, classes = {}, {}
        for view in VIEWS:
            vis = visible[view] == i + 1
            n_amodal = int(amodal[view][i].sum())
            n_visible = int(vis.sum())
            R, T, K = cameras[view]
            # Hidden includes cut off by the image border: the share of the *whole* apple seen.
            n_whole = max(silhouette_area_px(R @ apple.center_m + T, apple.radius_m, K), n_amodal)
            fractions[view] = n_visible / n_whole if n_amodal else 0.0
            entry[f"in_frame_fraction_{view}"] = n_amodal / n_whole if n_amodal else 0.0
            classes[view] = occlusion_class(fractions[view])
            entry[f"box_{view}"] = _box(vis)
            entry[f"amodal_box_{view}"] = _box(amodal[view][i])
            entry[f"visible_pixels_{view}"] = n_visible
            entry[f"amodal_pixels_{view}"] = n_amodal
        if calyx_seen is not None:
            seen = {view: calyx_seen[view][i] for view in VIEWS}
            entry["calyx_visibility"] = {v: calyx_visibility_class(*seen[v]) for v in VIEWS}
            entry["calyx_rim_visible_fraction"] = {v: seen[v][0] for v in VIEWS}
            entry["calyx_area_visible_fraction"] = {v: seen[v][1] for v in VIEWS}
        entry["visible_fraction"] = fractions
        entry["occlusion"] = classes
        entry["occlusion_class"] = max(classes.values(), key=OCCLUSION_CLASSES.index)
        apples.append(entry)
    return {"schema_version": SCHEMA_VERSION, "seed": scene.seed,
            "image_wh": list(scene.image_wh), "lighting": scene.lighting.value,
            "variety": scene.variety.value,
            "rig_rectified": bool(scene.rig.is_rectified),
            "n_leaves": len(scene.leaves), "n_branches": len(scene.branches), "apples": apples}
