"""Tests of fruitloc.synth._scene: sampling ranges, forced options, errors."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.synth import Lighting, sample_stereo_scene


def test_sampled_ranges():
    for seed in range(6):
        scene = sample_stereo_scene(seed, image_wh=(1280, 960))
        rig = scene.rig
        assert 1000 <= rig.K1[0, 0] <= 1400 * 1.01
        assert 0.06 <= rig.baseline_m <= 0.121
        assert scene.seed == seed
        for apple in scene.apples:
            assert 0.03 <= apple.radius_m <= 0.045
            assert 0.5 <= np.linalg.norm(apple.center_m) <= 1.5
            assert np.isclose(np.linalg.norm(apple.calyx_axis), 1)
        for i, a in enumerate(scene.apples):       # no two apples interpenetrate
            for b in scene.apples[i + 1:]:
                assert np.linalg.norm(a.center_m - b.center_m) >= a.radius_m + b.radius_m


def test_forced_options():
    scene = sample_stereo_scene(np.random.default_rng(1), image_wh=(320, 240), n_apples=4,
                                lighting="night", rectified=False, distance_range_m=(0.6, 0.8),
                                occluders=False)
    assert len(scene.apples) == 4 and scene.lighting is Lighting.NIGHT and scene.seed is None
    assert not scene.rig.is_rectified
    assert all(0.6 <= np.linalg.norm(a.center_m) <= 0.8 for a in scene.apples)
    far = max(np.linalg.norm(a.center_m) + a.radius_m for a in scene.apples)
    assert all(lf.center_m[2] - lf.semi_axes_m[0] >= far for lf in scene.leaves)
    assert all(min(b.start_m[2], b.end_m[2]) - b.radius_m >= far for b in scene.branches)
    assert sample_stereo_scene(2, image_wh=(320, 240), rectified=True).rig.is_rectified


def test_both_rig_kinds_occur():
    kinds = {sample_stereo_scene(s, image_wh=(64, 48)).rig.is_rectified for s in range(12)}
    assert kinds == {True, False}


def test_same_seed_same_scene():
    a, b = sample_stereo_scene(9), sample_stereo_scene(9)
    assert np.array_equal(a.rig.K1, b.rig.K1)
    assert [x.center_m.tolist() for x in a.apples] == [x.center_m.tolist() for x in b.apples]


@pytest.mark.parametrize("kwargs, message", [
    ({"image_wh": (0, 10)}, "expected image_wh"),
    ({"image_wh": (10.5, 10)}, "expected image_wh"),
    ({"n_apples": -1}, "expected n_apples"),
    ({"lighting": "dusk"}, "expected lighting"),
    ({"rectified": "yes"}, "expected rectified"),
    ({"distance_range_m": (2.0, 1.0)}, "expected distance_range_m"),
    ({"distance_range_m": "far"}, "expected distance_range_m"),
])
def test_bad_input(kwargs, message):
    with pytest.raises(InputError, match=message):
        sample_stereo_scene(0, **kwargs)


def test_bad_rng():
    with pytest.raises(InputError, match="expected rng"):
        sample_stereo_scene("seed")
