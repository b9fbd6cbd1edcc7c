"""The calyx basin and stem cavity of a rendered apple: where they lie on it, the cutter spheres
that carve them into the RGB-D renderer's apples, and how much of the basin a camera sees
(the visibility class; the definition is :mod:`fruitloc.synth._rgbd`'s docstring). Shared by
the stereo renderer (:mod:`._render`: the shading's rims, per-view visibility in its truth)
and the RGB-D one (:mod:`._rgbd`)."""

from __future__ import annotations

import math

import numpy as np

from fruitloc.errors import expect

# ------------------------------------------------------------------------- basin geometry
# Chosen (see the module docstring): rims where the stereo shading puts them, depths in
# apple radii (9.4 mm and 11.3 mm on a 75 mm apple).
# The calyx basin's and the stem cavity's rims: this angle from the apple's calyx axis (and
# from its opposite), where the stereo renderer's shading darkens them and its calyx masks end.
CALYX_BASIN_RAD = 0.38
STEM_CAVITY_RAD = 0.42
CALYX_RIM_RAD = CALYX_BASIN_RAD
CALYX_DEPTH_FRACTION = 0.25
STEM_RIM_RAD = STEM_CAVITY_RAD
STEM_DEPTH_FRACTION = 0.30


def cutter_sphere(rim_rad: float, depth_fraction: float) -> tuple[float, float]:
    """The sphere that carves a basin into a unit apple: ``(offset, radius)`` in apple radii,
    the cutter's centre lying ``offset`` from the apple's centre along the basin's axis.

    The cutter meets the apple on the rim circle at ``rim_rad`` from the axis and its surface
    crosses the axis ``depth_fraction`` below the apple's pole: with ``k = depth_fraction - 1``
    (the bottom at ``offset - radius = -k``) and the rim on both spheres,
    ``radius^2 = 1 + offset^2 - 2 offset cos(rim_rad)`` gives
    ``offset = (1 - k^2) / (2 (k + cos(rim_rad)))``. The basin must be deeper than the flat cut
    at the rim (``depth_fraction > 1 - cos(rim_rad)``).

    >>> [round(v, 3) for v in cutter_sphere(0.38, 0.25)]
    [1.224, 0.474]
    """
    k = float(depth_fraction) - 1.0
    c = math.cos(rim_rad)
    expect(0 < rim_rad < math.pi / 2 and 1.0 - c < depth_fraction < 1.0,
           "0 < rim_rad < pi/2 and 1 - cos(rim_rad) < depth_fraction < 1",
           (rim_rad, depth_fraction))
    offset = (1.0 - k * k) / (2.0 * (k + c))
    return offset, k + offset


CALYX_CUTTER = cutter_sphere(CALYX_RIM_RAD, CALYX_DEPTH_FRACTION)
STEM_CUTTER = cutter_sphere(STEM_RIM_RAD, STEM_DEPTH_FRACTION)

# --------------------------------------------------------------------- calyx visibility
RIM_SAMPLES = 64
AREA_RINGS, AREA_PER_RING = 16, 32          # 512 equal-area samples of the basin's surface
FULL_RIM_FRACTION = 0.95
FULL_AREA_FRACTION = 0.90
NONE_AREA_FRACTION = 0.05
CALYX_VISIBILITY_CLASSES = ("full", "partial", "none")
# A sample point is seen when the first hit along its ray lies no nearer than this (metres
# relative to its distance; the rim is a crease where both spheres meet).
_SEEN_REL_TOL = 1e-9


# ------------------------------------------------------------------ calyx visibility

def _frame(apple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    R = apple.left_from_apple
    return R[:, 0], R[:, 1], R[:, 2]


def _basin_samples(apple, carve: bool) -> tuple[np.ndarray, np.ndarray]:
    """Rim points (RIM_SAMPLES, 3) and equal-area points of the basin's surface
    (AREA_RINGS * AREA_PER_RING, 3), camera frame: the cutter's cap inside the apple, or
    (uncarved) the sphere's cap within the rim angle."""
    e1, e2, axis = _frame(apple)
    c, r = apple.center_m, apple.radius_m
    phi = 2 * np.pi * (np.arange(RIM_SAMPLES) + 0.5) / RIM_SAMPLES
    ring = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
    rim = c + r * (math.cos(CALYX_RIM_RAD) * axis + math.sin(CALYX_RIM_RAD) * ring)
    i, j = np.meshgrid(np.arange(AREA_RINGS), np.arange(AREA_PER_RING), indexing="ij")
    phi = (2 * np.pi * (j + 0.5 + 0.5 * (i % 2)) / AREA_PER_RING).ravel()
    around = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
    frac = ((i + 0.5) / AREA_RINGS).ravel()
    if carve:
        offset, radius = CALYX_CUTTER
        cos_max = (offset - math.cos(CALYX_RIM_RAD)) / radius    # rim angle seen from the cutter
        cos_b = 1.0 - frac * (1.0 - cos_max)
        sin_b = np.sqrt(1.0 - cos_b ** 2)
        centre = c + offset * r * axis
        area = centre + radius * r * (-cos_b[:, None] * axis + sin_b[:, None] * around)
    else:
        cos_t = 1.0 - frac * (1.0 - math.cos(CALYX_RIM_RAD))
        sin_t = np.sqrt(1.0 - cos_t ** 2)
        area = c + r * (cos_t[:, None] * axis + sin_t[:, None] * around)
    return rim, area


def _seen(scene, prims, prim_t, points: np.ndarray, camera, image_wh) -> np.ndarray:
    """Whether each left-frame point (M, 3) is the first surface along the ray from the
    camera ``(K, R, T)`` (a point ``p`` is ``R p + T`` in the camera's frame; no culling: every
    primitive is tested) and projects into the image (by ``K``, lens distortion left out)."""
    K, R, T = camera
    origin = -np.asarray(R).T @ np.asarray(T, float)
    rel = points - origin
    dist = np.linalg.norm(rel, axis=1)
    dirs = rel / dist[:, None]
    t_near = np.full(len(points), np.inf)
    for k in range(len(prims.kind)):
        t_near = np.minimum(t_near, prim_t(scene, prims, k, origin, dirs))
    w, h = image_wh
    cam = points @ np.asarray(R).T + np.asarray(T, float)
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * cam[:, 0] / z + K[0, 1] * cam[:, 1] / z + K[0, 2]
        v = K[1, 1] * cam[:, 1] / z + K[1, 2]
    inside = (z > 0) & (u >= -0.5) & (u < w - 0.5) & (v >= -0.5) & (v < h - 0.5)
    return inside & (t_near >= dist * (1.0 - _SEEN_REL_TOL))


def calyx_visibility_class(rim_fraction: float, area_fraction: float) -> str:
    """``"full"``, ``"partial"`` or ``"none"`` from the seen shares of the calyx basin's rim
    and area (see :mod:`fruitloc.synth._rgbd`).

    >>> calyx_visibility_class(1.0, 1.0), calyx_visibility_class(1.0, 0.6), calyx_visibility_class(0.0, 0.0)
    ('full', 'partial', 'none')
    """
    if area_fraction < NONE_AREA_FRACTION:
        return "none"
    if rim_fraction >= FULL_RIM_FRACTION and area_fraction >= FULL_AREA_FRACTION:
        return "full"
    return "partial"


def calyx_visibility(scene, prims, prim_t, carve: bool, camera=None) -> list[tuple[float, float]]:
    """Seen shares (rim, area) of each apple's calyx basin from ``camera`` ``(K, R, T)``
    (default: the scene's left camera), with the renderer's primitives ``prims`` and ray
    function ``prim_t`` (carved or not)."""
    if camera is None:
        camera = (np.asarray(scene.rig.K1, float), np.eye(3), np.zeros(3))
    if not scene.apples:
        return []
    rims, areas = zip(*(_basin_samples(a, carve) for a in scene.apples))
    points = np.concatenate(rims + areas)
    seen = _seen(scene, prims, prim_t, points, camera, scene.image_wh)
    n = len(scene.apples)
    rim_seen = seen[:n * RIM_SAMPLES].reshape(n, RIM_SAMPLES).mean(axis=1)
    area_seen = seen[n * RIM_SAMPLES:].reshape(n, -1).mean(axis=1)
    return [(float(a), float(b)) for a, b in zip(rim_seen, area_seen)]
