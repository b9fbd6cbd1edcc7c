"""The repeated facts of fruitloc._names agree with the registries they stand for, and the
CLI's light start needs no heavy import."""

from __future__ import annotations

import subprocess
import sys

from fruitloc import _names


def test_names_match_their_registries():
    from fruitloc.datasets import FORMATS
    from fruitloc.metrics._localization import OCCLUSION_CLASSES as METRIC_CLASSES
    from fruitloc.segmentation import SEGMENTERS
    from fruitloc.stereo import POINT_METHODS
    from fruitloc.synth import OCCLUSION_CLASSES

    assert tuple(SEGMENTERS) == _names.SEGMENTER_NAMES
    assert set(_names.LEARNED_SEGMENTERS) <= set(SEGMENTERS)
    assert tuple(FORMATS) == _names.DATA_FORMATS
    assert tuple(POINT_METHODS) == _names.POINT_METHOD_NAMES
    assert OCCLUSION_CLASSES == METRIC_CLASSES == _names.OCCLUSION_CLASSES
    from fruitloc.rgbd import PoseConfig, PoseMethod

    assert {m.value for m in PoseMethod} == set(_names.POSE_METHOD_NAMES)
    assert PoseConfig().method.value == _names.POSE_METHOD_NAMES[0]
    from fruitloc.segmentation._maskrcnn import Backbone
    from fruitloc.stereo import DenseConfig, DenseMatcher

    assert tuple(m.value for m in DenseMatcher) == _names.DENSE_MATCHER_NAMES
    assert DenseConfig().matcher == _names.DENSE_MATCHER_NAMES[0]

    assert tuple(b.value for b in Backbone) == _names.MASKRCNN_BACKBONES


def test_import_fruitloc_stereo_loads_no_dataset_reader():
    code = ("import sys, fruitloc.stereo; "
            "print(sorted(m for m in sys.modules if m.startswith('fruitloc.datasets')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_import_fruitloc_is_light_and_reexports_lazily():
    code = ("import sys, fruitloc; heavy = [m for m in ('numpy', 'cv2', 'numba') if m in "
            "sys.modules]; print(heavy); from fruitloc import StereoLocator, StereoConfig, "
            "load_rig, make_segmenter, Instances, Fruit; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["[]", "ok"]


def test_cli_help_and_version_load_no_heavy_module():
    code = ("import sys, fruitloc.cli as cli; cli.build_parser().format_help(); "
            "print([m for m in ('numpy', 'cv2', 'numba', 'torch') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    version = subprocess.run([sys.executable, "-m", "fruitloc", "--version"],
                             capture_output=True, text=True, check=True)
    assert version.stdout.startswith("fruitloc ")


def test_cli_choices_match_their_registries():
    from fruitloc.cli._common import DEFAULT_MIN_DEPTH_M, DEFAULT_POINTS, DEFAULT_SEGMENTER
    from fruitloc.cli._train import BACKENDS
    from fruitloc.pipeline import StereoConfig
    from fruitloc.train._yolo import TrainBackend

    assert BACKENDS == tuple(b.value for b in TrainBackend)
    config = StereoConfig()
    assert (config.segmenter, config.points, config.min_depth_m) == (
        DEFAULT_SEGMENTER, DEFAULT_POINTS, DEFAULT_MIN_DEPTH_M)


def test_synth_names_match_the_renderer():
    from fruitloc.synth import Lighting, Variety

    assert _names.VARIETIES == tuple(v.value for v in Variety)
    assert _names.LIGHTINGS == tuple(m.value for m in Lighting)
