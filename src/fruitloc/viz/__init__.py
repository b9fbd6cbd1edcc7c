"""Pictures: annotated stereo results."""

from fruitloc.viz._annotate import annotate_stereo

__all__ = ["annotate_stereo"]
