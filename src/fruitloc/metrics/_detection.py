"""Detection metrics: box IoU (paper 000 Eq. 6) and precision / recall at an IoU threshold."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from fruitloc._geometry import box_iou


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
