"""Detection and instance-segmentation quality of a segmenter on a labelled dataset.

COCO AP / AP50 / AP75 (pycocotools, boxes; masks too where every truth object has a polygon or
mask), precision / recall / F1 at IoU 0.5 (one-to-one Hungarian matching per image and class,
:class:`~fruitloc.metrics.DetectionCounts`), mean IoU of the matched pairs, and milliseconds
per image.

>>> ev = DetectionEval(("apple",), masks=False)
>>> ev.update(instances, labelled_image, time_ms=12.0)       # doctest: +SKIP
>>> report = ev.compute()                                    # doctest: +SKIP

Report fields (``report_version`` "1.0"; ``null`` where undefined):

- ``n_images``, ``n_truth``, ``n_predicted`` (predictions whose label is a dataset class),
  ``n_predicted_other_label`` (predictions of labels the dataset does not have: ignored);
- ``box`` and ``mask`` (``null`` without masks): ``{ap, ap50, ap75, ap_small, ap_medium,
  ap_large, ar100}``, pycocotools' ``stats`` (maxDets 100);
- ``precision``, ``recall``, ``f1``, ``tp``, ``fp``, ``fn`` at box IoU >= 0.5 over all
  predictions, ``mean_iou`` (box IoU of those matches), ``mean_mask_iou``;
- ``ms_per_image`` ``{n, median, mean}`` (the segmenter call only), ``pr_curve``
  ``{recall: 101 points, box_iou50, box_iou75, mask_iou50}`` (precision, category mean, -1
  where undefined), ``images`` (per image: image, n_truth, n_predicted, tp, ms);

and, from :func:`evaluate_detection`: ``config``, ``n_failed``, ``failures``.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from fruitloc.datasets import Dataset, LabelledImage, rle_encode
from fruitloc.errors import FruitlocError, InputError, expect
from fruitloc.metrics._detection import DetectionCounts, box_iou
from fruitloc.types import Instances

REPORT_VERSION = "1.0"
IOU_MATCH = 0.5
COCO_STATS = ("ap", "ap50", "ap75", "ap_small", "ap_medium", "ap_large")
AR100_INDEX = 8  # pycocotools stats[8]: AR at maxDets 100


def _quiet():
    """pycocotools prints progress to stdout; nothing below the CLI prints."""
    return contextlib.redirect_stdout(io.StringIO())


def _coco_api():
    try:
        from pycocotools.coco import COCO
        from pycocotools.cocoeval import COCOeval
    except ImportError:  # pragma: no cover - in the eval/dev extras
        raise InputError("expected pycocotools for COCO AP (pip install fruitloc[eval]), got "
                         "none installed") from None
    return COCO, COCOeval


def _truth_segmentation(ann, size_wh) -> Any:
    if ann.polygon is not None:
        return [np.asarray(ann.polygon, np.float64).reshape(-1).tolist()]
    return rle_encode(ann.mask)


def _mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 0.0


def _truth_mask(ann, size_wh) -> np.ndarray:
    """The annotation's mask; a polygon is rasterised by pycocotools, as COCOeval does."""
    from fruitloc.datasets import rle_decode
    from pycocotools import mask as mask_api

    if ann.mask is not None:
        return ann.mask
    w, h = size_wh
    rle = mask_api.frPyObjects([np.asarray(ann.polygon, np.float64).reshape(-1).tolist()], h, w)
    return rle_decode(mask_api.merge(rle))


class DetectionEval:
    """Accumulates predictions and truth image by image; :meth:`compute` gives the report.

    Parameters
    ----------
    class_names : the dataset's classes; predictions are matched to truth by label name.
    masks : also evaluate masks (every truth object must have a polygon or mask).
    """

    def __init__(self, class_names: tuple[str, ...], *, masks: bool = False) -> None:
        expect(len(class_names) > 0, "at least one class name", list(class_names))
        self.class_names = tuple(class_names)
        self.masks = bool(masks)
        self.reset()

    def reset(self) -> None:
        self._images: list[dict] = []
        self._truth: list[dict] = []
        self._dets: list[dict] = []
        self._counts = DetectionCounts()
        self._ious: list[float] = []
        self._mask_ious: list[float] = []
        self._ms: list[float] = []
        self._rows: list[dict] = []
        self._other = 0

    def update(self, predicted: Instances, truth: LabelledImage, *,
               time_ms: float | None = None) -> None:
        """Add one image: the segmenter's ``predicted`` instances and the ``truth``."""
        w, h = truth.size_wh
        expect(predicted.image_hw == (h, w), f"predictions of the image size {(h, w)}",
               predicted.image_hw)
        image_id = len(self._images) + 1
        self._images.append({"id": image_id, "width": int(w), "height": int(h),
                             "file_name": str(truth.image_path)})
        names = [predicted.label_names[int(i)] for i in predicted.labels]
        keep = np.array([n in self.class_names for n in names], bool)
        self._other += int((~keep).sum())
        pred_cls = np.array([self.class_names.index(n) for n, k in zip(names, keep) if k], int)
        pred = predicted.select(keep)
        for ann in truth.annotations:
            x1, y1, x2, y2 = ann.box_xyxy
            entry = {"id": len(self._truth) + 1, "image_id": image_id,
                     "category_id": self.class_names.index(ann.label) + 1,
                     "bbox": [x1, y1, x2 - x1, y2 - y1], "area": (x2 - x1) * (y2 - y1),
                     "iscrowd": 0}
            if self.masks:
                entry["segmentation"] = _truth_segmentation(ann, truth.size_wh)
                entry["area"] = float(_truth_mask(ann, truth.size_wh).sum())
            self._truth.append(entry)
        for box, mask, score, cls in zip(pred.boxes_xyxy, pred.masks, pred.scores, pred_cls):
            x1, y1, x2, y2 = (float(v) for v in box)
            det = {"image_id": image_id, "category_id": int(cls) + 1,
                   "bbox": [x1, y1, x2 - x1, y2 - y1], "score": float(score)}
            if self.masks:
                det["segmentation"] = rle_encode(mask)
            self._dets.append(det)
        truth_cls = np.array([self.class_names.index(a.label) for a in truth.annotations], int)
        truth_boxes = np.array([a.box_xyxy for a in truth.annotations], np.float64).reshape(-1, 4)
        tp_before = self._counts.tp
        for c in range(len(self.class_names)):
            p, t = np.flatnonzero(pred_cls == c), np.flatnonzero(truth_cls == c)
            self._counts.update(pred.boxes_xyxy[p], truth_boxes[t], IOU_MATCH)
            iou = box_iou(pred.boxes_xyxy[p], truth_boxes[t])
            if not iou.size:
                continue
            rows, cols = linear_sum_assignment(-iou)
            for r, k in zip(rows, cols):
                if iou[r, k] >= IOU_MATCH:
                    self._ious.append(float(iou[r, k]))
                    if self.masks:
                        ann = truth.annotations[t[k]]
                        self._mask_ious.append(_mask_iou(pred.masks[p[r]],
                                                         _truth_mask(ann, truth.size_wh)))
        if time_ms is not None:
            self._ms.append(float(time_ms))
        self._rows.append({"image": str(truth.image_path), "n_truth": len(truth.annotations),
                           "n_predicted": len(pred), "tp": self._counts.tp - tp_before,
                           "ms": None if time_ms is None else round(float(time_ms), 2)})

    def _coco(self, iou_type: str) -> tuple[dict | None, dict[str, list]]:
        if not self._truth:
            return None, {}
        COCO, COCOeval = _coco_api()
        with _quiet():
            gt = COCO()
            gt.dataset = {"images": self._images, "annotations": self._truth,
                          "categories": [{"id": i + 1, "name": n}
                                         for i, n in enumerate(self.class_names)]}
            gt.createIndex()
            if not self._dets:
                zeros = dict.fromkeys(COCO_STATS + ("ar100",), 0.0)
                return zeros, {}
            drop = "segmentation" if iou_type == "bbox" else "bbox"
            dt = gt.loadRes([{k: v for k, v in d.items() if k != drop} for d in self._dets])
            ev = COCOeval(gt, dt, iou_type)
            ev.params.catIds = sorted({a["category_id"] for a in self._truth})
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
        stats = {k: _undefined(v) for k, v in zip(COCO_STATS, ev.stats)}
        stats["ar100"] = _undefined(ev.stats[AR100_INDEX])
        prec = ev.eval["precision"]  # [T, R, K, A, M]: IoU, recall, class, area, maxDets

        def curve(t: int) -> list[float]:
            p = prec[t, :, :, 0, -1]
            valid = p > -1
            mean = np.where(valid.any(axis=1), (p * valid).sum(axis=1)
                            / np.maximum(valid.sum(axis=1), 1), -1.0)
            return np.round(mean, 4).tolist()

        t50 = int(np.argmin(np.abs(ev.params.iouThrs - 0.5)))
        t75 = int(np.argmin(np.abs(ev.params.iouThrs - 0.75)))

        def class_ap(k: int, thresholds: slice) -> float | None:
            p = prec[thresholds, :, k, 0, -1]
            return _round(p[p > -1].mean()) if (p > -1).any() else None

        # Per class (COCOeval's own per-category precision): AP over IoU 0.5:0.95 and AP50.
        stats["per_class"] = {
            self.class_names[cat - 1]: {"ap": class_ap(k, slice(None)),
                                        "ap50": class_ap(k, slice(t50, t50 + 1))}
            for k, cat in enumerate(ev.params.catIds)}
        return stats, {"recall": np.round(ev.params.recThrs, 2).tolist(),
                       "iou50": curve(t50), "iou75": curve(t75)}

    def compute(self) -> dict[str, Any]:
        box, box_curve = self._coco("bbox")
        mask, mask_curve = self._coco("segm") if self.masks else (None, {})
        counts = self._counts.compute()
        ms = np.asarray(self._ms)
        pr = {"recall": box_curve.get("recall", []), "box_iou50": box_curve.get("iou50", []),
              "box_iou75": box_curve.get("iou75", []), "mask_iou50": mask_curve.get("iou50", [])}
        return {
            "report_version": REPORT_VERSION,
            "class_names": list(self.class_names),
            "n_images": len(self._images),
            "n_truth": len(self._truth),
            "n_predicted": len(self._dets),
            "n_predicted_other_label": self._other,
            "box": box,
            "mask": mask,
            "iou_threshold": IOU_MATCH,
            "precision": _round(counts["precision"]), "recall": _round(counts["recall"]),
            "f1": _round(counts["f1"]),
            "tp": counts["tp"], "fp": counts["fp"], "fn": counts["fn"],
            "mean_iou": _round(np.mean(self._ious)) if self._ious else None,
            "mean_mask_iou": _round(np.mean(self._mask_ious)) if self._mask_ious else None,
            "ms_per_image": {"n": int(ms.size),
                             "median": _round(np.median(ms), 2) if ms.size else None,
                             "mean": _round(ms.mean(), 2) if ms.size else None},
            "pr_curve": pr,
            "images": self._rows,
        }


def _round(v: float, digits: int = 4) -> float:
    return round(float(v), digits)


def _undefined(v: float) -> float | None:
    """pycocotools writes -1 for a statistic with no truth (e.g. no small objects)."""
    return None if v < 0 else _round(v)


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
    from fruitloc.metrics._stereo_eval import write_report

    return write_report(report, out_path_stem, markdown_detection, plot_detection)
