""":class:`PoseLocator`: paper 004's apple pose from one RGB-D frame::

    segment (apples + calyx basins) -> each apple's pixels without its basin, back-projected
    with the depth -> voxel grid -> statistical outlier removal -> sphere fit (centre, radius)
    -> the basin's pixels the same way -> their mean -> pose = unit vector centre -> basin
    (paper 004; the ``robust`` method differs in the fit and the basin, below)

Two methods (:class:`PoseMethod`): ``paper004`` is the paper's steps as it states them (the
linear least-squares sphere of its A c = b); ``robust`` (the default) first erodes each apple
mask by :data:`EDGE_ERODE_PX` (a depth camera mixes the apple's edge with the background
behind it: flying pixels) and fits the sphere by RANSAC with a radius prior and a geometric
refit (:func:`~fruitloc.rgbd._sphere.fit_sphere_ransac`): a camera sees only the front cap of
an apple, where the free linear fit is ill-conditioned and its radius collapses
(tests/rgbd/test_sphere.py); and it takes the axis from the plane of the basin's rim instead
of the basin's mean (:func:`~fruitloc.rgbd._pose.calyx_axis_from_rim`: the camera sees the
basin's far wall more than its near one, so the mean leans off the axis). Where depth covers
little of an apple (the second imager's shadow behind a nearer leaf, a dark skin), ``robust``
fits the sphere inside the cone of the mask's outline instead
(:func:`~fruitloc.rgbd._sphere.fit_sphere_on_cone`; ``fit_method`` ``"silhouette"``).
Positions are in the colour camera's optical frame (x right, y down, z forward, metres), the
frame the depth is aligned to.

>>> from fruitloc.rgbd import load_frame
>>> frame = load_frame("a_color.png", "a_depth.png", "intrinsics.yaml")   # doctest: +SKIP
>>> result = PoseLocator(frame.intrinsics).locate(frame.color_bgr, frame.depth_m)  # doctest: +SKIP
>>> [(a.position_m, a.pose) for a in result.apples]                   # doctest: +SKIP
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from fruitloc.errors import checked_diameter_range, expect
from fruitloc.rgbd._cloud import (_normalised, backproject, remove_statistical_outliers,
                                  voxel_downsample)
from fruitloc.rgbd._intrinsics import CameraIntrinsics
from fruitloc.rgbd._pose import (MIN_BASIN_DEPTH_M, basin_depth_m, calyx_axis_from_rim,
                                 calyx_centre, pose_vector)
from fruitloc.rgbd._sphere import (APPLE_RADIUS_PRIOR_M, SphereFit, fit_sphere_lsq,
                                   fit_sphere_on_cone, fit_sphere_ransac)
from fruitloc.segmentation._calyx import assign_calyxes
from fruitloc.stereo._centre import edge_points, fit_view, view_axis
from fruitloc.types import Instances

#: Voxel edge of the grid, metres. Paper 004 gives none; chosen on rendered development
#: frames against 2 and 4 mm (docs/tuning.md): about two colour pixels' footprint at 1 m for
#: a 640x480 D4xx, it evens the near apples' dense clouds and keeps the far ones.
DEFAULT_VOXEL_M = 0.003
#: Paper 004's statistical outlier removal: 100 neighbours, alpha 0.25.
DEFAULT_NEIGHBOURS = 100
DEFAULT_STD_RATIO = 0.25
#: ``robust``: 16 neighbours (RANSAC takes the outliers): chosen on rendered development
#: frames against 100, 30 and none (docs/tuning.md).
ROBUST_NEIGHBOURS = 16
#: ``robust``: pixels this close to an apple mask's edge are left out (depth cameras mix the
#: edge with the background: 1-3 px of flying pixels at 640x480); a physical margin, not tuned.
EDGE_ERODE_PX = 2
#: Fewer points than this after the filters (an apple mostly without depth) are not fitted.
MIN_APPLE_POINTS = 30
#: ``robust``: an apple with depth on under this share of its eroded mask is fitted inside its
#: outline's cone (the free fit, kept where that fails, sees too little of the cap there); with
#: more, the free fit places it, and a flat cloud is a leaf. Chosen on the RGB-D development
#: frames against 0.3, 0.7 and every apple (docs/tuning.md).
SPARSE_DEPTH_FRACTION = 0.5
#: The fewest points the silhouette fit takes (their median distance places the sphere).
MIN_SILHOUETTE_POINTS = 5
#: A basin with fewer valid points than this is "not visible" (no pose is guessed).
MIN_CALYX_POINTS = 5
#: Calyxes scoring below this give no pose (the calyx stage takes some stalk cavities for a
#: calyx, at low scores): chosen on rendered development frames (docs/tuning.md). The stage's
#: own threshold (0.1) stays for segmentation AP.
DEFAULT_MIN_CALYX_SCORE = 0.3


class PoseMethod(enum.Enum):
    """The steps :class:`PoseLocator` takes (see the module docstring)."""

    PAPER004 = "paper004"
    ROBUST = "robust"


@dataclass(frozen=True)
class PoseConfig:
    """Settings of :class:`PoseLocator`.

    method : :class:`PoseMethod` or its name.
    voxel_m : voxel grid edge, metres (None: no downsampling).
    n_neighbors, std_ratio : statistical outlier removal (paper 004: 100, 0.25); None: the
        method's (``paper004`` :data:`DEFAULT_NEIGHBOURS`, ``robust``
        :data:`ROBUST_NEIGHBOURS`).
    min_score : apples scoring below this are left out.
    min_calyx_score : calyxes scoring below this give no pose (:data:`DEFAULT_MIN_CALYX_SCORE`).
    diameter_range_m : your orchard's apple diameters ``(smallest, largest)``, metres: a fitted
        apple outside them is left out (``rejected["off_size"]``); None (default) keeps every
        apple the fit accepts (40-110 mm). As :class:`fruitloc.pipeline.StereoConfig`'s.
    """

    method: PoseMethod | str = PoseMethod.ROBUST
    voxel_m: float | None = DEFAULT_VOXEL_M
    n_neighbors: int | None = None
    std_ratio: float = DEFAULT_STD_RATIO
    min_score: float = 0.0
    min_calyx_score: float = DEFAULT_MIN_CALYX_SCORE
    diameter_range_m: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "diameter_range_m",
                           checked_diameter_range(self.diameter_range_m))
        valid = [m.value for m in PoseMethod]
        expect(isinstance(self.method, PoseMethod) or self.method in valid,
               f"a pose method among {valid}", repr(self.method))
        object.__setattr__(self, "method", PoseMethod(self.method))
        expect(self.voxel_m is None or 0 < float(self.voxel_m) < 0.1,
               "voxel_m in (0, 0.1) metres or None", self.voxel_m)
        if self.n_neighbors is None:
            object.__setattr__(self, "n_neighbors", DEFAULT_NEIGHBOURS
                               if self.method is PoseMethod.PAPER004 else ROBUST_NEIGHBOURS)
        expect(int(self.n_neighbors) >= 2, "n_neighbors >= 2", self.n_neighbors)
        expect(float(self.std_ratio) >= 0, "std_ratio >= 0", self.std_ratio)


@dataclass(frozen=True, eq=False)
class ApplePose:
    """One apple: ``position_m`` the fitted sphere's centre and ``radius_m`` its radius (colour
    camera's optical frame), ``pose`` the unit vector centre -> calyx basin or None when the
    basin is not visible (``calyx_visible``), ``calyx_m`` the basin's centre (or None);
    ``rms_m`` / ``n_inliers`` / ``n_points`` the fit's residual and counts, ``fit_method`` the
    fit's (:attr:`~fruitloc.rgbd.SphereFit.method`: ``"ransac"``, ``"lsq"`` or
    ``"silhouette"``, the outline's cone where depth was sparse); ``index`` the
    apple's index among the segmenter's apples, ``calyx_index`` its calyx's (or -1);
    ``cloud_m`` / ``calyx_cloud_m`` the filtered points the fit and the basin's centre used."""

    id: int
    position_m: np.ndarray
    radius_m: float
    score: float
    box: tuple[float, float, float, float]
    pose: np.ndarray | None
    calyx_visible: bool
    calyx_m: np.ndarray | None
    rms_m: float
    n_inliers: int
    n_points: int
    method: str
    index: int
    calyx_index: int = -1
    fit_method: str = "ransac"
    cloud_m: np.ndarray | None = None
    calyx_cloud_m: np.ndarray | None = None

    @property
    def diameter_m(self) -> float:
        return 2.0 * self.radius_m


@dataclass(frozen=True, eq=False)
class PoseResult:
    """The apples of one frame; ``rejected`` counts apples left out by reason
    (``no_depth``: too few points with depth; ``unfitted``: no plausible sphere; ``flat``:
    ``robust`` only, a sphere at the radius prior's upper bound);
    ``timing_ms`` the stages' times; ``instances`` the segmenter's output."""

    apples: list[ApplePose]
    rejected: dict[str, int]
    timing_ms: dict[str, float]
    instances: Instances
    image_wh: tuple[int, int] = (0, 0)


def rim_mask(calyx_mask: np.ndarray, apple_mask: np.ndarray) -> np.ndarray:
    """The calyx mask's edge pixels that border the apple's own pixels (not an occluder's or
    the image border): the basin's rim as the camera sees it."""
    k = np.ones((3, 3), np.uint8)
    edge = calyx_mask & ~cv2.erode(calyx_mask.astype(np.uint8), k, borderValue=0).astype(bool)
    return edge & cv2.dilate((apple_mask & ~calyx_mask).astype(np.uint8), k).astype(bool)


def _window(box, other_box, hw: tuple[int, int]) -> tuple[tuple[slice, slice], tuple[int, int]]:
    """``(rows, cols)`` slices of the union of ``box`` and ``other_box`` (x1, y1, x2, y2 pixel
    edges; None: only ``box``) grown by a pixel, and its top-left pixel ``(u0, v0)``."""
    boxes = [b for b in (box, other_box) if b is not None]
    x1 = max(0, int(np.floor(min(b[0] for b in boxes))) - 1)
    y1 = max(0, int(np.floor(min(b[1] for b in boxes))) - 1)
    x2 = min(hw[1], int(np.ceil(max(b[2] for b in boxes))) + 1)
    y2 = min(hw[0], int(np.ceil(max(b[3] for b in boxes))) + 1)
    return (slice(y1, y2), slice(x1, x2)), (x1, y1)


class _Pinhole(NamedTuple):
    """The pinhole of undistorted rays, as :func:`~fruitloc.stereo._centre.fit_view` reads it."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float


def _erode(mask: np.ndarray, px: int) -> np.ndarray:
    if px <= 0:
        return mask
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))
    return cv2.erode(mask.astype(np.uint8), kernel).astype(bool)


def _depth_share(depth_m: np.ndarray, mask: np.ndarray) -> float:
    """The share of ``mask``'s pixels with a depth measurement (0 for an empty mask)."""
    n = int(mask.sum())
    if not n:
        return 0.0
    with np.errstate(invalid="ignore"):
        return float((mask & np.isfinite(depth_m) & (depth_m > 0)).sum()) / n


def _sized(diameter_m: float, diameter_range_m: tuple[float, float] | None) -> bool:
    return diameter_range_m is None or diameter_range_m[0] <= diameter_m <= diameter_range_m[1]


class PoseLocator:
    """Apple centres, radii and calyx directions from aligned colour + depth images.

    Parameters
    ----------
    intrinsics : CameraIntrinsics of the colour image (the depth aligned to it).
    config : PoseConfig (default: the ``robust`` method).
    segmenter : a callable ``(image_bgr) -> Instances`` with ``apple`` and ``calyx`` labels;
        None: the registry's default (:data:`fruitloc.segmentation.DEFAULT_SEGMENTER`) with
        its calyx stage. A segmenter without calyxes gives apples without pose.
    """

    def __init__(self, intrinsics: CameraIntrinsics, config: PoseConfig | None = None, *,
                 segmenter=None) -> None:
        expect(isinstance(intrinsics, CameraIntrinsics), "a CameraIntrinsics",
               type(intrinsics).__name__)
        self.intrinsics = intrinsics
        self.config = config if config is not None else PoseConfig()
        expect(isinstance(self.config, PoseConfig), "a PoseConfig", type(self.config).__name__)
        if segmenter is None:
            from fruitloc.segmentation import rgbd_segmenter

            segmenter = rgbd_segmenter()
        expect(callable(segmenter), "a segmenter callable (image_bgr) -> Instances",
               type(segmenter).__name__)
        self.segmenter = segmenter

    def _cloud(self, depth_m: np.ndarray, mask: np.ndarray, origin: tuple[int, int]
               ) -> np.ndarray:
        points = backproject(depth_m, mask, self.intrinsics, origin_px=origin)
        if self.config.voxel_m is not None and len(points):
            points = voxel_downsample(points, float(self.config.voxel_m))
        if len(points) > 2:
            points = remove_statistical_outliers(points, int(self.config.n_neighbors),
                                                 float(self.config.std_ratio))[0]
        return points

    def _calyx(self, depth_m: np.ndarray, calyx_mask: np.ndarray, apple_mask: np.ndarray,
               fit: SphereFit, origin: tuple[int, int]
               ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
        """``(the basin's points, the pose, the basin's centre)``, None each when the basin has
        too few points with depth. ``paper004``: voxel grid, outlier removal, the points' mean
        and the unit vector to it; ``robust``: the plane of the basin's rim where it borders the
        apple (:func:`~fruitloc.rgbd._pose.calyx_axis_from_rim`), the centre where that axis
        leaves the sphere; none where the basin's points do not sink below the sphere
        (:func:`~fruitloc.rgbd._pose.basin_depth_m`: a spot or a leaf, not a basin)."""
        if self.config.method is PoseMethod.PAPER004:
            points = self._cloud(depth_m, calyx_mask, origin)
            if len(points) < MIN_CALYX_POINTS:
                return None, None, None
            centre = calyx_centre(points)
            return points, pose_vector(fit.centre_m, centre), centre
        points = backproject(depth_m, calyx_mask, self.intrinsics, origin_px=origin)
        if (len(points) < MIN_CALYX_POINTS
                or basin_depth_m(points, fit.centre_m, fit.radius_m) <= MIN_BASIN_DEPTH_M):
            return None, None, None
        rim = backproject(depth_m, rim_mask(calyx_mask, apple_mask), self.intrinsics,
                          origin_px=origin)
        axis = calyx_axis_from_rim(rim, fit.centre_m)
        if axis is None:
            return None, None, None
        return points, axis, np.asarray(fit.centre_m, float) + float(fit.radius_m) * axis

    def _fit(self, points: np.ndarray) -> SphereFit:
        if self.config.method is PoseMethod.PAPER004:
            return fit_sphere_lsq(points)
        return fit_sphere_ransac(points)

    def _sphere(self, points: np.ndarray) -> tuple[SphereFit | None, str]:
        """The cloud's sphere and ``""``, or why it has none (a :class:`PoseResult`
        ``rejected`` reason)."""
        if len(points) < MIN_APPLE_POINTS:
            return None, "no_depth"
        fit = self._fit(points)
        if not fit:
            return fit, "unfitted"
        # the refit held the radius at the prior's upper bound: the free optimum is a larger
        # sphere, a surface flatter than any apple's (a leaf; docs/tuning.md)
        if (self.config.method is PoseMethod.ROBUST
                and fit.radius_m >= APPLE_RADIUS_PRIOR_M[1] * (1 - 1e-9)):
            return fit, "flat"
        return fit, ""

    def _silhouette_fit(self, apple_mask: np.ndarray, origin: tuple[int, int],
                        points: np.ndarray) -> SphereFit | None:
        """The sphere inside the cone of ``apple_mask``'s outline (stereo's silhouette fit, on
        the undistorted rays of its edge points: RANSAC, so an occluder's edge does not bend
        it) that ``points`` lie on; None where the outline fits no cone."""
        k = self.intrinsics
        edges = edge_points(apple_mask) + np.asarray(origin, np.float64)
        x, y = _normalised(edges[:, 0], edges[:, 1], k)
        rays = np.column_stack([x, y, np.ones_like(x)])
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        pinhole = _Pinhole(k.fx, k.fy, k.cx, k.cy)
        view = fit_view(apple_mask, pinhole, points=edges, rays=rays)
        if not view:
            return None
        return fit_sphere_on_cone(points, view_axis(view, pinhole), view.sin_half_angle)

    def locate(self, color_bgr: np.ndarray, depth_m: np.ndarray) -> PoseResult:
        """Every apple of one frame: ``color_bgr`` (H, W, 3) uint8 and ``depth_m`` (H, W) float
        metres (0 or NaN: no measurement), both of the intrinsics' size."""
        w, h = self.intrinsics.size_wh
        color_bgr, depth_m = np.asarray(color_bgr), np.asarray(depth_m)
        expect(color_bgr.ndim == 3 and color_bgr.shape[2] == 3 and color_bgr.dtype == np.uint8,
               "a colour image (H, W, 3) uint8", f"shape {color_bgr.shape} {color_bgr.dtype}")
        expect(color_bgr.shape[:2] == (h, w) and depth_m.shape == (h, w),
               f"colour and depth images of the intrinsics' size {w}x{h}",
               f"{color_bgr.shape[1]}x{color_bgr.shape[0]} and "
               f"{depth_m.shape[1] if depth_m.ndim == 2 else '?'}x{depth_m.shape[0]}")
        expect(np.issubdtype(depth_m.dtype, np.floating), "depth in metres as floats",
               f"dtype {depth_m.dtype} (multiply depth units by depth_scale_m)")
        t0 = time.perf_counter()
        found = self.segmenter(color_bgr)
        t1 = time.perf_counter()
        names = found.label_names
        apples = found.of_label("apple") if "apple" in names else found
        calyxes = found.of_label("calyx") if "calyx" in names else Instances.empty((h, w), names)
        calyx_of = assign_calyxes(apples.masks, calyxes.masks, calyxes.scores)
        robust = self.config.method is PoseMethod.ROBUST
        out, rejected = [], {"no_depth": 0, "unfitted": 0, "flat": 0, "off_size": 0}
        for i in range(len(apples)):
            if apples.scores[i] < self.config.min_score:
                continue
            j = int(calyx_of[i])
            # every step on a window around the apple (and its calyx): the same points
            win, origin = _window(apples.boxes_xyxy[i], calyxes.boxes_xyxy[j] if j >= 0 else None,
                                  (h, w))
            depth_w, calyx_w = depth_m[win], calyxes.masks[j][win] if j >= 0 else None
            mask = apples.masks[i][win] & ~calyx_w if j >= 0 else apples.masks[i][win]
            used = _erode(mask, EDGE_ERODE_PX) if robust else mask
            points = self._cloud(depth_w, used, origin)
            fit, why = self._sphere(points)
            if robust and len(points) >= MIN_SILHOUETTE_POINTS and _depth_share(
                    depth_w, used) < SPARSE_DEPTH_FRACTION:
                on_cone = self._silhouette_fit(apples.masks[i][win], origin, points)
                if on_cone:
                    fit, why = on_cone, ""
            if not why and not _sized(2 * fit.radius_m, self.config.diameter_range_m):
                why = "off_size"
            if why:
                rejected[why] += 1
                continue
            calyx_points = pose = centre_c = None
            if j >= 0 and calyxes.scores[j] >= self.config.min_calyx_score:
                calyx_points, pose, centre_c = self._calyx(depth_w, calyx_w, mask, fit, origin)
                if pose is None:
                    calyx_points = centre_c = None
            out.append(ApplePose(
                id=len(out), position_m=np.asarray(fit.centre_m, float),
                radius_m=float(fit.radius_m), score=float(apples.scores[i]),
                box=tuple(float(v) for v in apples.boxes_xyxy[i]), pose=pose,
                calyx_visible=pose is not None, calyx_m=centre_c, rms_m=float(fit.rms_m),
                n_inliers=int(fit.n_inliers), n_points=int(fit.n_points),
                method=self.config.method.value, index=i,
                calyx_index=j if pose is not None else -1, fit_method=fit.method, cloud_m=points,
                calyx_cloud_m=calyx_points))
        t2 = time.perf_counter()
        timing = {"segment": (t1 - t0) * 1e3, "pose": (t2 - t1) * 1e3, "total": (t2 - t0) * 1e3}
        return PoseResult(out, rejected, timing, found, (w, h))


__all__ = ["DEFAULT_NEIGHBOURS", "DEFAULT_STD_RATIO", "DEFAULT_VOXEL_M", "ROBUST_NEIGHBOURS",
           "ApplePose",
           "PoseConfig", "PoseLocator", "PoseMethod", "PoseResult"]
