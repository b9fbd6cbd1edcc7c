"""The default pipeline on three fixed rendered pairs, with tight bounds: a regression of the
headline accuracy fails here, not only in the benchmark. The bounds are about twice what the
default measured when they were set (the figures below), so noise does not trip them and a
real regression does."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.metrics import LocalizationEval
from fruitloc.pipeline import StereoConfig, StereoLocator
from fruitloc.segmentation import DEFAULT_SEGMENTER
from fruitloc.synth import render_stereo, sample_stereo_scene

#: (seed, variety, lighting): one red, one green and one yellow scene, three lights.
SCENES = ((11, "red", "day"), (12, "green", "overcast"), (13, "yellow", "sun"))
#: measured with the default when set: 9 localizable apples, recall 0.89 (8), precision 1.0,
#: median 0.6 mm, worst 3.8 mm
MIN_RECALL = 0.75
MIN_PRECISION = 0.85
MAX_MEDIAN_MM = 1.5
MAX_WORST_MM = 8.0


@pytest.fixture(scope="module")
def report():
    ev = LocalizationEval()
    for seed, variety, lighting in SCENES:
        scene = sample_stereo_scene(seed, image_wh=(1280, 960), n_apples=8, variety=variety,
                                    lighting=lighting, rectified=bool(seed % 2),
                                    distance_range_m=(0.6, 1.4))
        render = render_stereo(scene, seed)
        locator = StereoLocator(scene.rig, StereoConfig(parallel_views=False))
        ev.update_from_result(locator.locate(render.left, render.right),
                              render.truth["apples"], scene=f"scene_{seed}")
    return ev.compute()


def test_default_finds_every_variety(report):
    assert report["n_localizable"] == 9
    assert report["recall"] >= MIN_RECALL, report["recall"]
    assert report["precision"] >= MIN_PRECISION, report["precision"]
    for seed, variety, _ in SCENES:   # the green scene too: recall does not hang on colour
        scene = next(s for s in report["scenes"] if s["scene"] == f"scene_{seed}")
        assert scene["n_matched_localizable"] >= 1, variety


def test_default_is_right_to_the_millimetre(report):
    errors = [a["error_3d_mm"] for a in report["apples"] if a["matched"]]
    assert np.median(errors) <= MAX_MEDIAN_MM, errors
    assert max(errors) <= MAX_WORST_MM, errors


def test_the_default_is_the_learned_one_with_refined_outlines():
    assert DEFAULT_SEGMENTER == "yolo+refine"
