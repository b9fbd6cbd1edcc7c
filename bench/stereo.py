"""Benchmark stereo localization: every segmenter x every point method against synthetic truth.

Not run by CI. Renders a fixed set of stereo scenes (default 80 pairs, 1280x960, apple centres
0.5-1.5 m from the left camera), stratified by light and variety: scene ``k`` is lit by
``LIGHTINGS[k % 5]`` (day, overcast, night, sun, backlight), its apples are
``VARIETIES[(k // 5) % 4]`` (red, bicolour, yellow, green), its rig is rectified when
``(k // 20) % 2 == 0`` (else rotated + distorted) and it has camera effects (white balance,
vignetting, blur, JPEG) when ``(k // 40) % 2 == 0``; so any multiple of 20 scenes covers every
light x variety stratum, and 80 every stratum with both rigs and with and without effects.
Occlusion comes from the leaves and branches the sampler places. The set goes into
``bench/out/stereo_set`` (reused when its parameters and the synth code are unchanged; missing
scenes are rendered, so a larger ``--count`` extends a smaller set). Then runs every registered
segmenter (:data:`fruitloc.segmentation.SEGMENTERS`) plus ``oracle`` (the truth's visible label
maps, rectified with nearest-neighbour remapping: point methods compared apart from
segmentation errors) with every point method (:data:`fruitloc.stereo.POINT_METHODS`), and
writes ``bench/results/stereo.md`` (table) and ``bench/results/stereo.png`` (error vs distance).
Full per-method reports (``fruitloc.metrics`` report JSON) go to ``bench/out/stereo_reports``.

Usage (from the repository root)::

    .venv/bin/python bench/stereo.py                          # full set (long on 2 cores)
    .venv/bin/python bench/stereo.py --count 12               # quick check
    .venv/bin/python bench/stereo.py --segmenters color,oracle --points four

Timing: each view is segmented once per segmenter and the cached instances are reused for
every point method, so the pipeline's ``segment`` stage is replaced by the measured
segmentation time of that pair (left + right) and ``total`` corrected by the difference;
``oracle`` segmentation costs only the remap of the label maps. Times are wall-clock on
whatever machine runs the bench (2 shared cores here), single process.
"""

from __future__ import annotations

import argparse
import hashlib
import inspect
import json
import shlex
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from stamp import stamp_line

import fruitloc
from fruitloc.cli._common import diameter_range_mm
from fruitloc.metrics import (CRR_TOLERANCE_MM, DISTANCE_BINS_M, MATCH_GATE_M, LocalizationEval,
                              bin_label, paper003_stereo)
from fruitloc.pipeline import StereoConfig, StereoLocator
from fruitloc.segmentation import SEGMENTERS, split_instances, stereo_segmenter
from fruitloc.stereo import POINT_METHODS
from fruitloc.synth import (SCHEMA_VERSION, Lighting, LoadedScene, Variety, load_scene,
                            render_stereo, sample_stereo_scene, scene_seed, write_scene)
from fruitloc.types import Instances

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SET = REPO / "bench" / "out" / "stereo_set"
DEFAULT_MD = REPO / "bench" / "results" / "stereo.md"
DEFAULT_COUNT = 80
BENCH_SEED = 0
DEV_SEED = 1  # a disjoint set of scenes for choosing parameters (bench/out/stereo_dev)
IMAGE_WH = (1280, 960)
DISTANCE_RANGE_M = (0.5, 1.5)
LIGHTINGS = tuple(m.value for m in Lighting)   # day, overcast, night, sun, backlight
VARIETIES = tuple(m.value for m in Variety)    # red, bicolour, yellow, green
ORACLE = "oracle"
# The oracle drops visible slivers a segmenter would drop too: split_instances' own minimum.
ORACLE_MIN_AREA_PX = inspect.signature(split_instances).parameters["min_area_px"].default
SYNTH_DIR = REPO / "src" / "fruitloc" / "synth"


# ----------------------------------------------------------------------------- the scene set
STRATUM = len(LIGHTINGS) * len(VARIETIES)


def scene_options(k: int) -> dict:
    """Sampling options of bench scene ``k`` (the schedule of the module docstring)."""
    return {"lighting": LIGHTINGS[k % len(LIGHTINGS)],
            "variety": VARIETIES[(k // len(LIGHTINGS)) % len(VARIETIES)],
            "rectified": (k // STRATUM) % 2 == 0,
            "camera_effects": (k // (2 * STRATUM)) % 2 == 0}


def set_params(seed: int = 0) -> dict:
    """What the cached set depends on (not the count: scene k is the same whatever the count)."""
    code = hashlib.sha256()
    for path in sorted(SYNTH_DIR.glob("*.py")):
        code.update(path.name.encode() + path.read_bytes())
    return {"seed": seed, "image_wh": list(IMAGE_WH), "distance_range_m": list(DISTANCE_RANGE_M),
            "schedule": "lighting = LIGHTINGS[k % 5]; variety = VARIETIES[(k // 5) % 4]; "
                        "rectified = (k // 20) % 2 == 0; camera_effects = (k // 40) % 2 == 0",
            "truth_schema": SCHEMA_VERSION, "synth_code_sha256": code.hexdigest()}


def ensure_set(set_dir: Path, count: int, seed: int = 0) -> tuple[list[Path], float]:
    """The first ``count`` scene folders of the bench set, rendering whatever is missing.
    Returns the folders and the seconds spent rendering."""
    params = set_params(seed)
    manifest = set_dir / "manifest.json"
    if manifest.is_file() and json.loads(manifest.read_text()).get("params") != params:
        print(f"bench set parameters or synth code changed: re-rendering {set_dir}")
        shutil.rmtree(set_dir)
    set_dir.mkdir(parents=True, exist_ok=True)
    manifest.write_text(json.dumps({"params": params}, indent=1) + "\n")
    dirs, seconds, todo = [], 0.0, []
    for k in range(count):
        d = set_dir / f"scene_{k:04d}"
        dirs.append(d)
        if not (d / "truth.json").is_file():
            todo.append(k)
    if todo:
        print(f"rendering {len(todo)} scenes into {set_dir} ...", flush=True)
    for k in _bar(todo, "render"):
        start = time.perf_counter()
        s = scene_seed(seed, k)   # the seeding of fruitloc.synth.synth_stereo
        scene = sample_stereo_scene(s, image_wh=IMAGE_WH, distance_range_m=DISTANCE_RANGE_M,
                                    **scene_options(k))
        write_scene(render_stereo(scene, np.random.default_rng([s, 1])), scene, dirs[k])
        seconds += time.perf_counter() - start
    return dirs, seconds


def _bar(items, desc: str):
    from tqdm import tqdm
    return tqdm(items, desc=desc, unit="pair", disable=not sys.stderr.isatty())


# ----------------------------------------------------------------------------- segmenters
def rectify_labels(labels: np.ndarray, maps: tuple | None, view: str) -> np.ndarray:
    """A uint16 label map moved into the rectified image, nearest neighbour (labels never blend).

    ``maps`` is ``Rectification.maps`` (left map1, map2, right map1, map2; fixed-point
    CV_16SC2) or None for a rig that is already rectified. The fixed-point maps are converted
    to float first, so INTER_NEAREST rounds to the nearest source pixel."""
    if maps is None:
        return labels
    m1, m2 = maps[:2] if view == "left" else maps[2:]
    mx, my = cv2.convertMaps(m1, m2, cv2.CV_32FC1)
    return cv2.remap(labels, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=0)


def oracle_instances(labels: np.ndarray) -> Instances:
    """One instance per apple id in a (rectified) label map (0 = background, id + 1 = apple)."""
    ids = [i for i in np.unique(labels) if i > 0]
    masks = np.array([labels == i for i in ids], bool).reshape(-1, *labels.shape)
    masks = masks[masks.sum(axis=(1, 2)) >= ORACLE_MIN_AREA_PX]
    return Instances.from_masks(masks)


@dataclass
class CachedViews:
    """A segmenter for one scene's two rectified views, computed once, answering by view.

    :class:`~fruitloc.pipeline.StereoLocator` calls its segmenter on the rectified left image,
    then on the rectified right one; each call is answered with the cached instances of the
    view whose image it is (compared pixel for pixel: rectification is deterministic)."""

    left_rect: np.ndarray
    right_rect: np.ndarray
    left: Instances
    right: Instances
    segment_ms: float

    def __call__(self, image: np.ndarray) -> Instances:
        if np.array_equal(image, self.left_rect):
            return self.left
        if np.array_equal(image, self.right_rect):
            return self.right
        raise RuntimeError("CachedViews called on an image that is neither of its scene's views")


def segment_scene(name: str, scene: LoadedScene, segmenter: Callable | None) -> CachedViews:
    """Segment (or, for the oracle, read the truth masks of) both rectified views, timed."""
    left_rect, right_rect = scene.rig.rectify(scene.left, scene.right)
    start = time.perf_counter()
    if name == ORACLE:
        maps = scene.rig.rectification.maps
        left = oracle_instances(rectify_labels(scene.left_visible, maps, "left"))
        right = oracle_instances(rectify_labels(scene.right_visible, maps, "right"))
    else:
        left, right = segmenter(left_rect), segmenter(right_rect)
    return CachedViews(left_rect, right_rect, left, right, (time.perf_counter() - start) * 1e3)


# ----------------------------------------------------------------------------- the run
def run(scene_dirs: list[Path], segmenters: list[str], points: list[str],
        maskrcnn_scale: float | None = None, **config_options) -> tuple[dict, list]:
    """``{(segmenter, points): report}`` and the failures ``[{scene, segmenter, error}]``;
    ``maskrcnn_scale`` is the input scale of ``maskrcnn:FILE`` entries (None: their own);
    ``config_options`` go to every :class:`~fruitloc.pipeline.StereoConfig`."""
    evals = {(s, p): LocalizationEval() for s in segmenters for p in points}
    built = {s: (None if s == ORACLE else stereo_segmenter(
        s, input_scale=maskrcnn_scale if s.startswith("maskrcnn:") else None))
        for s in segmenters}
    failures: list[dict] = []
    for scene_dir in _bar(scene_dirs, "bench stereo"):
        try:
            scene = load_scene(scene_dir)
        except (fruitloc.FruitlocError, OSError, ValueError, KeyError) as exc:
            failures.append({"scene": scene_dir.name, "segmenter": "*", "error": str(exc)})
            continue
        for s in segmenters:
            try:
                views = segment_scene(s, scene, built[s])
                for p in points:
                    config = StereoConfig(points=p, **config_options)
                    result = StereoLocator(scene.rig, config, segmenter=views).locate(
                        scene.left, scene.right)
                    timing = dict(result.timing_ms)
                    timing["total"] += views.segment_ms - timing.get("segment", 0.0)
                    timing["segment"] = views.segment_ms
                    evals[s, p].update_from_result(replace(result, timing_ms=timing),
                                                   scene.truth["apples"], scene=scene_dir.name)
            except fruitloc.FruitlocError as exc:
                failures.append({"scene": scene_dir.name, "segmenter": s, "error": str(exc)})
    reports = {}
    for (s, p), ev in evals.items():
        report = ev.compute()
        report["config"] = {"segmenter": s, "points": p}
        reports[s, p] = report
    return reports, failures


def _pair_ms(report: dict, keys: tuple[str, ...]) -> float | None:
    values = [sum(sc["timing_ms"].get(k, 0.0) for k in keys) for sc in report["scenes"]]
    return float(np.median(values)) if values else None


def _f(value, fmt=".1f") -> str:
    return "-" if value is None else format(value, fmt)


def _pct(value) -> str:
    return "-" if value is None else f"{value * 100:.1f}"


def table(reports: dict) -> list[str]:
    lines = ["| segmenter | points | recall % | precision % | 3D err median mm | 3D err p95 mm "
             "| median err slight mm | median err severe mm | abs depth err median % "
             "| signed depth err median % | drops | end-to-end ms/pair | match+localize ms/pair |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for (s, p), r in reports.items():
        occ = r["by_occlusion"]
        lines.append(
            f"| {s} | {p} | {_pct(r['recall'])} | {_pct(r['precision'])} "
            f"| {_f(r['error_3d_mm']['median'])} | {_f(r['error_3d_mm']['p95'])} "
            f"| {_f(occ['slight']['error_3d_mm']['median'])} "
            f"| {_f(occ['severe']['error_3d_mm']['median'])} "
            f"| {_f(r['abs_depth_error_pct']['median'], '.2f')} "
            f"| {_f(r['depth_error_pct']['median'], '+.2f')} | {r['dropped']['total']} "
            f"| {_f(_pair_ms(r, ('total',)), '.0f')} | {_f(_pair_ms(r, ('match', 'localize')), '.0f')} |")
    return lines


def _scene_index(name: str) -> int:
    return int(name.split("_")[-1])


def _summary_row(apples: list[dict], scenes: list[dict]) -> tuple[int, str, str, str, str]:
    """(localizable, recall %, precision %, median mm, p95 mm) of some apples and the scenes
    they come from."""
    loc = [a for a in apples if a["localizable"]]
    errors = [a["error_3d_mm"] for a in apples if a["matched"]]
    reported = sum(sc["n_reported"] for sc in scenes)
    matched = sum(sc["n_matched"] for sc in scenes)
    recall = sum(a["matched"] for a in loc) / len(loc) if loc else None
    precision = matched / reported if reported else None
    med, p95 = ((float(np.median(errors)), float(np.percentile(errors, 95))) if errors
                else (None, None))
    return len(loc), _pct(recall), _pct(precision), _f(med), _f(p95)


def strata_table(reports: dict) -> list[str]:
    """Recall, precision and errors of every row by the scenes' variety x lighting stratum
    (scene k's options are :func:`scene_options`'s)."""
    lines = ["| segmenter | points | variety | lighting | localizable | recall % | precision % "
             "| 3D err median mm | 3D err p95 mm |", "|---|---|---|---|---:|---:|---:|---:|---:|"]
    for (s, p), r in reports.items():
        for variety in VARIETIES:
            for light in LIGHTINGS:
                def here(name: str, light=light, variety=variety) -> bool:
                    o = scene_options(_scene_index(name))
                    return o["lighting"] == light and o["variety"] == variety

                scenes = [sc for sc in r["scenes"] if here(sc["scene"])]
                if not scenes:
                    continue
                row = _summary_row([a for a in r["apples"] if here(a["scene"])], scenes)
                lines.append(f"| {s} | {p} | {variety} | {light} | " + " | ".join(map(str, row))
                             + " |")
    return lines


def paper003_table(reports: dict) -> list[str]:
    """Paper 003's figures of every row by variety (its Figure 5: red and green apples) and
    over all varieties by occlusion class (its Figure 6: fruit overlap)."""
    def f(v, fmt=".3f"):
        return "-" if v is None else format(v, fmt)

    lines = ["| segmenter | points | apples | localizable | recall % | RA | "
             f"CRR (E <= {CRR_TOLERANCE_MM:g} mm) | MCD mm | E mean / median mm "
             "| depth err % at 0.8-1.1 m (n) | FPS |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for (s, p), r in reports.items():
        pair_ms = [sc["timing_ms"]["total"] for sc in r["scenes"]]
        groups = {}   # name: (apple rows, paper 003 block)
        for variety in VARIETIES:
            scenes = [sc for sc in r["scenes"]
                      if scene_options(_scene_index(sc["scene"]))["variety"] == variety]
            names = {sc["scene"] for sc in scenes}
            rows = [a for a in r["apples"] if a["scene"] in names]
            groups[variety] = (rows, paper003_stereo(
                rows, sum(sc["n_reported"] for sc in scenes),
                sum(sc["n_matched"] for sc in scenes), pair_ms))
        groups["all"] = (r["apples"], r["paper003"])
        for cls in ("slight", "moderate", "severe"):   # "complete": never localizable
            groups[f"all, {cls} overlap"] = (
                [a for a in r["apples"] if a["occlusion_class"] == cls],
                r["paper003"]["by_occlusion"][cls])
        for name, (rows, b) in groups.items():
            n_loc = sum(a["localizable"] for a in rows)
            recall = sum(a["localizable"] and a["matched"] for a in rows) / n_loc if n_loc else None
            lines.append(
                f"| {s} | {p} | {name} | {n_loc} | {_pct(recall)} | {f(b['ra'])} | {f(b['crr'])} "
                f"| {f(b['mcd_mm'], '.2f')} | {f(b['e_mm']['mean'], '.2f')} / "
                f"{f(b['e_mm']['median'], '.2f')} | {f(b['depth_error_pct_800_1100'], '.2f')} "
                f"({b['n_800_1100']}) | {f(b['fps'], '.1f')} |")
    return lines


def plot(reports: dict, segmenters: list[str], points: list[str], path: Path) -> None:
    """One panel per segmenter: median 3D error per distance bin, one line per point method,
    matched apples as faint dots."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure


    cols = min(3, len(segmenters))
    rows = -(-len(segmenters) // cols)
    fig = Figure(figsize=(4.2 * cols, 3.4 * rows), dpi=100)
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False)).ravel()
    centres = [(lo + hi) / 2 for lo, hi in DISTANCE_BINS_M]
    colours = [f"C{k}" for k in range(len(points))]
    for ax, s in zip(axes, segmenters):
        for p, colour in zip(points, colours):
            r = reports[s, p]
            hit = [a for a in r["apples"] if a["matched"]]
            if hit:
                ax.scatter([a["distance_m"] for a in hit], [a["error_3d_mm"] for a in hit], s=4,
                           alpha=0.25, color=colour)
            med = [r["by_distance"][bin_label(lo, hi)]["error_3d_mm"]["median"]
                   for lo, hi in DISTANCE_BINS_M]
            ax.plot(centres, [np.nan if m is None else m for m in med], "o-", color=colour,
                    label=f"{p} (n={r['n_matched']})")
        ax.set_title(s)
        ax.set_xlabel("true distance (m)")
        ax.set_ylabel("3D centre error (mm)")
        ax.set_ylim(0, MATCH_GATE_M * 1e3 + 2)  # nothing above the gate is matched
        ax.legend(fontsize=7)
    for ax in axes[len(segmenters):]:
        ax.set_visible(False)
    fig.suptitle("3D centre error vs distance (lines: median per bin; dots: matched apples)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


def _names(text: str | None, valid: list[str], what: str) -> list[str]:
    if text is None:
        return valid
    names = [n.strip() for n in text.split(",") if n.strip()]
    # a registry entry with a model file (maskrcnn:FILE.pth, yolo:FILE.onnx) is valid too
    unknown = [n for n in names if n not in valid and n.partition(":")[0] not in valid]
    if unknown or not names:
        raise SystemExit(f"bench/stereo.py: expected {what} among {valid}, got {unknown or text!r}")
    return names


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=DEFAULT_COUNT,
                        help=f"number of pairs (default {DEFAULT_COUNT}; a multiple of 6 is balanced)")
    parser.add_argument("--segmenters", help=f"comma-separated subset of {[*SEGMENTERS, ORACLE]}")
    parser.add_argument("--points", help=f"comma-separated subset of {list(POINT_METHODS)}")
    parser.add_argument("--set", type=Path, default=DEFAULT_SET, help="scene cache folder")
    parser.add_argument("--seed", type=int, default=BENCH_SEED,
                        help=f"scene seed; {BENCH_SEED} is the reported set, {DEV_SEED} the "
                             "development set that parameters are chosen on")
    parser.add_argument("--diameter-mm", type=diameter_range_mm, metavar="MIN,MAX",
                        help="StereoConfig.diameter_range_m (default: none)")
    parser.add_argument("--md", type=Path, default=DEFAULT_MD, help="table (PNG beside it)")
    parser.add_argument("--maskrcnn-scale", type=float, metavar="S",
                        help="input scale of maskrcnn:FILE segmenters (default: their own)")
    args = parser.parse_args(argv)
    if args.count < 1:
        parser.error("expected --count >= 1")
    segmenters = _names(args.segmenters, [*SEGMENTERS, ORACLE], "segmenters")
    points = _names(args.points, list(POINT_METHODS), "point methods")

    wall = time.perf_counter()
    scene_dirs, render_s = ensure_set(args.set, args.count, args.seed)
    start = time.perf_counter()
    reports, failures = run(scene_dirs, segmenters, points, diameter_range_m=args.diameter_mm,
                            maskrcnn_scale=args.maskrcnn_scale)
    eval_s = time.perf_counter() - start

    reports_dir = args.set.with_name(f"{args.set.name}_reports")
    reports_dir.mkdir(parents=True, exist_ok=True)
    for (s, p), r in reports.items():
        (reports_dir / f"{s.replace('/', '_').replace(':', '_')}_{p}.json").write_text(json.dumps(r, indent=1) + "\n")
    any_report = next(iter(reports.values()))
    n_true, n_loc = any_report["n_true"], any_report["n_localizable"]
    occ = {c: g["n_true"] for c, g in any_report["by_occlusion"].items()}
    lighting = {k: 0 for k in LIGHTINGS}
    variety = {k: 0 for k in VARIETIES}
    rect = {True: 0, False: 0}
    effects = 0
    for k in range(args.count):
        o = scene_options(k)
        lighting[o["lighting"]] += 1
        variety[o["variety"]] += 1
        rect[o["rectified"]] += 1
        effects += o["camera_effects"]
    command = shlex.join([".venv/bin/python", "bench/stereo.py", *argv])
    png = args.md.with_suffix(".png")
    lines = [
        "# Stereo localization benchmark", "",
        f"Command: `{command}`  ", stamp_line(),
        f"fruitloc {fruitloc.__version__}; {args.count} synthetic pairs "
        f"{IMAGE_WH[0]}x{IMAGE_WH[1]}, seed {args.seed}, apples {DISTANCE_RANGE_M[0]}-"
        f"{DISTANCE_RANGE_M[1]} m; lighting " + ", ".join(f"{k} {v}" for k, v in lighting.items())
        + "; varieties " + ", ".join(f"{k} {v}" for k, v in variety.items())
        + f"; rigs rectified {rect[True]}, rotated + distorted {rect[False]}; camera effects "
          f"in {effects}.  ",
        f"True apples {n_true} ({n_loc} localizable: visible >= 50 % in both views); by "
        "occlusion class " + ", ".join(f"{k} {v}" for k, v in occ.items()) + ".  ",
        "Recall = matched localizable / localizable; precision = matched / reported (Hungarian on "
        "3D distance, 30 mm gate, so an apple off by more than 30 mm counts as missed and a false "
        "positive, never as a large error); errors over all matched apples; depth error = "
        "(z_reported - z_true) / ||p_true||; drops = left only + right only + unmatched; "
        "times are medians per pair on this machine (segmentation measured once per view and "
        "segmenter, see bench/stereo.py). `oracle` = truth visible masks (no segmentation "
        "error).", "",
        *table(reports), "",
        f"![error vs distance]({png.name})", "",
        "By variety x lighting stratum (`night` is a flash at the left camera):", "",
        *strata_table(reports), "",
        "Paper 003's figures (definitions: docs/results.md) by variety and, over every variety, "
        "by occlusion class; FPS is of every pair:", "",
        *paper003_table(reports), "",
        f"Rendering {render_s:.0f} s (0 when cached), evaluation {eval_s:.0f} s, "
        f"wall {time.perf_counter() - wall:.0f} s.",
    ]
    if failures:
        lines += ["", f"{len(failures)} failures (skipped):", ""]
        lines += [f"- `{f['scene']}` ({f['segmenter']}): {f['error']}" for f in failures]
    args.md.parent.mkdir(parents=True, exist_ok=True)
    args.md.write_text("\n".join(lines) + "\n")
    plot(reports, segmenters, points, png)
    print("\n".join(lines))
    print(f"wrote {args.md} and {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
