"""Depth spread: SD, LP (paper 001 Eqs. 13-14), CoV, PA (paper 000 Eqs. 10-11), by hand."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.metrics import (coefficient_of_variation, depth_sd, depth_spread,
                              localization_precision, positioning_accuracy)


def test_paper_001_two_point_example():
    # depths 1.1710, 1.2226 m: mean = 2.3936 / 2 = 1.1968; deviations -0.0258, +0.0258
    # SD = sqrt((0.0258^2 + 0.0258^2) / 2) = 0.0258; LP = 1 - 0.0258 / 1.1968 = 0.978443
    # CoV = 0.0258 / 1.1968 = 0.021557; PA = 1 - max(0.0258, 0.0258) / 1.1968 = LP
    s = depth_spread([1.1710, 1.2226])
    assert s.mean_m == pytest.approx(1.1968, abs=1e-12)
    assert s.sd_m == pytest.approx(0.0258, abs=1e-12)
    assert s.lp == pytest.approx(1 - 0.0258 / 1.1968, abs=1e-12)
    assert round(s.lp, 4) == 0.9784
    assert s.cov == pytest.approx(0.0258 / 1.1968, abs=1e-12)
    assert s.pa == pytest.approx(s.lp, abs=1e-12)
    assert s.n == 2


def test_far_point_dominates():
    # depths 1.0, 1.0, 1.0, 1.4: mean 1.1; deviations -0.1 x3, +0.3
    # SD = sqrt((3 * 0.01 + 0.09) / 4) = sqrt(0.03) = 0.173205
    # LP = 1 - (1.4 - 1.1) / 1.1 = 0.727273; PA = 1 - max(0.3, 0.1) / 1.1 = 0.727273
    # CoV = 0.173205 / 1.1 = 0.157459
    d = [1.0, 1.0, 1.0, 1.4]
    assert depth_sd(d) == pytest.approx(np.sqrt(0.03), abs=1e-12)
    assert localization_precision(d) == pytest.approx(1 - 0.3 / 1.1, abs=1e-12)
    assert positioning_accuracy(d) == pytest.approx(1 - 0.3 / 1.1, abs=1e-12)
    assert coefficient_of_variation(d) == pytest.approx(np.sqrt(0.03) / 1.1, abs=1e-12)


def test_near_point_dominates_pa_but_not_lp():
    # depths 0.6, 1.0, 1.0, 1.0: mean 0.9; deviations -0.3, +0.1 x3
    # SD = sqrt((0.09 + 3 * 0.01) / 4) = sqrt(0.03); LP only sees the far side:
    # LP = 1 - (1.0 - 0.9) / 0.9 = 0.888889; PA sees the near side: 1 - 0.3 / 0.9 = 0.666667
    s = depth_spread([0.6, 1.0, 1.0, 1.0])
    assert s.sd_m == pytest.approx(np.sqrt(0.03), abs=1e-12)
    assert s.lp == pytest.approx(1 - 0.1 / 0.9, abs=1e-12)
    assert s.pa == pytest.approx(1 - 0.3 / 0.9, abs=1e-12)
    assert s.cov == pytest.approx(np.sqrt(0.03) / 0.9, abs=1e-12)


def test_functions_agree_with_depth_spread():
    d = np.array([0.83, 0.91, 0.87, 0.95])
    s = depth_spread(d)
    assert (s.sd_m, s.lp, s.cov, s.pa) == (depth_sd(d), localization_precision(d),
                                          coefficient_of_variation(d), positioning_accuracy(d))


def test_single_depth_has_no_spread():
    s = depth_spread([1.5])
    assert (s.mean_m, s.sd_m, s.lp, s.cov, s.pa, s.n) == (1.5, 0.0, 1.0, 0.0, 1.0, 1)


@pytest.mark.parametrize("depths", [[], [1.0, -0.5], [1.0, np.nan], [0.0]])
def test_bad_depths_raise(depths):
    with pytest.raises(InputError, match="expected"):
        depth_spread(depths)
