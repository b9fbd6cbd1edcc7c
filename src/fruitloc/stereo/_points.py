"""Feature points on an apple mask, paired between the two views of a stereo match.

The papers' two methods, still selectable by name (in :data:`POINT_METHODS`). fruitloc's default
centre method is ``sphere``, a silhouette fit (:mod:`fruitloc.stereo._centre`); it still takes
the four points for the depth spread, and for the position where an outline is too small to fit.

``"two"`` (paper 001 s2.6, Fig. 8)
    Traverse the mask inside the box column by column from the top-left corner (columns from
    ``x1`` rightwards, each column top-down from ``y1``) and from the bottom-right corner
    (columns from ``x2`` leftwards, each column bottom-up from ``y2``); each traversal stops at
    its first apple pixel. Gives ``[top of the leftmost column, bottom of the rightmost
    column]``. Both points are mask pixels, exactly.

``"four"`` (paper 000 s2.6, Fig. 10 and Algorithm 1; paper 002 s2.6)
    The four extreme mask points ``[min u, max u, min v, max v]`` (leftmost, rightmost,
    topmost, bottommost). Where several pixels tie (the leftmost column usually holds a run of
    pixels), the point's other coordinate is the **median** of the tied pixels' coordinates,
    i.e. the centre of the run for a convex mask (a half-integer for an even run).

Points are ``(u, v)`` float pixels, pixel centres at integers. The right view's points are taken
the same way on the associated right mask, so row ``k`` of both arrays is the same feature.
Sub-pixel refinement is not done here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from enum import Enum

import numpy as np

from fruitloc.errors import InputError, expect
from fruitloc.stereo import _fit_kernels


class PointMethod(str, Enum):
    """Names of the feature-point methods."""

    TWO = "two"
    FOUR = "four"
    SPHERE = "sphere"  # silhouette fits (stereo/_centre.py), not feature points: see
    CIRCLE = "circle"  # localize_pair, which uses them in place of the mean of points
    SPHERE_TEXTURE = "sphere+texture"  # sphere, depth checked by texture (stereo/_photo.py)
    DENSE = "dense"  # block-matching disparities inside the mask (paper 003, stereo/_dense.py)


SILHOUETTE_METHODS = (PointMethod.SPHERE, PointMethod.CIRCLE, PointMethod.SPHERE_TEXTURE)


_METHODS: dict[PointMethod, Callable[[np.ndarray], np.ndarray]] = {
    PointMethod.TWO: _fit_kernels.two_points,  # compiled, as localize_pairs runs them
    PointMethod.FOUR: _fit_kernels.four_points,
}
_FEATURE_METHODS = (f"a feature-point method in {tuple(m.value for m in _METHODS)} "
                    "(silhouette fits go through localize_pair)")
#: The valid method names, in registry order (feature points first, then silhouette fits).
POINT_METHODS: tuple[str, ...] = tuple(m.value for m in PointMethod)


def point_method(name: str | PointMethod) -> PointMethod:
    """The :class:`PointMethod` called ``name``; raises :class:`InputError` listing valid names."""
    try:
        return PointMethod(name)
    except ValueError:
        raise InputError(f"expected a feature-point method in {POINT_METHODS}, got {name!r}") from None


def _box_slices(box_xyxy: object, hw: tuple[int, int]) -> tuple[int, int, int, int]:
    box = np.asarray(box_xyxy, np.float64).reshape(-1)
    if not (box.shape == (4,) and bool(np.isfinite(box).all())):
        expect(False, "a box (x1, y1, x2, y2)", box.tolist())
    h, w = hw
    x0, y0 = max(0, math.floor(box[0])), max(0, math.floor(box[1]))
    x1, y1 = min(w, math.ceil(box[2])), min(h, math.ceil(box[3]))
    if not (x0 < x1 and y0 < y1):
        expect(False, f"a box inside the {w}x{h} mask", box.tolist())
    return x0, x1, y0, y1


def feature_points(mask: np.ndarray, method: str | PointMethod = PointMethod.FOUR,
                   box_xyxy: np.ndarray | None = None) -> np.ndarray:
    """Feature points of one apple mask.

    Parameters
    ----------
    mask : ndarray of shape (H, W), bool
    method : ``"two"`` (paper 001) or ``"four"`` (papers 000, 002); see the module docstring.
    box_xyxy : optional ``(x1, y1, x2, y2)`` pixel edges; the traversal runs inside it (the
        whole mask when None).

    Returns
    -------
    ndarray of shape (K, 2), float64, ``(u, v)`` pixels (u right, v down); K = 2 or 4.

    >>> m = np.zeros((5, 6), bool); m[1:4, 2:5] = True
    >>> feature_points(m, "four").tolist()
    [[2.0, 2.0], [4.0, 2.0], [3.0, 1.0], [3.0, 3.0]]
    >>> feature_points(m, "two").tolist()
    [[2.0, 1.0], [4.0, 3.0]]
    """
    kind = point_method(method)
    expect(kind in _METHODS, _FEATURE_METHODS, repr(kind.value))
    mask = np.asarray(mask)
    if not (mask.ndim == 2 and mask.dtype == bool):  # (the message only when it is needed)
        expect(False, "a bool mask of shape (H, W)", f"{mask.dtype} of shape {mask.shape}")
    if box_xyxy is None:
        x0, y0, sub = 0, 0, mask
    else:
        x0, x1, y0, y1 = _box_slices(box_xyxy, mask.shape)
        sub = mask[y0:y1, x0:x1]
    expect(bool(sub.any()), "a mask with apple pixels inside the box", "an empty mask")
    return _METHODS[kind](sub) + np.array([x0, y0], np.float64)


def feature_point_pairs(left_mask: np.ndarray, right_mask: np.ndarray,
                        method: str | PointMethod = PointMethod.FOUR,
                        left_box_xyxy: np.ndarray | None = None,
                        right_box_xyxy: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
    """``(points_left, points_right)``, each (K, 2), the same method on both masks, paired by row."""
    return (feature_points(left_mask, method, left_box_xyxy),
            feature_points(right_mask, method, right_box_xyxy))
