"""Pictures: annotated stereo results and dataset labels."""

from fruitloc.viz._annotate import annotate_stereo
from fruitloc.viz._labels import draw_labels

__all__ = ["annotate_stereo", "draw_labels"]
