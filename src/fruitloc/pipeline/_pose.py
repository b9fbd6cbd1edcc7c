"""Apple pose from a stereo pair (``StereoConfig.pose``; ``fruitloc locate --pose``).

Paper 004's pose (the unit vector from the apple's centre to its calyx basin) without a depth
camera: the shipped calyx stage looks for the basin in a crop of each located apple in both
rectified views (scoring at least the RGB-D pose's ``DEFAULT_MIN_CALYX_SCORE``); where it
finds one in both, on one rectified row (:data:`MAX_ROW_DIFFERENCE_PX`), the pose comes from
the sphere ``locate`` fitted, by one of the RGB-D pose's methods (:class:`PoseMethod`):

- ``robust`` (the default): the rays of the basin's rim pixels in both views (where its mask
  borders the apple's) meet the fitted sphere on the rim circle; the axis is the normal of
  the plane of their unit directions from the centre
  (:func:`~fruitloc.rgbd._pose.calyx_axis_from_rim`, as the RGB-D ``robust`` pose);
- ``paper004``: the basin's centroids in the two views (the area centroid of its mask) are
  triangulated like any other point pair, and the pose is the unit vector from the sphere's
  centre to that point. The two views see different parts of a basin seen obliquely, so
  their centroids are not one point (docs/tuning.md has both measured).

Apples whose basin is found in only one view, or in neither, keep ``pose`` None: the basin is
"not visible" rather than guessed.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fruitloc.rgbd._locate import DEFAULT_MIN_CALYX_SCORE, PoseMethod, rim_mask
from fruitloc.rgbd._pose import calyx_axis_from_rim
from fruitloc.segmentation._calyx import assign_calyxes
from fruitloc.stereo._triangulate import rect_to_left, triangulate
from fruitloc.types import Fruit, Instances

#: The two views' basin centroids must lie on one rectified row within this many pixels (a
#: basin found in the wrong place in one view gives a pose from a wrong point).
MAX_ROW_DIFFERENCE_PX = 3.0


def _centroid(mask: np.ndarray) -> np.ndarray:
    v, u = np.nonzero(mask)
    return np.array([u.mean(), v.mean()])


def _calyxes(stage, image: np.ndarray, apples: Instances, index: list[int]) -> np.ndarray:
    """For each of ``apples[index]``, the mask of its calyx in ``image`` (all False: none)."""
    subset = apples.select(np.asarray(index, np.int64))
    found = stage.__class__(lambda _image: subset, stage.calyx, crop_px=stage.crop_px)(image)
    calyx = found.of_label("calyx")
    calyx = calyx.select(calyx.scores >= DEFAULT_MIN_CALYX_SCORE)
    owner = assign_calyxes(subset.masks, calyx.masks, calyx.scores)
    masks = np.zeros(subset.masks.shape, bool)
    for k, j in enumerate(owner):
        if j >= 0:
            masks[k] = calyx.masks[j]
    return masks


def _rim_on_sphere(calyx_mask: np.ndarray, apple_mask: np.ndarray, rect,
                   origin_rect: np.ndarray, centre_rect: np.ndarray, radius_m: float) -> np.ndarray:
    """Where the rays of the basin's rim pixels in one rectified view (from the camera centre
    ``origin_rect``) first meet the fitted sphere (rectified left frame, metres); a ray that
    misses it gives its nearest approach (the sphere's outline)."""
    v, u = np.nonzero(rim_mask(calyx_mask, apple_mask))
    d = np.column_stack([(u - rect.cx_px) / rect.fx_px, (v - rect.cy_px) / rect.fy_px,
                         np.ones(len(u))])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    oc = centre_rect - origin_rect
    b = d @ oc
    t = b - np.sqrt(np.maximum(b * b - (oc @ oc - radius_m * radius_m), 0.0))
    return origin_rect + t[:, None] * d


def _rim_axis(fruit: Fruit, lm: np.ndarray, rm: np.ndarray, left: Instances, right: Instances,
              rect) -> np.ndarray | None:
    """``robust``: the axis of the basin's rim, seen in both views, on the fitted sphere."""
    centre_rect = rect.left_from_rect.T @ np.asarray(fruit.position_m, float)
    r = 0.5 * float(fruit.diameter_m)
    rim = np.vstack([
        _rim_on_sphere(lm, left.masks[fruit.left_index], rect, np.zeros(3), centre_rect, r),
        _rim_on_sphere(rm, right.masks[fruit.right_index], rect,
                       np.array([rect.baseline_m, 0.0, 0.0]), centre_rect, r)])
    axis = calyx_axis_from_rim(rim, centre_rect)
    return None if axis is None else rect.left_from_rect @ axis


def _triangulated_axis(fruit: Fruit, lm: np.ndarray, rm: np.ndarray, rect) -> np.ndarray | None:
    """``paper004``: the unit vector to the basin's triangulated centroid."""
    tri = triangulate(_centroid(lm)[None], _centroid(rm)[None], rect)
    if not tri:
        return None
    calyx_m = rect_to_left(tri.position_in_rect[None], rect.left_from_rect)[0]
    v = calyx_m - np.asarray(fruit.position_m, float)
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else None


def with_stereo_poses(fruits: list[Fruit], left: Instances, right: Instances,
                      left_rect: np.ndarray, right_rect: np.ndarray, rect, stage,
                      method: PoseMethod | str = PoseMethod.ROBUST) -> list[Fruit]:
    """``fruits`` with ``pose`` set where ``stage`` (a :class:`CalyxCropSegmenter`, see
    :func:`fruitloc.segmentation.shipped_calyx_stage`) finds the calyx in both views, by
    ``method`` (see the module docstring)."""
    method = PoseMethod(method)
    usable = [f for f in fruits if 0 <= f.left_index < len(left) and 0 <= f.right_index < len(right)]
    if not usable or stage is None:
        return fruits
    left_c = _calyxes(stage, left_rect, left, [f.left_index for f in usable])
    right_c = _calyxes(stage, right_rect, right, [f.right_index for f in usable])
    poses: dict[int, np.ndarray] = {}
    for fruit, lm, rm in zip(usable, left_c, right_c):
        if not (lm.any() and rm.any()):
            continue
        if abs(_centroid(lm)[1] - _centroid(rm)[1]) > MAX_ROW_DIFFERENCE_PX:
            continue
        axis = (_rim_axis(fruit, lm, rm, left, right, rect) if method is PoseMethod.ROBUST
                else _triangulated_axis(fruit, lm, rm, rect))
        if axis is not None:
            poses[fruit.id] = axis
    return [dataclasses.replace(f, pose=poses[f.id]) if f.id in poses else f for f in fruits]


__all__ = ["MAX_ROW_DIFFERENCE_PX", "with_stereo_poses"]
