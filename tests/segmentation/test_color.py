"""Known answers for the per-pixel colour rules (paper 001 s2.3) and their input checks."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.segmentation import (
    chromatic_mask,
    hsv_window_mask,
    hue_mask,
    otsu_a_mask,
    otsu_r_mask,
    otsu_threshold,
)

RULES = [hue_mask, otsu_r_mask, otsu_a_mask, chromatic_mask, hsv_window_mask]


def row(*bgr: tuple[int, int, int]) -> np.ndarray:
    """A 1 x N BGR uint8 image of the given pixels."""
    return np.array([bgr], np.uint8)


# Pixels (B, G, R) at full saturation and value whose OpenCV hue is exactly the key.
HUE_PIXELS = {0: (0, 0, 255), 10: (0, 85, 255), 20: (0, 170, 255), 21: (0, 179, 255),
              30: (0, 255, 255), 60: (0, 255, 0), 159: (179, 0, 255), 160: (170, 0, 255),
              170: (85, 0, 255), 179: (5, 0, 255)}


def test_hue_pixels_have_the_stated_hue():
    image = row(*HUE_PIXELS.values())
    assert cv2.cvtColor(image, cv2.COLOR_BGR2HSV)[0, :, 0].tolist() == list(HUE_PIXELS)


def test_hue_mask_paper_ranges_known_answers():
    got = dict(zip(HUE_PIXELS, hue_mask(row(*HUE_PIXELS.values()))[0].tolist()))
    assert got == {0: True, 10: True, 20: True, 21: False, 30: False, 60: False,
                   159: False, 160: True, 170: True, 179: True}


def test_hue_mask_takes_grey_as_apple_as_the_paper_states():
    # OpenCV gives grey hue 0, inside [0, 20]: the paper's rule (not fixed here) keeps it.
    assert hue_mask(row((128, 128, 128)))[0].tolist() == [True]


def test_hue_mask_custom_ranges():
    assert hue_mask(row(HUE_PIXELS[30]), hue_ranges=((25, 35),))[0].tolist() == [True]


def test_otsu_threshold_two_level_image_lies_between_levels():
    channel = np.array([[50] * 6 + [200] * 4], np.uint8)
    assert 50 <= otsu_threshold(channel) < 200


def test_otsu_on_constant_channel_takes_nothing():
    image = np.full((3, 3, 3), 90, np.uint8)
    assert otsu_threshold(image[..., 2]) == 90
    assert not otsu_r_mask(image).any() and not otsu_a_mask(image).any()


def test_otsu_r_mask_two_level_image():
    image = np.zeros((4, 8, 3), np.uint8)
    image[..., 2] = 50
    image[:, 5:, 2] = 200
    expected = np.zeros((4, 8), bool)
    expected[:, 5:] = True
    np.testing.assert_array_equal(otsu_r_mask(image), expected)


def test_otsu_a_mask_red_on_green():
    image = np.zeros((6, 6, 3), np.uint8)
    image[:] = (40, 160, 40)  # green: low a
    image[1:3, 2:5] = (40, 40, 200)  # red: high a
    expected = np.zeros((6, 6), bool)
    expected[1:3, 2:5] = True
    np.testing.assert_array_equal(otsu_a_mask(image), expected)


@pytest.mark.parametrize(("bgr", "inside"), [
    ((60, 40, 200), True),    # R-G = 160, R-B = 140: ratio 1.14 > 1
    ((40, 60, 200), False),   # R-G = 140, R-B = 160: ratio 0.875
    ((100, 50, 150), True),   # ratio 100 / 50 = 2
    ((50, 50, 100), False),   # ratio 50 / 50 = 1, not > 1
    ((200, 40, 200), True),   # R == B, R > G: ratio taken as +inf
    ((100, 100, 100), False),  # R == B == G: Eq. 2 fails
    ((80, 100, 80), False),   # R == B, R < G
    ((50, 100, 80), False),   # R - G = -20 < 0
    ((250, 40, 200), False),  # R - B = -50: ratio 160 / -50 < 0
])
def test_chromatic_mask_worked_cases(bgr, inside):
    assert chromatic_mask(row(bgr))[0].tolist() == [inside]


def test_chromatic_mask_thresholds_are_parameters():
    pixel = row((100, 50, 150))  # R-G = 100, ratio 2
    assert chromatic_mask(pixel, min_ratio=1.9)[0, 0]
    assert not chromatic_mask(pixel, min_ratio=2.5)[0, 0]
    assert chromatic_mask(pixel, min_difference=99)[0, 0]
    assert not chromatic_mask(pixel, min_difference=100)[0, 0]


def test_chromatic_mask_no_overflow_on_extremes():
    assert chromatic_mask(row((255, 0, 255), (0, 255, 0)))[0].tolist() == [True, False]


def test_hsv_window_mask_known_answers():
    # red, grey, yellow, dark red
    image = row((30, 30, 200), (150, 150, 160), (0, 255, 255), (5, 5, 15))
    assert hsv_window_mask(image, rim_px=0)[0].tolist() == [True, False, False, False]
    assert hsv_window_mask(image[:, 3:], value_min=0)[0].tolist() == [True]


def test_dark_rim_is_kept_only_next_to_bright_apple():
    # bright red, then dark red (V 15, under the floor 20) at 1..9 px from it, then very dark
    dark, very_dark = (5, 5, 15), (1, 1, 6)
    image = row((30, 30, 200), *[dark] * 9, very_dark)
    mask = hsv_window_mask(image, rim_value_min=8, rim_px=4)[0].tolist()
    assert mask == [True] * 5 + [False] * 6
    assert hsv_window_mask(row(dark, dark))[0].tolist() == [False, False]   # no bright seed
    with pytest.raises(InputError, match="rim_px"):
        hsv_window_mask(image, rim_px=-1)


@pytest.mark.parametrize("rule", RULES)
def test_rules_return_bool_mask_of_image_shape(rule):
    image = np.random.default_rng(0).integers(0, 256, (7, 9, 3), dtype=np.uint8)
    mask = rule(image)
    assert mask.shape == (7, 9) and mask.dtype == bool


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("bad", [
    np.zeros((4, 4, 3), np.float32),
    np.zeros((4, 4), np.uint8),
    np.zeros((4, 4, 4), np.uint8),
    np.zeros((4, 4, 1), np.uint8),
    np.zeros((0, 4, 3), np.uint8),
    [[[0, 0, 255]]],
], ids=["float32", "2d", "4ch", "1ch", "empty", "list"])
def test_rules_reject_bad_images(rule, bad):
    with pytest.raises(InputError, match="expected"):
        rule(bad)
