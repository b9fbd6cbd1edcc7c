"""Per-pixel colour rules for red apples: paper 001 section 2.3, and a tuned HSV window.

Every rule maps a BGR ``uint8`` image of shape (H, W, 3) (as OpenCV reads it) to a ``bool``
mask of shape (H, W), True where a pixel is taken for apple. The four rules of paper 001
(section 2.3, compared in its section 3.2) are implemented exactly as the paper states them,
with the paper's thresholds as keyword defaults:

- :func:`hue_mask`: fixed threshold on the OpenCV 8-bit hue, apple where H in [0, 20] or
  [160, 179];
- :func:`otsu_r_mask`: Otsu threshold (paper Eq. 1) on the R channel, apple above it;
- :func:`otsu_a_mask`: Otsu threshold on the a channel of CIE Lab, apple above it;
- :func:`chromatic_mask`: chromatic aberration ``R - G > 0`` (Eq. 2) and chromatic aberration
  ratio ``(R - G) / (R - B) > 1`` (Eq. 3).

:func:`hsv_window_mask` is fruitloc's default rule: a hue window like the paper's, plus floors
on saturation and value, with thresholds tuned on applebbch81 ``train.txt`` (see
``bench/segmentation.py``).
"""

from __future__ import annotations

import cv2
import numpy as np

from fruitloc.errors import expect

# Paper 001 s2.3: "pixels between [160, 179] or [0, 20] in the H channel are red".
PAPER_HUE_RANGES: tuple[tuple[int, int], ...] = ((0, 20), (160, 179))
# Paper 001 Eq. 2 (R - G > 0) and Eq. 3 ((R - G) / (R - B) > 1).
PAPER_MIN_RG_DIFFERENCE: float = 0.0
PAPER_MIN_RG_RB_RATIO: float = 1.0

# Default rule (hsv_window_mask): tuned on applebbch81 train by bench/segmentation.py
# (docs/tuning.md).
TUNED_HUE_LOW_MAX: int = 10
TUNED_HUE_HIGH_MIN: int = 150
TUNED_SATURATION_MIN: int = 40
TUNED_VALUE_MIN: int = 20
# The dark rim (hsv_window_mask): below the value floor, pixels of the same hue and saturation
# are kept within this many pixels of the mask. Chosen on the stereo development set's night
# scenes, not on applebbch81, whose daylight boxes it leaves unchanged (docs/tuning.md).
TUNED_RIM_VALUE_MIN: int = 8
TUNED_RIM_PX: int = 4


def check_image_bgr(image_bgr: object) -> np.ndarray:
    """Validate a BGR image: ``uint8`` ndarray of shape (H, W, 3) with H, W >= 1.

    Raises
    ------
    InputError
        With an "expected X, got Y" message when the image is anything else.
    """
    expect(isinstance(image_bgr, np.ndarray), "an image as a numpy array",
           type(image_bgr).__name__)
    assert isinstance(image_bgr, np.ndarray)
    expect(image_bgr.ndim == 3 and image_bgr.shape[2] == 3,
           "a BGR image of shape (H, W, 3)", f"shape {image_bgr.shape}")
    expect(image_bgr.dtype == np.uint8, "a uint8 image", f"dtype {image_bgr.dtype}")
    expect(image_bgr.shape[0] >= 1 and image_bgr.shape[1] >= 1, "a non-empty image",
           f"shape {image_bgr.shape}")
    return image_bgr


def _hue_in_ranges(hue: np.ndarray, ranges: tuple[tuple[int, int], ...]) -> np.ndarray:
    mask = np.zeros(hue.shape, bool)
    for low, high in ranges:
        mask |= (hue >= low) & (hue <= high)
    return mask


def hue_mask(image_bgr: np.ndarray, *,
             hue_ranges: tuple[tuple[int, int], ...] = PAPER_HUE_RANGES) -> np.ndarray:
    """Fixed threshold on hue (paper 001 s2.3): apple where H lies in any of ``hue_ranges``.

    Parameters
    ----------
    image_bgr : ndarray of shape (H, W, 3), uint8, BGR
    hue_ranges : tuple of (low, high), inclusive, OpenCV 8-bit hue (0..179)
        Paper default ``((0, 20), (160, 179))``. Grey pixels have hue 0 in OpenCV, so this
        rule, as the paper states it, takes them for apple too.

    Returns
    -------
    ndarray of shape (H, W), bool

    >>> px = np.array([[[0, 0, 255]]], np.uint8)  # pure red, H = 0
    >>> hue_mask(px).tolist()
    [[True]]
    """
    check_image_bgr(image_bgr)
    hue = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)[..., 0]
    return _hue_in_ranges(hue, hue_ranges)


def otsu_threshold(channel: np.ndarray) -> float:
    """Otsu's threshold (paper 001 Eq. 1) of a ``uint8`` channel: pixels ``> t`` are one class.

    Uses OpenCV's implementation (``cv2.THRESH_OTSU``), which maximises the between-class
    variance ``g = w0 * w1 * (u0 - u1)^2``. A constant channel has no two classes (OpenCV
    would return 0 and put every nonzero pixel above it); its value is returned instead, so
    no pixel lies above the threshold.

    >>> otsu_threshold(np.array([[50, 50, 50, 200, 200]], np.uint8))
    50.0
    """
    if channel.min() == channel.max():
        return float(channel.max())
    threshold, _ = cv2.threshold(np.ascontiguousarray(channel), 0, 255,
                                 cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    return float(threshold)


def otsu_r_mask(image_bgr: np.ndarray) -> np.ndarray:
    """Otsu threshold on the R channel (paper 001 s2.3): apple where R > Otsu(R).

    Returns
    -------
    ndarray of shape (H, W), bool
    """
    check_image_bgr(image_bgr)
    red = image_bgr[..., 2]
    return red > otsu_threshold(red)


def otsu_a_mask(image_bgr: np.ndarray) -> np.ndarray:
    """Otsu threshold on Lab's a channel (paper 001 s2.3): apple where a > Otsu(a).

    The a channel runs from green (low) to red (high); OpenCV's 8-bit Lab stores it offset
    by 128.

    Returns
    -------
    ndarray of shape (H, W), bool
    """
    check_image_bgr(image_bgr)
    a = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2Lab)[..., 1]
    return a > otsu_threshold(a)


def chromatic_mask(image_bgr: np.ndarray, *,
                   min_difference: float = PAPER_MIN_RG_DIFFERENCE,
                   min_ratio: float = PAPER_MIN_RG_RB_RATIO) -> np.ndarray:
    """Chromatic aberration and its ratio (paper 001 Eqs. 2, 3).

    Apple where ``R - G > min_difference`` and ``(R - G) / (R - B) > min_ratio``.

    The ratio is never computed by division. Where ``R - B > 0`` the test is
    ``R - G > min_ratio * (R - B)``; where ``R - B < 0`` dividing flips it to
    ``R - G < min_ratio * (R - B)``; where ``R == B`` the ratio is taken as its limit
    ``sign(R - G) * inf``, so the pixel passes exactly when ``R > G`` (with the paper's
    defaults Eq. 2 then decides). With the paper's values the two equations amount to
    ``R > G``, ``R >= B`` and ``B > G``.

    Parameters
    ----------
    image_bgr : ndarray of shape (H, W, 3), uint8, BGR
    min_difference : float, default 0 (paper Eq. 2)
    min_ratio : float, default 1 (paper Eq. 3)

    Returns
    -------
    ndarray of shape (H, W), bool

    >>> px = np.array([[[60, 40, 200], [40, 60, 200], [200, 40, 200]]], np.uint8)
    >>> chromatic_mask(px).tolist()  # (B, G, R): ratio 160/140, 140/160, 160/0
    [[True, False, True]]
    """
    check_image_bgr(image_bgr)
    bgr = image_bgr.astype(np.int16)
    rg = bgr[..., 2] - bgr[..., 1]
    rb = bgr[..., 2] - bgr[..., 0]
    scaled = min_ratio * rb
    ratio_ok = np.where(rb > 0, rg > scaled, np.where(rb < 0, rg < scaled, rg > 0))
    return (rg > min_difference) & ratio_ok


def hsv_window_mask(image_bgr: np.ndarray, *,
                    hue_low_max: int = TUNED_HUE_LOW_MAX,
                    hue_high_min: int = TUNED_HUE_HIGH_MIN,
                    saturation_min: int = TUNED_SATURATION_MIN,
                    value_min: int = TUNED_VALUE_MIN,
                    rim_value_min: int = TUNED_RIM_VALUE_MIN,
                    rim_px: int = TUNED_RIM_PX) -> np.ndarray:
    """fruitloc's default rule: a red hue window with saturation and value floors.

    Apple where ``(H <= hue_low_max or H >= hue_high_min)`` and ``S >= saturation_min`` and
    ``V >= value_min`` (OpenCV 8-bit HSV: H in 0..179, S and V in 0..255). The hue window
    follows paper 001 s2.3; the saturation floor rejects grey and brown bark (whose hue
    also reads red) and the value floor rejects deep shadow. Defaults were tuned on
    applebbch81 ``train.txt`` for box F1 at IoU 0.5 (see ``bench/segmentation.py``).

    The dark rim: a pixel in the hue and saturation window with ``rim_value_min <= V <
    value_min`` is apple too when one above the floor lies within ``rim_px`` pixels of it (a
    hysteresis threshold). Lit by a flash, an apple's limb faces away from the light and is
    darker than its middle; without the rim the outline shrinks, and unevenly in the two views
    of a stereo pair (the flash sits nearer one camera), which biases the depth. ``rim_px`` 0
    turns it off.

    Returns
    -------
    ndarray of shape (H, W), bool

    >>> px = np.array([[[30, 30, 200], [150, 150, 160]]], np.uint8)  # red, grey
    >>> hsv_window_mask(px).tolist()
    [[True, False]]
    """
    check_image_bgr(image_bgr)
    expect(rim_px >= 0, "rim_px >= 0", rim_px)
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    floor = min(rim_value_min, value_min) if rim_px else value_min
    # Two boxes in HSV (cv2.inRange, inclusive bounds): the low and the high red hues.
    low = cv2.inRange(hsv, (0, saturation_min, floor), (hue_low_max, 255, 255))
    high = cv2.inRange(hsv, (hue_high_min, saturation_min, floor), (255, 255, 255))
    mask = cv2.bitwise_or(low, high)
    if rim_px:
        _, bright = cv2.threshold(cv2.extractChannel(hsv, 2), value_min - 1, 255,
                                  cv2.THRESH_BINARY)
        # a disc: a square, though faster, grows the corners and costs precision (docs/tuning.md)
        near = cv2.dilate(cv2.bitwise_and(mask, bright), cv2.getStructuringElement(
            cv2.MORPH_ELLIPSE, (2 * rim_px + 1, 2 * rim_px + 1)))
        mask = cv2.bitwise_and(mask, near)
    return mask > 0
