"""An apple's pose from its fitted centre and its calyx (paper 004, 2.3.3 and 3.3).

Paper 004 defines the apple's orientation as the vector from the centre of the sphere fitted
to the apple's cloud to the centre of its calyx basin, the basin's centre being the plain mean
of its (small, dense) cloud; estimates are scored by the angle between the estimated and the
true vector, ``arccos`` of their normalised dot product. Here the vector is returned as a unit
vector, since only its direction is the pose.

Points and vectors are in one Cartesian frame (the camera's optical frame, in practice),
metres.
"""

from __future__ import annotations

import numpy as np

from fruitloc._geometry import angle_deg
from fruitloc.errors import expect
from fruitloc.rgbd._cloud import as_points

# Two centres closer than this coincide: no direction between them. A nanometre: rounding
# of metre-scale coordinates, six orders below a depth camera's resolution (~0.1-1 mm).
COINCIDENT_M = 1e-9
# calyx_axis_from_rim: a plane through fewer points than this is not pinned down (3 fix it;
# the margin is for the noise of a depth camera).
MIN_RIM_POINTS = 6
#: ``robust``: a calyx whose points do not sink below the fitted sphere by at least this much
#: (median) is not a basin but a spot, a leaf or a blob off the apple: no pose. Zero, the
#: physical line (a basin is a depression), not tuned; dev figures in docs/tuning.md.
MIN_BASIN_DEPTH_M = 0.0


def calyx_centre(calyx_points: np.ndarray) -> np.ndarray:
    """The centre of the calyx basin: the mean of its points (paper 004, 2.3.3).

    Parameters
    ----------
    calyx_points : ndarray of shape (N, 3), N >= 1, metres.

    Returns
    -------
    ndarray of shape (3,), float64, metres, in the points' frame.

    >>> calyx_centre([[0.0, 0.0, 0.5], [0.01, 0.0, 0.52]]).tolist()
    [0.005, 0.0, 0.51]
    """
    pts = as_points(calyx_points, "calyx_points")
    expect(len(pts) >= 1, "at least one calyx point", "an empty cloud")
    return pts.mean(axis=0)


def calyx_axis_from_rim(rim_points: np.ndarray, apple_centre: np.ndarray) -> np.ndarray | None:
    """The apple's axis (unit, centre -> calyx) from points on the rim of its calyx basin
    (``robust`` pose): the rim is a circle on the apple around the axis, so the unit vectors
    ``u_i`` from the centre to the rim points lie on one plane, ``u . a = cos(theta)``; ``a`` is
    that plane's normal (least squares, the smallest singular vector of the centred ``u_i``),
    turned towards the rim. None for fewer than :data:`MIN_RIM_POINTS` points.

    Why not the basin's mean (paper 004): the camera sees the basin's far wall more than its
    near one, so the mean of the visible basin leans away from the axis (the figures are on
    docs/tuning.md); and a part of the rim is enough to fix the plane, which is what a partly
    visible basin shows.

    >>> t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    >>> rim = np.stack([0.02 * np.cos(t), 0.02 * np.sin(t), np.full(12, -0.03)], axis=1)
    >>> (calyx_axis_from_rim(rim + [0, 0, 0.5], [0, 0, 0.5]).round(6) + 0.0).tolist()
    [0.0, 0.0, -1.0]
    """
    pts = as_points(rim_points, "rim_points")
    centre = _as_vector(apple_centre, "apple_centre")
    if len(pts) < MIN_RIM_POINTS:
        return None
    offset = pts - centre
    norm = np.linalg.norm(offset, axis=1)
    keep = norm > COINCIDENT_M
    if keep.sum() < MIN_RIM_POINTS:
        return None
    u = offset[keep] / norm[keep, None]
    mean = u.mean(axis=0)
    normal = np.linalg.svd(u - mean, full_matrices=False)[2][-1]
    return normal if normal @ mean >= 0 else -normal


def _as_vector(v, what: str) -> np.ndarray:
    arr = np.asarray(v)
    expect(arr.shape == (3,) and arr.dtype.kind in "iuf", f"{what} a real vector of shape (3,)",
           f"{arr.dtype} array of shape {arr.shape}")
    arr = arr.astype(np.float64)
    expect(bool(np.isfinite(arr).all()), f"a finite {what}", arr.tolist())
    return arr


def basin_depth_m(calyx_points: np.ndarray, apple_centre: np.ndarray, radius_m: float) -> float:
    """How far the calyx's points lie inside the apple's fitted sphere: the median of
    ``radius - |p - centre|``, metres; positive for a basin (a depression), about zero for a
    spot on the skin, negative for something in front of the apple or behind its limb.

    >>> round(basin_depth_m([[0.0, 0.0, 0.47], [0.0, 0.0, 0.48]], [0.0, 0.0, 0.5], 0.03), 6)
    0.005
    """
    pts = as_points(calyx_points, "calyx_points")
    expect(len(pts) >= 1, "at least one calyx point", "an empty cloud")
    offset = pts - _as_vector(apple_centre, "apple_centre")
    return float(np.median(float(radius_m) - np.linalg.norm(offset, axis=1)))


def pose_vector(apple_centre: np.ndarray, calyx_centre: np.ndarray) -> np.ndarray | None:
    """The apple's pose: the unit vector from the apple's centre to its calyx's centre,
    ``v = C_calyx - C_apple`` normalised (paper 004, 2.3.3); None when the two centres
    coincide (closer than :data:`COINCIDENT_M`).

    Parameters
    ----------
    apple_centre, calyx_centre : array-like of shape (3,), metres, in one frame.

    Returns
    -------
    ndarray of shape (3,), float64, unit length, in that frame; or None.

    >>> pose_vector([0.0, 0.0, 0.6], [0.0, 0.0, 0.56]).tolist()
    [0.0, 0.0, -1.0]
    >>> pose_vector([0.0, 0.0, 0.6], [0.0, 0.0, 0.6]) is None
    True
    """
    v = _as_vector(calyx_centre, "calyx_centre") - _as_vector(apple_centre, "apple_centre")
    norm = float(np.linalg.norm(v))
    if norm < COINCIDENT_M:
        return None
    return v / norm


def angle_error_deg(estimated: np.ndarray, true: np.ndarray) -> float | np.ndarray:
    """The angle between estimated and true pose vectors, degrees (paper 004, 3.3):
    ``theta = arccos(p . p~ / (|p| |p~|))``, the cosine clipped to [-1, 1] against rounding.

    Parameters
    ----------
    estimated, true : array-like of shape (3,) or (N, 3) (broadcast against each other),
        non-zero vectors, in one frame; need not be unit vectors.

    Returns
    -------
    float for two (3,) vectors, else ndarray of shape (N,), degrees in [0, 180].

    >>> angle_error_deg([1.0, 0.0, 0.0], [0.0, 2.0, 0.0])
    90.0
    >>> angle_error_deg([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0]], [1.0, 0.0, 0.0]).round(6).tolist()
    [0.0, 45.0]
    """
    p = np.asarray(estimated)
    q = np.asarray(true)
    for arr, what in ((p, "estimated"), (q, "true")):
        expect(arr.ndim in (1, 2) and arr.shape[-1] == 3 and arr.dtype.kind in "iuf",
               f"{what} a real array of shape (3,) or (N, 3)",
               f"{arr.dtype} array of shape {arr.shape}")
    expect(p.ndim == 1 or q.ndim == 1 or len(p) == len(q),
           "estimated and true of the same length N", f"{len(p)} and {len(q)}")
    p, q = p.astype(np.float64), q.astype(np.float64)
    expect(bool(np.isfinite(p).all() and np.isfinite(q).all()), "finite vectors",
           "NaN or inf")
    norms = np.linalg.norm(p, axis=-1) * np.linalg.norm(q, axis=-1)
    expect(bool(np.all(norms > 0)), "non-zero vectors (a zero vector has no direction)",
           f"{int(np.sum(norms == 0))} zero")
    angle = angle_deg(p, q)
    return float(angle) if angle.ndim == 0 else angle


__all__ = ["COINCIDENT_M", "MIN_BASIN_DEPTH_M", "MIN_RIM_POINTS", "angle_error_deg",
           "basin_depth_m", "calyx_axis_from_rim",
           "calyx_centre", "pose_vector"]
