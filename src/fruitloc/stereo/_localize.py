"""Matched apples from masks to 3D positions: silhouette fits, feature points, spread.

For each left/right mask pair: the silhouette fits (:mod:`fruitloc.stereo._centre`; ``sphere``
is the pipeline's default centre method) or the feature points of the papers' methods
(:mod:`fruitloc.stereo._points`: ``four``, papers 000/002, and ``two``, paper 001, still
selectable) with their :func:`triangulate`; :func:`rect_to_left`; and the feature points'
depth spread (:func:`fruitloc.metrics.depth_spread`; the four extreme points' for a silhouette
fit), giving every value a :class:`fruitloc.types.Fruit` needs from the stereo stages.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from types import SimpleNamespace

import cv2
import numpy as np

from fruitloc.errors import expect
from fruitloc.metrics._spread import depth_spreads
from fruitloc.stereo import _centre, _fit_kernels, _uncertainty
from fruitloc.stereo._centre import edge_points, fit_centre
from fruitloc.stereo._compile import compile_lock
from fruitloc.stereo._dense import DenseConfig, dense_position, disparity_px
from fruitloc.stereo._match import match_apples
from fruitloc.stereo._photo import refine_scale
from fruitloc.stereo._points import PointMethod, _box_slices, point_method
from fruitloc.stereo._threads import run_split
from fruitloc.stereo._triangulate import Triangulation, rect_to_left, triangulate
from fruitloc.types import Fruit

#: ``sphere+texture`` takes the texture's depth only where it moves the disparity by more than
#: this from the outlines' (within it the outline fit is the more precise; beyond it the
#: outline is ragged). Chosen on the stereo development set, not the benchmark (docs/tuning.md).
TEXTURE_OVERRIDE_PX = 1.0
#: ``dense`` searches the disparities the template matches found, this far either side (an
#: apple's surface spans about 5 % of its disparity: 12 px at 240 px), and the rows of the
#: matched boxes with this much above and below.
DENSE_MARGIN_PX = 24


@dataclass(frozen=True, eq=False)
class PairLocation:
    """Where one matched apple is; falsy when no feature point could be triangulated.

    Attributes
    ----------
    position_m : (3,) mean of the valid feature points, metres, physical left camera frame
        (NaN when none is valid).
    position_in_rect_m : (3,) the same point in the rectified left frame.
    diameter_m : float, ``width_px * Z / fx``: the left mask's width in pixels (columns
        spanned) at the mean feature depth ``Z``. A silhouette of a sphere of radius ``r`` at
        distance ``Z`` is ``2 r fx / Z`` wide (to first order), so this is the apple's diameter
        when it is not occluded; occlusion makes it an underestimate.
    points_left, points_right : (K, 2) feature points ``(u, v)``, rectified images, paired.
    depths_m : (K,) depths ``Z`` of the feature points in the rectified frame, NaN where invalid.
    sd_m, lp, cov, pa : spread of the valid depths (:mod:`fruitloc.metrics._spread`); NaN when
        no point is valid.
    match_cost : the template-matching cost passed in (NaN when none).
    triangulation : the underlying :class:`Triangulation` (``valid``, ``reason``...).
    position_cov_m2 : (3, 3) covariance of ``position_m``, m^2
        (:func:`~fruitloc.stereo._uncertainty.position_covariance_m2`).
    """

    position_m: np.ndarray
    position_in_rect_m: np.ndarray
    diameter_m: float
    points_left: np.ndarray
    points_right: np.ndarray
    depths_m: np.ndarray
    sd_m: float
    lp: float
    cov: float
    pa: float
    match_cost: float
    triangulation: Triangulation
    method: str = ""
    position_cov_m2: np.ndarray | None = None

    def __bool__(self) -> bool:
        return bool(self.triangulation) and self.apple_sized

    @property
    def apple_sized(self) -> bool:
        """Whether the diameter is at most an apple's (:data:`~._centre.APPLE_RADIUS_RANGE_M`,
        which the sphere fits check both ways; the point methods' width can only shrink under
        occlusion, so only the upper bound applies to them): a pair whose points give a 0.5 m
        apple 18 m away (two views cut by the image border) is not one."""
        return not self.diameter_m > 2 * _centre.APPLE_RADIUS_RANGE_M[1]

    @property
    def reason(self) -> str:
        if self.triangulation and not self.apple_sized:
            return (f"a diameter of {self.diameter_m * 1e3:.0f} mm is larger than an apple's "
                    f"({2e3 * _centre.APPLE_RADIUS_RANGE_M[1]:.0f} mm at most)")
        return self.triangulation.reason

    def to_fruit(self, fruit_id: int, *, score: float, box_left: np.ndarray,
                 box_right: np.ndarray, left_index: int, right_index: int) -> Fruit:
        """The :class:`~fruitloc.types.Fruit` record of this location, with what the stereo
        stage does not know (its id, detection score, boxes and instance indices)."""
        return Fruit(id=fruit_id, position_m=self.position_m, diameter_m=self.diameter_m,
                     score=float(score), box_left=tuple(float(v) for v in box_left),
                     box_right=tuple(float(v) for v in box_right),
                     points_left=self.points_left, points_right=self.points_right,
                     depths_m=self.depths_m, sd_m=self.sd_m, lp=self.lp, cov=self.cov,
                     pa=self.pa, match_cost=self.match_cost, method=self.method,
                     left_index=int(left_index), right_index=int(right_index),
                     position_cov_m2=self.position_cov_m2,
                     confidence=(_uncertainty.confidence(self.position_cov_m2)
                                 if self.position_cov_m2 is not None else float("nan")))


def localize_pair(left_mask: np.ndarray, right_mask: np.ndarray, rect, *,
                  method: str | PointMethod = PointMethod.FOUR,
                  left_box_xyxy: np.ndarray | None = None,
                  right_box_xyxy: np.ndarray | None = None,
                  match_cost: float = math.nan, left_image: np.ndarray | None = None,
                  right_image: np.ndarray | None = None,
                  disparity_hint_px: float = math.nan) -> PairLocation:
    """Localize one matched apple from its left and right masks.

    Parameters
    ----------
    left_mask, right_mask : ndarray (H, W) bool, the apple in the rectified left/right image.
    rect : :class:`fruitloc.camera.Rectification` (``fx_px, fy_px, cx_px, cy_px,
        baseline_m, left_from_rect``).
    method : ``"four"`` (papers 000/002) or ``"two"`` (paper 001) feature points, or a
        silhouette fit, ``"sphere"`` or ``"circle"`` (:mod:`fruitloc.stereo._centre`). A
        silhouette fit gives the position, its radius the diameter and its centre's images the
        points; SD/LP/CoV/PA still come from the four extreme points, so they describe the
        same thing whatever the method. Where an outline is too small to fit, the four-point
        position is used and ``method`` says ``"four (fallback)"``; where both views fit but
        not to one apple-sized sphere (two different apples paired), the result is falsy.
    left_box_xyxy, right_box_xyxy : optional boxes the point traversal is limited to.
    match_cost : carried through to the result (e.g. :attr:`StereoPair.cost`).
    disparity_hint_px : the template match's disparity (:attr:`StereoPair.disparity_px`), for
        the silhouette fits: the joint sphere is also searched around it, which finds the
        apple where one view's mask merges it with a neighbour and its own cone fits the wrong
        arcs (NaN: no hint).
    left_image, right_image : the rectified images: the silhouette fits' edge points snap to
        their edges (:data:`~fruitloc.stereo._centre.SNAP_REACH_PX`); needed by
        ``"sphere+texture"``: the sphere fit's depth is checked against the apple's texture
        (:mod:`fruitloc.stereo._photo`) and replaced where they disagree by more than
        :data:`TEXTURE_OVERRIDE_PX` of disparity (``method`` then says ``"sphere+texture"``,
        else ``"sphere"``); the left one also scales the covariance by the
        scene's brightness (:func:`fruitloc.stereo._uncertainty.fit_spread`).

    Returns
    -------
    :class:`PairLocation`; falsy, with NaN position and spread, when every disparity is <= 0.
    """
    masks = [np.asarray(m) for m in (left_mask, right_mask)]
    for mask in masks:
        if not (mask.ndim == 2 and mask.dtype == bool):  # (the message only when it is needed)
            expect(False, "a bool mask of shape (H, W)", f"{mask.dtype} of shape {mask.shape}")
    boxes = [np.array([0.0, 0.0, m.shape[1], m.shape[0]]) if b is None else b
             for m, b in zip(masks, (left_box_xyxy, right_box_xyxy))]
    one = np.zeros(1, np.int64)
    return _localize(masks[0][None], masks[1][None], one, one, *(np.asarray(b, np.float64)[None]
                                                                  for b in boxes),
                     np.array([match_cost], np.float64), np.array([disparity_hint_px], np.float64),
                     rect, point_method(method), left_image, right_image)[0]


def localize_pairs(pairs, left_masks: np.ndarray, right_masks: np.ndarray,
                   left_boxes_xyxy: np.ndarray, right_boxes_xyxy: np.ndarray, rect, *,
                   method: str | PointMethod = PointMethod.FOUR,
                   left_image: np.ndarray | None = None,
                   right_image: np.ndarray | None = None,
                   dense: DenseConfig | None = None) -> list[PairLocation]:
    """:func:`localize_pair` of every :class:`~fruitloc.stereo.StereoPair` of one image pair,
    in their order. ``left_masks`` (N, H, W) and the boxes (N, 4) are indexed by
    ``pair.left``, the right ones by ``pair.right``. ``method="dense"`` needs both rectified
    images; ``dense`` sets its block matching (default
    :class:`~fruitloc.stereo._dense.DenseConfig`). Given both images, the silhouette fits'
    edge points snap to the images' edges (:data:`~fruitloc.stereo._centre.SNAP_REACH_PX`);
    the left image also scales their covariances by the scene's brightness (as
    :func:`localize_pair`).

    The per-apple work (points, edge points, sphere fits) is one compiled call
    (:func:`fruitloc.stereo._fit_kernels.locate_pairs`), on two threads where there are enough
    apples (:mod:`fruitloc.stereo._threads`; 18 apples' ``sphere``: 5.3 -> 2.0 ms).
    """
    kind = point_method(method)
    if not len(pairs):
        return []
    masks = []
    for name, stack in (("left_masks", left_masks), ("right_masks", right_masks)):
        stack = np.asarray(stack)
        if not (stack.ndim == 3 and stack.dtype == bool):
            expect(False, f"{name} as bool masks of shape (N, H, W)",
                   f"{stack.dtype} of shape {stack.shape}")
        masks.append(stack)
    index = [np.array([getattr(p, side) for p in pairs], np.int64) for side in ("left", "right")]
    costs, hints = (np.array([getattr(p, k) for p in pairs], np.float64)
                    for k in ("cost", "disparity_px"))
    left_boxes, right_boxes = (np.asarray(b, np.float64) for b in (left_boxes_xyxy,
                                                                    right_boxes_xyxy))
    if kind is PointMethod.DENSE:
        expect(left_image is not None and right_image is not None,
               "left_image and right_image for method 'dense'", "none")
        four = _localize(*masks, *index, left_boxes, right_boxes, costs, hints, rect,
                         PointMethod.FOUR, None, None)
        return _dense_locations(four, masks[0], index[0], left_boxes, hints, rect, left_image,
                                right_image, dense or DenseConfig())
    return _localize(*masks, *index, left_boxes, right_boxes, costs, hints, rect, kind,
                     left_image, right_image)


def _dense_locations(four: list[PairLocation], left_masks, left_idx, left_boxes, hints, rect,
                     left_image, right_image, config: DenseConfig) -> list[PairLocation]:
    """The ``four`` locations with each position replaced by :func:`dense_position`'s (kept
    where it has none). One disparity map for the pair, on the band of rows the matched apples
    span and over the disparities their matches found (plus :data:`DENSE_MARGIN_PX`), unless
    ``config`` fixes the range or no pair has a match's disparity (pairs made by hand)."""
    rows = left_boxes[left_idx][:, [1, 3]]
    r0 = max(0, int(rows[:, 0].min()) - DENSE_MARGIN_PX)
    r1 = min(left_image.shape[0], int(np.ceil(rows[:, 1].max())) + DENSE_MARGIN_PX)
    found = hints[np.isfinite(hints)]
    if config.num_disparities_px is None and len(found):
        low = max(0, int(found.min()) - DENSE_MARGIN_PX)
        config = dataclasses.replace(config, min_disparity_px=low, num_disparities_px=int(
            found.max()) + DENSE_MARGIN_PX - low)
    band = np.full(left_image.shape[:2], np.nan, np.float32)
    band[r0:r1] = disparity_px(left_image[r0:r1], right_image[r0:r1], config)
    out = []
    for loc, i in zip(four, left_idx):
        centre, _, diameter = dense_position(band, left_masks[i], rect)
        if not np.isfinite(centre).all():
            out.append(loc)
            continue
        position = rect_to_left(centre[None], np.asarray(rect.left_from_rect))[0]
        out.append(dataclasses.replace(
            loc, position_m=position, position_in_rect_m=centre, diameter_m=diameter,
            method=PointMethod.DENSE.value,
            position_cov_m2=_uncertainty.position_covariance_m2(
                position, rect.fx_px, rect.baseline_m, _uncertainty.G_UNKNOWN)))
    return out


@dataclass(frozen=True)
class _Estimate:
    """One pair's position as a method gives it, in the rectified left frame (the
    :class:`PairLocation` fields that do not depend on the spread or the frame)."""

    position_in_rect_m: np.ndarray
    diameter_m: float
    points_left: np.ndarray
    points_right: np.ndarray
    depths_m: np.ndarray
    triangulation: Triangulation
    method: str


@dataclass(frozen=True)
class _TextureInputs:
    """What ``"sphere+texture"``'s depth check reads of one pair (:func:`refine_scale`)."""

    left_image: np.ndarray
    right_image: np.ndarray
    left_mask: np.ndarray
    right_mask: np.ndarray
    left_box: np.ndarray


def _checked_boxes(boxes: np.ndarray, used: np.ndarray, hw: tuple[int, int]) -> None:
    """Raise :func:`fruitloc.stereo.feature_points`'s error for the first of the boxes
    ``boxes[used]`` that is not a box inside an image of ``hw`` (H, W)."""
    box = boxes[used] if boxes.ndim == 2 and boxes.shape[1] == 4 else boxes
    if box.ndim == 2 and box.shape[1] == 4:
        h, w = hw
        good = np.isfinite(box).all(axis=1)  # _box_slices' conditions, for all boxes at once
        good &= (np.maximum(0, np.floor(box[:, 0])) < np.minimum(w, np.ceil(box[:, 2])))
        good &= (np.maximum(0, np.floor(box[:, 1])) < np.minimum(h, np.ceil(box[:, 3])))
        if good.all():
            return
        box = box[np.argmin(good)]
    _box_slices(box, hw)  # raises


def _compiled(left_masks, right_masks, left_idx, right_idx, left_boxes, right_boxes, hints,
              n_points: int, sphere: bool, greys: tuple[np.ndarray, np.ndarray], rect) -> tuple:
    """:func:`fruitloc.stereo._fit_kernels.locate_pairs` of every pair, in pair order, on two
    threads from :data:`~fruitloc.stereo._threads.THREADED_ITEMS` pairs up: the outline's
    length (the boxes' width plus height in both views) taken as each pair's work, which
    balances the two halves (docs/tuning.md)."""
    def run(rows: np.ndarray) -> tuple:
        return _fit_kernels.locate_pairs(left_masks, right_masks, left_idx, right_idx, left_boxes,
                                     right_boxes, hints, rows, n_points, sphere, *greys,
                                     _centre.SNAP_REACH_PX, *_centre.fit_settings(rect))

    lb, rb = left_boxes[left_idx], right_boxes[right_idx]
    return run_split(run, (lb[:, 2:] - lb[:, :2] + rb[:, 2:] - rb[:, :2]).sum(axis=1))


def _localize(left_masks, right_masks, left_idx, right_idx, left_boxes, right_boxes, costs,
              hints, rect, kind: PointMethod, left_image, right_image) -> list[PairLocation]:
    """:func:`localize_pairs` on arrays: pair ``p`` is left mask ``left_idx[p]``, right mask
    ``right_idx[p]``, its match cost ``costs[p]`` and disparity hint ``hints[p]``."""
    texture = kind is PointMethod.SPHERE_TEXTURE
    expect(not texture or (left_image is not None and right_image is not None),
           "left_image and right_image for method 'sphere+texture'", "none")
    for side, boxes, used, masks in (("left", left_boxes, left_idx, left_masks),
                                     ("right", right_boxes, right_idx, right_masks)):
        expect(0 <= used.min() and used.max() < min(len(masks), len(boxes)),
               f"{side} indices within the {len(masks)} masks and {len(boxes)} boxes",
               used.tolist())
        _checked_boxes(boxes, used, masks.shape[1:])
    # one memory layout, so that the kernel is compiled once (no copy where it is already so)
    left_masks, right_masks, left_boxes, right_boxes = (
        np.ascontiguousarray(a) for a in (left_masks, right_masks, left_boxes, right_boxes))
    sphere = kind in (PointMethod.SPHERE, PointMethod.SPHERE_TEXTURE)
    n_points = 2 if kind is PointMethod.TWO else 4
    greys = _greys(left_image, right_image) if sphere else _NO_GREYS
    points, empty, n_edges, views, position, joint_radius, radii, _ = _compiled(
        left_masks, right_masks, left_idx, right_idx, left_boxes, right_boxes, hints,
        n_points, sphere, greys, rect)
    expect(not empty.any(), "a mask with apple pixels inside the box", "an empty mask")
    tri, depths, mean_point, spread, diameter = _rim_figures(points, rect)
    if sphere:  # the fits that pass fit_centre's checks as they are, read off the arrays
        plain = _centre.passes_checks(views, radii) & (not texture)
        centre_images = _centre_images(position, rect)
    located = []
    for p, (i, j) in enumerate(zip(left_idx, right_idx)):
        part = tri.part(slice(n_points * p, n_points * (p + 1)))
        estimate = _Estimate(mean_point[p], float(diameter[p]), points[p, 0], points[p, 1],
                             depths[p], part, kind.value)
        if sphere and plain[p]:
            u_left, u_right, v = centre_images[p]
            estimate = _Estimate(position[p], 2 * float(joint_radius[p]), np.array([[u_left, v]]),
                                 np.array([[u_right, v]]), position[p, 2:3], part, kind.value)
        elif sphere or kind is PointMethod.CIRCLE:
            def outlines(i=i, j=j) -> tuple[np.ndarray, np.ndarray]:
                return tuple(_fit_kernels.snap_edges(edge_points(m, b), g, _centre.SNAP_REACH_PX)
                             for m, b, g in ((left_masks[i], left_boxes[i], greys[0]),
                                             (right_masks[j], right_boxes[j], greys[1])))
            fit = (_centre.joint_fit(views[p], position[p], joint_radius[p], radii[p],
                                     (int(n_edges[p, 0]), int(n_edges[p, 1])), outlines, rect)
                   if sphere else
                   fit_centre(left_masks[i], right_masks[j], rect, model="circle",
                              left_box_xyxy=left_boxes[i], right_box_xyxy=right_boxes[j]))
            photo = (_TextureInputs(left_image, right_image, left_masks[i], right_masks[j],
                                    left_boxes[i]) if texture else None)
            estimate = _silhouette(estimate, fit, kind, photo, rect)
        located.append(estimate)
    in_left = rect_to_left(np.array([e.position_in_rect_m for e in located]).reshape(-1, 3),
                           np.asarray(rect.left_from_rect))
    grey = None if left_image is None or not sphere else _uncertainty.mean_grey(left_image)
    spreads = [_uncertainty.fit_spread(views[p, :, 4], n_edges[p], views[p, :, 6], grey)
               if sphere else _uncertainty.G_UNKNOWN for p in range(len(located))]
    return [PairLocation(position, e.position_in_rect_m, e.diameter_m, e.points_left,
                         e.points_right, e.depths_m, *(float(v) for v in spread[p, 1:]),
                         float(costs[p]), e.triangulation, e.method,
                         _uncertainty.position_covariance_m2(position, rect.fx_px,
                                                             rect.baseline_m, spreads[p]))
            for p, (position, e) in enumerate(zip(in_left, located))]


#: No images: the edge points stay on the masks' pixel grid (:func:`_fit_kernels.snap_edges`).
_NO_GREYS = (np.zeros((0, 0), np.uint8), np.zeros((0, 0), np.uint8))


def _greys(left_image: np.ndarray | None, right_image: np.ndarray | None
           ) -> tuple[np.ndarray, np.ndarray]:
    """The rectified views' uint8 grey images that the edge points snap to; :data:`_NO_GREYS`
    unless both images are given (uint8, BGR as the pipeline has them, or grey) at one size."""
    if left_image is None or right_image is None:
        return _NO_GREYS
    images = [np.asarray(im) for im in (left_image, right_image)]
    if (any(im.dtype != np.uint8 or not (im.ndim == 2 or (im.ndim == 3 and im.shape[2] == 3))
            for im in images) or images[0].shape != images[1].shape):
        return _NO_GREYS
    return tuple(np.ascontiguousarray(im) if im.ndim == 2 else
                 cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) for im in images)


def _rim_figures(points: np.ndarray, rect) -> tuple:
    """What the feature points ``points`` (P, 2 views, K, 2) of P pairs give, all pairs at once:
    their :class:`Triangulation` (P * K points), depths (P, K) (NaN where invalid), the mean
    of each pair's valid points (P, 3), the spread of their depths (P, 5: ``mean_m, sd_m, lp,
    cov, pa``) and the diameter (P,): the left mask's width in columns at the mean depth (NaN
    where no point is valid)."""
    n, k = points.shape[0], points.shape[2]
    tri = triangulate(points[:, 0].reshape(-1, 2), points[:, 1].reshape(-1, 2), rect)
    valid = tri.valid.reshape(n, k)
    in_rect = tri.points_in_rect.reshape(n, k, 3)
    count = valid.sum(axis=1)
    mean_point = np.full((n, 3), np.nan)  # of the valid points (Triangulation.position_in_rect)
    mean_point[count > 0] = (np.where(valid[..., None], in_rect, 0.0).sum(axis=1)[count > 0]
                             / count[count > 0, None])
    spread = np.full((n, 5), np.nan)
    every = count == k
    spread[every] = depth_spreads(in_rect[every, :, 2])
    for p in np.flatnonzero(~every & (count > 0)):
        spread[p] = depth_spreads(in_rect[p, valid[p], 2][None])[0]
    width_px = points[:, 0, 1, 0] - points[:, 0, 0, 0] + 1  # the two/four points' u span
    return tri, in_rect[..., 2], mean_point, spread, width_px * spread[:, 0] / float(rect.fx_px)


def _centre_images(positions_in_rect: np.ndarray, rect) -> np.ndarray:
    """``(u_left, u_right, v)`` (P, 3) of centres (P, 3) in the rectified left frame: the points
    a silhouette fit reports (the joint sphere's centre seen in both views)."""
    x, y, z = positions_in_rect.T
    u_left = rect.cx_px + rect.fx_px * x / z
    return np.column_stack([u_left, u_left - rect.fx_px * rect.baseline_m / z,
                            rect.cy_px + rect.fy_px * y / z])


def _silhouette(points: _Estimate, fit, kind: PointMethod, photo: _TextureInputs | None,
                rect) -> _Estimate:
    """The estimate of the silhouette ``fit`` (a :class:`~fruitloc.stereo._centre.CentreFit`)
    where it succeeded, else that of the feature ``points``; ``"sphere+texture"``'s depth check
    applied when ``photo`` is given (see :func:`localize_pair`)."""
    used = PointMethod.SPHERE.value if photo is not None else kind.value
    if fit and photo is not None:
        found = refine_scale(photo.left_image, photo.right_image, photo.left_mask,
                             photo.right_mask, fit.position_in_rect_m, fit.radius_m, rect,
                             photo.left_box)
        if found and abs(found.shift_px) > TEXTURE_OVERRIDE_PX:
            fit = dataclasses.replace(fit, position_in_rect_m=found.scale * fit.position_in_rect_m,
                                      radius_m=found.scale * fit.radius_m)
            used = kind.value
    if fit:
        u_left, u_right, v = _centre_images(fit.position_in_rect_m[None], rect)[0]
        return _Estimate(fit.position_in_rect_m, 2 * fit.radius_m, np.array([[u_left, v]]),
                         np.array([[u_right, v]]), fit.position_in_rect_m[2:3].copy(),
                         points.triangulation, used)
    if fit.implausible:
        # Both outlines were fitted but are not one apple: most likely two different apples
        # were paired, and the rim points would be wrong too. Report nothing.
        tri = Triangulation(np.full((1, 3), np.nan), np.zeros(1, bool), np.full(1, np.nan),
                            np.full(1, np.nan), f"silhouette fit refused: {fit.reason}")
        return dataclasses.replace(points, position_in_rect_m=np.full(3, np.nan),
                                   triangulation=tri, method=used)
    return dataclasses.replace(points, method=f"{PointMethod.FOUR.value} (fallback)")


@functools.cache
def warm_up() -> None:
    """Load the compiled stages (:mod:`._fit_kernels`, :mod:`._match_kernels`: the matching's template
    costs, the extreme points, the sphere fits) now, so that a process's first pair does not
    pay for it (about 0.2 s from numba's cache, a compile on a new machine): matches (with
    masks and without) and fits grey discs of radius 60 and 20 px (a large and a small
    template) seen in both views of a made-up rectified rig, the large one also with a notch
    (the fits' RANSAC), and runs the fits' rescue of disagreeing views on the small one (code
    the common path does not call). Once per process: the loaded code is kept.

    Processes warming up at the same moment take turns (:func:`compile_lock`): numba's cache
    can be left inconsistent by two processes compiling the same kernels into it at once
    (numba issues 4807 and 10128; seen here once as "'descr' is NULL"), so on a new machine the
    first one compiles and the others then load its result."""
    with compile_lock():
        rect = SimpleNamespace(fx_px=1000.0, fy_px=1000.0, cx_px=160.0, cy_px=120.0,
                               baseline_m=0.06, left_from_rect=np.eye(3))
        v, u = np.mgrid[:240, :320]
        for radius_px, notch in ((60, False), (60, True), (20, False)):
            masks = [(u - (160.0 - shift)) ** 2 + (v - 120.0) ** 2 < radius_px**2
                     for shift in (0.0, 40.0)]
            if notch:
                masks[0] &= ~((u > 190) & (np.abs(v - 120) < 30))
            images = [np.where(m[..., None], 150, 40).astype(np.uint8).repeat(3, axis=2)
                      for m in masks]
            boxes = [np.array([[u[m].min(), v[m].min(), u[m].max() + 1, v[m].max() + 1]], float)
                     for m in masks]
            matches = match_apples(*images, *boxes, left_masks=masks[0][None],
                                   right_masks=masks[1][None], two_way=True)
            match_apples(*images, *boxes)  # the paper's whole-box templates
            localize_pairs(matches.pairs, masks[0][None], masks[1][None], *boxes, rect,
                           method=PointMethod.SPHERE, left_image=images[0],
                           right_image=images[1])
        _centre.warm_up_rescue(*masks, rect)
