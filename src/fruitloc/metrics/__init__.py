"""Metrics: detection (IoU, precision/recall) and localization spread (SD, LP, CoV, PA)."""

from fruitloc.metrics._detection import DetectionCounts, box_iou

__all__ = ["DetectionCounts", "box_iou"]
