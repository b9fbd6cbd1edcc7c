"""Pipelines: the stages composed for the common jobs (:class:`StereoLocator` on stereo pairs;
the second process that segments the right view beside the left, :mod:`._view_process`)."""

from fruitloc._names import DEFAULT_MIN_DEPTH_M, DEFAULT_POINTS
from fruitloc.pipeline._stereo import (StereoConfig, StereoLocator, StereoResult,
                                       locator_segmenter, shared_apple_segmenter)

__all__ = ["DEFAULT_MIN_DEPTH_M", "DEFAULT_POINTS", "StereoConfig", "StereoLocator",
           "StereoResult", "locator_segmenter", "shared_apple_segmenter"]
