"""Metrics: detection (IoU, precision/recall, COCO AP: :func:`evaluate_detection`), localization spread (SD, LP, CoV, PA) and
localization accuracy against ground truth (:class:`LocalizationEval`, :func:`evaluate_stereo`)."""

from fruitloc.metrics._detection import DetectionCounts, box_iou
from fruitloc.metrics._coco_eval import (DetectionEval, evaluate_detection,
                                        markdown_detection, plot_detection,
                                        write_detection_report)
from fruitloc.metrics._localization import (DISTANCE_BINS_M, LOCALIZABLE_MIN_VISIBLE,
                                            MATCH_GATE_M, LocalizationEval, bin_label, markdown,
                                            match_to_truth, plot_report)
from fruitloc.metrics._spread import (DepthSpread, coefficient_of_variation, depth_sd,
                                      depth_spread, localization_precision,
                                      positioning_accuracy)
from fruitloc.metrics._stereo_eval import (evaluate_stereo, find_scene_dirs, report_paths,
                                           write_eval_report)

__all__ = ["DISTANCE_BINS_M", "DetectionCounts", "DetectionEval", "evaluate_detection",
           "markdown_detection", "plot_detection", "write_detection_report", "LOCALIZABLE_MIN_VISIBLE", "LocalizationEval",
           "MATCH_GATE_M", "bin_label", "box_iou", "DepthSpread", "coefficient_of_variation",
           "depth_sd", "depth_spread", "evaluate_stereo", "find_scene_dirs",
           "localization_precision", "markdown", "match_to_truth", "plot_report",
           "positioning_accuracy", "report_paths", "write_eval_report"]
