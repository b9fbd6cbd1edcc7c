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


def _disc_pair(disparity_px: float = 20.0, radius_px: float = 10.0):
    """A rig and a pair with one red disc on green (the right one ``disparity_px`` to the left):
    an apple of diameter 2 Z r / f = 60 mm at Z = f B / d = 0.9 m."""
    K = np.array([[300.0, 0, 160], [0, 300, 120], [0, 0, 1]])
    rig = StereoRig((320, 240), K, np.zeros(5), K, np.zeros(5), np.eye(3), [-0.06, 0, 0])
    v, u = np.mgrid[0:240, 0:320]
    images = []
    for cx in (170.0, 170.0 - disparity_px):
        image = np.empty((240, 320, 3), np.uint8)
        image[:] = (40, 120, 40)
        image[(u - cx) ** 2 + (v - 120) ** 2 <= radius_px ** 2] = (30, 30, 200)
        images.append(image)
    return rig, images


def _red(image):
    return Instances.from_masks((image[:, :, 2] > 150)[None])


@pytest.mark.parametrize("points, range_m, kept", [
    ("sphere", None, True),
    ("sphere", (0.05, 0.07), True),
    ("sphere", (0.07, 0.10), False),     # a 60 mm apple is smaller than the orchard's
    ("sphere", (0.03, 0.05), False),     # larger
    ("four", (0.07, 0.10), True),        # the points' width only shrinks: no smallest for them
])
def test_diameter_range_drops_apples_of_another_size(points, range_m, kept):
    rig, (left, right) = _disc_pair()
    config = StereoConfig(points=points, diameter_range_m=range_m, parallel_views=False)
    result = StereoLocator(rig, config, segmenter=_red).locate(left, right)
    if range_m is None:
        assert len(result.fruits) == 1
        assert result.fruits[0].diameter_m == pytest.approx(0.06, abs=0.008)
    assert (len(result.fruits) == 1) is kept
    assert result.rejected["off_size"] == (0 if kept else 1)
    assert result.off_size == (() if kept else (0,))


@pytest.mark.parametrize("range_m", [(0.09, 0.06), (0.0, 0.1), (0.05,), (0.05, 0.9), "55,95"])
def test_diameter_range_refuses_what_is_not_a_range_in_metres(range_m):
    from fruitloc.errors import InputError

    with pytest.raises(InputError, match="diameter_range_m"):
        StereoConfig(diameter_range_m=range_m)


def test_diameter_range_from_json_is_a_tuple_of_floats():
    assert StereoConfig(diameter_range_m=[0.055, 0.095]).diameter_range_m == (0.055, 0.095)
    assert StereoConfig(diameter_range_m=(1 / 20, 0.1)).diameter_range_m == (0.05, 0.1)


def test_diameter_mm_flag_reaches_the_config(capsys):
    from fruitloc.cli import build_parser
    from fruitloc.cli._common import stereo_config

    args = build_parser().parse_args(["locate", "--left", "l.png", "--right", "r.png",
                                      "--rig", "rig.yaml", "--diameter-mm", "55,95"])
    assert stereo_config(args).diameter_range_m == (0.055, 0.095)
    assert stereo_config(build_parser().parse_args(
        ["locate", "--left", "l.png", "--right", "r.png"])).diameter_range_m is None
    for bad in ("95,55", "60", "a,b"):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["locate", "--left", "l.png", "--right", "r.png",
                                       "--diameter-mm", bad])
        assert "--diameter-mm" in capsys.readouterr().err
