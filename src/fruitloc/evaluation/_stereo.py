"""Evaluate :class:`~fruitloc.pipeline.StereoLocator` on rendered scenes against their truth.

>>> report = evaluate_stereo(find_scene_dirs("scenes"), StereoConfig())   # doctest: +SKIP
>>> write_eval_report(report, "out/eval")   # out/eval.json, .md, .png    # doctest: +SKIP

Report fields (``report_version`` "1.0"; JSON-ready, ``null`` for undefined statistics): the
fields of :meth:`LocalizationEval.compute` —

- ``definitions`` (gate, localizable rule, error and bin definitions), ``n_scenes``,
  ``n_true``, ``n_localizable``, ``n_matched``, ``n_matched_localizable``, ``n_reported``,
  ``n_matched_reported``, ``n_false_positives``, ``recall``, ``precision``;
- ``error_3d_mm``, ``abs_depth_error_pct`` ``{n, mean, median, p95}`` and ``depth_error_pct``
  (signed) ``{n, mean, median}``;
- ``by_distance`` ``{"0.5-0.8": {range_m, n_true, ..., recall, error_3d_mm, ...}, ...}``,
  ``n_outside_bins``, ``by_occlusion`` ``{slight, moderate, severe, complete}`` (same fields);
- ``paper003`` ``{ra, crr, mcd_mm, e_mm, depth_error_pct_800_1100, n_800_1100, fps,
  by_occlusion}`` (paper 003's figures, defined in :mod:`fruitloc.metrics._paper003`);
- ``dropped`` ``{left_only, right_only, unmatched, unlocalized, total}`` (total = the
  first three), ``spread`` (mean ``sd_m``, ``lp``, ``cov``, ``pa`` of reported apples and their
  counts), ``timing_ms`` ``{stage: {n, mean, median}}`` per pair;
- ``scenes`` (one row per evaluated scene: counts, rejected, timing_ms) and ``apples`` (one
  row per true apple: scene, truth_id, distance_m, distance_bin, occlusion_class,
  visible_fraction, localizable, matched, reported_index, error_3d_mm, deviation_mm,
  depth_error_pct);

and, added here, ``config`` (segmenter, points, max_match_cost, min_iou), ``n_failed`` and
``failures`` (``[{scene, error}]``: scenes that could not be read or located, skipped).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fruitloc.errors import FruitlocError, InputError
from fruitloc.metrics._localization import LocalizationEval, markdown, plot_report

if TYPE_CHECKING:
    from fruitloc.pipeline import StereoConfig
    from fruitloc.synth import LoadedScene
    from fruitloc.types import Instances

# What a bad scene folder raises: our own errors, unreadable files, malformed truth.json
# (JSONDecodeError is a ValueError; a missing key a KeyError).
_SCENE_ERRORS = (FruitlocError, OSError, ValueError, KeyError, TypeError)
REPORT_SUFFIXES = (".json", ".md", ".png")


def find_scene_dirs(data_dir: str | os.PathLike) -> list[Path]:
    """The scene folders of ``data_dir``, sorted: sub-folders named ``scene_*`` (as
    :func:`~fruitloc.synth.synth_stereo` writes) or holding a ``truth.json``.

    A ``scene_*`` folder without truth.json is still listed, so that the evaluation reports it
    as a failure instead of skipping it silently. Raises :class:`InputError` when ``data_dir``
    is no folder or holds no scene.
    """
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise InputError(f"expected a folder of scene folders, got no folder at {data_dir}")
    dirs = [p for p in sorted(data_dir.iterdir()) if p.is_dir() and not p.name.startswith(".")
            and (p.name.startswith("scene_") or (p / "truth.json").is_file())]
    if not dirs:
        raise InputError(f"expected scene folders (scene_*/ with truth.json) in {data_dir}, "
                         f"got none")
    return dirs


def evaluate_stereo(scene_dirs: Iterable[str | os.PathLike], config: StereoConfig | None = None,
                    *, progress: bool = True,
                    segmenter_for_scene: Callable[[LoadedScene], Callable[..., Instances]]
                    | None = None) -> dict[str, Any]:
    """Run :class:`~fruitloc.pipeline.StereoLocator` on every scene and compare with its truth.

    Parameters
    ----------
    scene_dirs : scene folders (``load_scene`` layout: left/right.png, rig.yaml, truth.json).
    config : :class:`~fruitloc.pipeline.StereoConfig` (default ``StereoConfig()``). Its
        segmenter is built once; a locator is built per scene (each scene has its own rig).
    progress : show a progress bar (only when stderr is a terminal).
    segmenter_for_scene : optional ``(LoadedScene) -> segmenter`` used instead of
        ``config.segmenter`` (e.g. an oracle built from the scene's truth masks).

    Returns
    -------
    dict, the report (module docstring). A scene that fails to load or locate is listed in
    ``failures``, counted in ``n_failed`` and skipped; the others go on.
    """
    from tqdm import tqdm

    from fruitloc.pipeline import StereoConfig, StereoLocator, locator_segmenter
    from fruitloc.synth import load_scene

    config = StereoConfig() if config is None else config
    if not isinstance(config, StereoConfig):
        raise InputError(f"expected a StereoConfig, got {type(config).__name__}")
    scene_dirs = [Path(p) for p in scene_dirs]
    if segmenter_for_scene is None:
        locator_segmenter(config)  # a bad name or scale fails here, once; the locators share it
    ev = LocalizationEval()
    failures: list[dict[str, str]] = []
    bar = tqdm(scene_dirs, desc=f"eval {config.segmenter}/{config.points}", unit="pair",
               disable=not (progress and sys.stderr.isatty()))
    for scene_dir in bar:
        try:
            scene = load_scene(scene_dir)
            # None: the locator's own (config.segmenter, built once and shared by every locator)
            seg = segmenter_for_scene(scene) if segmenter_for_scene is not None else None
            result = StereoLocator(scene.rig, config, segmenter=seg).locate(scene.left, scene.right)
            ev.update_from_result(result, with_calyx_pixels(scene), scene=scene_dir.name)
        except _SCENE_ERRORS as exc:
            failures.append({"scene": scene_dir.name, "path": str(scene_dir),
                             "error": f"{type(exc).__name__}: {exc}"})
    report = ev.compute()
    report["config"] = asdict(config) if segmenter_for_scene is None else \
        {**asdict(config), "segmenter": "custom"}
    report["n_failed"] = len(failures)
    report["failures"] = failures
    return report


def with_calyx_pixels(scene: LoadedScene) -> list[dict]:
    """The scene's truth apples, each with ``calyx_pixels`` {left, right}: its visible calyx
    basin's pixel count in each view (from the calyx label maps; none for older folders)."""
    apples = [dict(a) for a in scene.truth["apples"]]
    if scene.left_calyx is None or scene.right_calyx is None:
        return apples
    import numpy as np

    counts = [np.bincount(m.ravel(), minlength=len(apples) + 1)
              for m in (scene.left_calyx, scene.right_calyx)]
    for k, a in enumerate(apples):
        a["calyx_pixels"] = {"left": int(counts[0][k + 1]), "right": int(counts[1][k + 1])}
    return apples


def report_paths(out_path_stem: str | os.PathLike) -> dict[str, Path]:
    """``{"json", "md", "png"}`` paths of a report stem; a ``.json`` (``.md``, ``.png``) suffix
    is taken off first, so ``out/eval`` and ``out/eval.json`` both give ``out/eval.json``, ..."""
    stem = Path(out_path_stem)
    if stem.suffix.lower() in REPORT_SUFFIXES:
        stem = stem.with_suffix("")
    if not stem.name:
        raise InputError(f"expected a report path stem such as out/eval, got {out_path_stem!r}")
    return {s[1:]: stem.parent / (stem.name + s) for s in REPORT_SUFFIXES}


def write_report(report: dict[str, Any], out_path_stem: str | os.PathLike,
                 markdown_fn: Callable[[dict], str], plot_fn: Callable[[dict, Path], None]
                 ) -> dict[str, Path]:
    """Write ``STEM.json`` (the report), ``STEM.md`` (``markdown_fn``) and ``STEM.png``
    (``plot_fn``), each atomically. Returns the three paths."""
    from fruitloc._io import write_json, write_text

    paths = report_paths(out_path_stem)
    write_json(paths["json"], report)
    write_text(paths["md"], markdown_fn(report) + "\n")
    plot_fn(report, paths["png"])
    return paths


def write_eval_report(report: dict[str, Any], out_path_stem: str | os.PathLike) -> dict[str, Path]:
    """The stereo report as ``STEM.json``, ``STEM.md`` (:func:`markdown`) and ``STEM.png``
    (:func:`plot_report`)."""
    return write_report(report, out_path_stem, markdown, plot_report)
