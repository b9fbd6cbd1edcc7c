"""evaluate_stereo end to end on tiny rendered scenes, with a truth-mask segmenter."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.evaluation import evaluate_stereo, find_scene_dirs, write_eval_report
from fruitloc.synth import synth_stereo
from fruitloc.types import Instances


@pytest.fixture(scope="module")
def rectified_scenes(tmp_path_factory):
    out = tmp_path_factory.mktemp("rect_scenes")
    # rectified rigs and no leaves in front: the truth label maps are the rectified masks
    synth_stereo(out, 2, 11, image_wh=(320, 240), n_apples=2, rectified=True, occluders=False,
                 progress=False)
    return out


def truth_segmenter(scene):
    """Segmenter returning the scene's visible truth masks for whichever view it is given."""
    views = [(scene.left, scene.left_visible), (scene.right, scene.right_visible)]

    def segment(image):
        labels = next(lab for img, lab in views if np.array_equal(img, image))
        ids = [i for i in np.unique(labels) if i > 0]
        return Instances.from_masks(np.array([labels == i for i in ids]).reshape(-1, *labels.shape))
    return segment


def test_truth_masks_localize_within_a_few_cm(rectified_scenes, tmp_path):
    from fruitloc.pipeline import StereoConfig
    report = evaluate_stereo(find_scene_dirs(rectified_scenes), StereoConfig(), progress=False,
                             segmenter_for_scene=truth_segmenter)
    assert report["n_scenes"] == 2 and report["n_failed"] == 0
    assert report["config"]["segmenter"] == "custom"
    assert report["n_matched"] >= 1 and report["precision"] >= 0.5
    assert report["error_3d_mm"]["median"] < 30
    paths = write_eval_report(report, tmp_path / "r")
    assert all(p.is_file() for p in paths.values())


def test_bad_scene_is_counted_not_lost(rectified_scenes, tmp_path):
    bad = tmp_path / "scene_bad"
    bad.mkdir()
    (bad / "truth.json").write_text("{not json")
    dirs = [*find_scene_dirs(rectified_scenes), bad, tmp_path / "scene_missing"]
    report = evaluate_stereo(dirs, progress=False)
    assert report["n_scenes"] == 2 and report["n_failed"] == 2
    assert [f["scene"] for f in report["failures"]] == ["scene_bad", "scene_missing"]


def test_find_scene_dirs_errors(tmp_path):
    with pytest.raises(InputError, match="no folder"):
        find_scene_dirs(tmp_path / "nope")
    (tmp_path / "other").mkdir()
    with pytest.raises(InputError, match="got none"):
        find_scene_dirs(tmp_path)
    with pytest.raises(InputError):
        evaluate_stereo([], config="color")
