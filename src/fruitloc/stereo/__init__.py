"""Binocular localization (papers 000, 001, 002 s2.4-2.8): match, locate, triangulate.

``match_apples`` (template matching on the epipolar band, then IoU association) ->
``localize_pairs`` (per matched apple: by default ``"sphere"``, a sphere fitted to both views'
outlines, :mod:`._centre`; or the papers' ``"two"`` / ``"four"`` feature points per mask,
``feature_point_pairs``, triangulated with ``Z = f B / d``) -> ``rect_to_left`` (the physical
left camera's frame); ``localize_pair`` does one apple. ``"dense"`` (paper 003) takes each
apple's depth from a block-matching disparity map instead (:mod:`._dense`).
"""

from fruitloc.stereo._dense import DenseConfig, DenseMatcher, dense_position, disparity_px
from fruitloc.stereo._localize import PairLocation, localize_pair, localize_pairs, warm_up
from fruitloc.stereo._match import (
                                    DEFAULT_BAND_SLACK_PX,
                                    DEFAULT_MAX_COST,
                                    DEFAULT_MIN_IOU,
                                    DEFAULT_RELAXED_MAX_COST,
                                    StereoMatches,
                                    StereoPair,
                                    associate,
                                    border_cut_iou,
                                    match_apples,
                                    match_template_in_band,
                                    overlap_cost,
                                    search_band,
)
from fruitloc.stereo._points import (
                                    POINT_METHODS,
                                    PointMethod,
                                    feature_point_pairs,
                                    feature_points,
                                    point_method,
)
from fruitloc.stereo._triangulate import Triangulation, rect_to_left, triangulate

__all__ = [
    "DEFAULT_BAND_SLACK_PX", "DEFAULT_MAX_COST", "DEFAULT_MIN_IOU", "DEFAULT_RELAXED_MAX_COST",
    "DenseConfig", "DenseMatcher", "POINT_METHODS",
    "PairLocation", "PointMethod", "StereoMatches", "StereoPair", "Triangulation", "associate",
    "border_cut_iou",
    "feature_point_pairs", "feature_points", "localize_pair", "localize_pairs",
    "dense_position", "disparity_px", "match_apples",
    "match_template_in_band", "overlap_cost", "point_method", "rect_to_left", "search_band",
    "triangulate",
    "warm_up",
]
