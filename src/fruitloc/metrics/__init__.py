"""Metrics: detection (IoU, precision/recall) and localization spread (SD, LP, CoV, PA)."""

from fruitloc.metrics._detection import DetectionCounts, box_iou
from fruitloc.metrics._spread import (DepthSpread, coefficient_of_variation, depth_sd,
                                      depth_spread, localization_precision,
                                      positioning_accuracy)

__all__ = ["DetectionCounts", "box_iou", "DepthSpread", "coefficient_of_variation", "depth_sd",
           "depth_spread", "localization_precision", "positioning_accuracy"]
