"""Detection metrics: box IoU (paper 000 Eq. 6) and precision / recall at an IoU threshold."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment


def box_iou(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """Pairwise intersection over union of ``(x1, y1, x2, y2)`` boxes.

    Parameters
    ----------
    boxes_a : ndarray of shape (N, 4), pixels
    boxes_b : ndarray of shape (M, 4), pixels

    Returns
    -------
    ndarray of shape (N, M), float64 in [0, 1]; 0 where a union is empty.

    >>> box_iou(np.array([[0, 0, 2, 2]]), np.array([[1, 0, 3, 2]])).round(4).tolist()
    [[0.3333]]
    """
    a = np.asarray(boxes_a, np.float64).reshape(-1, 4)
    b = np.asarray(boxes_b, np.float64).reshape(-1, 4)
    iw = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    ih = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(iw, 0, None) * np.clip(ih, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


@dataclass
class DetectionCounts:
    """True positives, false positives and false negatives, accumulated over images."""

    tp: int = 0
    fp: int = 0
    fn: int = 0

    def update(self, predicted_xyxy: np.ndarray, truth_xyxy: np.ndarray,
               iou_threshold: float = 0.5) -> None:
        """Add one image: predictions and truths matched one-to-one (Hungarian on IoU)."""
        iou = box_iou(predicted_xyxy, truth_xyxy)
        matched = 0
        if iou.size:
            rows, cols = linear_sum_assignment(-iou)
            matched = int((iou[rows, cols] >= iou_threshold).sum())
        self.tp += matched
        self.fp += iou.shape[0] - matched
        self.fn += iou.shape[1] - matched

    def reset(self) -> None:
        self.tp = self.fp = self.fn = 0

    def compute(self) -> dict[str, float]:
        """``precision``, ``recall`` and ``f1`` (0 where undefined)."""
        p = self.tp / (self.tp + self.fp) if self.tp + self.fp else 0.0
        r = self.tp / (self.tp + self.fn) if self.tp + self.fn else 0.0
        f1 = 2 * p * r / (p + r) if p + r else 0.0
        return {"precision": p, "recall": r, "f1": f1, "tp": self.tp, "fp": self.fp, "fn": self.fn}
