"""Synthetic RGB-D frames with exact truth: one camera of a stereo scene, colour plus aligned depth.

:func:`render_rgbd` ray-casts the *left* camera of a :class:`~fruitloc.synth.StereoScene` with
the stereo renderer's own casting, shading, lights, varieties, camera effects and sensor noise
(the private helpers of :mod:`._render`), and adds what an RGB-D camera gives and paper 004
(apple pose from a RealSense D457: sphere fit of the apple's points, mean of the calyx basin's
points) needs to be tested against:

* **real calyx and stem geometry.** The stereo renderer's apples are spheres whose basin is
  only shading. Here each apple is constructive solid geometry, a sphere minus two *cutter*
  spheres centred outside it on its calyx axis (one on the calyx side, one on the stem side):
  a ray's hit is the sphere's entry point unless that lies inside a cutter, in which case it
  is the cutter's exit point if that lies inside the sphere (else the ray passes on). The
  basin is therefore concave and deeper than the sphere, the surface the pose pipeline
  really sees. Numbers (chosen): the calyx basin's rim lies at the angle the stereo shading
  and calyx masks use (``CALYX_BASIN_RAD`` = 0.38 rad from the axis, so the rim is
  2 sin 0.38 = 0.74 apple radii = 0.37 diameters across, 27.8 mm on a 75 mm apple) and its
  bottom is ``CALYX_DEPTH_FRACTION`` = 0.25 radii below the sphere's pole (9.4 mm on a 75 mm
  apple, within the 8-15 mm of real basins); the stem cavity's rim lies at
  ``STEM_CAVITY_RAD`` = 0.42 rad (0.41 diameters across) and it is 0.30 radii deep (11.3 mm).
  The calyx cutter is centred 1.224 radii from the apple's centre with radius 0.474 radii,
  the stem cutter 1.197 radii with radius 0.497 (:func:`cutter_sphere`). ``center_m`` stays the
  big sphere's centre, ``radius_m`` its radius.
* **the depth a D4xx-like stereo depth camera reports** (:class:`DepthModel`,
  :func:`apply_depth_model`): z-noise growing with z squared, missing depth where the second
  imager cannot see a point (half-occlusion next to depth edges), a few pixels further on the
  far side of every depth edge, on dark and on saturated (specular) pixels, and outside the
  camera's range; flying pixels between foreground and background. ``depth_model=None``
  gives exact depth.
* **truth per apple**: centre, radius, pose axis (centre to calyx), visibility, label maps of
  the visible apple and calyx basin, and the calyx basin's visibility class (below).

Calyx visibility (paper 004, Table 4, splits pose errors by a calyx basin "fully visible" or
"partially visible" and defines neither in numbers; our definition, thresholds chosen): the
basin's rim circle is sampled at ``RIM_SAMPLES`` points and its concave surface (the cutter
cap inside the apple) at ``AREA_SAMPLES`` points of equal area; a point counts as seen when
the ray from the camera reaches it before any surface (the apple's own wall included) and it
projects into the image. ``full``: at least ``FULL_RIM_FRACTION`` (95 %) of the rim and
``FULL_AREA_FRACTION`` (90 %) of the basin's area are seen (the whole opening and its inside
are in view, as in the paper's Figure 13a); ``none``: under ``NONE_AREA_FRACTION`` (5 %) of the
area is seen; ``partial`` otherwise (an oblique view where the near wall hides part of the
basin, the basin at the apple's limb, or a leaf over part of it: Figure 13b). For an unoccluded apple
0.45 m in front of the camera (measured): the near wall starts to hide the basin's inside
once the calyx axis tilts about 38 degrees from the line of sight (the wall meets the rim at
51 degrees to the axis), the class is ``full`` up to 45 degrees, ``partial`` from 46 to 83
(the basin at the limb from about 68) and ``none`` from 84 degrees on.

>>> scene = sample_rgbd_scene(0, image_wh=(64, 48), n_apples=1)
>>> frame = render_rgbd(scene, 0)                   # doctest: +SKIP
>>> write_rgbd_frame(frame, scene, "out/frame_0000")  # doctest: +SKIP

Frame folder (:func:`write_rgbd_frame`, read back by :func:`load_rgbd_frame`)::

    color.png            BGR uint8
    depth.png            uint16 depth in millimetres (depth_scale 0.001 m), 0 = no measurement
    intrinsics.yaml      width, height, fx, fy, cx, cy (pixels), depth_scale (metres per unit)
    truth.json           the frame's truth (RgbdRender.truth; schema below)
    apple_visible.png    uint16, 0 = no apple, i + 1 = apple i (visible part)
    calyx_visible.png    uint16, 0 = no calyx, i + 1 = apple i's visible calyx basin

``truth.json`` (``schema_version`` 1, ``kind`` "rgbd"): ``seed``, ``image_wh``, ``lighting``,
``variety``, ``intrinsics`` {fx, fy, cx, cy}, ``carved`` (real basin geometry or not),
``basin`` (rim angles and depth fractions), ``depth_model`` (its parameters, or null for
exact depth), ``n_leaves``, ``n_branches`` and ``apples``, ids 0..N-1, each with
``center_m`` and ``pose_axis`` (unit, centre toward the calyx; also as ``calyx_axis``, the
stereo truth's name) in the camera's optical frame (x right, y down, z forward, metres),
``radius_m``, ``calyx_depth_m`` (the basin's depth below the sphere), ``calyx_bottom_m`` (the
basin's deepest point), ``calyx_view_angle_rad`` (between the pose axis and the direction from
the apple to the camera; 0 = calyx facing the camera), ``calyx_visibility`` ("full",
"partial", "none"), ``calyx_rim_visible_fraction``, ``calyx_area_visible_fraction``,
``visible_fraction`` (visible pixels / pixels of the whole apple's image, as the stereo truth),
``in_frame_fraction``, ``occlusion_class`` (paper 002's classes), ``box`` and ``amodal_box``
(``[x1, y1, x2, y2]`` pixel edges, null if none), ``visible_pixels``, ``amodal_pixels``,
``calyx_pixels``.

Limits: one camera; the depth is registered to the colour camera as if both shared a centre
(a real D4xx's colour camera sits beside its left imager, which adds parallax holes); depth
noise is independent per pixel (a real matcher's window correlates it); dark and saturated
pixels are judged on the colour image, not on the infrared images a D4xx matches; the
image-border band a D4xx loses on its left is outside a colour camera's narrower view and is
not modelled.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from fruitloc._io import atomic_dir
from fruitloc.errors import expect
from fruitloc.synth._folder import _read, check_batch, scene_seed
from fruitloc.synth._basin import (
    CALYX_CUTTER,
    CALYX_DEPTH_FRACTION,
    CALYX_RIM_RAD,
    CALYX_VISIBILITY_CLASSES,
    STEM_CUTTER,
    STEM_DEPTH_FRACTION,
    STEM_RIM_RAD,
    calyx_visibility,
    calyx_visibility_class,
    cutter_sphere,
)
from fruitloc.synth._render import (
    KIND_APPLE,
    _calyx_labels,
    _make_view,
    _Noise,
    _prim_t,
    _primitives,
    _render_linear,
    _sensor,
    _shade_apples,
    _visible_labels,
)
from fruitloc.synth._scene import (
    Lighting,
    StereoScene,
    Variety,
    as_generator,
    check_image_wh,
    sample_stereo_scene,
)
from fruitloc.synth._truth import _box, occlusion_class, silhouette_area_px

SCHEMA_VERSION = 1

# --------------------------------------------------------------------- depth error model
# Depth noise (Intel's white paper "Tuning depth cameras for best performance", Grunnet-Jepsen,
# Sweetser, Woodfill): RMS depth error = z^2 * subpixel / (focal length in pixels * baseline),
# with a subpixel RMS of about 0.08 px for a well-textured target (the paper's value, as the
# issue states it; the paper's text was not re-read for this module).
SUBPIXEL_RMS_PX = 0.08
# D435 (the default): imagers 50 mm apart (Intel's D400 datasheet); depth imagers' focal length
# about 645 px in their 1280x720 mode (Intel's D400 high-speed-capture white paper; its
# subpixel-linearity white paper gives a 90 degree HFOV, f = 640 / tan(45 deg) = 640 px, the
# same within 1 %); minimum depth ("Min-Z") about 0.28 m at that
# resolution and ideal range 0.3-3 m (Intel's D435 specifications; Min-Z is what the issue
# gives, neither was re-read here). The D435 covers a 0.4-1.2 m working range.
D435_BASELINE_M = 0.050
D435_FOCAL_PX = 645.0
D435_MIN_RANGE_M = 0.28
D435_MAX_RANGE_M = 3.0
# D457, paper 004's camera, is NOT a 50 mm camera: Intel's D457 specifications give the D450
# camera module (the D455's, whose imagers are 95 mm apart per the D400 datasheet), Min-Z about
# 0.52 m at max resolution and ideal range 0.6-6 m; depth FOV 87 degrees, so
# f = 640 / tan(43.5 deg) = 674 px at 1280x720 (the 95 mm baseline is from the datasheet as
# remembered, not re-read here). It measures nothing in the near part of a 0.4-1.2 m working
# range (hence not the default).
D457_BASELINE_M = 0.095
D457_FOCAL_PX = 674.0
D457_MIN_RANGE_M = 0.52
D457_MAX_RANGE_M = 6.0
# librealsense's default depth unit: depth images count millimetres.
DEPTH_UNIT_M = 0.001
# Chosen: a depth edge is a jump larger than 3 cm between neighbouring pixels (an apple's own
# limb changes by under 2 cm over 2 px at 0.6 m in a 320 px wide image); the matcher's window
# loses 2 px beyond it on the far side; 30 % of the foreground's edge pixels fly; luminance
# under 0.03 (8 grey levels) is too dark to match; any channel at the sensor's clip (1.0, the
# 8-bit image's 255) is a specular highlight.
EDGE_JUMP_M = 0.03
EDGE_BAND_PX = 2
FLYING_PIXEL_FRACTION = 0.3
DARK_LEVEL = 0.03
SATURATION_LEVEL = 1.0

#: Codes of :attr:`RgbdRender.depth_missing`: index = code, 0 = a measurement.
MISSING_REASONS = ("valid", "no_surface", "too_near", "too_far", "occluded", "edge", "dark",
                   "saturated")
(MISSING_VALID, MISSING_NO_SURFACE, MISSING_TOO_NEAR, MISSING_TOO_FAR, MISSING_OCCLUDED,
 MISSING_EDGE, MISSING_DARK, MISSING_SATURATED) = range(len(MISSING_REASONS))


@dataclass(frozen=True)
class DepthModel:
    """Errors of a stereo depth camera (RealSense D4xx-like), applied to exact depth.

    Parameters (defaults: a D435, see the module's constants for each source)
    ----------
    baseline_m : distance between the two imagers, metres; the second imager sits at +x of the
        reference one (the depth camera's left imager, the frame's camera).
    focal_px : the depth imagers' focal length in *their* pixels (the noise's scale; it does
        not change with the rendered frame's size).
    subpixel_rms_px : RMS disparity error, pixels; noise std ``sigma_z = z^2 * subpixel_rms_px
        / (focal_px * baseline_m)``.
    min_range_m, max_range_m : exact z outside [min, max] gives no measurement.
    edge_jump_m : a depth edge is a jump larger than this between neighbouring pixels.
    edge_band_px : pixels on the far side of a depth edge, within this many pixels (Chebyshev)
        of a nearer surface, get no measurement (the matching window straddles the edge).
    occlusion : True drops what the second imager cannot see: a pixel whose point hides
        behind a nearer surface from ``baseline_m`` to the right (the left-right check); the
        band left of a near object is ``fx * baseline_m * (1/z_near - 1/z_far)`` frame pixels.
    flying_pixel_fraction : share of the foreground's pixels next to a depth edge that get a
        depth drawn uniformly between theirs and the far neighbour's.
    dark_level : luminance (linear, 0-1, before the sensor noise) under which a pixel gets no
        measurement.
    saturation_level : a pixel with any linear channel at or above this gets no measurement.
    depth_unit_m : measured depths are rounded to multiples of this (None: not rounded).

    >>> round(float(DepthModel().sigma_m(1.0)) * 1000, 2), round(float(D457.sigma_m(1.0)) * 1000, 2)
    (2.48, 1.25)
    """

    baseline_m: float = D435_BASELINE_M
    focal_px: float = D435_FOCAL_PX
    subpixel_rms_px: float = SUBPIXEL_RMS_PX
    min_range_m: float = D435_MIN_RANGE_M
    max_range_m: float = D435_MAX_RANGE_M
    edge_jump_m: float = EDGE_JUMP_M
    edge_band_px: int = EDGE_BAND_PX
    occlusion: bool = True
    flying_pixel_fraction: float = FLYING_PIXEL_FRACTION
    dark_level: float = DARK_LEVEL
    saturation_level: float = SATURATION_LEVEL
    depth_unit_m: float | None = DEPTH_UNIT_M

    def __post_init__(self) -> None:
        def number(v) -> bool:
            return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) \
                and math.isfinite(v)

        for name in ("baseline_m", "focal_px", "edge_jump_m", "saturation_level"):
            v = getattr(self, name)
            expect(number(v) and v > 0, f"DepthModel.{name} a finite number > 0", repr(v))
        for name in ("subpixel_rms_px", "dark_level", "min_range_m"):
            v = getattr(self, name)
            expect(number(v) and v >= 0, f"DepthModel.{name} a finite number >= 0", repr(v))
        expect(number(self.max_range_m) and self.max_range_m > self.min_range_m,
               "DepthModel.max_range_m finite and > min_range_m",
               (self.min_range_m, self.max_range_m))
        expect(isinstance(self.edge_band_px, (int, np.integer)) and not isinstance(self.edge_band_px, bool)
               and self.edge_band_px >= 0, "DepthModel.edge_band_px an integer >= 0",
               repr(self.edge_band_px))
        expect(isinstance(self.occlusion, (bool, np.bool_)), "DepthModel.occlusion a bool",
               repr(self.occlusion))
        expect(number(self.flying_pixel_fraction) and 0 <= self.flying_pixel_fraction <= 1,
               "DepthModel.flying_pixel_fraction in [0, 1]", repr(self.flying_pixel_fraction))
        expect(self.depth_unit_m is None or (number(self.depth_unit_m) and self.depth_unit_m > 0),
               "DepthModel.depth_unit_m None or a finite number > 0", repr(self.depth_unit_m))

    def sigma_m(self, z_m):
        """Depth noise std (metres) at exact depth ``z_m`` (metres, scalar or array)."""
        return np.square(z_m) * self.subpixel_rms_px / (self.focal_px * self.baseline_m)


#: A RealSense D435-like camera (the default).
D435 = DepthModel()
#: A RealSense D457-like camera (paper 004's): wider baseline, less noise, 0.52 m minimum.
D457 = DepthModel(baseline_m=D457_BASELINE_M, focal_px=D457_FOCAL_PX,
                  min_range_m=D457_MIN_RANGE_M, max_range_m=D457_MAX_RANGE_M)


@dataclass(frozen=True, eq=False)
class RgbdRender:
    """One rendered RGB-D frame and its exact truth.

    Attributes
    ----------
    color : ndarray (H, W, 3) uint8, BGR.
    depth_m : ndarray (H, W) float32, metres along the optical axis (z), NaN = no measurement,
        after the depth model.
    depth_true_m : ndarray (H, W) float32, exact z of the first surface, NaN where the ray
        meets nothing (the far background).
    depth_missing : ndarray (H, W) uint8, why ``depth_m`` is NaN, an index into
        :data:`MISSING_REASONS` (0 = measured).
    apple_visible, calyx_visible : ndarray (H, W) uint16 label maps, 0 = none, ``i + 1`` =
        apple ``i`` (its visible part; its visible calyx basin), from pixel-centre rays.
    apple_amodal : ndarray (N, H, W) bool, apple ``i``'s pixels with no occluder.
    K : ndarray (3, 3) float64, the camera matrix of colour and depth (no distortion).
    truth : dict, the content of ``truth.json`` (see :mod:`fruitloc.synth._rgbd`).
    """

    color: np.ndarray
    depth_m: np.ndarray
    depth_true_m: np.ndarray
    depth_missing: np.ndarray
    apple_visible: np.ndarray
    calyx_visible: np.ndarray
    apple_amodal: np.ndarray
    K: np.ndarray
    truth: dict


# ---------------------------------------------------------------------- carved apples

def _interval(o: np.ndarray, d: np.ndarray, c: np.ndarray, r) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit distances (M,) of rays ``o + t d`` (unit ``d`` (M, 3)) through the
    sphere (``c`` (3,) or (M, 3), ``r`` scalar or (M,)); both inf for a miss."""
    oc = o - c
    b = np.einsum("mk,mk->m", d, oc) if oc.ndim == 2 else d @ oc
    oc2 = np.sum(oc * oc, axis=-1)
    disc = b * b - (oc2 - np.square(r))
    hit = disc >= 0
    s = np.sqrt(np.where(hit, disc, 0.0))
    return np.where(hit, -b - s, np.inf), np.where(hit, -b + s, np.inf)


def _cutter_centres(c: np.ndarray, r, axis: np.ndarray):
    """Centres and radii of the calyx and stem cutters of apples (centres ``c``, radii ``r``,
    unit calyx axes ``axis``; scalars or arrays that broadcast)."""
    r = np.asarray(r, np.float64)
    return ((c + CALYX_CUTTER[0] * r[..., None] * axis, CALYX_CUTTER[1] * r),
            (c - STEM_CUTTER[0] * r[..., None] * axis, STEM_CUTTER[1] * r))


def _carved_t(o: np.ndarray, d: np.ndarray, apple) -> np.ndarray:
    """First hit (M,) of rays with an apple carved by its calyx and stem cutters, inf = miss."""
    t_in, t_out = _interval(o, d, apple.center_m, apple.radius_m)
    t = t_in
    for centre, radius in _cutter_centres(apple.center_m, apple.radius_m, apple.calyx_axis):
        a_in, a_out = _interval(o, d, centre, radius)
        # Entry point inside the cutter: the surface is the cutter's far side (the cutters
        # are disjoint, so at most one applies).
        t = np.where((a_in <= t) & (t < a_out), a_out, t)
    return np.where(np.isfinite(t_in) & (t_in > 0) & (t <= t_out), t, np.inf)


def _carved_prim_t(scene, prims, k, o, d) -> np.ndarray:
    """:func:`._render._prim_t` with carved apples."""
    if prims.kind[k] == KIND_APPLE:
        return _carved_t(o, d, scene.apples[prims.index[k]])
    return _prim_t(scene, prims, k, o, d)


def _carved_normals(scene: StereoScene, p: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Unit outward normals (M, 3) of carved apples ``idx`` at their surface points ``p``."""
    c = np.array([a.center_m for a in scene.apples])[idx]
    r = np.array([a.radius_m for a in scene.apples])[idx]
    axis = np.array([a.calyx_axis for a in scene.apples])[idx]
    rel = p - c
    n = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    cos_t = np.einsum("mk,mk->m", n, axis)
    (calyx_c, _), (stem_c, _) = _cutter_centres(c, r, axis)
    # The basin's points are the surface points within its rim angle of the axis; there the
    # surface is the cutter's inside, whose outward normal points at the cutter's centre.
    n = np.where((cos_t > math.cos(CALYX_RIM_RAD))[:, None], calyx_c - p, n)
    n = np.where((cos_t < -math.cos(STEM_RIM_RAD))[:, None], stem_c - p, n)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _shade_carved_apples(scene, noise, o, d, t, idx):
    """:func:`._render._shade_apples` lit with the carved surface's true normals."""
    p = o + t[:, None] * d
    return _shade_apples(scene, noise, o, d, t, idx, normals=_carved_normals(scene, p, idx))


# ------------------------------------------------------------------------ depth errors

def apply_depth_model(depth_true_m: np.ndarray, model: DepthModel, rng, *, fx_px: float,
                      colour_linear: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The depth a stereo depth camera would report for exact depth ``depth_true_m``.

    Parameters
    ----------
    depth_true_m : ndarray (H, W), exact z in metres, NaN (or inf) = no surface.
    model : DepthModel
    rng : numpy.random.Generator, int or None; draws the noise and the flying pixels (the same
        number of draws whatever the content, so a seed gives the same bytes).
    fx_px : the frame's focal length in pixels (disparities in frame pixels, for the
        half-occlusion band).
    colour_linear : ndarray (H, W, 3), the frame's linear BGR before the sensor noise (for the
        dark and saturated pixels); None skips those two.

    Returns
    -------
    depth_m : ndarray (H, W) float32, NaN = no measurement.
    missing : ndarray (H, W) uint8, the reason per pixel (:data:`MISSING_REASONS`).
    """
    expect(isinstance(model, DepthModel), "a DepthModel", type(model).__name__)
    z = np.asarray(depth_true_m, np.float64)
    expect(z.ndim == 2, "depth_true_m of shape (H, W)", f"shape {z.shape}")
    rng = as_generator(rng)
    h, w = z.shape
    surface = np.isfinite(z)
    z_far = np.where(surface, z, np.inf)              # nothing there: infinitely far
    # Draws first, always the same number of them.
    gauss = rng.standard_normal((h, w))
    fly_pick = rng.random((h, w))
    fly_mix = rng.random((h, w))
    # Flying pixels: a foreground pixel next to a farther surface takes a depth between.
    z_near = np.where(surface, z, -np.inf)
    neighbour_far = ndimage.maximum_filter(z_near, size=3, mode="nearest")
    flying = surface & np.isfinite(neighbour_far) & (neighbour_far - z > model.edge_jump_m) \
        & (fly_pick < model.flying_pixel_fraction)
    base = np.where(flying, z + fly_mix * (neighbour_far - z), z)
    measured = base + model.sigma_m(np.where(surface, base, 0.0)) * gauss
    if model.depth_unit_m is not None:
        measured = np.rint(measured / model.depth_unit_m) * model.depth_unit_m
    missing = np.zeros((h, w), np.uint8)

    def mark(mask: np.ndarray, code: int) -> None:
        missing[(missing == MISSING_VALID) & mask] = code

    mark(~surface, MISSING_NO_SURFACE)
    mark(z < model.min_range_m, MISSING_TOO_NEAR)
    mark(z > model.max_range_m, MISSING_TOO_FAR)
    if model.occlusion:
        mark(_half_occluded(z_far, fx_px * model.baseline_m), MISSING_OCCLUDED)
    if model.edge_band_px > 0:
        nearest = ndimage.minimum_filter(z_far, size=2 * model.edge_band_px + 1, mode="nearest")
        mark(z - nearest > model.edge_jump_m, MISSING_EDGE)
    if colour_linear is not None:
        colour = np.asarray(colour_linear, np.float64)
        expect(colour.shape == (h, w, 3), f"colour_linear of shape ({h}, {w}, 3)",
               f"shape {colour.shape}")
        luminance = cv2.cvtColor(colour.astype(np.float32), cv2.COLOR_BGR2GRAY)
        mark(luminance < model.dark_level, MISSING_DARK)
        mark(colour.max(axis=2) >= model.saturation_level, MISSING_SATURATED)
    depth = np.where(missing == MISSING_VALID, measured, np.nan).astype(np.float32)
    return depth, missing


def _half_occluded(z_far: np.ndarray, fb_px_m: float) -> np.ndarray:
    """Pixels whose point the second imager (at +x) cannot see: left pixel ``u`` with
    disparity ``d(u) = f B / z`` lands at ``u - d(u)`` in the other image, where a nearer pixel
    ``u + s`` lands on or left of it when ``d(u + s) - d(u) >= s``, and covers it."""
    disparity = fb_px_m / z_far                       # 0 for the far background
    occluded = np.zeros(z_far.shape, bool)
    finite = np.isfinite(z_far)
    if not finite.any():
        return occluded
    # Only a surface pixel can be hidden, by a nearer one: no shift beyond the surfaces' span.
    span = int(np.ceil(disparity[finite].max() - disparity[finite].min()))
    for s in range(1, min(span, z_far.shape[1] - 1) + 1):
        occluded[:, :-s] |= disparity[:, s:] - disparity[:, :-s] >= s
    return occluded & finite


# --------------------------------------------------------------------------- rendering

def render_rgbd(scene: StereoScene, rng: np.random.Generator | int | None = None, *,
                depth_model: DepthModel | None = D435, carve: bool = True) -> RgbdRender:
    """Render the scene's left camera as an RGB-D camera: colour, exact and measured depth,
    label maps and truth.

    Parameters
    ----------
    scene : StereoScene whose left camera has no lens distortion (:func:`sample_rgbd_scene`,
        or :func:`~fruitloc.synth.sample_stereo_scene` with ``rectified=True``).
    rng : numpy.random.Generator, int or None; draws the colour sensor noise (as
        :func:`~fruitloc.synth.render_stereo` draws the left view's), then the depth errors.
    depth_model : DepthModel (default :data:`D435`), or None for exact depth.
    carve : True (default) cuts the real calyx basin and stem cavity into the apples; False
        renders the stereo renderer's spheres (colour and labels then equal
        ``render_stereo(scene, rng).left`` and its label maps, byte for byte).

    Returns
    -------
    RgbdRender

    >>> r = render_rgbd(sample_rgbd_scene(0, image_wh=(64, 48), n_apples=1), 0)
    >>> r.color.shape, r.depth_m.dtype.name, r.apple_visible.dtype.name
    ((48, 64, 3), 'float32', 'uint16')
    """
    expect(isinstance(scene, StereoScene), "a StereoScene", type(scene).__name__)
    rng = as_generator(rng)
    expect(depth_model is None or isinstance(depth_model, DepthModel), "depth_model a DepthModel or None",
           type(depth_model).__name__)
    expect(isinstance(carve, (bool, np.bool_)), "carve as bool", repr(carve))
    rig = scene.rig
    expect(not np.any(rig.D1 != 0),
           "a scene whose left camera has no lens distortion (sample_rgbd_scene, or "
           "sample_stereo_scene(rectified=True))", f"D1 = {rig.D1.tolist()}")
    K = np.array(rig.K1, np.float64)
    prims = _primitives(scene)
    noise = _Noise(scene.texture_seed)
    view = _make_view(K, rig.D1, np.eye(3), np.zeros(3), rig.image_wh)
    prim_t, shade = (_carved_prim_t, _shade_carved_apples) if carve else (_prim_t, _shade_apples)
    lin = _render_linear(scene, prims, noise, view, prim_t, shade)
    color = _sensor(lin.colour, scene, rng)
    visible = _visible_labels(prims, lin.ids)
    if carve:
        calyx = _calyx_labels(scene, view, visible, lin.t, lin.dirs, carved=True)
    else:
        calyx = _calyx_labels(scene, view, visible, lin.t, lin.dirs)
    w, h = rig.image_wh
    with np.errstate(invalid="ignore"):
        z = (lin.t * lin.dirs[:, 2]).reshape(h, w)
    depth_true = np.where(np.isfinite(z), z, np.nan)
    if depth_model is None:
        depth = depth_true.astype(np.float32)
        missing = np.where(np.isfinite(depth_true), MISSING_VALID, MISSING_NO_SURFACE).astype(np.uint8)
    else:
        depth, missing = apply_depth_model(depth_true, depth_model, rng, fx_px=float(K[0, 0]),
                                           colour_linear=lin.colour)
    visibility = calyx_visibility(scene, prims, prim_t, carve)
    truth = _build_truth(scene, K, visible, calyx, lin.amodal, visibility, depth_model, carve)
    return RgbdRender(color, depth, depth_true.astype(np.float32), missing, visible, calyx,
                      lin.amodal, K, truth)


def _build_truth(scene, K, visible, calyx, amodal, visibility, depth_model, carve) -> dict:
    apples = []
    for i, apple in enumerate(scene.apples):
        c, r, axis = apple.center_m, float(apple.radius_m), apple.calyx_axis
        vis = visible == i + 1
        n_visible, n_amodal = int(vis.sum()), int(amodal[i].sum())
        n_whole = max(silhouette_area_px(c, r, K), n_amodal)
        fraction = n_visible / n_whole if n_amodal else 0.0
        depth_m = CALYX_DEPTH_FRACTION * r if carve else 0.0
        to_camera = -c / np.linalg.norm(c)
        rim_seen, area_seen = visibility[i]
        apples.append({
            "id": i, "center_m": [float(v) for v in c], "radius_m": r,
            "pose_axis": [float(v) for v in axis], "calyx_axis": [float(v) for v in axis],
            "calyx_depth_m": depth_m,
            "calyx_bottom_m": [float(v) for v in c + (r - depth_m) * axis],
            "calyx_view_angle_rad": float(np.arccos(np.clip(axis @ to_camera, -1.0, 1.0))),
            "calyx_visibility": calyx_visibility_class(rim_seen, area_seen),
            "calyx_rim_visible_fraction": rim_seen, "calyx_area_visible_fraction": area_seen,
            "visible_fraction": fraction,
            "in_frame_fraction": n_amodal / n_whole if n_amodal else 0.0,
            "occlusion_class": occlusion_class(fraction),
            "box": _box(vis), "amodal_box": _box(amodal[i]),
            "visible_pixels": n_visible, "amodal_pixels": n_amodal,
            "calyx_pixels": int((calyx == i + 1).sum()),
        })
    return {
        "schema_version": SCHEMA_VERSION, "kind": "rgbd", "seed": scene.seed,
        "image_wh": list(scene.image_wh), "lighting": scene.lighting.value,
        "variety": scene.variety.value,
        "intrinsics": {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]),
                       "cy": float(K[1, 2])},
        "carved": bool(carve),
        "basin": {"calyx_rim_rad": CALYX_RIM_RAD, "calyx_depth_fraction": CALYX_DEPTH_FRACTION,
                  "stem_rim_rad": STEM_RIM_RAD, "stem_depth_fraction": STEM_DEPTH_FRACTION},
        "depth_model": None if depth_model is None else dataclasses.asdict(depth_model),
        "n_leaves": len(scene.leaves), "n_branches": len(scene.branches), "apples": apples,
    }


# ------------------------------------------------------------------------------ scenes

def sample_rgbd_scene(
    rng: np.random.Generator | int | None,
    *,
    image_wh: tuple[int, int] = (640, 480),
    n_apples: int | None = None,
    lighting: Lighting | str | None = None,
    distance_range_m: tuple[float, float] = (0.4, 1.2),
    occluders: bool = True,
    n_leaves: int | None = None,
    n_branches: int | None = None,
    variety: Variety | str | None = None,
    camera_effects: bool = False,
) -> StereoScene:
    """A scene for :func:`render_rgbd`: :func:`~fruitloc.synth.sample_stereo_scene` with a
    rectified rig (its left camera has no distortion; the rig's right camera is not used) at
    an RGB-D camera's image size and an orchard robot's working range.

    Parameters are :func:`~fruitloc.synth.sample_stereo_scene`'s (``rectified`` is always
    True); ``distance_range_m`` is the range of the apples' centres' distances, metres. The
    focal length is the stereo sampler's: 1000-1400 px at 1280 px width, so 500-700 px at the
    default 640x480 (a horizontal field of view of 49-65 degrees, about a D435 colour camera's).

    >>> scene = sample_rgbd_scene(0, image_wh=(64, 48), n_apples=2)
    >>> bool(scene.rig.is_rectified), len(scene.apples)
    (True, 2)
    """
    return sample_stereo_scene(rng, image_wh=check_image_wh(image_wh), n_apples=n_apples,
                               lighting=lighting, rectified=True,
                               distance_range_m=distance_range_m, occluders=occluders,
                               n_leaves=n_leaves, n_branches=n_branches, variety=variety,
                               camera_effects=camera_effects)


# -------------------------------------------------------------------------- frame folders

def _write_png(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")


def depth_to_png_units(depth_m: np.ndarray, depth_scale_m: float = DEPTH_UNIT_M) -> np.ndarray:
    """uint16 depth units (``round(depth / depth_scale_m)``, 0 = no measurement, NaN or out of
    the uint16 range) of a float depth image in metres.

    >>> depth_to_png_units(np.array([[0.5004, np.nan]])).tolist()
    [[500, 0]]
    """
    depth = np.asarray(depth_m, np.float64)
    with np.errstate(invalid="ignore"):
        units = np.rint(depth / depth_scale_m)
        ok = np.isfinite(units) & (units >= 1) & (units <= np.iinfo(np.uint16).max)
    return np.where(ok, units, 0).astype(np.uint16)


def write_rgbd_frame(render: RgbdRender, scene: StereoScene, folder: str | os.PathLike) -> Path:
    """Write a rendered frame into ``folder`` (replaced if it exists), atomically: everything
    goes into a temporary sibling folder that is then renamed. Returns the folder.

    Files: ``color.png``, ``depth.png`` (uint16 millimetres, 0 = none), ``intrinsics.yaml``
    (``width``, ``height``, ``fx``, ``fy``, ``cx``, ``cy``, ``depth_scale``), ``truth.json``,
    ``apple_visible.png``, ``calyx_visible.png`` (see :mod:`fruitloc.synth._rgbd`).
    """
    import yaml

    expect(isinstance(render, RgbdRender), "an RgbdRender", type(render).__name__)
    expect(isinstance(scene, StereoScene), "a StereoScene", type(scene).__name__)
    expect(list(scene.image_wh) == render.truth["image_wh"],
           f"the scene the frame was rendered from (image_wh {render.truth['image_wh']})",
           f"image_wh {list(scene.image_wh)}")
    folder = Path(folder)
    w, h = scene.image_wh
    K = render.K
    intrinsics = {"width": int(w), "height": int(h), "fx": float(K[0, 0]), "fy": float(K[1, 1]),
                  "cx": float(K[0, 2]), "cy": float(K[1, 2]), "depth_scale": DEPTH_UNIT_M}
    with atomic_dir(folder) as tmp:
        _write_png(tmp / "color.png", render.color)
        _write_png(tmp / "depth.png", depth_to_png_units(render.depth_m))
        _write_png(tmp / "apple_visible.png", render.apple_visible)
        _write_png(tmp / "calyx_visible.png", render.calyx_visible)
        (tmp / "intrinsics.yaml").write_text(yaml.safe_dump(intrinsics, sort_keys=False))
        (tmp / "truth.json").write_text(json.dumps(render.truth, indent=1) + "\n")
    return folder


@dataclass(frozen=True, eq=False)
class LoadedRgbdFrame:
    """A frame folder read back: ``color`` BGR uint8, ``depth_m`` float32 metres (NaN = no
    measurement), ``K`` (3, 3), ``intrinsics`` (the YAML's mapping), ``truth`` dict and the
    uint16 label maps."""

    folder: Path
    color: np.ndarray
    depth_m: np.ndarray
    K: np.ndarray
    intrinsics: dict
    truth: dict
    apple_visible: np.ndarray
    calyx_visible: np.ndarray


def load_rgbd_frame(folder: str | os.PathLike) -> LoadedRgbdFrame:
    """Read a folder written by :func:`write_rgbd_frame`."""
    import yaml

    folder = Path(folder)
    expect((folder / "truth.json").is_file(), "an RGB-D frame folder with truth.json",
           f"none in {folder}")
    truth = json.loads((folder / "truth.json").read_text())
    expect(truth.get("schema_version") == SCHEMA_VERSION and truth.get("kind") == "rgbd",
           f"an RGB-D truth.json (kind 'rgbd', schema_version {SCHEMA_VERSION})",
           (truth.get("kind"), truth.get("schema_version")))
    expect((folder / "intrinsics.yaml").is_file(), "intrinsics.yaml", f"none in {folder}")
    intrinsics = yaml.safe_load((folder / "intrinsics.yaml").read_text())
    keys = ("width", "height", "fx", "fy", "cx", "cy", "depth_scale")
    expect(isinstance(intrinsics, dict) and all(k in intrinsics for k in keys),
           f"intrinsics.yaml with {', '.join(keys)}", intrinsics)
    depth_units = _read(folder / "depth.png", cv2.IMREAD_UNCHANGED)
    expect(depth_units.dtype == np.uint16 and depth_units.ndim == 2, "a uint16 depth.png",
           f"{depth_units.dtype} of shape {depth_units.shape}")
    depth = np.where(depth_units > 0, depth_units * float(intrinsics["depth_scale"]), np.nan)
    K = np.array([[intrinsics["fx"], 0.0, intrinsics["cx"]], [0.0, intrinsics["fy"], intrinsics["cy"]],
                  [0.0, 0.0, 1.0]], np.float64)
    return LoadedRgbdFrame(
        folder=folder, color=_read(folder / "color.png", cv2.IMREAD_COLOR),
        depth_m=depth.astype(np.float32), K=K, intrinsics=intrinsics, truth=truth,
        apple_visible=_read(folder / "apple_visible.png", cv2.IMREAD_UNCHANGED),
        calyx_visible=_read(folder / "calyx_visible.png", cv2.IMREAD_UNCHANGED))




def synth_rgbd(out_dir: str | os.PathLike, count: int, seed: int, *,
               image_wh: tuple[int, int] = (640, 480), depth_model: DepthModel | None = D435,
               progress: bool = True, **sampling_options) -> list[Path]:
    """Render ``count`` RGB-D frames into ``out_dir/frame_0000``, ``frame_0001``, ...

    Frame ``k`` is sampled from ``scene_seed(seed, k)`` (:func:`sample_rgbd_scene`, with
    ``sampling_options``) and its noise from ``[scene_seed(seed, k), 1]``, so it is the same
    whatever ``count`` is, as :func:`~fruitloc.synth.synth_stereo`'s scenes. Returns the
    frame folders.
    """
    import sys

    from tqdm import tqdm

    check_batch(count, seed)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in tqdm(range(count), desc="synth rgbd", unit="frame",
                  disable=not (progress and sys.stderr.isatty())):
        s = scene_seed(seed, k)
        scene = sample_rgbd_scene(s, image_wh=image_wh, **sampling_options)
        render = render_rgbd(scene, np.random.default_rng([s, 1]), depth_model=depth_model)
        render = dataclasses.replace(render, truth={**render.truth,
                                                    "batch": {"seed": int(seed), "index": k}})
        paths.append(write_rgbd_frame(render, scene, out_dir / f"frame_{k:04d}"))
    return paths


__all__ = [
    "CALYX_CUTTER", "CALYX_DEPTH_FRACTION", "CALYX_RIM_RAD", "CALYX_VISIBILITY_CLASSES", "D435",
    "D457", "DepthModel", "LoadedRgbdFrame", "MISSING_REASONS", "RgbdRender", "STEM_CUTTER",
    "STEM_DEPTH_FRACTION", "STEM_RIM_RAD", "apply_depth_model", "calyx_visibility_class",
    "cutter_sphere", "depth_to_png_units", "load_rgbd_frame", "render_rgbd", "sample_rgbd_scene",
    "synth_rgbd", "write_rgbd_frame",
]
