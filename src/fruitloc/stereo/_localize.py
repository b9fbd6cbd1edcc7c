"""One matched apple from masks to a 3D position: feature points, triangulation, spread.

Composes :func:`feature_point_pairs`, :func:`triangulate`, :func:`rect_to_left` and
:func:`fruitloc.metrics.depth_spread` for one left/right mask pair, giving every value a
:class:`fruitloc.types.Fruit` needs from the stereo stages.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from fruitloc.errors import expect
from fruitloc.metrics._spread import depth_spread
from fruitloc.stereo import _centre
from fruitloc.stereo._centre import fit_centre
from fruitloc.stereo._match import match_apples
from fruitloc.stereo._photo import refine_scale
from fruitloc.stereo._points import SILHOUETTE_METHODS, PointMethod, feature_point_pairs, point_method
from fruitloc.stereo._triangulate import Triangulation, rect_to_left, triangulate
from fruitloc.types import Fruit


#: ``sphere+texture`` takes the texture's depth only where it moves the apple's disparity by more
#: than this from the outlines' (within it the outline fit is the more precise; beyond it the
#: outline is ragged). Chosen on the 60-pair development set bench/out/stereo_dev (apples within
#: 30 mm, colour masks; 0 / 0.5 / 1 / 1.5 px: median 1.21 / 0.91 / 0.73 / 0.79 mm, p95 12.5 /
#: 12.5 / 12.7 / 12.7 mm; the outlines alone 0.93 and 17.7), not on the reported benchmark set.
TEXTURE_OVERRIDE_PX = 1.0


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

    def __bool__(self) -> bool:
        return bool(self.triangulation)

    @property
    def reason(self) -> str:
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
                     left_index=int(left_index), right_index=int(right_index))


def _width_px(mask: np.ndarray, box_xyxy: np.ndarray | None) -> float:
    """Columns spanned by the mask (inside the box when given)."""
    if box_xyxy is not None:
        box = np.asarray(box_xyxy, np.float64)
        x0, y0 = max(0, math.floor(box[0])), max(0, math.floor(box[1]))
        mask = mask[y0:math.ceil(box[3]), x0:math.ceil(box[2])]
    cols = np.flatnonzero(np.asarray(mask).any(axis=0))
    return float(cols[-1] - cols[0] + 1)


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
    left_image, right_image : the rectified images, needed by ``"sphere+texture"``: the
        sphere fit's depth is checked against the apple's texture
        (:mod:`fruitloc.stereo._photo`) and replaced where they disagree by more than
        :data:`TEXTURE_OVERRIDE_PX` of disparity (``method`` then says ``"sphere+texture"``,
        else ``"sphere"``).

    Returns
    -------
    :class:`PairLocation`; falsy, with NaN position and spread, when every disparity is <= 0.
    """
    kind = point_method(method)
    silhouette = kind in SILHOUETTE_METHODS
    points_left, points_right = feature_point_pairs(
        left_mask, right_mask, PointMethod.FOUR if silhouette else kind, left_box_xyxy,
        right_box_xyxy)
    tri = triangulate(points_left, points_right, rect)
    position_in_rect = tri.position_in_rect
    depths = tri.points_in_rect[:, 2]
    nan = math.nan
    if tri:
        spread = depth_spread(tri.depths_m)
        sd, lp, cov, pa = spread.sd_m, spread.lp, spread.cov, spread.pa
        width_px = _width_px(left_mask, left_box_xyxy)
        diameter = width_px * spread.mean_m / float(rect.fx_px)
    else:
        sd = lp = cov = pa = diameter = nan
    used = kind.value
    if silhouette:
        texture = kind is PointMethod.SPHERE_TEXTURE
        expect(not texture or (left_image is not None and right_image is not None),
               "left_image and right_image for method 'sphere+texture'", "none")
        model = PointMethod.SPHERE.value if texture else kind.value
        fit = fit_centre(left_mask, right_mask, rect, model=model,
                         left_box_xyxy=left_box_xyxy, right_box_xyxy=right_box_xyxy,
                         disparity_hint_px=disparity_hint_px)
        used = model
        if fit and texture:
            photo = refine_scale(left_image, right_image, left_mask, right_mask,
                                 fit.position_in_rect_m, fit.radius_m, rect, left_box_xyxy)
            if photo and abs(photo.shift_px) > TEXTURE_OVERRIDE_PX:
                fit = dataclasses.replace(fit, position_in_rect_m=photo.scale
                                          * fit.position_in_rect_m,
                                          radius_m=photo.scale * fit.radius_m)
                used = kind.value
        if fit:
            position_in_rect, diameter = fit.position_in_rect_m, 2 * fit.radius_m
            # the fitted centre's images (the joint sphere's, not each view's own cone)
            x, y, z = position_in_rect
            u_left = rect.cx_px + rect.fx_px * x / z
            v = rect.cy_px + rect.fy_px * y / z
            points_left = np.array([[u_left, v]])
            points_right = np.array([[u_left - rect.fx_px * rect.baseline_m / z, v]])
            depths = position_in_rect[2:3].copy()
        elif fit.implausible:
            # Both outlines were fitted but are not one apple: most likely two different apples
            # were paired, and the rim points would be wrong too. Report nothing.
            tri = Triangulation(np.full((1, 3), np.nan), np.zeros(1, bool), np.full(1, np.nan),
                                np.full(1, np.nan), f"silhouette fit refused: {fit.reason}")
            position_in_rect = np.full(3, np.nan)
        else:
            used = f"{PointMethod.FOUR.value} (fallback)"
    position = rect_to_left(position_in_rect, np.asarray(rect.left_from_rect))
    return PairLocation(position, position_in_rect, float(diameter), points_left, points_right,
                        depths, float(sd), float(lp), float(cov), float(pa), float(match_cost), tri,
                        used)


def localize_pairs(pairs, left_masks: np.ndarray, right_masks: np.ndarray,
                   left_boxes_xyxy: np.ndarray, right_boxes_xyxy: np.ndarray, rect, *,
                   method: str | PointMethod = PointMethod.FOUR,
                   left_image: np.ndarray | None = None,
                   right_image: np.ndarray | None = None) -> list[PairLocation]:
    """:func:`localize_pair` of every :class:`~fruitloc.stereo.StereoPair` of one image pair,
    in their order. ``left_masks`` (N, H, W) and the boxes (N, 4) are indexed by ``pair.left``,
    the right ones by ``pair.right``. (Two threads were tried: slower, 5.8 -> 7.1 ms for 18
    apples, since the Python between the compiled calls takes turns on the interpreter lock.)"""
    return [localize_pair(left_masks[p.left], right_masks[p.right], rect, method=method,
                          left_box_xyxy=left_boxes_xyxy[p.left],
                          right_box_xyxy=right_boxes_xyxy[p.right], match_cost=p.cost,
                          left_image=left_image, right_image=right_image,
                          disparity_hint_px=p.disparity_px) for p in pairs]


@functools.cache
def warm_up() -> None:
    """Load the compiled stages (:mod:`fruitloc.stereo._kernels`: the matching's template
    costs, the extreme points, the sphere fits) now, so that a process's first pair does not
    pay for it (about 0.2 s from numba's cache, a compile on a new machine): matches and fits
    grey discs of radius 60 and 20 px (a large and a small template) seen in both views of a
    made-up rectified rig, the large one also with a notch (the fits' RANSAC), and runs the
    fits' rescue of disagreeing views on the small one (code the common path does not call).
    Once per process: the loaded code is kept."""
    rect = SimpleNamespace(fx_px=1000.0, fy_px=1000.0, cx_px=160.0, cy_px=120.0, baseline_m=0.06,
                           left_from_rect=np.eye(3))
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
        localize_pairs(matches.pairs, masks[0][None], masks[1][None], *boxes, rect,
                       method=PointMethod.SPHERE)
    _centre.warm_up_rescue(*masks, rect)
