"""Localization against ground truth: matching reported and true 3D centres, and the accumulator
:class:`LocalizationEval` that turns many scenes into one accuracy report.

Definitions (every figure in a report follows them):

- An apple is **localizable** when its ``visible_fraction`` is at least
  :data:`LOCALIZABLE_MIN_VISIBLE` (0.5) in *both* views: at least half of it shows on each
  image, so a segmenter and a matcher can be asked to find it.
- Reported centres are matched one-to-one to **all** true apples (localizable or not) by
  :func:`match_to_truth` (Hungarian on the 3D distance, 30 mm gate). A report matched to a
  hidden apple is no false positive: the apple is there.
- **recall** = matched localizable apples / localizable apples;
  **precision** = matched reported apples / reported apples.
- Per matched apple: the **3D centre error** ``||p_reported - p_true||`` in mm, and the
  **depth error** in % of the true distance, measured along the camera's optical axis:
  ``(z_reported - z_true) / ||p_true|| * 100`` (signed: > 0 is too far), with its absolute value.
  Error figures cover every matched apple, localizable or not.
- **distance** of an apple is ``||center_m||`` (metres from the left camera's centre); bins are
  :data:`DISTANCE_BINS_M`, half-open ``[lo, hi)`` except the last, closed ``[lo, hi]``; apples
  outside every bin count in the overall figures only.
- Statistics are mean, median and p95 (``numpy.percentile``, linear interpolation); a group
  without values gives ``None`` (``null`` in JSON), never an error.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from fruitloc._geometry import angle_deg
from fruitloc._names import OCCLUSION_CLASSES
from fruitloc.errors import InputError, expect
from fruitloc.metrics._paper003 import markdown_paper003, paper003_stereo

# A reported apple further than this from every true centre is a false positive: well over
# the errors the pipeline makes (a few mm) and under the distance between touching apples'
# centres (>= 60 mm, the smallest apple diameter).
MATCH_GATE_M = 0.030
# An apple counts for recall when at least half of it shows in both views (see module doc).
LOCALIZABLE_MIN_VISIBLE = 0.5
# Distance bins (metres, norm of the true centre): near, middle and far thirds of the
# 0.5-1.5 m working range of the synthetic scenes (and of papers 000-002's orchards).
DISTANCE_BINS_M: tuple[tuple[float, float], ...] = ((0.5, 0.8), (0.8, 1.1), (1.1, 1.5))
SPREAD_KEYS: tuple[str, ...] = ("sd_m", "lp", "cov", "pa")
DROP_KEYS: tuple[str, ...] = ("left_only", "right_only", "unmatched")
REPORT_VERSION = "1.0"
_P95 = 95
# A calyx counts as visible in a view (stereo pose) with at least this many pixels of its
# basin there (the calyx stage's crops show a basin of 20 px as 6-8 px: about its limit).
MIN_CALYX_PIXELS = 20


def match_to_truth(reported_m: np.ndarray, truth_m: np.ndarray, gate_m: float = MATCH_GATE_M
                   ) -> list[tuple[int, int, float]]:
    """Pair reported centres with true ones: Hungarian on 3D distance, pairs beyond the gate dropped.

    Parameters
    ----------
    reported_m : ndarray of shape (N, 3), metres, same frame as ``truth_m``.
    truth_m : ndarray of shape (M, 3), metres.
    gate_m : a pair further apart than this is no match.

    Returns
    -------
    list of ``(reported_index, truth_index, distance_m)``, sorted by reported index.

    >>> match_to_truth(np.array([[0, 0, 1.0]]), np.array([[0.5, 0, 1], [0, 0.01, 1]]))
    [(0, 1, 0.01)]
    """
    reported_m = np.asarray(reported_m, np.float64).reshape(-1, 3)
    truth_m = np.asarray(truth_m, np.float64).reshape(-1, 3)
    if not len(reported_m) or not len(truth_m):
        return []
    dist = np.linalg.norm(reported_m[:, None] - truth_m[None], axis=2)
    # Gated entries get a cost above any admissible one, so the assignment never trades a
    # good pair for a gated one.
    cost = np.where(dist <= gate_m, dist, gate_m * 10 + dist)
    rows, cols = linear_sum_assignment(cost)
    return sorted((int(i), int(j), round(float(dist[i, j]), 12)) for i, j in zip(rows, cols)
                  if dist[i, j] <= gate_m)


# ----------------------------------------------------------------------------- helpers
def _num(value: float | None, digits: int = 6) -> float | None:
    if value is None:
        return None
    value = float(value)
    return round(value, digits) if math.isfinite(value) else None


def _stats(values: Sequence[float], p95: bool = True) -> dict[str, Any]:
    """``{"n", "mean", "median"[, "p95"]}`` of the finite values; ``None`` figures when empty."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], np.float64)
    out: dict[str, Any] = {"n": int(v.size)}
    out["mean"] = _num(v.mean()) if v.size else None
    out["median"] = _num(np.median(v)) if v.size else None
    if p95:
        out["p95"] = _num(np.percentile(v, _P95)) if v.size else None
    return out


def angle_stats(values: Sequence[float]) -> dict[str, Any]:
    """:func:`_stats` of angle errors with their ``min`` and ``max`` (paper 004 reports both)."""
    v = [x for x in values if x is not None and math.isfinite(x)]
    return {**_stats(v), "min": _num(min(v)) if v else None, "max": _num(max(v)) if v else None}


def _ratio(num: int, den: int) -> float | None:
    return _num(num / den) if den else None


def bin_label(lo: float, hi: float) -> str:
    """``"0.5-0.8"``: the key of a distance bin in reports."""
    return f"{lo:g}-{hi:g}"


def _truth_apples(truth_apples: object) -> list[dict]:
    """truth.json apples checked, as dicts ``id, center_m (3,), visible_left, visible_right,
    occlusion_class``."""
    expect(isinstance(truth_apples, Sequence) and not isinstance(truth_apples, (str, bytes)),
           "truth apples as a list of truth.json apple dicts", type(truth_apples).__name__)
    out = []
    for k, apple in enumerate(truth_apples):
        expect(isinstance(apple, Mapping), f"truth apple {k} as a dict", type(apple).__name__)
        try:
            center = np.asarray(apple["center_m"], np.float64).reshape(-1)
            vis = apple["visible_fraction"]
            vis_left, vis_right = float(vis["left"]), float(vis["right"])
            occ = apple["occlusion_class"]
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"expected truth apple {k} with center_m [x, y, z], visible_fraction "
                             f"{{left, right}} and occlusion_class, got {type(exc).__name__}: {exc}"
                             ) from None
        expect(center.shape == (3,) and bool(np.isfinite(center).all()),
               f"truth apple {k} center_m as 3 finite numbers", center.tolist())
        expect(np.linalg.norm(center) > 0, f"truth apple {k} away from the camera centre",
               center.tolist())
        expect(occ in OCCLUSION_CLASSES, f"truth apple {k} occlusion_class in {OCCLUSION_CLASSES}",
               repr(occ))
        calyx_px = apple.get("calyx_pixels") or {}
        classes = apple.get("calyx_visibility")
        out.append({"id": int(apple.get("id", k)), "center_m": center,
                    "visible_left": vis_left, "visible_right": vis_right, "occlusion_class": occ,
                    "calyx_axis": apple.get("calyx_axis"),
                    "calyx_in_both": (min(calyx_px.get("left", 0), calyx_px.get("right", 0))
                                      >= MIN_CALYX_PIXELS if calyx_px else None),
                    "calyx_visibility": _both_views_class(classes) if classes else None})
    return out


def _both_views_class(classes: Mapping) -> str:
    """One calyx visibility class from the two views' (truth.json ``calyx_visibility``):
    ``full`` where both see the whole basin, ``none`` where either sees none of it, else
    ``partial``."""
    left, right = classes.get("left"), classes.get("right")
    if left == right == "full":
        return "full"
    return "none" if "none" in (left, right) or None in (left, right) else "partial"


def _counts(mapping: object, what: str, integer: bool) -> dict[str, float]:
    if mapping is None:
        return {}
    expect(isinstance(mapping, Mapping), f"{what} as a dict", type(mapping).__name__)
    out = {}
    for key, value in mapping.items():
        ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
        ok = ok and math.isfinite(float(value)) and float(value) >= 0
        if integer:
            ok = ok and float(value) == int(value)
        expect(ok, f"{what}[{key!r}] as a {'count' if integer else 'number'} >= 0", repr(value))
        out[str(key)] = int(value) if integer else float(value)
    return out


def _spread(spread: object, n: int) -> dict[str, np.ndarray]:
    if spread is None:
        return {}
    expect(isinstance(spread, Mapping), f"spread as a dict among {SPREAD_KEYS}",
           type(spread).__name__)
    out = {}
    for key, values in spread.items():
        expect(key in SPREAD_KEYS, f"spread keys among {SPREAD_KEYS}", repr(key))
        arr = np.asarray([np.nan if v is None else v for v in np.asarray(values, object).reshape(-1)],
                         np.float64)
        expect(arr.shape == (n,), f"spread[{key!r}] with one value per reported apple ({n})",
               arr.shape[0])
        out[key] = arr
    return out


# ----------------------------------------------------------------------------- accumulator
class LocalizationEval:
    """Accumulate per-scene localization results against truth; :meth:`compute` the report.

    Parameters
    ----------
    gate_m : matching gate (:data:`MATCH_GATE_M`, 30 mm).
    min_visible_fraction : localizable threshold in both views (:data:`LOCALIZABLE_MIN_VISIBLE`).
    distance_bins_m : ``((lo, hi), ...)`` metres (:data:`DISTANCE_BINS_M`).

    >>> ev = LocalizationEval()
    >>> apple = {"id": 0, "center_m": [0.0, 0.0, 1.0], "radius_m": 0.04,
    ...          "visible_fraction": {"left": 0.9, "right": 0.8}, "occlusion_class": "slight"}
    >>> ev.update([[0.0, 0.003, 1.004]], [apple], rejected={"left_only": 1})
    >>> r = ev.compute()
    >>> r["recall"], r["precision"], r["error_3d_mm"]["median"], r["dropped"]["total"]
    (1.0, 1.0, 5.0, 1)
    """

    def __init__(self, *, gate_m: float = MATCH_GATE_M,
                 min_visible_fraction: float = LOCALIZABLE_MIN_VISIBLE,
                 distance_bins_m: Sequence[tuple[float, float]] = DISTANCE_BINS_M) -> None:
        expect(gate_m > 0, "gate_m > 0", gate_m)
        expect(0 <= min_visible_fraction <= 1, "min_visible_fraction in [0, 1]",
               min_visible_fraction)
        bins = tuple((float(lo), float(hi)) for lo, hi in distance_bins_m)
        expect(all(lo < hi for lo, hi in bins) and
               all(a[1] <= b[0] for a, b in zip(bins, bins[1:])),
               "increasing, non-overlapping distance bins (lo < hi)", bins)
        self.gate_m = float(gate_m)
        self.min_visible_fraction = float(min_visible_fraction)
        self.distance_bins_m = bins
        self.reset()

    def reset(self) -> None:
        """Forget every scene seen so far."""
        self._apples: list[dict] = []
        self._scenes: list[dict] = []
        self._spread: dict[str, list[np.ndarray]] = {k: [] for k in SPREAD_KEYS}
        self._n_reported = 0
        self._n_matched_reported = 0

    def _bin(self, distance_m: float) -> str | None:
        last = len(self.distance_bins_m) - 1
        for k, (lo, hi) in enumerate(self.distance_bins_m):
            if lo <= distance_m < hi or (k == last and distance_m == hi):
                return bin_label(lo, hi)
        return None

    def update(self, reported_m: np.ndarray, truth_apples: Sequence[Mapping], *,
               rejected: Mapping[str, int] | None = None,
               timing_ms: Mapping[str, float] | None = None,
               spread: Mapping[str, Sequence[float]] | None = None,
               scene: str | None = None,
               poses: Sequence[Any] | None = None) -> None:
        """Add one scene.

        Parameters
        ----------
        reported_m : array_like of shape (N, 3), metres, the reported apple centres in the
            same frame as the truth (physical left camera's optical frame).
        truth_apples : the ``apples`` list of truth.json (dicts with ``center_m``,
            ``visible_fraction`` {left, right}, ``occlusion_class``; ``id`` defaults to the index).
        rejected : drop counts of the pair, e.g. ``StereoResult.rejected``
            (``left_only``, ``right_only``, ``unmatched``; other keys are summed too).
        timing_ms : wall time per stage of the pair, milliseconds.
        spread : ``{"sd_m" | "lp" | "cov" | "pa": (N,) values}`` of the reported apples
            (None or NaN for an undefined figure).
        scene : name kept in the per-apple rows (default ``scene_<k>``).
        poses : the reported apples' pose vectors (centre -> calyx) or None each; a matched
            apple's angle error is taken against the truth's ``calyx_axis`` (paper 004's
            arccos formula).

        Raises :class:`~fruitloc.errors.InputError` on malformed input; the accumulator is then
        left as it was.
        """
        reported = np.asarray(reported_m, np.float64)
        if reported.size == 0:
            reported = reported.reshape(0, 3)
        expect(reported.ndim == 2 and reported.shape[1] == 3, "reported_m of shape (N, 3)",
               f"shape {reported.shape}")
        expect(bool(np.isfinite(reported).all()), "finite reported positions", "non-finite values")
        apples = _truth_apples(truth_apples)
        drops = _counts(rejected, "rejected", integer=True)
        times = _counts(timing_ms, "timing_ms", integer=False)
        spreads = _spread(spread, len(reported))
        name = str(scene) if scene is not None else f"scene_{len(self._scenes)}"

        truth_m = np.array([a["center_m"] for a in apples]).reshape(-1, 3)
        matched = {j: i for i, j, _ in match_to_truth(reported, truth_m, self.gate_m)}
        n_localizable = n_matched_localizable = 0
        for j, apple in enumerate(apples):
            center = apple["center_m"]
            distance = float(np.linalg.norm(center))
            localizable = (apple["visible_left"] >= self.min_visible_fraction and
                           apple["visible_right"] >= self.min_visible_fraction)
            row = {"scene": name, "truth_id": apple["id"], "distance_m": _num(distance),
                   "occlusion_class": apple["occlusion_class"],
                   "visible_fraction": {"left": _num(apple["visible_left"], 4),
                                        "right": _num(apple["visible_right"], 4)},
                   "localizable": bool(localizable), "matched": j in matched,
                   "reported_index": None, "error_3d_mm": None, "deviation_mm": None,
                   "depth_error_pct": None,
                   "distance_bin": self._bin(distance), "calyx_in_both": apple["calyx_in_both"],
                   "calyx_visibility": apple["calyx_visibility"],
                   "has_pose": False, "angle_error_deg": None}
            if j in matched:
                p = reported[matched[j]]
                row["reported_index"] = int(matched[j])
                row["error_3d_mm"] = _num(np.linalg.norm(p - center) * 1e3, 4)
                row["deviation_mm"] = [_num(v * 1e3, 4) for v in p - center]
                row["depth_error_pct"] = _num((p[2] - center[2]) / distance * 100, 4)
                pose = poses[matched[j]] if poses is not None else None
                if pose is not None:
                    row["has_pose"] = True
                    if apple["calyx_axis"] is not None:
                        row["angle_error_deg"] = _num(float(angle_deg(
                            pose, apple["calyx_axis"])), 4)
            n_localizable += localizable
            n_matched_localizable += localizable and j in matched
            self._apples.append(row)
        self._scenes.append({"scene": name, "n_true": len(apples), "n_localizable": n_localizable,
                             "n_reported": len(reported), "n_matched": len(matched),
                             "n_matched_localizable": n_matched_localizable,
                             "n_false_positives": len(reported) - len(matched),
                             "rejected": drops, "timing_ms": times})
        for key, arr in spreads.items():
            self._spread[key].append(arr)
        self._n_reported += len(reported)
        self._n_matched_reported += len(matched)

    def update_from_result(self, result: Any, truth_apples: Sequence[Mapping], *,
                           scene: str | None = None) -> None:
        """:meth:`update` from a :class:`~fruitloc.pipeline.StereoResult` (fruits' positions and
        SD/LP/CoV/PA, ``rejected`` with ``unlocalized`` = pairs that failed, ``timing_ms``)."""
        fruits = list(result.fruits)
        rejected = dict(result.rejected)
        self.update(np.array([f.position_m for f in fruits], np.float64).reshape(-1, 3),
                    truth_apples, rejected=rejected, timing_ms=result.timing_ms,
                    spread={k: [getattr(f, k) for f in fruits] for k in SPREAD_KEYS}, scene=scene,
                    poses=[getattr(f, "pose", None) for f in fruits])

    def _group(self, rows: list[dict]) -> dict[str, Any]:
        n_loc = sum(r["localizable"] for r in rows)
        n_matched_loc = sum(r["localizable"] and r["matched"] for r in rows)
        hit = [r for r in rows if r["matched"]]
        return {"n_true": len(rows), "n_localizable": n_loc, "n_matched": len(hit),
                "n_matched_localizable": n_matched_loc, "recall": _ratio(n_matched_loc, n_loc),
                "error_3d_mm": _stats([r["error_3d_mm"] for r in hit]),
                "abs_depth_error_pct": _stats([abs(r["depth_error_pct"]) for r in hit]),
                "depth_error_pct": _stats([r["depth_error_pct"] for r in hit], p95=False)}

    def _paper003(self, rows: list[dict]) -> dict[str, Any]:
        """Paper 003's figures (:mod:`fruitloc.metrics._paper003`), overall and by occlusion
        class; a false positive belongs to no class, so a class's RA counts its misses only."""
        pair_ms = [s["timing_ms"]["total"] for s in self._scenes if "total" in s["timing_ms"]]
        block = paper003_stereo(rows, self._n_reported, self._n_matched_reported, pair_ms)

        def group(c: str) -> dict[str, Any]:
            g = [r for r in rows if r["occlusion_class"] == c]
            n = sum(r["matched"] for r in g)
            return paper003_stereo(g, n, n, pair_ms)

        return {**block, "by_occlusion": {c: group(c) for c in OCCLUSION_CLASSES}}

    @staticmethod
    def _pose(rows: list[dict]) -> dict[str, Any]:
        """Stereo pose figures: angle errors of the matched apples with a pose, all of them,
        those whose calyx the truth shows in both views (``calyx_in_both``), and by the
        truth's calyx visibility in both views (``by_calyx_visibility``, where the truth has
        it: ``full`` in both, ``partial``, ``none`` in either)."""
        posed = [r for r in rows if r["matched"] and r["angle_error_deg"] is not None]
        both = [r for r in rows if r["matched"] and r["calyx_in_both"]]
        angles = [r["angle_error_deg"] for r in posed]
        angles_both = [r["angle_error_deg"] for r in posed if r["calyx_in_both"]]

        return {"n_with_pose": sum(r["matched"] and r["has_pose"] for r in rows),
                "angle_error_deg": angle_stats(angles),
                "n_matched_calyx_in_both": len(both),
                "angle_error_deg_calyx_in_both": angle_stats(angles_both),
                "pose_rate_calyx_in_both": _ratio(sum(r["has_pose"] for r in both), len(both)),
                "false_poses": sum(r["matched"] and r["has_pose"] and r["calyx_in_both"] is False
                                   for r in rows),
                "by_calyx_visibility": {
                    c: {"n_matched": sum(r["matched"] and r["calyx_visibility"] == c
                                         for r in rows),
                        "n_with_pose": sum(r["calyx_visibility"] == c for r in posed),
                        "angle_error_deg": angle_stats([r["angle_error_deg"] for r in posed
                                                        if r["calyx_visibility"] == c])}
                    for c in ("full", "partial", "none")}}

    def compute(self) -> dict[str, Any]:
        """The report: a JSON-ready dict (see :func:`fruitloc.evaluation.evaluate_stereo` for the
        fields). Empty input gives counts 0 and ``None`` statistics."""
        rows = self._apples
        overall = self._group(rows)
        drops: dict[str, int] = {k: 0 for k in DROP_KEYS}
        for s in self._scenes:
            for key, value in s["rejected"].items():
                drops[key] = drops.get(key, 0) + value
        drops["total"] = sum(drops[k] for k in DROP_KEYS)
        stages: list[str] = []
        for s in self._scenes:
            stages += [k for k in s["timing_ms"] if k not in stages]
        timing = {k: _stats([s["timing_ms"][k] for s in self._scenes if k in s["timing_ms"]],
                            p95=False) for k in stages}
        spread: dict[str, Any] = {}
        for key in SPREAD_KEYS:
            values = np.concatenate(self._spread[key]) if self._spread[key] else np.zeros(0)
            values = values[np.isfinite(values)]
            spread[key] = _num(values.mean()) if values.size else None
            spread[f"n_{key}"] = int(values.size)
        return {
            "report_version": REPORT_VERSION,
            "definitions": {
                "gate_m": self.gate_m, "localizable_min_visible_fraction": self.min_visible_fraction,
                "recall": "matched localizable / localizable (visible_fraction >= "
                          f"{self.min_visible_fraction:g} in both views)",
                "precision": "reported matched to any true apple / reported",
                "error_3d_mm": "||p_reported - p_true||, matched apples",
                "paper003": "fruitloc.metrics.paper003_stereo (RA, CRR, MCD, E, depth error at "
                            "0.8-1.1 m, FPS)",
                "depth_error_pct": "(z_reported - z_true) / ||p_true|| * 100 (optical axis)",
                "distance_m": "||p_true||, left camera frame",
                "distance_bins_m": [list(b) for b in self.distance_bins_m],
                "p95": "numpy.percentile(values, 95), linear interpolation"},
            "n_scenes": len(self._scenes),
            "n_reported": self._n_reported,
            "n_matched_reported": self._n_matched_reported,
            "n_false_positives": self._n_reported - self._n_matched_reported,
            **overall,
            "precision": _ratio(self._n_matched_reported, self._n_reported),
            "by_distance": {bin_label(lo, hi): {"range_m": [lo, hi], **self._group(
                [r for r in rows if r["distance_bin"] == bin_label(lo, hi)])}
                for lo, hi in self.distance_bins_m},
            "n_outside_bins": sum(r["distance_bin"] is None for r in rows),
            "by_occlusion": {c: self._group([r for r in rows if r["occlusion_class"] == c])
                             for c in OCCLUSION_CLASSES},
            "dropped": drops,
            "paper003": self._paper003(rows),
            "pose": self._pose(rows),
            "spread": spread,
            "timing_ms": timing,
            "scenes": [dict(s) for s in self._scenes],
            "apples": [dict(r) for r in rows],
        }


# ----------------------------------------------------------------------------- rendering
def _f(value: float | None, fmt: str = ".1f") -> str:
    return "-" if value is None else format(value, fmt)


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{value * 100:.1f} %"


def markdown(report: Mapping[str, Any]) -> str:
    """A Markdown summary of a report from :meth:`LocalizationEval.compute` or
    :func:`~fruitloc.evaluation.evaluate_stereo` (config and failures shown when present)."""
    lines = ["# Stereo localization against ground truth", ""]
    cfg = report.get("config")
    if cfg:
        lines.append("Config: " + ", ".join(f"{k} `{v}`" for k, v in cfg.items()) + "  ")
    lines.append(f"Scenes: {report['n_scenes']} evaluated"
                 + (f", {report.get('n_failed', 0)} failed" if "n_failed" in report else "")
                 + f"; true apples {report['n_true']} ({report['n_localizable']} localizable); "
                 f"reported {report['n_reported']} ({report['n_false_positives']} false positives)")
    lines.append("")
    e, d = report["error_3d_mm"], report["abs_depth_error_pct"]
    lines += ["| recall | precision | matched | 3D error mm mean / median / p95 | "
              "abs depth error % mean / median / p95 | signed depth error % median |",
              "|---:|---:|---:|---:|---:|---:|",
              f"| {_pct(report['recall'])} | {_pct(report['precision'])} | {report['n_matched']} "
              f"| {_f(e['mean'])} / {_f(e['median'])} / {_f(e['p95'])} "
              f"| {_f(d['mean'], '.2f')} / {_f(d['median'], '.2f')} / {_f(d['p95'], '.2f')} "
              f"| {_f(report['depth_error_pct']['median'], '+.2f')} |", ""]

    def group_table(title: str, groups: Mapping[str, Mapping]) -> list[str]:
        out = [f"| {title} | true | localizable | matched | recall | 3D error mm median / p95 "
               "| abs depth error % median / p95 |", "|---|---:|---:|---:|---:|---:|---:|"]
        for name, g in groups.items():
            ge, gd = g["error_3d_mm"], g["abs_depth_error_pct"]
            out.append(f"| {name} | {g['n_true']} | {g['n_localizable']} | {g['n_matched']} | "
                       f"{_pct(g['recall'])} | {_f(ge['median'])} / {_f(ge['p95'])} | "
                       f"{_f(gd['median'], '.2f')} / {_f(gd['p95'], '.2f')} |")
        return out + [""]

    lines += ["## By distance (m, norm of the true centre)", ""]
    lines += group_table("distance m", report["by_distance"])
    if report.get("n_outside_bins"):
        lines += [f"{report['n_outside_bins']} apples lie outside the bins (overall figures only).", ""]
    lines += ["## By occlusion class (paper 002)", ""]
    lines += group_table("occlusion", report["by_occlusion"])
    if report.get("paper003"):
        p3 = report["paper003"]
        lines += markdown_paper003(p3, p3.get("by_occlusion"))
    drops = report["dropped"]
    lines += ["## Dropped and spread", "",
              "Dropped: " + ", ".join(f"{k} {v}" for k, v in drops.items()) + "  ",
              "Mean spread of reported apples: " + ", ".join(
                  f"{k} {_f(report['spread'][k], '.4f')}" for k in SPREAD_KEYS), ""]
    pose = report.get("pose")
    if pose and pose["n_with_pose"]:
        both = pose["angle_error_deg_calyx_in_both"]
        lines += ["## Pose (angle error, degrees)", "",
                  f"{pose['n_with_pose']} matched apples with a pose; of the "
                  f"{pose['n_matched_calyx_in_both']} whose calyx the truth shows in both views, "
                  f"{both['n']} posed: mean {_f(both['mean'])}, median {_f(both['median'])}; "
                  f"false poses {pose['false_poses']}.", "",
                  "| calyx in both views | matched | with a pose | mean | median | p95 |",
                  "|---|---:|---:|---:|---:|---:|"]
        for name, g in pose["by_calyx_visibility"].items():
            a = g["angle_error_deg"]
            lines.append(f"| {name} | {g['n_matched']} | {g['n_with_pose']} | {_f(a['mean'])} | "
                         f"{_f(a['median'])} | {_f(a.get('p95'))} |")
        lines.append("")
    if report["timing_ms"]:
        lines += ["## Time per pair (ms)", "", "| stage | median | mean |", "|---|---:|---:|"]
        lines += [f"| {k} | {_f(t['median'])} | {_f(t['mean'])} |"
                  for k, t in report["timing_ms"].items()]
        lines.append("")
    failures = report.get("failures") or []
    if failures:
        lines += ["## Failed scenes", ""]
        lines += [f"- `{f['scene']}`: {f['error']}" for f in failures]
        lines.append("")
    return "\n".join(lines)


def plot_report(report: Mapping[str, Any], path: str | Any) -> None:
    """Write a PNG: 3D error vs distance (scatter by occlusion class, box per distance bin) and
    median / p95 error by occlusion class (bars, with counts). matplotlib is imported here
    (Agg canvas, bundled DejaVu font: nothing downloads); the file is written atomically."""
    import io
    from pathlib import Path

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from fruitloc._io import write_atomic

    colours = dict(zip(OCCLUSION_CLASSES, ("tab:green", "tab:blue", "tab:orange", "tab:red")))
    rows = [r for r in report["apples"] if r["matched"]]
    fig = Figure(figsize=(11, 4.2), dpi=100)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2, gridspec_kw={"width_ratios": [3, 2]})
    bins = report["definitions"]["distance_bins_m"]
    data = [[r["error_3d_mm"] for r in rows if r["distance_bin"] == bin_label(lo, hi)]
            for lo, hi in bins]
    keep = [k for k, d in enumerate(data) if d]
    if keep:
        ax1.boxplot([data[k] for k in keep], positions=[(bins[k][0] + bins[k][1]) / 2 for k in keep],
                    widths=[(bins[k][1] - bins[k][0]) * 0.8 for k in keep], showfliers=False,
                    manage_ticks=False, medianprops={"color": "black"})
    for occ in OCCLUSION_CLASSES:
        pts = [(r["distance_m"], r["error_3d_mm"]) for r in rows if r["occlusion_class"] == occ]
        if pts:
            x, y = zip(*pts)
            ax1.scatter(x, y, s=12, alpha=0.7, color=colours[occ], label=f"{occ} ({len(pts)})")
    ax1.set_xlabel("true distance (m)")
    ax1.set_ylabel("3D centre error (mm)")
    ax1.set_title("error vs distance (boxes: distance bins)")
    ax1.set_ylim(bottom=0)
    if rows:
        ax1.legend(fontsize=8)
    occ = report["by_occlusion"]
    x = np.arange(len(OCCLUSION_CLASSES))
    med = [occ[c]["error_3d_mm"]["median"] or 0.0 for c in OCCLUSION_CLASSES]
    p95 = [occ[c]["error_3d_mm"]["p95"] or 0.0 for c in OCCLUSION_CLASSES]
    ax2.bar(x - 0.2, med, 0.4, label="median", color=[colours[c] for c in OCCLUSION_CLASSES])
    ax2.bar(x + 0.2, p95, 0.4, label="p95", color="lightgrey", edgecolor="grey")
    for k, c in enumerate(OCCLUSION_CLASSES):
        ax2.text(k, max(med[k], p95[k]), f"n={occ[c]['n_matched']}", ha="center", va="bottom",
                 fontsize=8)
    ax2.set_xticks(x, OCCLUSION_CLASSES)
    ax2.set_ylabel("3D centre error (mm)")
    ax2.set_title("error by occlusion class")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    write_atomic(Path(path), lambda tmp: Path(tmp).write_bytes(buf.getvalue()))
