"""LocalizationEval on hand-made truth / reported sets (answers worked by hand in comments)."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.evaluation import report_paths
from fruitloc.metrics import (DISTANCE_BINS_M, LocalizationEval, markdown, match_to_truth,
                              plot_report)
from fruitloc.metrics._localization import OCCLUSION_CLASSES


def apple(i, center, vis=(1.0, 1.0), occ="slight"):
    return {"id": i, "center_m": list(center), "radius_m": 0.04,
            "visible_fraction": {"left": vis[0], "right": vis[1]}, "occlusion_class": occ}


def one(reported, truth, **kw):
    ev = LocalizationEval()
    ev.update(reported, truth, **kw)
    return ev.compute()


def test_known_answer_error_and_depth():
    # Truth at distance 1.0 m (0.6, 0, 0.8); reported 10 mm further along z:
    # 3D error 10 mm, depth error (0.81 - 0.80) / 1.0 * 100 = +1.0 %.
    r = one([[0.6, 0.0, 0.81]], [apple(0, (0.6, 0.0, 0.8))])
    assert r["recall"] == 1.0 and r["precision"] == 1.0
    assert r["error_3d_mm"] == {"n": 1, "mean": 10.0, "median": 10.0, "p95": 10.0}
    assert r["depth_error_pct"]["median"] == pytest.approx(1.0)
    assert r["abs_depth_error_pct"]["median"] == pytest.approx(1.0)
    # too near gives a negative signed error and the same absolute one
    r = one([[0.6, 0.0, 0.79]], [apple(0, (0.6, 0.0, 0.8))])
    assert r["depth_error_pct"]["median"] == pytest.approx(-1.0)
    assert r["abs_depth_error_pct"]["median"] == pytest.approx(1.0)
    row = r["apples"][0]
    assert row["matched"] and row["reported_index"] == 0 and row["distance_m"] == 1.0


def test_statistics_mean_median_p95():
    # errors 1, 2, 3, 4, 10 mm along x: mean 4, median 3, p95 = 4 + 0.8 * (10 - 4) = 8.8
    truth = [apple(i, (0.2 * i, 0.0, 1.0)) for i in range(5)]
    reported = [[0.2 * i + e, 0.0, 1.0] for i, e in enumerate((0.001, 0.002, 0.003, 0.004, 0.010))]
    s = one(reported, truth)["error_3d_mm"]
    assert s["n"] == 5
    assert s["mean"] == pytest.approx(4.0) and s["median"] == pytest.approx(3.0)
    assert s["p95"] == pytest.approx(8.8)


def test_gate():
    truth = [apple(0, (0.0, 0.0, 1.0)), apple(1, (0.5, 0.0, 1.0))]
    # 29 mm from apple 0 matches; 31 mm from apple 1 does not
    r = one([[0.029, 0.0, 1.0], [0.531, 0.0, 1.0]], truth)
    assert r["n_matched"] == 1 and r["n_false_positives"] == 1
    assert r["recall"] == 0.5 and r["precision"] == 0.5
    assert r["error_3d_mm"]["median"] == pytest.approx(29.0)
    # a tighter gate drops the 29 mm one too
    ev = LocalizationEval(gate_m=0.02)
    ev.update([[0.029, 0.0, 1.0]], truth)
    assert ev.compute()["n_matched"] == 0


def test_ties_are_one_to_one():
    # two reports equally far (10 mm) from one apple: one matches, one is a false positive
    r = one([[0.01, 0.0, 1.0], [-0.01, 0.0, 1.0]], [apple(0, (0.0, 0.0, 1.0))])
    assert r["n_matched"] == 1 and r["precision"] == 0.5 and r["recall"] == 1.0
    # one report midway (10 mm) between two apples 20 mm apart: matched to one of them
    r = one([[0.0, 0.0, 1.0]], [apple(0, (-0.01, 0.0, 1.0)), apple(1, (0.01, 0.0, 1.0))])
    assert r["n_matched"] == 1 and r["recall"] == 0.5 and r["precision"] == 1.0
    # Hungarian prefers the assignment with the smallest total: r0 -> t0 (2 mm), r1 -> t1 (5 mm)
    r = one([[0.002, 0.0, 1.0], [0.035, 0.0, 1.0]],
            [apple(0, (0.0, 0.0, 1.0)), apple(1, (0.040, 0.0, 1.0))])
    assert r["n_matched"] == 2
    assert [a["reported_index"] for a in r["apples"]] == [0, 1]


def test_empty_sides():
    r = one(np.empty((0, 3)), [apple(0, (0.0, 0.0, 1.0))])
    assert r["recall"] == 0.0 and r["precision"] is None and r["n_reported"] == 0
    assert r["error_3d_mm"]["median"] is None
    r = one([[0.0, 0.0, 1.0]], [])
    assert r["recall"] is None and r["precision"] == 0.0 and r["n_false_positives"] == 1
    r = one([], [])
    assert r["n_true"] == 0 and r["n_scenes"] == 1 and r["recall"] is None
    r = LocalizationEval().compute()
    assert r["n_scenes"] == 0 and r["n_true"] == 0 and r["timing_ms"] == {}
    assert all(g["n_true"] == 0 and g["error_3d_mm"]["p95"] is None
               for g in [*r["by_distance"].values(), *r["by_occlusion"].values()])
    assert r["spread"]["lp"] is None and r["dropped"]["total"] == 0
    json.dumps(r, allow_nan=False)


def test_localizable_rule_both_views_at_least_half():
    truth = [apple(0, (0.0, 0.0, 1.0), (0.5, 0.5), "moderate"),     # localizable (>= 0.5)
             apple(1, (0.2, 0.0, 1.0), (0.49, 0.9), "moderate"),    # not: left < 0.5
             apple(2, (0.4, 0.0, 1.0), (0.9, 0.3), "severe"),       # not: right < 0.5
             apple(3, (0.6, 0.0, 1.0), (0.0, 0.0), "complete")]     # not: hidden
    # found: apple 0 (4 mm) and the non-localizable apple 1 (6 mm)
    r = one([[0.004, 0.0, 1.0], [0.206, 0.0, 1.0]], truth)
    assert r["n_localizable"] == 1 and r["n_matched_localizable"] == 1
    assert r["recall"] == 1.0          # 1 / 1: apple 1 is not in the denominator
    assert r["precision"] == 1.0       # both reports matched a true apple
    assert r["error_3d_mm"]["n"] == 2 and r["error_3d_mm"]["mean"] == pytest.approx(5.0)
    assert [a["localizable"] for a in r["apples"]] == [True, False, False, False]


def test_distance_bins_edges_and_outside():
    assert DISTANCE_BINS_M == ((0.5, 0.8), (0.8, 1.1), (1.1, 1.5))
    dists = (0.45, 0.5, 0.79, 0.8, 1.1, 1.5, 1.6)
    truth = [apple(i, (0.0, 0.0, d)) for i, d in enumerate(dists)]
    reported = [[0.0, 0.001 * (i + 1), d] for i, d in enumerate(dists)]  # error i+1 mm
    r = one(reported, truth)
    bins = {k: v["n_true"] for k, v in r["by_distance"].items()}
    assert bins == {"0.5-0.8": 2, "0.8-1.1": 1, "1.1-1.5": 2}
    assert r["n_outside_bins"] == 2 and r["n_true"] == 7
    assert [a["distance_bin"] for a in r["apples"]] == [
        None, "0.5-0.8", "0.5-0.8", "0.8-1.1", "1.1-1.5", "1.1-1.5", None]
    # bin 0.5-0.8 holds errors 2 and 3 mm; bin 1.1-1.5 holds 5 and 6 mm
    assert r["by_distance"]["0.5-0.8"]["error_3d_mm"]["median"] == pytest.approx(2.5)
    assert r["by_distance"]["1.1-1.5"]["error_3d_mm"]["mean"] == pytest.approx(5.5)
    assert r["by_distance"]["0.8-1.1"]["recall"] == 1.0
    assert r["by_distance"]["0.5-0.8"]["range_m"] == [0.5, 0.8]


def test_occlusion_classes():
    assert OCCLUSION_CLASSES == ("slight", "moderate", "severe", "complete")
    from fruitloc.synth import OCCLUSION_CLASSES as SYNTH_CLASSES
    assert OCCLUSION_CLASSES == tuple(SYNTH_CLASSES)
    truth = [apple(0, (0.0, 0.0, 1.0), occ="slight"), apple(1, (0.2, 0.0, 1.0), occ="slight"),
             apple(2, (0.4, 0.0, 1.0), (0.3, 0.9), occ="severe")]
    r = one([[0.0, 0.0, 1.002], [0.4, 0.0, 1.02]], truth)
    occ = r["by_occlusion"]
    assert list(occ) == list(OCCLUSION_CLASSES)
    assert (occ["slight"]["n_true"], occ["slight"]["n_matched"], occ["slight"]["recall"]) == (2, 1, 0.5)
    assert occ["severe"]["n_localizable"] == 0 and occ["severe"]["recall"] is None
    assert occ["severe"]["error_3d_mm"]["median"] == pytest.approx(20.0)
    assert occ["moderate"]["n_true"] == 0 and occ["moderate"]["error_3d_mm"]["median"] is None


def test_accumulates_drops_timing_spread_over_scenes():
    ev = LocalizationEval()
    ev.update([[0.0, 0.0, 1.0]], [apple(0, (0.0, 0.0, 1.0))],
              rejected={"left_only": 1, "right_only": 2, "unmatched": 0, "unlocalized": 1},
              timing_ms={"segment": 10.0, "total": 20.0},
              spread={"sd_m": [0.01], "lp": [0.9], "cov": [0.02], "pa": [0.8]}, scene="a")
    ev.update([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]], [apple(0, (0.0, 0.0, 1.0))],
              rejected={"left_only": 0, "right_only": 1, "unmatched": 3},
              timing_ms={"segment": 30.0, "total": 50.0, "match": 4.0},
              spread={"sd_m": [0.03, None], "lp": [0.7, float("nan")]}, scene="b")
    r = ev.compute()
    assert r["n_scenes"] == 2 and r["n_reported"] == 3 and r["n_true"] == 2
    assert r["precision"] == pytest.approx(2 / 3) and r["recall"] == 1.0
    assert r["dropped"] == {"left_only": 1, "right_only": 3, "unmatched": 3,
                            "unlocalized": 1, "total": 7}
    assert r["timing_ms"]["segment"] == {"n": 2, "mean": 20.0, "median": 20.0}
    assert r["timing_ms"]["match"] == {"n": 1, "mean": 4.0, "median": 4.0}
    assert r["spread"]["sd_m"] == pytest.approx(0.02) and r["spread"]["n_sd_m"] == 2
    assert r["spread"]["lp"] == pytest.approx(0.8) and r["spread"]["pa"] == pytest.approx(0.8)
    assert [s["scene"] for s in r["scenes"]] == ["a", "b"]
    assert [a["scene"] for a in r["apples"]] == ["a", "b"]
    json.dumps(r, allow_nan=False)
    ev.reset()
    assert ev.compute()["n_scenes"] == 0


def test_update_from_result():
    fruit = SimpleNamespace(position_m=np.array([0.0, 0.0, 1.003]), sd_m=0.002, lp=0.99,
                            cov=0.002, pa=0.98)
    result = SimpleNamespace(fruits=[fruit], rejected={"left_only": 0, "right_only": 1,
                                                       "unmatched": 0, "unlocalized": 1},
                             timing_ms={"total": 12.5})
    ev = LocalizationEval()
    ev.update_from_result(result, [apple(0, (0.0, 0.0, 1.0))], scene="s")
    r = ev.compute()
    assert r["error_3d_mm"]["median"] == pytest.approx(3.0)
    assert r["dropped"]["unlocalized"] == 1 and r["dropped"]["total"] == 1
    assert r["spread"]["lp"] == pytest.approx(0.99) and r["timing_ms"]["total"]["median"] == 12.5


@pytest.mark.parametrize("kwargs, truth", [
    ({"reported_m": [[0.0, 1.0]]}, [apple(0, (0, 0, 1))]),
    ({"reported_m": [[0.0, np.nan, 1.0]]}, [apple(0, (0, 0, 1))]),
    ({"reported_m": [[0.0, 0.0, 1.0]]}, [{"id": 0, "center_m": [0, 0, 1]}]),
    ({"reported_m": [[0.0, 0.0, 1.0]]}, [apple(0, (0, 0, 1), occ="partial")]),
    ({"reported_m": [[0.0, 0.0, 1.0]]}, [apple(0, (0, 1))]),
    ({"reported_m": [[0.0, 0.0, 1.0]], "spread": {"lp": [0.9, 0.8]}}, [apple(0, (0, 0, 1))]),
    ({"reported_m": [[0.0, 0.0, 1.0]], "spread": {"bogus": [0.9]}}, [apple(0, (0, 0, 1))]),
    ({"reported_m": [[0.0, 0.0, 1.0]], "rejected": {"left_only": -1}}, [apple(0, (0, 0, 1))]),
    ({"reported_m": [[0.0, 0.0, 1.0]], "rejected": {"left_only": 1.5}}, [apple(0, (0, 0, 1))]),
    ({"reported_m": [[0.0, 0.0, 1.0]], "timing_ms": {"total": "fast"}}, [apple(0, (0, 0, 1))]),
    ({"reported_m": [[0.0, 0.0, 1.0]]}, "truth.json"),
])
def test_bad_input_raises_and_leaves_state(kwargs, truth):
    ev = LocalizationEval()
    ev.update([[0.0, 0.0, 1.0]], [apple(0, (0.0, 0.0, 1.0))])
    before = ev.compute()
    reported = kwargs.pop("reported_m")
    with pytest.raises(InputError, match="expected"):
        ev.update(reported, truth, **kwargs)
    assert ev.compute() == before


def test_bad_options():
    with pytest.raises(InputError):
        LocalizationEval(gate_m=0)
    with pytest.raises(InputError):
        LocalizationEval(distance_bins_m=((0.5, 1.0), (0.9, 1.5)))


def test_match_to_truth_kept():
    assert match_to_truth(np.array([[0, 0, 1.0]]), np.array([[0.5, 0, 1], [0, 0.01, 1]])) == [
        (0, 1, 0.01)]
    assert match_to_truth(np.empty((0, 3)), np.array([[0, 0, 1.0]])) == []


def test_markdown_and_plot(tmp_path):
    truth = [apple(0, (0.0, 0.0, 0.6)), apple(1, (0.1, 0.0, 1.2), (0.4, 0.8), "severe")]
    r = one([[0.0, 0.0, 0.605], [0.1, 0.01, 1.2]], truth, timing_ms={"total": 5.0})
    text = markdown(r)
    assert "| recall |" in text and "100.0 %" in text and "severe" in text and "| total |" in text
    assert "nan" not in text.lower()
    pytest.importorskip("matplotlib")
    for report in (r, LocalizationEval().compute()):
        plot_report(report, tmp_path / "r.png")
        assert (tmp_path / "r.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in tmp_path.iterdir() if p.name != "r.png"]  # no temporary left


def test_report_paths():
    for stem in ("out/eval", "out/eval.json", "out/eval.png"):
        paths = report_paths(stem)
        assert [str(p) for p in paths.values()] == ["out/eval.json", "out/eval.md", "out/eval.png"]
    assert str(report_paths("out/run.v2")["json"]) == "out/run.v2.json"


def test_stereo_pose_angle_errors_by_calyx_visibility():
    truth = [{**apple(0, (0.0, 0.0, 1.0)), "calyx_axis": [0.0, 0.0, -1.0],
              "calyx_pixels": {"left": 200, "right": 150}},
             {**apple(1, (0.2, 0.0, 1.0)), "calyx_axis": [1.0, 0.0, 0.0],
              "calyx_pixels": {"left": 0, "right": 40}}]
    tilted = np.array([np.sin(np.radians(10)), 0.0, -np.cos(np.radians(10))])
    ev = LocalizationEval()
    ev.update([[0.0, 0.0, 1.002], [0.2, 0.0, 1.001]], truth, poses=[tilted, [0.0, 1.0, 0.0]])
    p = ev.compute()["pose"]
    assert p["n_with_pose"] == 2 and p["n_matched_calyx_in_both"] == 1
    assert p["angle_error_deg_calyx_in_both"]["mean"] == pytest.approx(10.0, abs=1e-3)
    assert p["angle_error_deg"]["max"] == pytest.approx(90.0, abs=1e-3)
    assert p["false_poses"] == 1 and p["pose_rate_calyx_in_both"] == 1.0
    # without the truth's calyx_visibility nothing is split
    assert all(g["n_matched"] == 0 for g in p["by_calyx_visibility"].values())


def test_stereo_pose_split_by_both_views_calyx_visibility():
    vis = [{"left": "full", "right": "full"}, {"left": "full", "right": "partial"},
           {"left": "partial", "right": "none"}]
    truth = [{**apple(k, (0.2 * k, 0.0, 1.0)), "calyx_axis": [0.0, 0.0, -1.0],
              "calyx_visibility": v} for k, v in enumerate(vis)]
    ev = LocalizationEval()
    ev.update([[0.2 * k, 0.0, 1.0] for k in range(3)], truth,
              poses=[[0.0, 0.0, -1.0], [0.0, np.sin(np.radians(20)), -np.cos(np.radians(20))],
                     None])
    report = ev.compute()
    by = report["pose"]["by_calyx_visibility"]
    assert [by[c]["n_matched"] for c in ("full", "partial", "none")] == [1, 1, 1]
    assert [by[c]["n_with_pose"] for c in ("full", "partial", "none")] == [1, 1, 0]
    assert by["partial"]["angle_error_deg"]["mean"] == pytest.approx(20.0, abs=1e-3)
    assert by["full"]["angle_error_deg"]["mean"] == pytest.approx(0.0, abs=1e-3)
    text = markdown(report)
    assert "## Pose" in text and "| partial | 1 | 1 | 20.0 |" in text
