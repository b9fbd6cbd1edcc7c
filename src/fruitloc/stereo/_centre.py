"""Apple centres from the visible silhouette in both views (beyond the papers).

The papers average feature points on the apple's rim, so a leaf hiding one side in one view
moves an extreme point and with it the depth (paper 001 reports a 5 cm miss from this). Here
the centre is fitted to the *silhouette*, robustly, so the occluded part of the outline is
ignored:

``sphere`` (default)
    A sphere of radius ``r`` at distance ``D`` is seen from a camera as a circular cone of
    half-angle ``alpha`` (``sin alpha = r / D``) around the direction ``c`` of its centre: every
    ray ``n`` tangent to it satisfies ``n . c = cos alpha``, which is linear in
    ``w = c / cos alpha`` (``n . w = 1``). The cone is fitted per view to the mask's edge
    points (RANSAC on triples, then least squares on the inliers); the two cone axes meet at the
    centre, triangulated from their image points. A leaf edge lies *inside* the true cone, so
    its points are outliers of the fit instead of pulling the rim inward. Exact for a sphere
    at any place in the image. Then one sphere is fitted to both views at once (``joint``):
    the radius is common, so an outline shrunk on one side in one view (the flash-darkened
    limb at night, a leaf along the edge) is outvoted instead of moving the depth. Where the
    two views' own fits disagree (a mask merging two touching apples in one view), the view
    that fits better anchors a search for the apple-sized sphere that the other view's outline
    shows too (``_rescue``), instead of refusing the pair.

``circle``
    The same robust fit with a circle in the image (algebraic, Kasa) per view, its centre taken
    as the projection of the apple's centre. Simpler, but a sphere off the optical axis projects
    to an ellipse whose centre is pushed outward (about 3 px at 30 deg off-axis for an 80 mm
    apple at 0.6 m), which biases the disparity; kept for comparison.

Edge points are the midpoints between each mask pixel and a 4-neighbour outside the mask
(sub-pixel, unbiased for a mask thresholded at pixel centres); no point is taken where the
mask meets the image border, since the outline is cut there. Where the rectified images are
given (``localize_pair(s)``, as the pipeline does; not :func:`fit_centre`, which has only the
masks), each point is then moved along its axis onto the image's edge by the grey steps around
it (:data:`SNAP_REACH_PX`), which puts a learned mask's pixel-grid outline on the apple's edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fruitloc._geometry import kasa_circle
from fruitloc.errors import expect
from fruitloc.stereo import _fit_kernels

# RANSAC: this many random triples; a point is an inlier within this many pixels of the fit.
# 1 px covers the +-0.5 px quantisation of edge midpoints with margin; 64 triples find an
# all-inlier triple with probability 1 - (7/8)^64 > 0.999 when half of the outline is inliers
# (1 - (26/27)^64 = 0.91 when a third is).
RANSAC_TRIPLES = 64
INLIER_PX = 1.0
# Fewer edge points than this in a view cannot pin a cone down robustly.
MIN_EDGE_POINTS = 12
# An outline whose least-squares fit explains this share of its points skips RANSAC (a speed-up
# that leaves the development set's figures as they were, docs/tuning.md).
CLEAN_OUTLINE_FRACTION = 0.9
RANSAC_SCORE_POINTS = 200
# Joint fit (``fit_centre(joint=True)``): with one view's cone as the anchor, the other view's
# outline is searched over this many pixels of disparity either side of the views' own fits,
# in these steps; then this many Gauss-Newton steps on both views' inliers.
ANCHOR_RANGE_PX = 4.0
ANCHOR_STEP_PX = 0.25
COARSE_STEP_PX = 1.0  # the searches are first made at this spacing, then refined around the best
JOINT_ITERATIONS = 3
# Plausibility of a fit: apples are 40-110 mm across (fruitlets and small cider apples to the
# largest dessert apples, about 100 mm), and the two views of one sphere give radii within 25 %
# of each other (exact silhouettes agree to < 1 %; the margin is for segmentation noise).
APPLE_RADIUS_RANGE_M = (0.020, 0.055)
MAX_RADIUS_DISAGREEMENT = 0.25
# Views that disagree (_rescue): apple-sized spheres on the cone of the view that explains
# more of its outline are tried in steps of RESCUE_STEP_PX of disparity. That view must explain
# MIN_ANCHOR_INLIERS of its own outline, and the sphere kept must have an inlier in
# MIN_RESCUE_COVERAGE of COVERAGE_SECTORS equal angles around its outline in both views. The
# floors: chosen on the stereo development set, colour masks (docs/tuning.md).
RESCUE_STEP_PX = 0.5
COVERAGE_SECTORS = 36
MIN_RESCUE_COVERAGE = 0.15
MIN_ANCHOR_INLIERS = 0.25
_RANSAC_SEED = 0  # fixed: the fit of a given mask is reproducible
# The edge points of a mask sit on its pixel grid, wherever the segmenter put the edge; where
# the rectified images are at hand (``localize_pairs``), each is moved along its axis onto the
# image's edge, at most this many pixels, by the grey steps around it
# (``_fit_kernels.snap_edges``). Chosen on the stereo development sets (seeds 1, 2) against no
# snap and other forms (docs/tuning.md).
SNAP_REACH_PX = 1


def _random_draws(n_outputs: int) -> np.ndarray:
    """The RANSAC triples' random stream: the uint32 draws of NumPy's PCG64 with
    :data:`_RANSAC_SEED`, low half of each of its first ``n_outputs`` 64-bit outputs first (the
    order NumPy's Generator reads them in), as int64."""
    raw = np.random.default_rng(_RANSAC_SEED).bit_generator.random_raw(n_outputs)
    return np.column_stack([raw & 0xFFFFFFFF, raw >> 32]).ravel().astype(np.int64)


_DRAWS = _random_draws(2 * RANSAC_TRIPLES)  # 4 per triple: 3 and room for redraws


@dataclass(frozen=True)
class ViewFit:
    """A silhouette fit in one rectified view; falsy when it failed (``reason`` says why).

    ``centre_px`` is the image of the apple's centre ``(u, v)``; ``sin_half_angle`` is
    ``r / D`` (sphere only, NaN for circles); ``radius_px`` the outline's radius;
    ``inlier_fraction`` the share of edge points the fit explains.
    """

    centre_px: np.ndarray
    radius_px: float
    sin_half_angle: float
    inlier_fraction: float
    n_edge_points: int
    reason: str = ""

    def __bool__(self) -> bool:
        return not self.reason


def edge_points(mask: np.ndarray, box_xyxy: np.ndarray | None = None) -> np.ndarray:
    """Sub-pixel outline points of a mask, shape (N, 2), ``(u, v)`` pixels.

    Midpoints between a mask pixel and each 4-neighbour outside the mask, inside ``box_xyxy``
    (grown by one pixel) when given; the image border gives no point.

    >>> m = np.zeros((5, 5), bool); m[2, 2] = True
    >>> sorted(edge_points(m).tolist())
    [[1.5, 2.0], [2.0, 1.5], [2.0, 2.5], [2.5, 2.0]]
    """
    mask = np.ascontiguousarray(mask if mask.dtype == bool else mask != 0)
    box = (np.array([0.0, 0.0, mask.shape[1], mask.shape[0]]) if box_xyxy is None
           else np.asarray(box_xyxy, np.float64))
    return _fit_kernels.edge_points_in_box(mask, box)


def _rays(points_px: np.ndarray, rect) -> np.ndarray:
    """Unit rays (N, 3) through pixels of a rectified view (both views share K)."""
    return _fit_kernels.rays_of(np.ascontiguousarray(points_px, np.float64), float(rect.fx_px),
                            float(rect.fy_px), float(rect.cx_px), float(rect.cy_px))


def _circle_residual_px(points: np.ndarray, circle: np.ndarray) -> np.ndarray:
    """Signed distance to the circle in pixels (positive: inside)."""
    c = circle.reshape(-1, 3)
    d = np.linalg.norm(points[None] - c[:, None, :2], axis=2)
    return c[:, 2:3] - d


def _ransac_circle(points: np.ndarray) -> np.ndarray | None:
    """The circle ``(u, v, r)`` through one of :data:`RANSAC_TRIPLES` random point triples with
    the most inliers among at most :data:`RANSAC_SCORE_POINTS` evenly spread outline points;
    None if every triple is degenerate (for cones: :func:`fruitloc.stereo._fit_kernels.ransac_cone`)."""
    p3 = points[_triples(len(points))]                    # (T, 3, 2)
    a = np.concatenate([2 * p3, np.ones((len(p3), 3, 1))], axis=2)
    ok = np.abs(np.linalg.det(a)) > 1e-9
    uvk = np.linalg.solve(a[ok], (p3[ok]**2).sum(axis=2)[..., None])[..., 0]
    rho2 = uvk[:, 2] + uvk[:, 0]**2 + uvk[:, 1]**2
    hyp = np.column_stack([uvk[:, :2], np.sqrt(np.clip(rho2, 0, None))])
    if not len(hyp):
        return None
    res = _circle_residual_px(_spread(points), hyp)
    return hyp[np.argmax((np.abs(res) <= INLIER_PX).sum(axis=1))]


def _fit_circle(points: np.ndarray) -> tuple[np.ndarray, float, bool]:
    """:func:`fit_view`'s circle fit, the steps of :func:`fruitloc.stereo._fit_kernels.fit_cone`
    with image circles (Kasa): ``(circle (u, v, r), inlier fraction, ok)``."""
    def inliers_of(circle: np.ndarray) -> np.ndarray:
        return np.abs(_circle_residual_px(points, circle)[0]) <= INLIER_PX

    fitted = np.ones(len(points), bool)  # the points ``best`` was solved on
    try:
        best = kasa_circle(points)
    except np.linalg.LinAlgError:
        best = np.full(3, np.nan)
    inliers = inliers_of(best)
    if not (np.isfinite(best).all() and inliers.mean() >= CLEAN_OUTLINE_FRACTION):
        best = _ransac_circle(points)
        if best is None:
            return np.full(3, np.nan), 0.0, False
        fitted = None
        inliers = inliers_of(best)
    for _ in range(2):  # least squares on the inliers, twice (or until they are the fitted ones)
        if inliers.sum() < MIN_EDGE_POINTS or (fitted is not None
                                                and np.array_equal(inliers, fitted)):
            break
        best, fitted = kasa_circle(points[inliers]), inliers
        inliers = inliers_of(best)
    return best, float(inliers.mean()), True


def fit_view(mask: np.ndarray, rect, *, model: str = "sphere",
             box_xyxy: np.ndarray | None = None, points: np.ndarray | None = None,
             rays: np.ndarray | None = None) -> ViewFit:
    """Fit the apple's outline in one rectified view (``model`` ``"sphere"`` or ``"circle"``).

    Robust to a partly hidden outline: RANSAC on point triples scores each hypothesis by its
    inliers (within :data:`INLIER_PX`), then least squares on the inliers, twice. An outline
    whose least-squares fit already explains :data:`CLEAN_OUTLINE_FRACTION` of it skips the
    RANSAC (faster, same development-set figures: docs/tuning.md).
    ``points``: the mask's :func:`edge_points`, when the caller has them already (and
    ``rays``, their rays, for ``sphere``).
    """
    expect(model in ("sphere", "circle"), "model 'sphere' or 'circle'", repr(model))
    points = edge_points(mask, box_xyxy) if points is None else points
    if model == "sphere":
        rays = _rays(points, rect) if rays is None else rays
        return _view_fit(_fit_kernels.view_cone(rays, _triples(len(points)), *_intrinsics(rect),
                                            INLIER_PX, MIN_EDGE_POINTS, CLEAN_OUTLINE_FRACTION,
                                            RANSAC_SCORE_POINTS), len(points))
    failed = np.array([np.nan] * 4 + [0.0, 1.0])  # a failed view_cone row: too few points
    if len(points) < MIN_EDGE_POINTS:
        return _view_fit(failed, len(points))
    best, inlier_fraction, ok = _fit_circle(points)
    if not ok:
        failed[5] = 2.0  # degenerate
        return _view_fit(failed, len(points))
    return ViewFit(best[:2], float(best[2]), np.nan, float(inlier_fraction), len(points))


def _intrinsics(rect) -> tuple[float, float, float, float]:
    """``(fx, fy, cx, cy)`` of a rectified view, in pixels, for the kernels."""
    return float(rect.fx_px), float(rect.fy_px), float(rect.cx_px), float(rect.cy_px)


def _triples(n: int) -> np.ndarray:
    """The RANSAC's (T, 3) triples of distinct indices among an outline's ``n`` points (none
    below MIN_EDGE_POINTS): the same ones for every outline of ``n`` points, so that the fit of
    a given mask is reproducible (:func:`fruitloc.stereo._fit_kernels.ransac_triples`)."""
    return _fit_kernels.ransac_triples(n if n >= MIN_EDGE_POINTS else 0, _DRAWS, RANSAC_TRIPLES)


def _view_fit(view: np.ndarray, n_points: int) -> ViewFit:
    """The :class:`ViewFit` of a row of :func:`fruitloc.stereo._fit_kernels.view_cone`."""
    failure = int(view[5])
    if failure == 0:
        return ViewFit(view[:2].copy(), float(view[2]), float(view[3]), float(view[4]), n_points)
    reason = (f"{n_points} outline points, need {MIN_EDGE_POINTS}", "degenerate outline",
              "outline does not fit a cone in front of the camera")[failure - 1]
    return ViewFit(np.full(2, np.nan), np.nan, np.nan, float(view[4]), n_points, reason)


def _spread(points: np.ndarray) -> np.ndarray:
    """At most about :data:`RANSAC_SCORE_POINTS` evenly spread outline points."""
    return _fit_kernels.spread(points, RANSAC_SCORE_POINTS)


def view_axis(fit: ViewFit, rect) -> np.ndarray:
    """Unit direction (3,) of a view fit's cone axis, in its camera's (rectified) frame."""
    return _fit_kernels.unit_axis(float(fit.centre_px[0]), float(fit.centre_px[1]), *_intrinsics(rect))


def _anchored(anchor: ViewFit, anchor_origin_m: np.ndarray, other_rays: np.ndarray,
              other_origin_m: np.ndarray, rect, disparities_px: np.ndarray
              ) -> tuple[np.ndarray, float, int]:
    """The sphere on the ``anchor`` view's cone whose cone in the other view explains most of
    that view's outline rays: its centre (3,) in the rectified left frame, its radius and that
    inlier count.

    On the anchor's cone a sphere is fixed by its distance ``D`` from the anchor camera (centre
    ``origin + D axis``, radius ``D sin alpha``). ``D`` is searched over the evenly spaced
    ``disparities_px`` (``f B / Z``), every :data:`COARSE_STEP_PX` first and then every one
    within a coarse step of the best; the best (most inliers, then the smallest squared
    residual) is kept.
    """
    centre, radius, count = _fit_kernels.anchored_search(
        view_axis(anchor, rect), anchor_origin_m, float(anchor.sin_half_angle),
        np.asarray(disparities_px, np.float64), float(rect.fx_px * rect.baseline_m),
        other_rays, other_origin_m, float(rect.fx_px), INLIER_PX, COARSE_STEP_PX)
    return centre, float(radius), int(count)


def _angular_residuals_px(params: np.ndarray, rays: np.ndarray, origin_m: np.ndarray,
                          f_px: float, jacobian: bool = True
                          ) -> tuple[np.ndarray, np.ndarray | None]:
    """For the sphere ``params`` = (x, y, z, r) seen from ``origin_m`` ((3,), or (N, 3): each
    ray's own camera): each ray's angle inside the sphere's cone, ``f sin(alpha - theta)``
    pixels (N,), and its derivatives (N, 4) (None unless ``jacobian``); computed by
    :func:`fruitloc.stereo._fit_kernels.angular_residuals_px`.

    The sine of the angle is the angle to within 2e-7 of a pixel inside the 1 px inlier band
    (``f = 1000`` px) and orders rays the same way; unlike ``arcsin`` and ``arccos`` it needs
    no transcendental function."""
    origins = np.ascontiguousarray(np.broadcast_to(origin_m, rays.shape), np.float64)
    res, jac = _fit_kernels.angular_residuals_px(np.asarray(params, np.float64),
                                             np.ascontiguousarray(rays, np.float64), origins,
                                             float(f_px), jacobian)
    return res, jac if jacobian else None


def _joint_refine(centre_m: np.ndarray, radius_m: float, views, f_px: float
                  ) -> tuple[np.ndarray, float]:
    """Gauss-Newton on (centre, radius) over both views' rays that are inliers of the start
    (``views``: (rays, camera origin) pairs), then once more over the inliers of the result if
    they changed; the start itself if the steps leave a sphere in front of both cameras. Each
    round stops once a step moves the sphere by under 0.1 mm. (The second round: chosen on the
    development set, docs/tuning.md.) The loop is
    :func:`fruitloc.stereo._fit_kernels.joint_refine`."""
    rays = np.ascontiguousarray(np.concatenate([v[0] for v in views]), np.float64)
    origins = np.ascontiguousarray(np.concatenate([np.broadcast_to(o, v.shape) for v, o in views]),
                                   np.float64)
    params = _fit_kernels.joint_refine(np.r_[centre_m, radius_m].astype(np.float64), rays, origins,
                                   float(f_px), INLIER_PX, JOINT_ITERATIONS)
    return params[:3], float(params[3])


def _outlines(points: tuple[np.ndarray, np.ndarray], rays: tuple[np.ndarray, np.ndarray],
              rect) -> list[tuple]:
    """``(points, rays, camera origin)`` of each view's outline (spread by :func:`_spread`),
    left then right, for the joint fits."""
    origins = (np.zeros(3), np.array([rect.baseline_m, 0.0, 0.0]))
    return [(_spread(p), _spread(r), o) for p, r, o in zip(points, rays, origins)]


def _coverage(points_px: np.ndarray, rays: np.ndarray, centre_m: np.ndarray, radius_m: float,
              origin_m: np.ndarray, rect) -> float:
    """Share of the sphere's outline in one view that the mask's edge shows: the fraction of
    :data:`COVERAGE_SECTORS` equal angles around the outline's centre holding an inlier."""
    res, _ = _angular_residuals_px(np.r_[centre_m, radius_m], rays, origin_m, float(rect.fx_px),
                                   jacobian=False)
    inliers = points_px[np.abs(res) <= INLIER_PX]
    q = centre_m - origin_m
    u0 = rect.cx_px + rect.fx_px * q[0] / q[2]
    v0 = rect.cy_px + rect.fy_px * q[1] / q[2]
    angle = np.arctan2(inliers[:, 1] - v0, inliers[:, 0] - u0)
    sectors = np.floor((angle + np.pi) / (2 * np.pi) * COVERAGE_SECTORS).astype(int)
    return len(np.unique(sectors % COVERAGE_SECTORS)) / COVERAGE_SECTORS


def _rescue(left: ViewFit, right: ViewFit, outlines: list[tuple], rect
            ) -> tuple[np.ndarray, float] | None:
    """One sphere for two views whose own fits disagree, or None.

    A mask that merges two touching apples (or splits one) gives a cone fitted to the wrong
    arcs. The view whose fit explains more of its outline is the anchor; every apple-sized
    sphere on its cone (radii :data:`APPLE_RADIUS_RANGE_M`) is tried against the other view's
    outline (:func:`_anchored`), the best refined on both views (:func:`_joint_refine`). It is
    kept only when the anchor explains :data:`MIN_ANCHOR_INLIERS` of its own outline and the
    sphere's outline is seen over :data:`MIN_RESCUE_COVERAGE` of the way round in both views;
    two different apples paired do not get there.
    """
    anchor_is_left = left.inlier_fraction >= right.inlier_fraction
    points, rays, origins = zip(*outlines)
    a, o = (0, 1) if anchor_is_left else (1, 0)
    anchor = left if anchor_is_left else right
    if anchor.inlier_fraction < MIN_ANCHOR_INLIERS:
        return None
    axis_z = view_axis(anchor, rect)[2]
    fb = rect.fx_px * rect.baseline_m
    # distance D along the cone of a sphere of radius r is r / sin(alpha); its disparity fB / Z
    d_near, d_far = (r / anchor.sin_half_angle for r in APPLE_RADIUS_RANGE_M)
    trial = np.arange(fb / (d_far * axis_z), fb / (d_near * axis_z), RESCUE_STEP_PX)
    if not len(trial):
        return None
    centre, radius, _ = _anchored(anchor, origins[a], rays[o], origins[o], rect, trial)
    centre, radius = _joint_refine(centre, radius, ((rays[0], origins[0]), (rays[1], origins[1])),
                                   float(rect.fx_px))
    if min(_coverage(points[k], rays[k], centre, radius, origins[k], rect)
           for k in (0, 1)) < MIN_RESCUE_COVERAGE:
        return None
    return centre, radius


@dataclass(frozen=True)
class CentreFit:
    """A stereo centre estimate; falsy when either view's fit failed or the disparity <= 0."""

    position_in_rect_m: np.ndarray
    radius_m: float
    left: ViewFit
    right: ViewFit
    reason: str = ""
    implausible: bool = False  # both views fitted, but not one apple-sized sphere

    def __bool__(self) -> bool:
        return not self.reason


def fit_centre(left_mask: np.ndarray, right_mask: np.ndarray, rect, *, model: str = "sphere",
               left_box_xyxy: np.ndarray | None = None,
               right_box_xyxy: np.ndarray | None = None, joint: bool = True,
               disparity_hint_px: float = math.nan) -> CentreFit:
    """The apple's centre in the rectified left frame from its two silhouettes.

    Parameters
    ----------
    left_mask, right_mask : ndarray (H, W) bool, the apple in the rectified views.
    rect : :class:`fruitloc.camera.Rectification`.
    model : ``"sphere"`` (exact cone fit) or ``"circle"`` (image circles).
    joint : ``sphere`` only: one sphere (centre and radius) fitted to both views' outlines
        (:func:`fruitloc.stereo._fit_kernels.sphere_pair`), started from each view's cone in turn
        with the distance along it chosen where the sphere's cone in the other view explains
        most of that view's outline; the start with the most inliers in both views is refined
        by least squares on them. A view whose outline is shrunk on one side (a dark rim, a
        leaf along the edge) then cannot pull the depth on its own: its points off the common
        sphere are outliers. False: each view's cone alone, the centre triangulated from the
        two axes.
        When the views' own radii disagree, ``joint`` also tries :func:`_rescue` before
        refusing the pair.

    Returns
    -------
    :class:`CentreFit`: ``position_in_rect_m`` (3,) metres; ``radius_m`` the joint sphere's
    (``joint``), else from the cones' half-angles (``sphere``) or the circles' radii
    (``circle``) averaged over the views. The plausibility checks use each view's own radius
    (a rescued sphere: its own).
    """
    points = (edge_points(left_mask, left_box_xyxy), edge_points(right_mask, right_box_xyxy))
    if joint and model == "sphere":  # every step but the checks in one compiled call
        fit = _fit_kernels.sphere_pair(*points, *_sphere_pair_args(rect, disparity_hint_px))
        return joint_fit(*fit[:4], tuple(len(p) for p in points), lambda: points, rect)
    left, right = (fit_view(mask, rect, model=model, points=p)
                   for mask, p in zip((left_mask, right_mask), points))
    failed = _unfitted(left, right)
    if failed is not None:
        return failed
    disparity = left.centre_px[0] - right.centre_px[0]
    z = rect.fx_px * rect.baseline_m / disparity
    v = 0.5 * (left.centre_px[1] + right.centre_px[1])  # rows agree up to rectification error
    position = np.array([(left.centre_px[0] - rect.cx_px) * z / rect.fx_px,
                         (v - rect.cy_px) * z / rect.fy_px, z])
    if model == "sphere":
        right_centre = position - np.array([rect.baseline_m, 0.0, 0.0])
        radii = np.array([np.linalg.norm(position) * left.sin_half_angle,
                          np.linalg.norm(right_centre) * right.sin_half_angle])
    else:
        radii = np.array([left.radius_px, right.radius_px]) * z / rect.fx_px
    return _plausible(left, right, position, np.nan, radii, None, rect)


def _sphere_pair_args(rect, disparity_hint_px: float) -> tuple:
    """The arguments of :func:`fruitloc.stereo._fit_kernels.sphere_pair` after the two outlines."""
    settings = fit_settings(rect)
    return (*settings[:7], float(disparity_hint_px), *settings[7:])


def fit_settings(rect) -> tuple:
    """The random stream, camera and settings the compiled sphere fits take, in their order
    (:func:`fruitloc.stereo._fit_kernels.locate_pairs`; :func:`~fruitloc.stereo._fit_kernels.sphere_pair`
    takes the disparity hint after the baseline)."""
    return (_DRAWS, RANSAC_TRIPLES, *_intrinsics(rect), float(rect.baseline_m), INLIER_PX,
            MIN_EDGE_POINTS, CLEAN_OUTLINE_FRACTION, RANSAC_SCORE_POINTS, ANCHOR_RANGE_PX,
            ANCHOR_STEP_PX, COARSE_STEP_PX, JOINT_ITERATIONS)


def _unfitted(left: ViewFit, right: ViewFit) -> CentreFit | None:
    """The failed :class:`CentreFit` of two view fits of which one failed or whose centres'
    disparity is <= 0; None when both are good."""
    nan3 = np.full(3, np.nan)
    if not (left and right):
        why = "; ".join(f"{v}: {f.reason}" for v, f in (("left", left), ("right", right)) if not f)
        return CentreFit(nan3, np.nan, left, right, why)
    disparity = left.centre_px[0] - right.centre_px[0]
    if not disparity > 0:
        return CentreFit(nan3, np.nan, left, right, f"centre disparity {disparity:.2f} px <= 0")
    return None


def joint_fit(views: np.ndarray, position: np.ndarray, joint_radius: float, radii: np.ndarray,
              n_points: tuple[int, int], outline_points, rect) -> CentreFit:
    """:func:`fit_centre`'s ``joint`` result from :func:`fruitloc.stereo._fit_kernels.sphere_pair`'s
    ``views, position, joint_radius, radii`` of outlines of ``n_points`` points:
    ``outline_points()`` gives the two outlines (:func:`edge_points`) where the rescue needs
    them."""
    left, right = (_view_fit(view, n) for view, n in zip(views, n_points))
    failed = _unfitted(left, right)
    if failed is not None:
        return failed
    return _plausible(left, right, position, float(joint_radius), radii, outline_points, rect)


def _plausible(left: ViewFit, right: ViewFit, position: np.ndarray, joint_radius: float,
               radii: np.ndarray, outline_points, rect) -> CentreFit:
    """The fit, or why it is refused. Two checks that it found the apple and not some other arc
    of a broken outline: both views must see the same sphere (each view's radius ``radii``; or
    one found by :func:`_rescue`, tried when ``outline_points`` is given), and it must be
    apple-sized."""
    nan3 = np.full(3, np.nan)
    radius = float(radii[0] + radii[1]) / 2
    if _disagree(radii[0], radii[1]):
        rescued = None
        if outline_points is not None:
            points = outline_points()
            rescued = _rescue(left, right, _outlines(points, tuple(_rays(p, rect) for p in points),
                                                     rect), rect)
        if rescued is None:
            return CentreFit(nan3, radius, left, right, f"the views' radii disagree: "
                             f"{radii[0] * 1e3:.1f} and {radii[1] * 1e3:.1f} mm", True)
        position, joint_radius = rescued
        radius = joint_radius
    if not _apple_sized(radius):
        return CentreFit(nan3, radius, left, right, f"radius {radius * 1e3:.1f} mm is not an "
                         f"apple's ({APPLE_RADIUS_RANGE_M[0] * 1e3:.0f}-"
                         f"{APPLE_RADIUS_RANGE_M[1] * 1e3:.0f} mm)", True)
    return CentreFit(position, joint_radius if math.isfinite(joint_radius) else radius, left, right)


def passes_checks(views: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """For rows of :func:`fruitloc.stereo._fit_kernels.sphere_pair`'s ``views`` (P, 2,
    ``VIEW_COLUMNS``) and ``radii`` (P, 2), whether :func:`joint_fit` accepts the fit as it is, (P,) bool: both views
    fitted, the centres' disparity > 0 (:func:`_unfitted`), the views' radii in agreement and
    apple-sized (:func:`_plausible`, no rescue needed)."""
    return ((views[:, :, 5] == 0).all(axis=1) & (views[:, 0, 0] - views[:, 1, 0] > 0)
            & ~_disagree(radii[:, 0], radii[:, 1]) & _apple_sized((radii[:, 0] + radii[:, 1]) / 2))


def _disagree(left_radius_m, right_radius_m):
    """Whether two views' radii (floats or arrays) are not one sphere's: apart by more than
    :data:`MAX_RADIUS_DISAGREEMENT` of their mean."""
    return (np.abs(left_radius_m - right_radius_m)
            > MAX_RADIUS_DISAGREEMENT * (left_radius_m + right_radius_m) / 2)


def _apple_sized(radius_m):
    """Whether a radius (float or array) is in :data:`APPLE_RADIUS_RANGE_M`."""
    return (APPLE_RADIUS_RANGE_M[0] <= radius_m) & (radius_m <= APPLE_RADIUS_RANGE_M[1])


def warm_up_rescue(left_mask: np.ndarray, right_mask: np.ndarray, rect) -> None:
    """:func:`_rescue` of the two masks' own fits, for :func:`fruitloc.stereo.warm_up`: it
    calls compiled code the common path does not."""
    points = (edge_points(left_mask), edge_points(right_mask))
    rays = tuple(_rays(p, rect) for p in points)
    views = [fit_view(mask, rect, points=p, rays=r)
             for mask, p, r in zip((left_mask, right_mask), points, rays)]
    _rescue(*views, _outlines(points, rays, rect), rect)
