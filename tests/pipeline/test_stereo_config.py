"""StereoConfig's matching switches reach match_apples (the passes themselves are tested in
tests/stereo/test_match.py)."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.camera import StereoRig
from fruitloc.pipeline import StereoConfig, StereoLocator
from fruitloc.pipeline import _stereo
from fruitloc.types import Instances


@pytest.mark.parametrize("on", [True, False])
def test_mask_overlap_reaches_the_matching(monkeypatch, on):
    seen = {}
    real = _stereo.match_apples

    def spy(*args, **kwargs):
        seen.update(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(_stereo, "match_apples", spy)
    K = np.array([[300.0, 0, 160], [0, 300, 120], [0, 0, 1]])
    rig = StereoRig((320, 240), K, np.zeros(5), K, np.zeros(5), np.eye(3), [-0.06, 0, 0])
    mask = np.zeros((1, 240, 320), bool)
    mask[0, 100:140, 150:190] = True
    locator = StereoLocator(rig, StereoConfig(mask_overlap=on, parallel_views=False),
                            segmenter=lambda image: Instances.from_masks(mask))
    image = np.full((240, 320, 3), 90, np.uint8)
    locator.locate(image, image)
    assert seen["mask_overlap"] is on
    assert StereoConfig().mask_overlap is True
