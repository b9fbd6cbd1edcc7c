"""Pictures: annotated stereo and RGB-D pose results, and dataset labels."""

from fruitloc.viz._annotate import annotate_pose, annotate_stereo, mark_target
from fruitloc.viz._labels import draw_labels

__all__ = ["annotate_pose", "annotate_stereo", "draw_labels", "mark_target"]
