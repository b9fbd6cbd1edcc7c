"""Facts that several layers repeat, in one leaf module (it imports nothing), so that the CLI
can build its parser without loading OpenCV or numba. Each registry checks its own entries
against these at import (tests/test_names.py)."""

from __future__ import annotations

#: Image files fruitloc reads (lower-case suffixes).
IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
#: Annotation formats (:data:`fruitloc.datasets.FORMATS`).
DATA_FORMATS: tuple[str, ...] = ("labelme", "via", "voc", "coco", "yolo")
#: Paper 002's occlusion classes (share of the fruit hidden): slight < 30 %, moderate 30-60 %,
#: severe 60-90 %, complete > 90 %; truth.json's ``occlusion_class``.
OCCLUSION_CLASSES: tuple[str, ...] = ("slight", "moderate", "severe", "complete")
#: The segmentation registry's names (:data:`fruitloc.segmentation.SEGMENTERS`).
SEGMENTER_NAMES: tuple[str, ...] = ("color", "hue", "otsu-r", "otsu-a", "chromatic", "kmeans",
                                    "kmeans+refine", "yolo", "boxes+color", "yolo+color",
                                    "yolo+refine", "maskrcnn")
#: Those with a learned model and a score threshold (``--conf``, ``--ap-conf``).
LEARNED_SEGMENTERS: tuple[str, ...] = ("yolo", "boxes+color", "yolo+color", "yolo+refine",
                                       "maskrcnn")
#: The segmenter ``locate``, ``segment`` and ``eval`` use unless told otherwise: the learned
#: model's apples with GrabCut outlines, the best of every variety x light stratum of the
#: stereo development set (docs/tuning.md, *Outline refinement*).
DEFAULT_SEGMENTER: str = "yolo+refine"
#: The stereo centre method by default: the silhouette sphere fit, one sphere for both views,
#: measured best on the development set (docs/how-it-works.md, *Centre estimation*).
DEFAULT_POINTS: str = "sphere"
#: Nearest apple searched for by default, metres (``StereoConfig.min_depth_m``).
DEFAULT_MIN_DEPTH_M: float = 0.3
#: Apple skins and light modes of the synthetic scenes (:class:`fruitloc.synth.Variety`,
#: :class:`fruitloc.synth.Lighting`).
VARIETIES: tuple[str, ...] = ("red", "bicolour", "yellow", "green")
LIGHTINGS: tuple[str, ...] = ("day", "overcast", "night", "sun", "backlight")
#: The stereo centre / feature-point methods (:data:`fruitloc.stereo.POINT_METHODS`).
POINT_METHOD_NAMES: tuple[str, ...] = ("two", "four", "sphere", "circle", "sphere+texture",
                                        "dense")
#: ``--points dense``'s block matchers (:class:`fruitloc.stereo.DenseMatcher`), the first the default.
DENSE_MATCHER_NAMES: tuple[str, ...] = ("sgbm", "bm")
#: Mask R-CNN backbones (:class:`fruitloc.segmentation._maskrcnn.Backbone`), the first the default.
MASKRCNN_BACKBONES: tuple[str, ...] = ("resnet50-fpn", "resnet-densenet")
#: RGB-D pose methods (``fruitloc pose --method``; :class:`fruitloc.rgbd.PoseMethod`), the default first.
POSE_METHOD_NAMES: tuple[str, ...] = ("robust", "paper004")
