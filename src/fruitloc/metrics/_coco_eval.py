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

and, from :func:`fruitloc.evaluation.evaluate_detection`: ``config``, ``n_failed``,
``failures``.
"""

from __future__ import annotations

import contextlib
import io
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from fruitloc.errors import InputError, expect
from fruitloc.metrics._detection import DetectionCounts, box_iou
from fruitloc.metrics._paper003 import paper003_detection
from fruitloc.types import Instances

if TYPE_CHECKING:
    from fruitloc.datasets import LabelledImage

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
    from fruitloc.datasets import rle_encode   # not at import: stereo imports metrics

    if ann.polygon is not None:
        return [np.asarray(ann.polygon, np.float64).reshape(-1).tolist()]
    return rle_encode(ann.mask)


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two bool masks of one shape (0 when both are empty)."""
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 0.0


def truth_mask(ann, size_wh) -> np.ndarray:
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
        self._centre_px: list[float] = []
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
                entry["area"] = float(truth_mask(ann, truth.size_wh).sum())
            self._truth.append(entry)
        for box, mask, score, cls in zip(pred.boxes_xyxy, pred.masks, pred.scores, pred_cls):
            x1, y1, x2, y2 = (float(v) for v in box)
            det = {"image_id": image_id, "category_id": int(cls) + 1,
                   "bbox": [x1, y1, x2 - x1, y2 - y1], "score": float(score)}
            if self.masks:
                from fruitloc.datasets import rle_encode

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
                    a, b = pred.boxes_xyxy[p[r]], truth_boxes[t[k]]
                    self._centre_px.append(float(np.hypot((a[0] + a[2] - b[0] - b[2]) / 2,
                                                          (a[1] + a[3] - b[1] - b[3]) / 2)))
                    if self.masks:
                        ann = truth.annotations[t[k]]
                        self._mask_ious.append(mask_iou(pred.masks[p[r]],
                                                         truth_mask(ann, truth.size_wh)))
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
            "paper003": paper003_detection(counts["tp"], counts["fp"], counts["fn"],
                                           self._centre_px, self._ms),
            "pr_curve": pr,
            "images": self._rows,
        }


def _round(v: float, digits: int = 4) -> float:
    return round(float(v), digits)


def _undefined(v: float) -> float | None:
    """pycocotools writes -1 for a statistic with no truth (e.g. no small objects)."""
    return None if v < 0 else _round(v)
