"""The stereo stage's second looks (stereo/_window.py): duplicates, windowed apples."""

from __future__ import annotations

import numpy as np

from fruitloc.stereo._window import drop_duplicates
from fruitloc.types import Fruit


def _fruit(fid, x_m, box_w_px, diameter_m=0.08):
    nan = float("nan")
    return Fruit(id=fid, position_m=np.array([x_m, 0.0, 1.0]), diameter_m=diameter_m, score=1.0,
                 box_left=(0.0, 0.0, box_w_px, 50.0), box_right=(0.0, 0.0, box_w_px, 50.0),
                 points_left=np.zeros((1, 2)), points_right=np.zeros((1, 2)),
                 depths_m=np.ones(1), sd_m=nan, lp=nan, cov=nan, pa=nan, match_cost=0.1,
                 left_index=fid)


def test_one_apple_reported_twice_keeps_the_larger_view():
    fruits = [_fruit(0, 0.000, 30), _fruit(1, 0.010, 60), _fruit(2, 0.300, 40)]
    kept, dropped = drop_duplicates(fruits)
    assert [f.left_index for f in kept] == [1, 2] and [f.id for f in kept] == [0, 1]
    assert [f.left_index for f in dropped] == [0]


def test_touching_or_overlapping_fits_are_both_kept():
    # centres 80 mm apart, radii 40 mm: touching; 40 mm apart: a fit gone wrong, not one apple
    for gap_m in (0.08, 0.04):
        kept, dropped = drop_duplicates([_fruit(0, 0.0, 50), _fruit(1, gap_m, 50)])
        assert len(kept) == 2 and not dropped
    assert drop_duplicates([]) == ([], [])


def test_windowed_apples_are_not_counted_as_dropped():
    from fruitloc.pipeline import StereoResult
    from fruitloc.stereo import StereoMatches
    from fruitloc.types import Instances

    matches = StereoMatches((), (0, 1), (0,), (2,), np.full((3, 4), np.nan), np.full(3, np.nan))
    views = Instances.empty((4, 4))
    image = np.zeros((4, 4, 3), np.uint8)
    result = StereoResult([], matches, views, views, image, image, windowed=(1, 2))
    assert result.rejected == {"left_only": 1, "right_only": 1, "unmatched": 0,
                               "unlocalized": 0, "duplicates": 0, "off_size": 0}
    assert result.left_only == (0,) and result.unmatched == ()

