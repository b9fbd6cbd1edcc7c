"""Rectified stereo triangulation (paper 000 s2.4, Eqs. 1-3; paper 001 s2.4, Eqs. 4-6).

In a rectified pair both virtual cameras share ``fx, fy, cx, cy`` and their rows, and the right
camera sits ``baseline_m`` to the right of the left one. A point seen at ``(uL, vL)`` in the left
image and ``(uR, vR)`` in the right one has disparity ``d = uL - uR > 0`` and, in the rectified
left frame (x right, y down, z forward, metres)::

    Z = fx * B / d              (paper 000 Eq. 1)
    X = (uL - cx) * Z / fx      (paper 000 Eq. 2)
    Y = (vL - cy) * Z / fy      (paper 000 Eq. 3)

The papers write the disparity as ``x_R - x_L`` and measure ``x_L, y_L`` from the principal
point; paper 000's Eq. 3 also divides by ``y_R - y_L``, a typo (the rows are equal after
rectification, so that would divide by zero). We implement the geometry, not the typos.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fruitloc.errors import expect


@dataclass(frozen=True, eq=False)
class Triangulation:
    """Triangulated feature points; falsy when no point could be triangulated.

    Attributes
    ----------
    points_in_rect : ndarray of shape (N, 3), float64, metres, rectified left frame; NaN rows
        where ``valid`` is False.
    valid : ndarray of shape (N,), bool; False where the disparity is ``<= 0`` (the point would
        lie at or behind infinity) or not finite.
    disparity_px : ndarray of shape (N,), float64, ``uL - uR``.
    row_error_px : ndarray of shape (N,), float64, ``vL - vR`` (0 for a perfect rectification;
        reported, not used).
    reason : str, empty when every point is valid, else which points failed and why.
    """

    points_in_rect: np.ndarray
    valid: np.ndarray
    disparity_px: np.ndarray
    row_error_px: np.ndarray
    reason: str = ""

    def __bool__(self) -> bool:
        return bool(self.valid.any())

    def part(self, rows: slice) -> Triangulation:
        """The triangulation of the points ``rows`` alone (with their own ``reason``)."""
        valid, disparity_px = self.valid[rows], self.disparity_px[rows]
        return Triangulation(self.points_in_rect[rows], valid, disparity_px,
                             self.row_error_px[rows], _reason(valid, disparity_px))

    @property
    def failed(self) -> np.ndarray:
        """Indices of the points that could not be triangulated, shape (K,), int64."""
        return np.flatnonzero(~self.valid)

    @property
    def depths_m(self) -> np.ndarray:
        """Depths ``Z`` of the valid points, shape (K,), metres, rectified frame."""
        return self.points_in_rect[self.valid, 2]

    @property
    def position_in_rect(self) -> np.ndarray:
        """Mean of the valid points, shape (3,), metres, rectified left frame; NaN if none."""
        if not self:
            return np.full(3, np.nan)
        return self.points_in_rect[self.valid].mean(axis=0)


def _as_points(points: object, name: str) -> np.ndarray:
    arr = np.asarray(points, np.float64)
    if arr.size == 0:
        arr = arr.reshape(0, 2)
    expect(arr.ndim == 2 and arr.shape[1] == 2, f"{name} of shape (N, 2) (u, v)", f"shape {arr.shape}")
    return arr


def triangulate(points_left: np.ndarray, points_right: np.ndarray, rect) -> Triangulation:
    """Triangulate paired pixel points of a rectified pair.

    Parameters
    ----------
    points_left, points_right : ndarray of shape (N, 2), float, pixels ``(u, v)`` in the
        rectified left and right images, paired row by row.
    rect : :class:`fruitloc.camera.Rectification` (or anything with ``fx_px, fy_px, cx_px,
        cy_px, baseline_m``).

    Returns
    -------
    :class:`Triangulation`, points in the *rectified* left frame (use :func:`rect_to_left` for
    the physical left camera). A disparity ``d <= 0`` is refused (NaN point, ``valid`` False),
    never divided by.

    >>> from types import SimpleNamespace
    >>> rect = SimpleNamespace(fx_px=1000.0, fy_px=1000.0, cx_px=640.0, cy_px=480.0, baseline_m=0.1)
    >>> triangulate([[740.0, 380.0]], [[690.0, 380.0]], rect).points_in_rect.tolist()
    [[0.2, -0.2, 2.0]]
    """
    left = _as_points(points_left, "points_left")
    right = _as_points(points_right, "points_right")
    expect(left.shape == right.shape, "points_left and points_right of the same shape",
           f"{left.shape} and {right.shape}")
    fx, fy = float(rect.fx_px), float(rect.fy_px)
    cx, cy, baseline_m = float(rect.cx_px), float(rect.cy_px), float(rect.baseline_m)
    expect(fx > 0 and fy > 0 and baseline_m > 0, "fx_px, fy_px, baseline_m > 0",
           (fx, fy, baseline_m))
    disparity_px = left[:, 0] - right[:, 0]
    row_error_px = left[:, 1] - right[:, 1]
    valid = np.isfinite(disparity_px) & (disparity_px > 0) & np.isfinite(left[:, 1])
    points = np.full((len(left), 3), np.nan)
    z = fx * baseline_m / disparity_px[valid]
    points[valid, 0] = (left[valid, 0] - cx) * z / fx
    points[valid, 1] = (left[valid, 1] - cy) * z / fy
    points[valid, 2] = z
    return Triangulation(points, valid, disparity_px, row_error_px, _reason(valid, disparity_px))


def _reason(valid: np.ndarray, disparity_px: np.ndarray) -> str:
    """:attr:`Triangulation.reason` of points with these ``valid`` flags and disparities."""
    if valid.all():
        return ""
    bad = np.flatnonzero(~valid)
    return (f"points {bad.tolist()} have disparity uL - uR <= 0 or not finite "
            f"({np.round(disparity_px[bad], 3).tolist()} px)")


def rect_to_left(points_in_rect: np.ndarray, left_from_rect: np.ndarray) -> np.ndarray:
    """Rotate points from the rectified left frame into the physical left camera's frame.

    Parameters
    ----------
    points_in_rect : ndarray of shape (N, 3) or (3,), metres.
    left_from_rect : ndarray of shape (3, 3), rotation (``R1.T`` of ``cv2.stereoRectify``,
        :attr:`Rectification.left_from_rect`).

    Returns
    -------
    ``points_in_left``, same shape as ``points_in_rect``; NaN rows stay NaN.
    """
    R = np.asarray(left_from_rect, np.float64)
    expect(R.shape == (3, 3), "left_from_rect of shape (3, 3)", f"shape {R.shape}")
    pts = np.asarray(points_in_rect, np.float64)
    expect(pts.shape[-1:] == (3,) and pts.ndim in (1, 2), "points of shape (N, 3) or (3,)",
           f"shape {pts.shape}")
    return pts @ R.T
