"""Detection evaluation runs: a segmenter over a labelled dataset, and its report files.

:func:`evaluate_detection` runs a segmenter over every image of a
:class:`~fruitloc.datasets.Dataset` into a :class:`~fruitloc.metrics.DetectionEval` (the
report's fields are listed there) and adds ``config``, ``n_failed`` and ``failures``;
:func:`write_detection_report` writes it as JSON, Markdown and a precision-recall plot.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from fruitloc.datasets import Dataset
from fruitloc.errors import FruitlocError, expect
from fruitloc.evaluation._stereo import write_report
from fruitloc.metrics import DetectionEval
from fruitloc.types import Instances


def evaluate_detection(dataset: Dataset, segmenter: Callable[[np.ndarray], Instances], *,
                       segmenter_name: str = "custom", progress: bool = True
                       ) -> dict[str, Any]:
    """Run ``segmenter`` on every image of ``dataset`` and compare with its annotations.

    Masks are evaluated when every annotation has a polygon or mask. An image that cannot be
    read or segmented is listed in ``failures``, counted in ``n_failed`` and skipped.
    Returns the report (module docstring) plus ``config``, ``n_failed``, ``failures``.
    """
    from tqdm import tqdm

    from fruitloc._io import read_image

    expect(isinstance(dataset, Dataset), "a Dataset", type(dataset).__name__)
    ev = DetectionEval(dataset.class_names or ("apple",), masks=dataset.has_shapes)
    failures = [{"image": s.path, "error": s.error} for s in dataset.skipped]
    bar = tqdm(dataset.images, desc=f"eval detect {segmenter_name}", unit="image",
               disable=not (progress and sys.stderr.isatty()))
    for labelled in bar:
        try:
            image = read_image(labelled.image_path)
            expect(image.shape[1::-1] == tuple(labelled.size_wh),
                   f"the annotated size {labelled.size_wh} for {labelled.image_path}",
                   image.shape[1::-1])
            t0 = time.perf_counter()
            predicted = segmenter(image)
            ms = (time.perf_counter() - t0) * 1e3
            ev.update(predicted, labelled, time_ms=ms)
        except FruitlocError as exc:
            failures.append({"image": str(labelled.image_path), "error": str(exc)})
    report = ev.compute()
    report["config"] = {"segmenter": segmenter_name, "masks": ev.masks}
    report["n_failed"] = len(failures)
    report["failures"] = failures
    return report


def markdown_detection(report: dict[str, Any]) -> str:
    """The report as a short Markdown page."""
    def f(v, digits=3):
        return "n/a" if v is None else f"{v:.{digits}f}"

    cfg = report.get("config", {})
    lines = [f"# Detection evaluation: segmenter `{cfg.get('segmenter', '?')}`", ""]
    if cfg.get("data"):
        lines += [f"Data: `{cfg['data']}` ({cfg.get('format', '?')}"
                  + (f", split `{cfg['split']}`" if cfg.get("split") else "") + ")", ""]
    lines += [f"{report['n_images']} images, {report['n_truth']} true objects, "
              f"{report['n_predicted']} predictions; {report.get('n_failed', 0)} images failed.",
              "", "| metric | box | mask |", "|---|---|---|"]
    box, mask = report["box"] or {}, report["mask"] or {}
    for key, name in (("ap", "AP (0.50:0.95)"), ("ap50", "AP50"), ("ap75", "AP75"),
                      ("ar100", "AR100")):
        lines.append(f"| {name} | {f(box.get(key))} | {f(mask.get(key)) if mask else 'n/a'} |")
    for cls, b in (box.get("per_class") or {}).items():
        m = (mask.get("per_class") or {}).get(cls, {})
        lines.append(f"| {cls}: AP / AP50 | {f(b['ap'])} / {f(b['ap50'])} | "
                     + (f"{f(m.get('ap'))} / {f(m.get('ap50'))}" if mask else "n/a") + " |")
    ms = report["ms_per_image"]
    lines += ["", f"At IoU {report['iou_threshold']}: precision {f(report['precision'])}, "
              f"recall {f(report['recall'])}, F1 {f(report['f1'])} (TP {report['tp']}, "
              f"FP {report['fp']}, FN {report['fn']}); mean IoU of matches "
              f"{f(report['mean_iou'])}"
              + (f", mean mask IoU {f(report['mean_mask_iou'])}"
                 if report.get("mean_mask_iou") is not None else "") + ".",
              "", f"Time: median {f(ms['median'], 1)} ms per image (mean {f(ms['mean'], 1)}, "
              f"n {ms['n']}), segmenter only."]
    p3 = report.get("paper003")
    if p3:
        lines += ["", f"Paper 003's figures: RA {f(p3['ra'])}, CRR {f(p3['crr'])}, MCD "
                  f"{f(p3['mcd_px'], 1)} px (box centres), FPS {f(p3['fps'], 1)}."]
    return "\n".join(lines)


def plot_detection(report: dict[str, Any], path: str | os.PathLike) -> None:
    """The precision-recall curves (box IoU 0.5 and 0.75, mask IoU 0.5) as a PNG, atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fruitloc._io import write_atomic

    pr = report["pr_curve"]
    fig, ax = plt.subplots(figsize=(5, 4), dpi=100)
    for key, name in (("box_iou50", "box IoU 0.5"), ("box_iou75", "box IoU 0.75"),
                      ("mask_iou50", "mask IoU 0.5")):
        p = np.asarray(pr.get(key) or [], np.float64)
        if p.size:
            r = np.asarray(pr["recall"])
            ok = p >= 0
            ax.plot(r[ok], p[ok], label=name)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    box = report["box"] or {}
    ap50 = box.get("ap50")
    ax.set_title(f"{report.get('config', {}).get('segmenter', '')}: box AP50 "
                 f"{'n/a' if ap50 is None else f'{ap50:.3f}'}")
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend(loc="lower left")
    fig.tight_layout()
    write_atomic(Path(path), lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)


def write_detection_report(report: dict[str, Any], out_path_stem: str | os.PathLike
                           ) -> dict[str, Path]:
    """Write ``STEM.json``, ``STEM.md`` and ``STEM.png`` atomically; returns the paths."""
    return write_report(report, out_path_stem, markdown_detection, plot_detection)
