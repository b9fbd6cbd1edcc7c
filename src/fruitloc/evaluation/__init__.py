"""Evaluation runs: pipelines against truth, written as JSON + Markdown + plots.

Above :mod:`fruitloc.pipeline` (it runs the pipelines) and :mod:`fruitloc.metrics` (whose pure
accumulators it fills): ``fruitloc eval stereo`` is :func:`evaluate_stereo`, ``fruitloc eval
detect`` is :func:`evaluate_detection`.
"""

from fruitloc.evaluation._detect import (evaluate_detection, markdown_detection,
                                         plot_detection, write_detection_report)
from fruitloc.evaluation._stereo import (evaluate_stereo, find_scene_dirs, report_paths,
                                         write_eval_report, write_report)

__all__ = ["evaluate_detection", "evaluate_stereo", "find_scene_dirs", "markdown_detection",
           "plot_detection", "report_paths", "write_detection_report", "write_eval_report",
           "write_report"]
