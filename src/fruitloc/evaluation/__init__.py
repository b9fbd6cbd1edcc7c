"""Evaluation runs: pipelines against truth, written as JSON + Markdown + plots.

Above :mod:`fruitloc.pipeline` (it runs the pipelines) and :mod:`fruitloc.metrics` (whose pure
accumulators it fills): ``fruitloc eval stereo`` is :func:`evaluate_stereo`, ``fruitloc eval
detect`` is :func:`evaluate_detection`, ``fruitloc eval pose`` is :func:`evaluate_pose`;
:func:`disparity_errors` scores a dense disparity map against a rendered scene.
"""

from fruitloc.evaluation._detect import (evaluate_detection, markdown_detection,
                                         plot_detection, write_detection_report)
from fruitloc.evaluation._disparity import disparity_errors
from fruitloc.evaluation._pose import evaluate_pose, find_frame_dirs, write_pose_report
from fruitloc.evaluation._stereo import (evaluate_stereo, find_scene_dirs, report_paths,
                                         write_eval_report, write_report)

__all__ = ["disparity_errors", "evaluate_detection", "evaluate_pose", "evaluate_stereo",
           "find_frame_dirs", "find_scene_dirs", "markdown_detection", "plot_detection", "report_paths",
           "write_detection_report", "write_eval_report", "write_pose_report", "write_report"]
