"""Paper 003's figures (RA, CRR, MCD, E, depth error at 0.8-1.1 m, FPS): known answers in the
stereo and the detection reports, empty groups."""

from __future__ import annotations

import pytest
from test_coco_eval import BOXES, predicted, truth

from fruitloc.metrics import DetectionEval, LocalizationEval
from fruitloc.metrics._paper003 import CRR_TOLERANCE_MM, paper003_stereo


def apple(i, z, visible=0.9, occlusion="slight"):
    return {"id": i, "center_m": [0.0, 0.0, z], "radius_m": 0.04, "occlusion_class": occlusion,
            "visible_fraction": {"left": visible, "right": visible}}


def test_stereo_report_figures():
    ev = LocalizationEval()
    truth_apples = [apple(0, 1.0), apple(1, 0.6, occlusion="severe"), apple(2, 1.3)]
    # apple 0: 3 mm off in x and 4 in z (E 5 mm); apple 1: 20 mm off in z (E 20 > tolerance);
    # apple 2 missed; one false report far from every apple
    ev.update([[0.003, 0.0, 1.004], [0.0, 0.0, 0.62], [0.5, 0.5, 0.5]], truth_apples,
              timing_ms={"total": 40.0})
    ev.update([], [apple(0, 0.9)], timing_ms={"total": 60.0})
    p3 = ev.compute()["paper003"]
    # TP 2, FP 1, FN 2 (apple 2 and the second scene's apple)
    assert p3["ra"] == pytest.approx(2 / 5, abs=1e-4)
    assert 5.0 <= CRR_TOLERANCE_MM < 20.0
    assert p3["crr"] == pytest.approx(1 / 4)
    assert p3["e_mm"]["mean"] == pytest.approx(12.5) and p3["e_mm"]["median"] == pytest.approx(12.5)
    assert p3["mcd_mm"] == pytest.approx(((3 + 4) / 3 + 20 / 3) / 2, abs=1e-3)
    # only apple 0 (1.0 m) lies in 0.8-1.1 m: 4 mm of 1000
    assert (p3["depth_error_pct_800_1100"], p3["n_800_1100"]) == (pytest.approx(0.4), 1)
    assert p3["fps"] == pytest.approx(1000 / 50)
    assert p3["by_occlusion"]["severe"]["crr"] == 0.0
    assert p3["by_occlusion"]["complete"]["ra"] is None


def test_empty_group_is_undefined_not_an_error():
    r = paper003_stereo([], 0, 0, [])
    assert r["ra"] is None and r["e_mm"]["mean"] is None and r["fps"] is None


def test_detection_figures():
    ev = DetectionEval(("apple",))
    x1, y1, x2, y2 = BOXES[1]
    ev.update(predicted([BOXES[0], (x1 + 2, y1, x2 + 2, y2), (40.0, 32.0, 55.0, 39.0)]),
              truth(), time_ms=25.0)
    p3 = ev.compute()["paper003"]
    assert p3["ra"] == pytest.approx(2 / 3, abs=1e-4)   # TP 2, FP 1, FN 0
    assert p3["crr"] == 1.0
    assert p3["mcd_px"] == pytest.approx(1.0)           # centres 0 and 2 px off
    assert p3["fps"] == pytest.approx(40.0)
