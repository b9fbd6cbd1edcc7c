"""Ray casting and shading of a :class:`StereoScene` from both cameras of its rig.

Every pixel of each (distorted) image gets its exact ray: ``cv2.undistortPoints`` iterated to
convergence gives the normalised pinhole coordinates, the right camera's rays are turned into
the left frame (origin ``-R.T @ T``, direction ``R.T @ ray_in_right``). Rays are intersected
with the analytic primitives (spheres, elliptic discs, capsules) tile by tile: a 16x16 pixel
tile is tested only against primitives whose bounding cone overlaps the tile's cone, so the
cost follows the covered area. Pixels whose neighbours show another object are re-shaded from
four sub-pixel rays (anti-aliasing); label maps and amodal masks come from pixel centres.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from fruitloc.errors import expect
from fruitloc.synth._basin import CALYX_BASIN_RAD, STEM_CAVITY_RAD, calyx_visibility
from fruitloc.synth._scene import CameraEffects, Lighting, StereoScene, as_generator
from fruitloc.synth._truth import build_truth

TILE_PX = 16
# Sub-pixel offsets of the anti-aliasing rays (a rotated-grid pattern), pixels.
AA_OFFSETS_PX = np.array([[-0.375, -0.125], [0.125, -0.375], [0.375, 0.125], [-0.125, 0.375]])
NOISE_LATTICE = 64
# Newton steps after cv2.undistortPoints' 5 iterations (~0.02 px off): quadratic convergence
# takes that below 1e-5 px (checked in tests/synth/test_render.py).
NEWTON_STEPS = 1
# Night flash: direct light equals ``light_intensity`` at this distance, falls off as 1/r^2.
FLASH_REFERENCE_M = 0.8
KIND_APPLE, KIND_LEAF, KIND_BRANCH = 0, 1, 2
# Branches are culled as a chain of bounding spheres over pieces this long.
BRANCH_PIECE_M = 0.05
# Sun through the canopy: dappled shadows from noise over the plane facing the sun, this many
# lattice cells per metre (patches of a few centimetres, as leaves cast them), hard-edged.
CANOPY_SHADOW_PER_M = 14.0
CANOPY_SHADOW_EDGE = (0.40, 0.45)   # about two thirds of the surface in sun
# Backlight: veiling glare (light scattered in the lens) added to every pixel, linear units.
BACKLIGHT_VEIL = 0.06
DEFAULT_GROUND_BGR = np.array([0.12, 0.62, 0.85])
RUSSET_BGR = np.array([0.16, 0.32, 0.45])
# The background (smooth far foliage and sky) is shaded on a grid this much coarser than the
# image and interpolated bilinearly.
BACKGROUND_STEP_PX = 4


@dataclass(frozen=True, eq=False)
class StereoRender:
    """Images and exact truth of one rendered scene.

    Attributes
    ----------
    left, right : ndarray (H, W, 3) uint8, BGR.
    left_visible, right_visible : ndarray (H, W) uint16, 0 = no apple, ``i + 1`` = apple ``i``
        (the visible part, from pixel-centre rays).
    left_amodal, right_amodal : ndarray (N, H, W) bool, apple ``i``'s pixels with no occluder
        (its silhouette clipped to the image).
    truth : dict, the content of ``truth.json`` (see :mod:`fruitloc.synth`).
    left_calyx, right_calyx : ndarray (H, W) uint16, 0 = no calyx, ``i + 1`` = apple ``i``'s
        calyx basin: its visible pixels (pixel-centre rays) whose surface point lies within
        ``CALYX_BASIN_RAD`` of the calyx axis (the basin :func:`_shade_apples` darkens).
    left_depth_m : ndarray (H, W) float32, the depth ``Z`` (metres, left camera frame) of the
        surface each left pixel-centre ray hits first (apple, leaf or branch), NaN where it
        hits none (sky, ground): the truth of a disparity map (``fx B / Z`` once rectified).
    """

    left: np.ndarray
    right: np.ndarray
    left_visible: np.ndarray
    right_visible: np.ndarray
    left_amodal: np.ndarray
    right_amodal: np.ndarray
    truth: dict
    left_calyx: np.ndarray
    right_calyx: np.ndarray
    left_depth_m: np.ndarray | None = None


# ---------------------------------------------------------------------------------- rays

def _distort(x: np.ndarray, y: np.ndarray, D: np.ndarray):
    """OpenCV's (k1, k2, p1, p2, k3) distortion of normalised points and its 2x2 Jacobian."""
    k1, k2, p1, p2, k3 = (list(D) + [0.0] * 5)[:5]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    g = k1 + r2 * (2 * k2 + 3 * k3 * r2)                 # d radial / d r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    jxx = radial + 2 * x * x * g + 2 * p1 * y + 6 * p2 * x
    jxy = 2 * x * y * g + 2 * p1 * x + 2 * p2 * y
    jyy = radial + 2 * y * y * g + 6 * p1 * y + 2 * p2 * x
    return xd, yd, jxx, jxy, jyy


def pixel_rays(K: np.ndarray, D: np.ndarray, left_from_cam: np.ndarray,
               uv: np.ndarray) -> np.ndarray:
    """Unit ray directions (M, 3) in the left frame of pixel points ``uv`` (M, 2), distorted
    image pixels (u right, v down, centres at integers) of a camera ``K``, ``D``.

    With distortion, ``cv2.undistortPoints`` (5 fixed-point iterations, ~0.02 px off at the
    corners) is refined by Newton steps on the distortion model until it reprojects to
    ``uv`` within 1e-6 px; only (k1, k2, p1, p2[, k3]) are supported.
    """
    uv = np.ascontiguousarray(uv, np.float64)
    fx, fy, cx, cy, skew = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
    yn = (uv[:, 1] - cy) / fy
    xn = (uv[:, 0] - cx - skew * yn) / fx
    if np.any(D != 0):
        expect(len(D) <= 5 or not np.any(D[5:] != 0), "distortion (k1, k2, p1, p2[, k3])",
               D.tolist())
        xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, D).reshape(-1, 2)
        x, y = xy[:, 0].copy(), xy[:, 1].copy()
        for _ in range(NEWTON_STEPS):
            xd, yd, jxx, jxy, jyy = _distort(x, y, D)
            xd -= xn
            yd -= yn
            det = jxx * jyy
            det -= jxy * jxy
            x -= (jyy * xd - jxy * yd) / det
            y -= (jxx * yd - jxy * xd) / det
    else:
        x, y = xn, yn
    inv_norm = 1.0 / np.sqrt(x * x + y * y + 1.0)
    cam = (x * inv_norm, y * inv_norm, inv_norm)
    dirs = np.empty((len(uv), 3))
    for row in range(3):
        m = left_from_cam[row]
        dirs[:, row] = cam[row] if np.array_equal(m, np.eye(3)[row]) else \
            m[0] * cam[0] + m[1] * cam[1] + m[2] * cam[2]
    return dirs


@dataclass(frozen=True, eq=False)
class _View:
    origin: np.ndarray          # (3,) camera centre, left frame
    K: np.ndarray
    D: np.ndarray
    left_from_cam: np.ndarray
    image_wh: tuple[int, int]
    grid: tuple[int, int]       # tiles (rows, cols)
    dirs: np.ndarray            # (ntiles * P, 3) pixel-centre rays in tile order
    tile_axis: np.ndarray       # (ntiles, 3)
    tile_halfangle: np.ndarray  # (ntiles,) radians, with a sub-pixel margin


def _make_view(K, D, left_from_cam, origin, image_wh) -> _View:
    w, h = image_wh
    th, tw = -(-h // TILE_PX), -(-w // TILE_PX)
    v, u = np.mgrid[0:th * TILE_PX, 0:tw * TILE_PX].astype(np.float64)
    uv = np.stack([u, v], -1).reshape(th, TILE_PX, tw, TILE_PX, 2).transpose(0, 2, 1, 3, 4)
    dirs = pixel_rays(K, D, left_from_cam, uv.reshape(-1, 2))
    tiles = dirs.reshape(th * tw, TILE_PX * TILE_PX, 3)
    axis = tiles.mean(axis=1)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    cos_min = np.einsum("tpk,tk->tp", tiles, axis).min(axis=1)
    # Margin: the anti-aliasing rays lie within ~0.4 px of a pixel centre; 2 px of angle covers
    # them anywhere in a mildly distorted image.
    margin = 2.0 / min(K[0, 0], K[1, 1])
    half = np.arccos(np.clip(cos_min, -1, 1)) + margin
    return _View(np.asarray(origin, np.float64), K, D, left_from_cam, image_wh, (th, tw), dirs,
                 axis, half)


def _to_image(values: np.ndarray, view: _View) -> np.ndarray:
    """Tile-ordered per-ray values (ntiles * P, ...) to an (H, W, ...) image."""
    th, tw = view.grid
    w, h = view.image_wh
    rest = values.shape[1:]
    img = values.reshape(th, tw, TILE_PX, TILE_PX, *rest).swapaxes(1, 2)
    return img.reshape(th * TILE_PX, tw * TILE_PX, *rest)[:h, :w]


# ---------------------------------------------------------------------------- primitives

@dataclass(frozen=True, eq=False)
class _Primitives:
    kind: np.ndarray            # (n,) KIND_*
    index: np.ndarray           # (n,) index within its kind
    bounds: tuple               # per primitive: (centres (k, 3), radii (k,)), spheres whose
                                # union holds it (several along a branch, for tighter culling)


def _primitives(scene: StereoScene) -> _Primitives:
    kinds, index, bounds = [], [], []
    for i, a in enumerate(scene.apples):
        kinds.append(KIND_APPLE)
        index.append(i)
        bounds.append((a.center_m[None], np.array([a.radius_m])))
    for i, lf in enumerate(scene.leaves):
        kinds.append(KIND_LEAF)
        index.append(i)
        bounds.append((lf.center_m[None], np.array([lf.semi_axes_m[0]])))
    for i, b in enumerate(scene.branches):
        kinds.append(KIND_BRANCH)
        index.append(i)
        length = float(np.linalg.norm(b.end_m - b.start_m))
        pieces = max(1, int(np.ceil(length / BRANCH_PIECE_M)))
        s = (np.arange(pieces) + 0.5) / pieces
        centres = b.start_m + s[:, None] * (b.end_m - b.start_m)
        bounds.append((centres, np.full(pieces, length / pieces / 2 + b.radius_m)))
    return _Primitives(np.array(kinds, np.int64), np.array(index, np.int64), tuple(bounds))


def _sphere_t(o: np.ndarray, d: np.ndarray, c: np.ndarray, r: float) -> np.ndarray:
    oc = o - c
    b = d @ oc
    disc = b * b - (oc @ oc - r * r)
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(disc)
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def _leaf_t(o, d, leaf) -> np.ndarray:
    n = leaf.normal
    denom = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((leaf.center_m - o) @ n) / denom
    p = o + t[:, None] * d - leaf.center_m
    minor = np.cross(n, leaf.major_axis)
    a, b = leaf.semi_axes_m
    inside = (p @ leaf.major_axis / a) ** 2 + (p @ minor / b) ** 2 <= 1.0
    return np.where(inside & (t > 0) & np.isfinite(t), t, np.inf)


def _capsule_t(o, d, br) -> np.ndarray:
    """First hit of a capsule: union of a finite cylinder and two end spheres."""
    ba = br.end_m - br.start_m
    oa = o - br.start_m
    baba, baoa = ba @ ba, ba @ oa
    bard = d @ ba
    a = baba - bard * bard
    b = baba * (d @ oa) - baoa * bard
    c = baba * (oa @ oa) - baoa * baoa - br.radius_m ** 2 * baba
    h = b * b - a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(h)) / a
    y = baoa + t * bard
    t_cyl = np.where((h >= 0) & (a > 1e-12) & (t > 0) & (y > 0) & (y < baba), t, np.inf)
    return np.minimum(t_cyl, np.minimum(_sphere_t(o, d, br.start_m, br.radius_m),
                                        _sphere_t(o, d, br.end_m, br.radius_m)))


def _prim_t(scene: StereoScene, prims: _Primitives, k: int, o, d) -> np.ndarray:
    kind, i = prims.kind[k], prims.index[k]
    if kind == KIND_APPLE:
        a = scene.apples[i]
        return _sphere_t(o, d, a.center_m, a.radius_m)
    if kind == KIND_LEAF:
        return _leaf_t(o, d, scene.leaves[i])
    return _capsule_t(o, d, scene.branches[i])


def _tiles_hit(view: _View, prims: _Primitives) -> list[np.ndarray]:
    """For each primitive, the tiles whose ray cone meets one of its bounding spheres."""
    out = []
    for centres, radii in prims.bounds:
        hit = np.zeros(len(view.tile_axis), bool)
        for c, r in zip(centres, radii):
            v = c - view.origin
            dist = float(np.linalg.norm(v))
            if dist <= r:
                hit[:] = True
                break
            cos_angle = view.tile_axis @ (v / dist)
            hit |= np.arccos(np.clip(cos_angle, -1, 1)) <= view.tile_halfangle + np.arcsin(r / dist)
        out.append(np.flatnonzero(hit))
    return out


def _cast(scene, prims, view, dirs, tile_start, tile_count, tiles_hit, want_amodal,
          prim_t=_prim_t):
    """Nearest hit of rays ``dirs`` (sorted by tile; tile ``j``'s rays are
    ``tile_start[j]:tile_start[j] + tile_count[j]``). Returns t (M,), primitive index (M,)
    (-1 = background) and, if asked, per apple the indices of the rays that hit it.
    ``prim_t(scene, prims, k, o, d)`` gives primitive ``k``'s hits (:func:`_prim_t`: apples are
    spheres; the RGB-D renderer passes carved apples)."""
    m = len(dirs)
    t_best = np.full(m, np.inf)
    id_best = np.full(m, -1, np.int64)
    amodal = []
    for k in range(len(prims.kind)):
        tiles = tiles_hit[k]
        counts = tile_count[tiles]
        tiles, counts = tiles[counts > 0], counts[counts > 0]
        if len(tiles) == 0:
            idx = np.zeros(0, np.int64)
        else:
            total = int(counts.sum())
            run_start = np.repeat(tile_start[tiles] - np.cumsum(counts) + counts, counts)
            idx = run_start + np.arange(total)
        t = prim_t(scene, prims, k, view.origin, dirs[idx])
        if want_amodal and prims.kind[k] == KIND_APPLE:
            amodal.append(idx[np.isfinite(t)])
        closer = t < t_best[idx]
        t_best[idx[closer]] = t[closer]
        id_best[idx[closer]] = k
    return t_best, id_best, amodal


# ------------------------------------------------------------------------------- shading

class _Noise:
    """Smooth periodic value noise in 3D: a random lattice sampled trilinearly."""

    def __init__(self, seed: int) -> None:
        self.lattice = np.random.default_rng(seed).random(
            (NOISE_LATTICE,) * 3, dtype=np.float32).astype(np.float64)

    def __call__(self, p: np.ndarray) -> np.ndarray:
        """Values in [0, 1] at points ``p`` (M, 3), lattice units."""
        if len(p) == 0:
            return np.zeros(0)
        return ndimage.map_coordinates(self.lattice, p.T, order=1, mode="grid-wrap")

    def fbm(self, p: np.ndarray, octaves: int = 3) -> np.ndarray:
        total, amp, norm = 0.0, 1.0, 0.0
        for o in range(octaves):
            total = total + amp * self(p * (2.0 ** o) + 17.0 * o)
            norm += amp
            amp *= 0.5
        return total / norm


def _smoothstep(e0, e1, x):
    s = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return s * s * (3 - 2 * s)


def _light(scene: StereoScene, p, n, d, shininess, specular):
    """Irradiance (M,) and specular term (M,) at points ``p`` with normals ``n`` seen along ``d``."""
    if scene.lighting is Lighting.NIGHT:
        to_light = -p                                   # the flash sits at the left camera
        r = np.linalg.norm(to_light, axis=1, keepdims=True)
        L = to_light / r
        power = scene.light_intensity * (FLASH_REFERENCE_M / r[:, 0]) ** 2
        ambient = scene.ambient
    else:
        L = np.broadcast_to(scene.sun_dir, p.shape)
        power = scene.light_intensity
        sky = 0.75 + 0.25 * np.clip(-n[:, 1], -1, 1)     # brighter from above (y is down)
        ambient = scene.ambient * sky
        if scene.lighting is Lighting.SUN:
            power = power * _canopy_light(scene, p)
    ndl = np.clip(np.einsum("mk,mk->m", n, L), 0, None)
    half = L - d
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    spec = specular * power * np.clip(np.einsum("mk,mk->m", n, half), 0, None) ** shininess
    spec = np.where(ndl > 0, spec, 0.0)
    return ambient + power * ndl, spec


def _canopy_light(scene: StereoScene, p: np.ndarray) -> np.ndarray:
    """1 where sun gets through the canopy to the points ``p`` (M, 3), 0 in a leaf's shadow: a
    function of where the point lies across the sun's rays, so both views see the same
    shadows."""
    L = scene.sun_dir
    across = (p - np.outer(p @ L, L)) * CANOPY_SHADOW_PER_M
    dapple = _Noise(scene.texture_seed + 1).fbm(across + 40.0, 2)
    return _smoothstep(*CANOPY_SHADOW_EDGE, dapple)


def _shade_background(scene, noise, d):
    if scene.lighting is Lighting.NIGHT:
        g = 0.015 + 0.02 * noise.fbm(d * 6.0 + 5.0, 2)
        return np.column_stack([g * 0.9, g * 1.1, g * 0.8])
    foliage = noise.fbm(d * 5.0 + 11.0, 3)
    up = np.clip(-d[:, 1] * 1.5 + 0.3, 0, 1)             # sky shows more toward the top
    sky_w = _smoothstep(0.55, 0.7, foliage * 0.6 + up * 0.5)
    bright = {Lighting.DAY: 1.0, Lighting.SUN: 1.1, Lighting.BACKLIGHT: 1.4}.get(scene.lighting, 0.8)
    sky = np.array([0.95, 0.85, 0.75]) * bright
    if scene.lighting is Lighting.OVERCAST:
        sky = np.array([0.85, 0.85, 0.82])
    shade = 0.35 + 0.65 * noise.fbm(d * 25.0 + 3.0, 2)
    leaves = np.column_stack([0.10 * shade, 0.32 * shade, 0.16 * shade]) * (0.6 + scene.ambient)
    return leaves * (1 - sky_w)[:, None] + sky[None, :] * sky_w[:, None]


def _shade_apples(scene, noise, o, d, t, idx, normals=None):
    """Linear colour of apple hits. With ``normals`` (M, 3), unit surface normals of carved
    apples (a real calyx basin and stem cavity, :mod:`._rgbd`), the texture follows the
    direction of the hit point from the centre and the light sees those normals instead of the
    sphere's bent ones."""
    apples = scene.apples
    c = np.array([a.center_m for a in apples])[idx]
    r = np.array([a.radius_m for a in apples])[idx]
    rot = np.array([a.left_from_apple for a in apples])[idx]        # (M, 3, 3)
    p = o + t[:, None] * d
    n = (p - c) / r[:, None]
    if normals is not None:                                        # inside a basin |p - c| < r
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
    q = np.einsum("mji,mj->mi", rot, n)                            # apple-local unit point
    off = np.array([a.texture_offset for a in apples])[idx]
    base = np.array([a.base_bgr for a in apples])[idx]
    yellow_amount = np.array([a.yellow_amount for a in apples])[idx]
    streak_amount = np.array([a.streak_amount for a in apples])[idx]
    cos_t = np.clip(q[:, 2], -1, 1)
    theta = np.arccos(cos_t)                                       # 0 at the calyx
    phi = np.arctan2(q[:, 1], q[:, 0])
    # Yellow ground colour showing through in patches, more on the shaded stem side.
    patches = noise.fbm(q * 1.8 + off, 3)
    yellow_w = _smoothstep(1.0 - yellow_amount, 1.15 - 0.5 * yellow_amount, patches + 0.15 * cos_t)
    yellow_w *= (yellow_amount > 0)
    ground = np.array([DEFAULT_GROUND_BGR if a.ground_bgr is None else a.ground_bgr
                       for a in apples])[idx]
    albedo = base * (1 - yellow_w[:, None]) + ground * yellow_w[:, None]
    # Streaks along the meridians (calyx to stem): noise stretched in latitude.
    streak_p = np.column_stack([np.cos(phi) * 9, np.sin(phi) * 9, theta * 1.5]) + off
    streak = _smoothstep(0.45, 0.75, noise(streak_p))
    albedo = albedo * (1 - 0.8 * (streak_amount * streak)[:, None] * np.array([0.6, 0.9, 0.35]))
    # Blush: low-frequency darkening of the red.
    albedo = albedo * (0.85 + 0.3 * noise(q * 0.9 + off + 31.0))[:, None]
    # Russet: rough brown patches spreading from the stem cavity.
    russet_amount = np.array([a.russet_amount for a in apples])[idx]
    russet_w = _smoothstep(1.0 - russet_amount, 1.1 - 0.6 * russet_amount,
                           noise.fbm(q * 4.0 + off + 57.0, 3) - 0.3 * cos_t) * (russet_amount > 0)
    albedo = albedo * (1 - 0.8 * russet_w[:, None]) + RUSSET_BGR * (0.8 * russet_w)[:, None]
    # Lenticels: small pale dots (more and larger with spot_amount).
    spots = np.array([a.spot_amount for a in apples])[idx]
    dots = _smoothstep(0.82 - 0.1 * spots, 0.9 - 0.08 * spots, noise(q * 45.0 + off))
    albedo = albedo * (1 - 0.6 * dots[:, None]) + np.array([0.45, 0.7, 0.85]) * 0.6 * dots[:, None]
    # Calyx basin and stem cavity: dark russet, with normals tilted as in a bowl.
    calyx_w = 1 - _smoothstep(0.6 * CALYX_BASIN_RAD, CALYX_BASIN_RAD, theta)
    star = 0.5 + 0.5 * np.cos(5 * phi)
    calyx_core = (1 - _smoothstep(0.08, 0.18, theta)) * (0.6 + 0.4 * star)
    stem_theta = np.pi - theta
    stem_w = 1 - _smoothstep(0.5 * STEM_CAVITY_RAD, STEM_CAVITY_RAD, stem_theta)
    stem_core = 1 - _smoothstep(0.05, 0.12, stem_theta)
    albedo = albedo * (1 - 0.5 * calyx_w)[:, None] + np.array([0.08, 0.16, 0.24]) * (0.5 * calyx_w)[:, None]
    albedo = albedo * (1 - calyx_core)[:, None] + np.array([0.03, 0.07, 0.1]) * calyx_core[:, None]
    albedo = albedo * (1 - 0.6 * stem_w)[:, None] + np.array([0.12, 0.3, 0.35]) * (0.6 * stem_w)[:, None]
    albedo = albedo * (1 - stem_core)[:, None] + np.array([0.05, 0.15, 0.18]) * stem_core[:, None]
    sin_t = np.sin(theta)
    e_theta = np.column_stack([cos_t * np.cos(phi), cos_t * np.sin(phi), -sin_t])
    dent = 0.8 * np.sin(np.pi * np.clip(theta / CALYX_BASIN_RAD, 0, 1)) * (theta < CALYX_BASIN_RAD)
    dent -= 0.8 * np.sin(np.pi * np.clip(stem_theta / STEM_CAVITY_RAD, 0, 1)) * (stem_theta < STEM_CAVITY_RAD)
    q_n = q - dent[:, None] * e_theta
    n_bump = np.einsum("mij,mj->mi", rot, q_n)
    n_bump /= np.linalg.norm(n_bump, axis=1, keepdims=True)
    if normals is not None:
        n_bump = normals
    irr, spec = _light(scene, p, n_bump, d, shininess=40.0, specular=0.35)
    return albedo * irr[:, None] + spec[:, None] * np.array([0.9, 0.95, 1.0])


def _shade_leaves(scene, noise, o, d, t, idx):
    leaves = scene.leaves
    c = np.array([lf.center_m for lf in leaves])[idx]
    n = np.array([lf.normal for lf in leaves])[idx]
    major = np.array([lf.major_axis for lf in leaves])[idx]
    semi = np.array([lf.semi_axes_m for lf in leaves])[idx]
    base = np.array([lf.base_bgr for lf in leaves])[idx]
    p = o + t[:, None] * d
    rel = p - c
    s = np.einsum("mk,mk->m", rel, major) / semi[:, 0]
    w = np.einsum("mk,mk->m", rel, np.cross(n, major)) / semi[:, 1]
    facing = np.einsum("mk,mk->m", n, d) < 0
    n = np.where(facing[:, None], n, -n)
    midrib = 1 - _smoothstep(0.02, 0.06, np.abs(w))
    vein_phase = (s * 5.0 - np.abs(w) * 2.5) % 1.0
    veins = (1 - _smoothstep(0.0, 0.08, np.minimum(vein_phase, 1 - vein_phase))) * (np.abs(w) < 0.85)
    tex = 0.8 + 0.4 * noise.fbm(p * 80.0, 2)
    albedo = base * tex[:, None] * np.where(facing, 1.0, 1.25)[:, None]
    albedo = albedo * (1 + 0.5 * np.maximum(midrib, 0.6 * veins))[:, None]
    edge = _smoothstep(0.8, 1.0, s * s + w * w)
    albedo = albedo * (1 - 0.25 * edge)[:, None]
    irr, spec = _light(scene, p, n, d, shininess=20.0, specular=0.12)
    return albedo * irr[:, None] + spec[:, None]


def _shade_branches(scene, noise, o, d, t, idx):
    brs = scene.branches
    p0 = np.array([b.start_m for b in brs])[idx]
    p1 = np.array([b.end_m for b in brs])[idx]
    base = np.array([b.base_bgr for b in brs])[idx]
    p = o + t[:, None] * d
    ax = p1 - p0
    s = np.clip(np.einsum("mk,mk->m", p - p0, ax) / np.einsum("mk,mk->m", ax, ax), 0, 1)
    n = p - (p0 + s[:, None] * ax)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    bark = 0.7 + 0.5 * noise.fbm(p * np.array([60.0, 60.0, 60.0]) + 7.0, 3)
    albedo = base * bark[:, None]
    irr, spec = _light(scene, p, n, d, shininess=8.0, specular=0.05)
    return albedo * irr[:, None] + spec[:, None]


def _shade(scene, prims, noise, origin, dirs, t, ids, background=None,
           shade_apples=_shade_apples) -> np.ndarray:
    """Linear colour (M, 3) in [0, ~1.5], BGR, of rays with hits ``t``, primitive ``ids``;
    ``background`` (M, 3), if given, is used for the rays that hit nothing. ``shade_apples``
    has :func:`_shade_apples`' signature (the RGB-D renderer passes its carved apples')."""
    bg = ids < 0
    if background is not None:
        out = np.array(background, np.float64)
    else:
        out = np.zeros((len(dirs), 3))
        out[bg] = _shade_background(scene, noise, dirs[bg])
    if bg.all():
        return out
    kind = np.where(bg, -1, prims.kind[np.maximum(ids, 0)])
    sub = prims.index[np.maximum(ids, 0)]
    for k, fn in ((KIND_APPLE, shade_apples), (KIND_LEAF, _shade_leaves),
                  (KIND_BRANCH, _shade_branches)):
        sel = np.flatnonzero(kind == k)
        if len(sel):
            out[sel] = fn(scene, noise, origin, dirs[sel], t[sel], sub[sel])
    return out


# ----------------------------------------------------------------------------- rendering

@dataclass(frozen=True, eq=False)
class _LinearView:
    """One view ray-cast and shaded, before the sensor: what :func:`_render_view` turns into
    an 8-bit image and label maps (and the RGB-D renderer into colour and depth)."""

    colour: np.ndarray          # (H, W, 3) float64, linear BGR after the optics (not clipped)
    ids: np.ndarray             # (H, W) int64, primitive of each pixel-centre ray, -1 = none
    t: np.ndarray               # (H * W,) distance along the pixel-centre ray, inf = none
    dirs: np.ndarray            # (H * W, 3) unit pixel-centre rays, left frame
    amodal: np.ndarray          # (N, H, W) bool, apple i's pixels with no occluder


def _render_linear(scene, prims, noise, view: _View, prim_t=_prim_t,
                   shade_apples=_shade_apples) -> _LinearView:
    """Cast and shade every pixel of ``view`` (anti-aliased at object edges), add the
    backlight's veil and the camera's optics. ``prim_t`` and ``shade_apples`` as in
    :func:`_cast` and :func:`_shade`."""
    w, h = view.image_wh
    n_tiles = len(view.tile_axis)
    per_tile = TILE_PX * TILE_PX
    tiles_hit = _tiles_hit(view, prims)
    t, ids, amodal_idx = _cast(scene, prims, view, view.dirs, np.arange(n_tiles) * per_tile,
                               np.full(n_tiles, per_tile), tiles_hit, True, prim_t)
    id_img = np.ascontiguousarray(_to_image(ids, view))
    t_img = _to_image(t, view).reshape(-1)
    dirs_img = _to_image(view.dirs, view).reshape(-1, 3)
    step = BACKGROUND_STEP_PX
    gv, gu = np.mgrid[0:-(-h // step), 0:-(-w // step)].astype(np.float64) * step + (step - 1) / 2
    coarse_dirs = pixel_rays(view.K, view.D, view.left_from_cam, np.column_stack([gu.ravel(), gv.ravel()]))
    coarse = _shade_background(scene, noise, coarse_dirs).reshape(*gu.shape, 3)
    background = cv2.resize(coarse, (gu.shape[1] * step, gu.shape[0] * step),
                            interpolation=cv2.INTER_LINEAR)[:h, :w].reshape(-1, 3)
    colour_img = _shade(scene, prims, noise, view.origin, dirs_img, t_img, id_img.reshape(-1),
                        background, shade_apples).reshape(h, w, 3)
    # Anti-aliasing: pixels with a 4-neighbour showing another primitive.
    edge = np.zeros((h, w), bool)
    diff_x = id_img[:, 1:] != id_img[:, :-1]
    diff_y = id_img[1:, :] != id_img[:-1, :]
    edge[:, 1:] |= diff_x
    edge[:, :-1] |= diff_x
    edge[1:, :] |= diff_y
    edge[:-1, :] |= diff_y
    ev, eu = np.nonzero(edge)
    if len(ev):
        uv = (np.column_stack([eu, ev]).astype(np.float64)[:, None, :] + AA_OFFSETS_PX[None]).reshape(-1, 2)
        tile = np.repeat((ev // TILE_PX) * view.grid[1] + eu // TILE_PX, len(AA_OFFSETS_PX))
        order = np.argsort(tile, kind="stable")
        sub_dirs = pixel_rays(view.K, view.D, view.left_from_cam, uv[order])
        counts = np.bincount(tile, minlength=n_tiles)
        starts = np.cumsum(counts) - counts
        ts, ids_s, _ = _cast(scene, prims, view, sub_dirs, starts, counts, tiles_hit, False, prim_t)
        sub_col = np.empty((len(order), 3))
        sub_col[order] = _shade(scene, prims, noise, view.origin, sub_dirs, ts, ids_s,
                                shade_apples=shade_apples)
        colour_img[ev, eu] = sub_col.reshape(len(ev), len(AA_OFFSETS_PX), 3).mean(axis=1)
    if scene.lighting is Lighting.BACKLIGHT:
        colour_img = colour_img + BACKLIGHT_VEIL
    colour_img = _optics(colour_img, scene.camera, view)
    amodal = np.zeros((len(scene.apples), h, w), bool)
    for i, idx in enumerate(amodal_idx):
        flat = np.zeros(len(view.dirs), bool)
        flat[idx] = True
        amodal[i] = _to_image(flat, view)
    return _LinearView(colour_img, id_img, t_img, dirs_img, amodal)


def _sensor(colour: np.ndarray, scene, rng: np.random.Generator) -> np.ndarray:
    """Linear colour (H, W, 3) to the camera's 8-bit image: Gaussian read noise plus
    signal-dependent shot noise (drawn from ``rng``), then the JPEG round trip if any."""
    signal = np.clip(colour, 0, 1) * 255.0
    sigma = np.sqrt(scene.read_noise ** 2 + scene.shot_noise_gain * signal)
    noisy = signal + sigma * rng.standard_normal(signal.shape)
    return _compress(np.clip(np.rint(noisy), 0, 255).astype(np.uint8), scene.camera)


def _visible_labels(prims, id_img: np.ndarray) -> np.ndarray:
    """uint16 (H, W) label map: ``i + 1`` where the nearest primitive is apple ``i``."""
    apple_prims = np.flatnonzero(prims.kind == KIND_APPLE)
    label_of_prim = np.zeros(len(prims.kind) + 1, np.uint16)        # last entry: background
    label_of_prim[apple_prims] = prims.index[apple_prims] + 1
    return label_of_prim[np.where(id_img < 0, len(prims.kind), id_img)]


def _render_view(scene, prims, noise, view: _View, rng: np.random.Generator):
    lin = _render_linear(scene, prims, noise, view)
    image = _sensor(lin.colour, scene, rng)
    visible = _visible_labels(prims, lin.ids)
    w, h = view.image_wh
    with np.errstate(invalid="ignore"):  # inf * 0 where a ray hits nothing
        depth = np.where(np.isfinite(lin.t), lin.t * lin.dirs[:, 2], np.nan)
    return (image, visible, lin.amodal, _calyx_labels(scene, view, visible, lin.t, lin.dirs),
            depth.reshape(h, w).astype(np.float32))


def _optics(colour: np.ndarray, camera: CameraEffects, view: _View) -> np.ndarray:
    """Linear colour (H, W, 3) through the camera: white balance, vignetting (cos^4-like
    falloff, quadratic in the distance from the principal point) and a linear motion blur."""
    h, w = colour.shape[:2]
    out = colour * np.asarray(camera.white_balance_bgr)[None, None, :]
    if camera.vignetting > 0:
        v, u = np.mgrid[0:h, 0:w].astype(np.float64)
        r2 = ((u - view.K[0, 2]) ** 2 + (v - view.K[1, 2]) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        out = out * (1 - camera.vignetting * r2)[:, :, None]
    if camera.motion_blur_px > 0:
        size = int(np.ceil(camera.motion_blur_px)) | 1
        kernel = np.zeros((size, size), np.float32)
        c = (size - 1) / 2
        dx, dy = np.cos(camera.motion_blur_angle_rad), np.sin(camera.motion_blur_angle_rad)
        for s in np.linspace(-camera.motion_blur_px / 2, camera.motion_blur_px / 2, 4 * size):
            kernel[int(round(c + s * dy)), int(round(c + s * dx))] += 1
        out = cv2.filter2D(out.astype(np.float32), -1, kernel / kernel.sum(),
                           borderType=cv2.BORDER_REFLECT).astype(np.float64)
    return out


def _compress(image: np.ndarray, camera: CameraEffects) -> np.ndarray:
    """``image`` after a JPEG round trip at ``camera.jpeg_quality`` (None: unchanged)."""
    if camera.jpeg_quality is None:
        return image
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, camera.jpeg_quality])
    expect(ok, "a JPEG encoding of the rendered view", "cv2.imencode failed")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def _calyx_labels(scene, view: _View, visible, t_flat, dirs_flat, carved: bool = False
                  ) -> np.ndarray:
    """uint16 (H, W) calyx label map: visible apple pixels whose surface point is within the
    basin's angular radius ``CALYX_BASIN_RAD`` of the apple's calyx axis, seen from the
    apple's centre (``carved``: the point may lie inside the sphere, in the RGB-D renderer's
    real basin, so its direction is normalised by its own distance, not the radius)."""
    calyx = np.zeros(visible.shape, np.uint16)
    sel = np.flatnonzero(visible.reshape(-1))
    if len(sel) == 0:
        return calyx
    label = visible.reshape(-1)[sel].astype(np.int64)
    centres = np.array([a.center_m for a in scene.apples])[label - 1]
    radii = np.array([a.radius_m for a in scene.apples])[label - 1]
    axes = np.array([a.calyx_axis for a in scene.apples])[label - 1]
    p = view.origin + t_flat[sel, None] * dirs_flat[sel]
    norm = np.linalg.norm(p - centres, axis=1) if carved else radii
    cos_t = np.einsum("mk,mk->m", (p - centres) / norm[:, None], axes)
    inside = cos_t > np.cos(CALYX_BASIN_RAD)
    calyx.reshape(-1)[sel[inside]] = label[inside]
    return calyx


def render_stereo(scene: StereoScene, rng: np.random.Generator | int | None = None) -> StereoRender:
    """Ray-cast both views of ``scene`` and compute its truth.

    Parameters
    ----------
    scene : StereoScene, from :func:`sample_stereo_scene`.
    rng : numpy.random.Generator, int or None; draws the sensor noise only (independent draws
        for the two views, the same statistics).

    Returns
    -------
    StereoRender

    >>> from fruitloc.synth import sample_stereo_scene
    >>> r = render_stereo(sample_stereo_scene(0, image_wh=(64, 48), n_apples=1), 0)
    >>> r.left.shape, r.left_visible.dtype.name
    ((48, 64, 3), 'uint16')
    """
    expect(isinstance(scene, StereoScene), "a StereoScene", type(scene).__name__)
    rng = as_generator(rng)
    rig = scene.rig
    prims = _primitives(scene)
    noise = _Noise(scene.texture_seed)
    left_view = _make_view(rig.K1, rig.D1, np.eye(3), np.zeros(3), rig.image_wh)
    right_view = _make_view(rig.K2, rig.D2, rig.R.T, -rig.R.T @ rig.T, rig.image_wh)
    left, left_visible, left_amodal, left_calyx, left_depth = _render_view(scene, prims, noise,
                                                                           left_view, rng)
    right, right_visible, right_amodal, right_calyx, _ = _render_view(scene, prims, noise,
                                                                      right_view, rng)
    calyx_seen = {"left": calyx_visibility(scene, prims, _prim_t, False),
                  "right": calyx_visibility(scene, prims, _prim_t, False,
                                            (np.asarray(rig.K2, float), rig.R, rig.T))}
    truth = build_truth(scene, left_visible, right_visible, left_amodal, right_amodal,
                        calyx_seen)
    return StereoRender(left, right, left_visible, right_visible, left_amodal, right_amodal, truth,
                        left_calyx, right_calyx, left_depth)
