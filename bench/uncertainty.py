"""Are the per-apple covariances honest? Coverage of the 95 % ellipsoid and the rank correlation
between the predicted standard deviation and the true error, on the stereo benchmark.

Usage (from the repository root; bench/stereo.py renders the sets):

    .venv/bin/python bench/uncertainty.py [--set bench/out/stereo_set] [--md bench/results/uncertainty.md]
    .venv/bin/python bench/uncertainty.py --set bench/out/stereo_dev --set bench/out/stereo_dev2 --fit
        # development sets only (stereo_dev2: bench/stereo.py --set bench/out/stereo_dev2 --seed 2)

Runs ``locate`` (default configuration) on every scene, pairs each reported apple with the true
one within 30 mm, and reports: the share of true centres inside the reported 95 % ellipsoid
(``d^2 = e^T C^-1 e <= chi2_3(0.95)``; target 0.90-0.98), Spearman's rank correlation between
``sqrt(trace C)`` and the error (target >= 0.5), the same for the papers' ``sd_m``, and the mean
``confidence`` against the share of apples truly within 5 mm. ``--fit`` (on development sets
only) prints the constants of :mod:`fruitloc.stereo._uncertainty` that these apples give.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.stats import chi2, spearmanr
from stamp import stamp_line, write_report

from fruitloc.evaluation import find_scene_dirs
from fruitloc.pipeline import StereoConfig, StereoLocator
from fruitloc.stereo import _uncertainty as U
from fruitloc.synth import load_scene

REPO = Path(__file__).resolve().parents[1]
GATE_M = 0.03


def matched_apples(scene_dirs) -> list[dict]:
    rows, locator, rig_file = [], None, None
    for d in scene_dirs:
        scene = load_scene(d)
        if locator is None or (d / "rig.yaml").read_bytes() != rig_file:
            locator, rig_file = StereoLocator(scene.rig, StereoConfig()), (d / "rig.yaml").read_bytes()
        truth = np.array([a["center_m"] for a in scene.truth["apples"]]).reshape(-1, 3)
        rect = scene.rig.rectification
        for f in locator.locate(scene.left, scene.right).fruits:
            dist = np.linalg.norm(truth - f.position_m, axis=1)
            k = int(np.argmin(dist)) if len(dist) else -1
            if k < 0 or dist[k] > GATE_M or f.position_cov_m2 is None:
                continue
            e = f.position_m - truth[k]
            rows.append({"scene": d.name, "error": e, "cov": f.position_cov_m2,
                         "confidence": f.confidence, "sd_m": f.sd_m, "position": f.position_m,
                         "fb": rect.fx_px * rect.baseline_m, "f": rect.fx_px})
    return rows


def figures(rows: list[dict]) -> dict:
    err = np.array([np.linalg.norm(r["error"]) for r in rows])
    d2 = np.array([r["error"] @ np.linalg.solve(r["cov"], r["error"]) for r in rows])
    sigma = np.array([np.sqrt(np.trace(r["cov"])) for r in rows])
    sd = np.array([r["sd_m"] for r in rows])
    ok = np.isfinite(sd)
    return {"n": len(rows), "coverage": float(np.mean(d2 <= chi2.ppf(0.95, 3))),
            "spearman": float(spearmanr(sigma, err)[0]),
            "spearman_sd": float(spearmanr(sd[ok], err[ok])[0]),
            "confidence": float(np.nanmean([r["confidence"] for r in rows])),
            "within": float(np.mean(err <= U.CONFIDENCE_RADIUS_M)),
            "error_median_mm": float(np.median(err) * 1e3),
            "sigma_median_mm": float(np.median(sigma) * 1e3)}


def fit(rows: list[dict]) -> tuple[float, float, float]:
    """K_RAY, K_ACROSS for these apples: the ratio from the medians of the squared errors
    along and across the ray (each over its chi-square median), the scale so that 95 % of the
    true centres lie inside the 95 % ellipsoid; and G_UNKNOWN, the 90th percentile of their
    spreads ``g``."""
    along, across, g_ray, g_across = [], [], [], []
    for r in rows:
        # the covariance's own axes: undo the current constants to get g z^2/(fB), g z/f
        p = r["position"]
        ray = p / np.linalg.norm(p)
        s_ray = np.sqrt(ray @ r["cov"] @ ray) / U.K_RAY
        s_across = np.sqrt((np.trace(r["cov"]) - (ray @ r["cov"] @ ray)) / 2) / U.K_ACROSS
        a = r["error"] @ ray
        along.append(a)
        across.append(np.linalg.norm(r["error"] - a * ray))
        g_ray.append(s_ray)
        g_across.append(s_across)
    along, across, g_ray, g_across = map(np.array, (along, across, g_ray, g_across))
    k_ray = np.sqrt(np.median((along / g_ray) ** 2) / chi2.ppf(0.5, 1))
    k_across = np.sqrt(np.median((across / g_across) ** 2) / chi2.ppf(0.5, 2))
    limit = chi2.ppf(0.95, 3)
    scales = np.linspace(0.5, 6.0, 1101)
    cover = [np.mean((along / (s * k_ray * g_ray)) ** 2 + (across / (s * k_across * g_across)) ** 2
                     <= limit) for s in scales]
    s = scales[int(np.argmin(np.abs(np.array(cover) - 0.95)))]
    g = g_ray * np.array([r["fb"] for r in rows]) / np.array([r["position"][2] ** 2 for r in rows])
    return float(s * k_ray), float(s * k_across), float(np.percentile(g, 90))


def _shown(path: Path) -> Path:
    path = path.resolve()
    return path.relative_to(REPO) if path.is_relative_to(REPO) else path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--set", type=Path, action="append",
                   help="scene folder (repeat to pool sets; default bench/out/stereo_set)")
    p.add_argument("--md", type=Path, default=REPO / "bench" / "results" / "uncertainty.md")
    p.add_argument("--fit", action="store_true", help="print the constants these apples give")
    args = p.parse_args(argv)
    sets = args.set or [REPO / "bench" / "out" / "stereo_set"]
    shown = " ".join(f"--set {_shown(s)}" for s in sets)
    scene_dirs = [d for s in sets for d in find_scene_dirs(s)]
    rows = matched_apples(scene_dirs)
    f = figures(rows)
    if args.fit:
        k_ray, k_across, g_unknown = fit(rows)
        print(f"K_RAY = {k_ray:.1f}, K_ACROSS = {k_across:.1f}, G_UNKNOWN = {g_unknown:.4f} "
              f"(now {U.K_RAY}, {U.K_ACROSS}, {U.G_UNKNOWN}); figures with the current ones: {f}")
        return 0
    lines = ["# Per-apple uncertainty", "",
             f"Command: `.venv/bin/python bench/uncertainty.py {shown}`  ",
             stamp_line(), "",
             f"{f['n']} reported apples within 30 mm of a true one ({len(scene_dirs)} "
             "pairs, default configuration). Targets (issue 19): coverage 0.90-0.98, rank "
             "correlation >= 0.5.", "",
             "| figure | value |", "|---|---:|",
             f"| true centres inside the 95 % ellipsoid | {f['coverage']:.3f} |",
             f"| Spearman: predicted sigma (sqrt trace) vs true error | {f['spearman']:.3f} |",
             f"| Spearman: the papers' `sd_m` vs true error | {f['spearman_sd']:.3f} |",
             f"| mean `confidence` (P within 5 mm) / share truly within 5 mm | "
             f"{f['confidence']:.3f} / {f['within']:.3f} |",
             f"| median true error / median predicted sigma, mm | {f['error_median_mm']:.2f} / "
             f"{f['sigma_median_mm']:.2f} |"]
    write_report(args.md, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
