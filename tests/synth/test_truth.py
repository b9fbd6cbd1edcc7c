"""Tests of fruitloc.synth._truth and ._folder: truth, scene folders, loading, batches, determinism."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.synth import load_scene, render_stereo, sample_stereo_scene, synth_stereo, write_scene

WH = (160, 120)


def _files(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_write_and_load_round_trip(tmp_path):
    scene = sample_stereo_scene(5, image_wh=WH, n_apples=4, rectified=False)
    render = render_stereo(scene, 5)
    out = write_scene(render, scene, tmp_path / "s")
    names = set(_files(out))
    assert {"left.png", "right.png", "rig.yaml", "truth.json", "left_visible.png",
            "right_visible.png"} <= names
    loaded = load_scene(out)
    assert np.array_equal(loaded.left, render.left) and np.array_equal(loaded.right, render.right)
    assert np.array_equal(loaded.left_visible, render.left_visible)
    assert loaded.left_visible.dtype == np.uint16
    assert np.array_equal(loaded.left_amodal, render.left_amodal)
    assert np.array_equal(loaded.right_amodal, render.right_amodal)
    assert np.allclose(loaded.rig.K2, scene.rig.K2) and np.allclose(loaded.rig.D1, scene.rig.D1)
    assert np.allclose(loaded.rig.R, scene.rig.R) and np.allclose(loaded.rig.T, scene.rig.T)
    assert loaded.truth == json.loads(json.dumps(render.truth))
    assert loaded.truth["rig_rectified"] is False and loaded.truth["seed"] == 5
    for i in range(len(scene.apples)):
        assert (out / "left_amodal" / f"{i}.png").is_file() == bool(render.left_amodal[i].any())


def test_write_replaces_and_leaves_no_temporaries(tmp_path):
    scene = sample_stereo_scene(6, image_wh=(64, 48), n_apples=1)
    render = render_stereo(scene, 6)
    write_scene(render, scene, tmp_path / "s")
    (tmp_path / "s" / "stale.txt").write_text("x")
    write_scene(render, scene, tmp_path / "s")
    assert [p.name for p in tmp_path.iterdir()] == ["s"]
    assert not (tmp_path / "s" / "stale.txt").exists()


def test_synth_stereo_is_deterministic_and_prefix_stable(tmp_path, capsys):
    a = synth_stereo(tmp_path / "a", 2, seed=11, image_wh=WH)
    b = synth_stereo(tmp_path / "b", 2, seed=11, image_wh=WH)
    c = synth_stereo(tmp_path / "c", 1, seed=11, image_wh=WH)
    assert [p.name for p in a] == ["scene_0000", "scene_0001"]
    assert _files(a[0]) == _files(b[0]) == _files(c[0])
    assert _files(a[1]) == _files(b[1])
    assert _files(a[0])["left.png"] != _files(a[1])["left.png"]
    assert capsys.readouterr().err == ""              # no progress bar off a terminal
    assert synth_stereo(tmp_path / "d", 0, seed=1) == []
    assert load_scene(a[1]).truth["batch"] == {"seed": 11, "index": 1}


def test_synth_stereo_passes_options(tmp_path):
    (path,) = synth_stereo(tmp_path, 1, seed=3, image_wh=(64, 48), n_apples=2,
                           lighting="overcast", rectified=True, occluders=False)
    truth = load_scene(path).truth
    assert truth["lighting"] == "overcast" and truth["rig_rectified"] is True
    assert len(truth["apples"]) == 2 and truth["image_wh"] == [64, 48]


@pytest.mark.parametrize("kwargs, message", [
    ({"count": -1, "seed": 0}, "expected count"),
    ({"count": 1.5, "seed": 0}, "expected count"),
    ({"count": 1, "seed": -2}, "expected seed"),
    ({"count": 1, "seed": 0, "image_wh": (0, 48)}, "expected image_wh"),
    ({"count": 1, "seed": 0, "lighting": "dawn"}, "expected lighting"),
])
def test_synth_stereo_bad_input(tmp_path, kwargs, message):
    with pytest.raises(InputError, match=message):
        synth_stereo(tmp_path, **kwargs)


def test_load_scene_bad_folder(tmp_path):
    with pytest.raises(InputError, match="expected a scene folder"):
        load_scene(tmp_path)
