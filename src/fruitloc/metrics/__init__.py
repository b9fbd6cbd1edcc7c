"""Metrics, pure accumulators with typed results: detection (IoU, precision/recall, COCO AP:
:class:`DetectionEval`), localization spread (SD, LP, CoV, PA) and localization accuracy
against ground truth (:class:`LocalizationEval`), paper 003's figures (:func:`paper003_stereo`,
:func:`paper003_detection`). The runs that fill them from pipelines and
write reports are :mod:`fruitloc.evaluation`."""

from fruitloc.metrics._detection import DetectionCounts, box_iou
from fruitloc.metrics._coco_eval import DetectionEval, mask_iou, truth_mask
from fruitloc.metrics._localization import (DISTANCE_BINS_M, LOCALIZABLE_MIN_VISIBLE,
                                            MATCH_GATE_M, LocalizationEval, bin_label, markdown,
                                            match_to_truth, plot_report)
from fruitloc.metrics._paper003 import (CRR_TOLERANCE_MM, DEPTH_RANGE_M, paper003_detection,
                                         paper003_stereo)
from fruitloc.metrics._spread import (DepthSpread, coefficient_of_variation, depth_sd,
                                      depth_spread, localization_precision,
                                      positioning_accuracy)

__all__ = ["CRR_TOLERANCE_MM", "DEPTH_RANGE_M", "DISTANCE_BINS_M", "DetectionCounts", "DetectionEval", "LOCALIZABLE_MIN_VISIBLE",
           "LocalizationEval", "MATCH_GATE_M", "bin_label", "box_iou", "DepthSpread",
           "coefficient_of_variation", "depth_sd", "depth_spread", "localization_precision",
           "markdown", "mask_iou", "match_to_truth", "paper003_detection", "paper003_stereo",
           "plot_report", "positioning_accuracy",
           "truth_mask"]
