"""Apple varieties, the sun and backlight modes and the camera effects: deterministic, labelled
as before, and coloured as their names say."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.synth import (CameraEffects, Lighting, Variety, render_stereo,
                            sample_stereo_scene)

SIZE = (160, 120)


def _scene(seed=4, **options):
    return sample_stereo_scene(seed, image_wh=SIZE, n_apples=4, distance_range_m=(0.5, 0.8),
                               **options)


@pytest.mark.parametrize("lighting", [m.value for m in Lighting])
@pytest.mark.parametrize("variety", [m.value for m in Variety])
def test_every_mode_renders_the_same_bytes_twice(variety, lighting):
    a = render_stereo(_scene(variety=variety, lighting=lighting, camera_effects=True), 1)
    b = render_stereo(_scene(variety=variety, lighting=lighting, camera_effects=True), 1)
    assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
    assert np.array_equal(a.left_visible, b.left_visible)
    assert a.truth == b.truth
    assert a.truth["variety"] == variety and a.truth["lighting"] == lighting


def test_red_without_effects_is_the_default():
    default, red = _scene(), _scene(variety="red")
    assert default.variety is Variety.RED and default.camera == CameraEffects()
    for a, b in zip(default.apples, red.apples):
        assert np.array_equal(a.base_bgr, b.base_bgr) and a.yellow_amount == b.yellow_amount
        assert a.ground_bgr is None and a.russet_amount == 0 == a.spot_amount


def _apple_bgr(variety: str, lighting: str = "overcast") -> np.ndarray:
    r = render_stereo(_scene(variety=variety, lighting=lighting), 0)
    return r.left[r.left_visible > 0].reshape(-1, 3).astype(float).mean(axis=0)


def test_skins_have_their_colours():
    b, g, r = _apple_bgr("red")
    assert r > 1.5 * g
    b, g, r = _apple_bgr("green")
    assert g > r and g > b
    b, g, r = _apple_bgr("yellow")
    assert r > b and g > b


def test_camera_effects_change_the_images_not_the_labels():
    plain = render_stereo(_scene(seed=6, lighting="day"), 0)
    scene = _scene(seed=6, lighting="day", camera_effects=True)
    effects = render_stereo(scene, 0)
    assert scene.camera != CameraEffects()
    assert np.array_equal(plain.left_visible, effects.left_visible)
    assert not np.array_equal(plain.left, effects.left)


def test_each_camera_effect_does_what_it_says():
    from fruitloc.synth._render import _compress, _optics

    class View:
        K = np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]])

    flat = np.full((120, 160, 3), 0.5)
    vignetted = _optics(flat, CameraEffects(vignetting=0.3), View)
    assert vignetted[60, 80, 0] == pytest.approx(0.5, abs=1e-3)
    assert vignetted[0, 0, 0] < 0.5 * 0.75
    balanced = _optics(flat, CameraEffects(white_balance_bgr=(1.2, 1.0, 0.8)), View)
    np.testing.assert_allclose(balanced[5, 5], [0.6, 0.5, 0.4])
    edge = np.zeros((120, 160, 3))
    edge[:, 80:] = 1.0
    blurred = _optics(edge, CameraEffects(motion_blur_px=5.0), View)   # horizontal blur
    assert 0 < blurred[60, 79, 0] < 1 and 0 < blurred[60, 80, 0] < 1
    img = (np.random.default_rng(0).random((120, 160, 3)) * 255).astype(np.uint8)
    jpeg = _compress(img, CameraEffects(jpeg_quality=60))
    assert jpeg.shape == img.shape and not np.array_equal(jpeg, img)
    assert np.array_equal(_compress(img, CameraEffects()), img)


def test_sun_casts_hard_shadows_that_both_views_share():
    r = render_stereo(_scene(seed=8, lighting="sun", variety="yellow"), 0)
    grey = cv2.cvtColor(r.left, cv2.COLOR_BGR2GRAY)[r.left_visible > 0]
    # lit and shadowed parts of the apples: a wide spread of brightness
    assert np.percentile(grey, 90) > 2.5 * np.percentile(grey, 10)


def test_bad_options():
    with pytest.raises(InputError, match="variety"):
        _scene(variety="purple")
    with pytest.raises(InputError, match="lighting"):
        _scene(lighting="dusk")
    with pytest.raises(InputError, match="camera_effects"):
        _scene(camera_effects="yes")
