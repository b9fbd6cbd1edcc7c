"""Sampling a synthetic stereo orchard scene: rig, apples, leaves, branches and lighting.

Everything is in the physical left camera's optical frame (x right, y down, z forward), in
metres. A scene is plain frozen data; :func:`fruitloc.synth.render_stereo` turns it into
images and truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fruitloc.camera import StereoRig
from fruitloc.errors import InputError, expect
from fruitloc.types import Choice

# Apple diameters of common dessert cultivars, 60-90 mm (the range).
APPLE_DIAMETER_RANGE_M = (0.060, 0.090)
# Focal length range of the issue for a 1280 px wide image; scaled with the width so a small
# test image sees the same field of view.
FX_RANGE_PX_AT_1280 = (1000.0, 1400.0)
REFERENCE_WIDTH_PX = 1280
BASELINE_RANGE_M = (0.06, 0.12)
# Non-rectified rigs: right camera rotated by at most this much, small lens distortion.
MAX_RIGHT_ROTATION_RAD = np.deg2rad(1.5)
K1_RANGE = (-0.15, 0.05)
K2_RANGE = (-0.03, 0.03)
P_TANGENTIAL_MAX = 0.001
# Apple leaves: blade 50-100 mm long, 25-50 mm wide (semi-axes below).
LEAF_SEMI_MAJOR_RANGE_M = (0.025, 0.05)
LEAF_ASPECT_RANGE = (0.4, 0.6)
BRANCH_RADIUS_RANGE_M = (0.008, 0.03)
# Closest any occluder comes to the camera.
MIN_OCCLUDER_DEPTH_M = 0.25
# Apples are sampled slightly outside the image too, so some are cut by its border.
IMAGE_MARGIN_FRACTION = 0.05
DEFAULT_APPLE_COUNT_RANGE = (3, 12)   # inclusive


class Lighting(Choice):
    """How a scene is lit: ``DAY`` sun + ambient, ``OVERCAST`` soft sky light, ``NIGHT`` a
    flash at the left camera (1/r^2 falloff, dark background), ``SUN`` strong direct sun
    through the canopy (hard-edged dappled shadows, little ambient), ``BACKLIGHT`` the sun
    behind the tree (apples lit from behind, a bright sky, veiling glare)."""

    DAY = "day"
    OVERCAST = "overcast"
    NIGHT = "night"
    SUN = "sun"
    BACKLIGHT = "backlight"


class Variety(Choice):
    """Apple skin colour: ``RED`` (red over a yellow ground, streaks), ``BICOLOUR`` (a red blush
    and stripes over a yellow-green ground), ``YELLOW`` (golden, some russet), ``GREEN``
    (green to yellow-green among green leaves, pale lenticel spots)."""

    RED = "red"
    BICOLOUR = "bicolour"
    YELLOW = "yellow"
    GREEN = "green"


@dataclass(frozen=True)
class CameraEffects:
    """What the camera adds on top of the scene's light, the same for both views.

    ``white_balance_bgr`` gains per channel; ``vignetting`` the darkening at the image corners
    (0: none, 0.3: corners at 70 %); ``motion_blur_px`` the length of a linear motion blur at
    ``motion_blur_angle_rad`` (0: none); ``jpeg_quality`` 1-100, or None for lossless PNG."""

    white_balance_bgr: tuple[float, float, float] = (1.0, 1.0, 1.0)
    vignetting: float = 0.0
    motion_blur_px: float = 0.0
    motion_blur_angle_rad: float = 0.0
    jpeg_quality: int | None = None


@dataclass(frozen=True, eq=False)
class Apple:
    """A spherical apple.

    ``left_from_apple`` rotates apple-local coordinates (unit sphere; +z toward the calyx,
    -z toward the stem cavity) into the left camera frame; surface texture is a function of
    the apple-local point, so both views see the same skin.
    """

    center_m: np.ndarray          # (3,), left camera frame
    radius_m: float
    left_from_apple: np.ndarray   # (3, 3) rotation
    base_bgr: np.ndarray          # (3,) in [0, 1], the over colour (red for a red apple)
    yellow_amount: float          # 0 = all over colour, 1 = large patches of the ground colour
    streak_amount: float          # strength of the red streaks along meridians
    texture_offset: np.ndarray    # (3,) offset into the scene's noise lattice
    ground_bgr: np.ndarray | None = None   # colour showing through the patches (None: yellow)
    russet_amount: float = 0.0    # brown russet patches, more toward the stem
    spot_amount: float = 0.0      # 0: faint lenticels, 1: pale spots all over

    @property
    def calyx_axis(self) -> np.ndarray:
        """Unit vector, left frame, from the centre toward the calyx."""
        return self.left_from_apple[:, 2].copy()


@dataclass(frozen=True, eq=False)
class Leaf:
    """A planar elliptic leaf: centre, unit normal, unit major axis (the midrib), semi-axes."""

    center_m: np.ndarray
    normal: np.ndarray
    major_axis: np.ndarray
    semi_axes_m: tuple[float, float]
    base_bgr: np.ndarray


@dataclass(frozen=True, eq=False)
class Branch:
    """A capsule (cylinder with round ends) from ``start_m`` to ``end_m``."""

    start_m: np.ndarray
    end_m: np.ndarray
    radius_m: float
    base_bgr: np.ndarray


@dataclass(frozen=True, eq=False)
class StereoScene:
    """A sampled scene: rig, objects, lighting and the seeds that make it reproducible.

    ``seed`` is the integer the scene was sampled from (``None`` when a Generator was given);
    ``texture_seed`` draws the noise lattice the renderer textures with. ``sun_dir`` is a unit
    vector from the scene toward the sun (left frame); ``light_intensity`` scales the direct
    light (sun or flash).
    """

    rig: StereoRig
    apples: tuple[Apple, ...]
    leaves: tuple[Leaf, ...]
    branches: tuple[Branch, ...]
    lighting: Lighting
    sun_dir: np.ndarray
    light_intensity: float
    ambient: float
    read_noise: float             # Gaussian sensor noise, std in 8-bit grey levels
    shot_noise_gain: float        # shot noise variance per grey level
    texture_seed: int
    seed: int | None = None
    variety: Variety = Variety.RED
    camera: CameraEffects = CameraEffects()

    @property
    def image_wh(self) -> tuple[int, int]:
        return self.rig.image_wh


def as_generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    """``rng`` as a Generator (an int or None seeds a new one)."""
    if isinstance(rng, np.random.Generator):
        return rng
    expect(rng is None or (isinstance(rng, (int, np.integer)) and not isinstance(rng, bool)),
           "rng as numpy.random.Generator, int or None", repr(rng))
    return np.random.default_rng(rng)


def check_image_wh(image_wh: object) -> tuple[int, int]:
    ok = (isinstance(image_wh, (tuple, list)) and len(image_wh) == 2
          and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in image_wh)
          and all(v > 0 for v in image_wh))
    expect(ok, "image_wh as two positive integers (width, height)", repr(image_wh))
    return int(image_wh[0]), int(image_wh[1])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (QR of a Gaussian matrix, sign-fixed)."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _frame_with_z(z: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A rotation whose third column is the unit vector ``z`` (random twist about it)."""
    z = _unit(z)
    a = _unit(np.cross(z, _unit(rng.standard_normal(3))))
    return np.column_stack([a, np.cross(z, a), z])


def sample_rig(rng: np.random.Generator, image_wh: tuple[int, int], rectified: bool) -> StereoRig:
    """A stereo rig as the issue describes: fx 1000-1400 px at 1280 px width, baseline
    0.06-0.12 m; either exactly rectified, or distorted with a slightly rotated right camera."""
    w, h = image_wh
    scale = w / REFERENCE_WIDTH_PX
    fx = float(rng.uniform(*FX_RANGE_PX_AT_1280)) * scale
    baseline = float(rng.uniform(*BASELINE_RANGE_M))
    cx = (w - 1) / 2 + float(rng.uniform(-0.02, 0.02)) * w
    cy = (h - 1) / 2 + float(rng.uniform(-0.02, 0.02)) * h
    if rectified:
        return StereoRig.rectified(image_wh, fx, cx, cy, baseline)

    def camera() -> tuple[np.ndarray, np.ndarray]:
        f = fx * float(rng.uniform(0.99, 1.01))
        K = np.array([[f, 0, cx + rng.uniform(-0.01, 0.01) * w],
                      [0, f * float(rng.uniform(0.998, 1.002)), cy + rng.uniform(-0.01, 0.01) * h],
                      [0, 0, 1.0]])
        D = np.array([rng.uniform(*K1_RANGE), rng.uniform(*K2_RANGE),
                      rng.uniform(-P_TANGENTIAL_MAX, P_TANGENTIAL_MAX),
                      rng.uniform(-P_TANGENTIAL_MAX, P_TANGENTIAL_MAX), 0.0])
        return K, D

    K1, D1 = camera()
    K2, D2 = camera()
    angle = float(rng.uniform(0.2, 1.0)) * MAX_RIGHT_ROTATION_RAD
    R, _ = cv2.Rodrigues(_unit(rng.standard_normal(3)) * angle)
    right_in_left = np.array([baseline, rng.uniform(-0.003, 0.003), rng.uniform(-0.003, 0.003)])
    T = -R @ right_in_left
    return StereoRig(image_wh, K1, D1, K2, D2, R, T)


def _pixel_direction(K: np.ndarray, u: float, v: float) -> np.ndarray:
    return _unit(np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0]))


def _skin(rng: np.random.Generator, variety: Variety, red: np.ndarray) -> dict:
    """Colour fields of one :class:`Apple` of ``variety`` (BGR in [0, 1]; ``red`` is the red
    over colour, drawn first). Red draws exactly what it drew before varieties existed, so older
    seeds keep their scenes."""
    if variety is Variety.RED:
        return {"base_bgr": red,
                "yellow_amount": float(rng.choice([0.0, rng.uniform(0.1, 0.6)], p=[0.4, 0.6])),
                "streak_amount": float(rng.uniform(0.0, 0.7))}
    if variety is Variety.BICOLOUR:
        ground = np.array([rng.uniform(0.1, 0.3), rng.uniform(0.55, 0.75), rng.uniform(0.55, 0.85)])
        return {"base_bgr": red, "ground_bgr": ground,
                "yellow_amount": float(rng.uniform(0.5, 0.95)),
                "streak_amount": float(rng.uniform(0.4, 1.0)),
                "spot_amount": float(rng.uniform(0.0, 0.5))}
    if variety is Variety.YELLOW:
        golden = np.array([rng.uniform(0.05, 0.25), rng.uniform(0.55, 0.78), rng.uniform(0.72, 0.95)])
        return {"base_bgr": golden, "ground_bgr": golden * np.array([1.3, 1.0, 0.8]),
                "yellow_amount": float(rng.uniform(0.0, 0.4)), "streak_amount": 0.0,
                "russet_amount": float(rng.uniform(0.0, 0.6)),
                "spot_amount": float(rng.uniform(0.0, 0.6))}
    green = np.array([rng.uniform(0.1, 0.32), rng.uniform(0.45, 0.72), rng.uniform(0.25, 0.55)])
    return {"base_bgr": green, "ground_bgr": green * np.array([1.2, 1.1, 1.35]),
            "yellow_amount": float(rng.uniform(0.0, 0.5)), "streak_amount": 0.0,
            "russet_amount": float(rng.uniform(0.0, 0.3)),
            "spot_amount": float(rng.uniform(0.3, 1.0))}


def _sample_apples(rng: np.random.Generator, rig: StereoRig, n: int,
                   distance_range_m: tuple[float, float],
                   variety: Variety = Variety.RED) -> list[Apple]:
    w, h = rig.image_wh
    mw, mh = IMAGE_MARGIN_FRACTION * w, IMAGE_MARGIN_FRACTION * h
    centers: list[np.ndarray] = []
    radii: list[float] = []
    apples: list[Apple] = []
    for _ in range(200 * max(n, 1)):
        if len(apples) == n:
            break
        r = float(rng.uniform(*APPLE_DIAMETER_RANGE_M)) / 2
        if centers and rng.random() < 0.4:   # grow a cluster: touch or nearly touch a neighbour
            j = int(rng.integers(len(centers)))
            c = centers[j] + _unit(rng.standard_normal(3)) * (radii[j] + r + rng.uniform(0, 0.015))
        else:
            d = _pixel_direction(rig.K1, rng.uniform(-mw, w + mw), rng.uniform(-mh, h + mh))
            c = d * rng.uniform(*distance_range_m)
        dist = float(np.linalg.norm(c))
        if not distance_range_m[0] <= dist <= distance_range_m[1] or c[2] <= r:
            continue
        if any(np.linalg.norm(c - c2) < r + r2 for c2, r2 in zip(centers, radii)):
            continue
        # Calyx mostly facing sideways or toward the camera, stem up-ish (apples hang).
        calyx = _unit(rng.standard_normal(3) + np.array([0.0, 0.8, -0.3]))
        red = np.array([rng.uniform(0.05, 0.2), rng.uniform(0.03, 0.14), rng.uniform(0.55, 0.85)])
        left_from_apple = _frame_with_z(calyx, rng)
        skin = _skin(rng, variety, red)
        apples.append(Apple(center_m=c, radius_m=r, left_from_apple=left_from_apple,
                            texture_offset=rng.uniform(0, 64, 3), **skin))
        centers.append(c)
        radii.append(r)
    return apples


def _leaf_hits_sphere(center, normal, major, semi, c, r) -> bool:
    """Conservative test whether a leaf disc comes within ``r`` of the point ``c``."""
    off = c - center
    dn = abs(float(off @ normal))
    if dn >= r:
        return False
    rr = np.sqrt(r * r - dn * dn)
    minor = np.cross(normal, major)
    s, t = float(off @ major), float(off @ minor)
    return (s / (semi[0] + rr)) ** 2 + (t / (semi[1] + rr)) ** 2 <= 1.0


def _segment_distance(p0: np.ndarray, p1: np.ndarray, c: np.ndarray) -> float:
    d = p1 - p0
    s = np.clip((c - p0) @ d / (d @ d), 0.0, 1.0)
    return float(np.linalg.norm(p0 + s * d - c))


def _green(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(0.05, 0.2), rng.uniform(0.35, 0.6), rng.uniform(0.1, 0.3)])


def _sample_leaves(rng, rig, apples, n, depth_range, near_apples, min_depth) -> list[Leaf]:
    w, h = rig.image_wh
    leaves: list[Leaf] = []
    for _ in range(20 * max(n, 1)):
        if len(leaves) == n:
            break
        a = float(rng.uniform(*LEAF_SEMI_MAJOR_RANGE_M))
        semi = (a, a * float(rng.uniform(*LEAF_ASPECT_RANGE)))
        if near_apples and apples:
            ap = apples[int(rng.integers(len(apples)))]
            center = ap.center_m + _unit(rng.standard_normal(3)) * (ap.radius_m + rng.uniform(0.01, 0.07))
        else:
            d = _pixel_direction(rig.K1, rng.uniform(-0.1 * w, 1.1 * w), rng.uniform(-0.1 * h, 1.1 * h))
            center = d * rng.uniform(*depth_range) / d[2]
        if center[2] - a < min_depth:
            continue
        normal = _unit(rng.standard_normal(3) + np.array([0.0, 0.0, -1.0]))
        major = _unit(np.cross(normal, _unit(rng.standard_normal(3))))
        if any(_leaf_hits_sphere(center, normal, major, semi, ap.center_m, ap.radius_m + 0.002)
               for ap in apples):
            continue
        leaves.append(Leaf(center, normal, major, semi, _green(rng)))
    return leaves


def _sample_branches(rng, rig, apples, n, depth_range, min_depth) -> list[Branch]:
    w, h = rig.image_wh
    branches: list[Branch] = []
    for _ in range(30 * max(n, 1)):
        if len(branches) == n:
            break
        radius = float(rng.uniform(*BRANCH_RADIUS_RANGE_M))
        d = _pixel_direction(rig.K1, rng.uniform(0, w), rng.uniform(0, h))
        mid = d * rng.uniform(*depth_range) / d[2]
        axis = _unit(rng.standard_normal(3) * np.array([1.0, 0.6, 0.3]))
        half = float(rng.uniform(0.2, 0.6))
        p0, p1 = mid - half * axis, mid + half * axis
        if min(p0[2], p1[2]) - radius < min_depth:
            continue
        if any(_segment_distance(p0, p1, ap.center_m) < ap.radius_m + radius + 0.002 for ap in apples):
            continue
        grey = rng.uniform(0.2, 0.4)
        # Brown-grey bark, saturation kept under ~25 % so a red-hue segmenter ignores it.
        bgr = grey * np.array([0.85, 0.95, 1.05]) * rng.uniform(0.97, 1.03, 3)
        branches.append(Branch(p0, p1, radius, bgr))
    return branches


def sample_stereo_scene(
    rng: np.random.Generator | int | None,
    *,
    image_wh: tuple[int, int] = (1280, 960),
    n_apples: int | None = None,
    lighting: Lighting | str | None = None,
    rectified: bool | None = None,
    distance_range_m: tuple[float, float] = (0.5, 1.5),
    occluders: bool = True,
    n_leaves: int | None = None,
    n_branches: int | None = None,
    variety: Variety | str | None = None,
    camera_effects: bool = False,
) -> StereoScene:
    """Sample a stereo orchard scene.

    Parameters
    ----------
    rng : numpy.random.Generator, int or None
    image_wh : (width, height) in pixels of both views.
    n_apples : number of apples (default: 3 to 12); fewer may be placed when the distance
        range is too tight to fit them without interpenetration.
    lighting : ``"day"``, ``"overcast"``, ``"night"``, ``"sun"``, ``"backlight"`` or a
        :class:`Lighting` (default random among the first three).
    rectified : True for an exactly rectified rig without distortion, False for a distorted,
        slightly rotated one (default: either, with probability 1/2).
    distance_range_m : (near, far), Euclidean distance in metres of apple centres from the left
        camera's centre.
    occluders : False puts every leaf and branch behind all apples (nothing occludes an apple
        but another apple).
    n_leaves, n_branches : leaf and branch counts (default random).
    variety : ``"red"``, ``"bicolour"``, ``"yellow"``, ``"green"`` or a :class:`Variety`, the
        skin of every apple in the scene (default red: a row of an orchard is one variety).
    camera_effects : True draws white balance, vignetting, motion blur and JPEG compression
        (:class:`CameraEffects`); False leaves the images as the sensor saw them.

    Returns
    -------
    StereoScene

    >>> scene = sample_stereo_scene(0, image_wh=(320, 240), n_apples=2, lighting="day")
    >>> len(scene.apples), scene.lighting.value
    (2, 'day')
    """
    seed = int(rng) if isinstance(rng, (int, np.integer)) else None
    rng = as_generator(rng)
    image_wh = check_image_wh(image_wh)
    for name, value in (("n_apples", n_apples), ("n_leaves", n_leaves), ("n_branches", n_branches)):
        expect(value is None or (isinstance(value, (int, np.integer)) and not isinstance(value, bool)
                                 and value >= 0), f"{name} as an integer >= 0 or None", repr(value))
    expect(rectified is None or isinstance(rectified, (bool, np.bool_)), "rectified as bool or None",
           repr(rectified))
    try:
        near, far = (float(v) for v in distance_range_m)
    except (TypeError, ValueError):
        raise InputError(f"expected distance_range_m as (near, far) in metres, got {distance_range_m!r}") from None
    expect(0.1 <= near <= far and np.isfinite(far),
           "distance_range_m (near, far) with 0.1 <= near <= far, finite", repr(distance_range_m))
    variety = Variety.parse(variety, "variety") if variety is not None else Variety.RED
    expect(isinstance(camera_effects, (bool, np.bool_)), "camera_effects as bool",
           repr(camera_effects))
    light = Lighting.parse(lighting, "lighting") if lighting is not None else \
        list(Lighting)[int(rng.choice(3, p=[0.5, 0.3, 0.2]))]
    if rectified is None:
        rectified = bool(rng.random() < 0.5)
    rig = sample_rig(rng, image_wh, bool(rectified))
    if n_apples is None:
        n_apples = int(rng.integers(DEFAULT_APPLE_COUNT_RANGE[0], DEFAULT_APPLE_COUNT_RANGE[1] + 1))
    apples = _sample_apples(rng, rig, int(n_apples), (near, far), variety)
    if n_leaves is None:
        n_leaves = int(rng.integers(10, 40))
    if n_branches is None:
        n_branches = int(rng.integers(1, 4))
    leaves: list[Leaf] = []
    branches: list[Branch] = []
    behind = max([np.linalg.norm(a.center_m) + a.radius_m for a in apples], default=far) + 0.05
    if occluders:
        n_front = n_leaves // 3
        n_among = n_leaves // 3
        leaves += _sample_leaves(rng, rig, apples, n_front, (MIN_OCCLUDER_DEPTH_M + 0.05, near),
                                 False, MIN_OCCLUDER_DEPTH_M)
        leaves += _sample_leaves(rng, rig, apples, n_among, (near, far), True, MIN_OCCLUDER_DEPTH_M)
        leaves += _sample_leaves(rng, rig, apples, n_leaves - n_front - n_among, (near, far + 0.5),
                                 False, MIN_OCCLUDER_DEPTH_M)
        branches += _sample_branches(rng, rig, apples, n_branches, (near, far + 0.5), MIN_OCCLUDER_DEPTH_M)
    else:
        leaves += _sample_leaves(rng, rig, [], n_leaves, (behind + 0.1, behind + 1.0), False, behind)
        branches += _sample_branches(rng, rig, [], n_branches, (behind + 0.1, behind + 1.0), behind)
    sun = _unit(np.array([rng.uniform(-0.8, 0.8), rng.uniform(-1.0, -0.3), rng.uniform(-0.6, 0.4)]))
    # The three older modes keep their draws (and so their seeds' scenes); the new ones draw on.
    old = light if light in (Lighting.DAY, Lighting.OVERCAST, Lighting.NIGHT) else Lighting.DAY
    intensity = {Lighting.DAY: rng.uniform(0.8, 1.1), Lighting.OVERCAST: rng.uniform(0.3, 0.45),
                 Lighting.NIGHT: rng.uniform(0.5, 0.8)}[old]
    ambient = {Lighting.DAY: rng.uniform(0.25, 0.4), Lighting.OVERCAST: rng.uniform(0.55, 0.75),
               Lighting.NIGHT: rng.uniform(0.01, 0.03)}[old]
    read_noise = float(rng.uniform(1.0, 3.0) * (2.0 if light is Lighting.NIGHT else 1.0))
    shot_noise_gain = float(rng.uniform(0.02, 0.08))
    texture_seed = int(rng.integers(2**31))
    if light is Lighting.SUN:
        intensity, ambient = rng.uniform(1.0, 1.3), rng.uniform(0.18, 0.3)
    elif light is Lighting.BACKLIGHT:
        # The sun behind the tree (+z is away from the camera), low to high in the sky.
        sun = _unit(np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.8, -0.1), rng.uniform(0.5, 1.0)]))
        intensity, ambient = rng.uniform(0.9, 1.2), rng.uniform(0.15, 0.3)
    camera = _sample_camera_effects(rng) if camera_effects else CameraEffects()
    return StereoScene(
        rig=rig, apples=tuple(apples), leaves=tuple(leaves), branches=tuple(branches),
        lighting=light, sun_dir=sun, light_intensity=float(intensity), ambient=float(ambient),
        read_noise=read_noise, shot_noise_gain=shot_noise_gain, texture_seed=texture_seed,
        seed=seed, variety=variety, camera=camera)


def _sample_camera_effects(rng: np.random.Generator) -> CameraEffects:
    """White balance off by up to about +-20 % per channel, vignetting up to 35 %, motion blur
    up to 5 px in half the scenes, JPEG at quality 60-95 in half (the compression of the
    phones and web cameras that take most orchard photos)."""
    wb = rng.uniform(0.8, 1.2, 3)
    wb = wb / wb[1]
    blur = float(rng.uniform(1.0, 5.0)) if rng.random() < 0.5 else 0.0
    return CameraEffects(white_balance_bgr=tuple(float(v) for v in wb),
                         vignetting=float(rng.uniform(0.0, 0.35)), motion_blur_px=blur,
                         motion_blur_angle_rad=float(rng.uniform(0, np.pi)),
                         jpeg_quality=int(rng.integers(60, 96)) if rng.random() < 0.5 else None)
