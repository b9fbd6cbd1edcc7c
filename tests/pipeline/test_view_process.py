"""The second process that segments the right view (fruitloc.pipeline._view_process)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from fruitloc.pipeline._view_process import ViewProcess, _pack, _unpack, view_process
from fruitloc.errors import InputError
from fruitloc.pipeline import (StereoConfig, StereoLocator, locator_segmenter,
                               shared_apple_segmenter)
from fruitloc.synth import render_stereo, sample_stereo_scene
from fruitloc.types import Instances

pytestmark = pytest.mark.skipif(os.name != "posix", reason="the view process needs POSIX")


@pytest.fixture(scope="module")
def pair():
    scene = sample_stereo_scene(3, image_wh=(320, 240), n_apples=4, rectified=True)
    return scene, render_stereo(scene, 3)


def test_pack_round_trip_keeps_masks_outside_their_box():
    masks = np.zeros((2, 20, 30), bool)
    masks[0, 2:8, 3:9] = True
    masks[1, 10:15, 20:30] = True
    masks[1, 0, 0] = True  # outside its box: the whole extent is sent instead
    boxes = np.array([[3, 2, 9, 8], [20, 10, 30, 15]], float)
    inst = Instances(boxes, masks, np.array([0.9, 0.5]), np.zeros(2, np.int64))
    back = _unpack(_pack(inst))
    assert (back.masks == masks).all() and (back.boxes_xyxy == boxes).all()
    assert (back.scores == inst.scores).all() and back.label_names == inst.label_names
    empty = _unpack(_pack(Instances.empty((20, 30))))
    assert len(empty) == 0 and empty.masks.shape == (0, 20, 30)


def test_same_instances_as_in_this_process(pair):
    _, render = pair
    process = view_process("color")
    here = shared_apple_segmenter("color")(render.right)
    there = process.submit(render.right).result(timeout=60)
    assert len(here) > 0
    assert (there.masks == here.masks).all() and (there.boxes_xyxy == here.boxes_xyxy).all()
    assert (there.scores == here.scores).all()
    # requests queued without waiting still get their own replies, in order
    jobs = [process.submit(image) for image in (render.left, render.right, render.left)]
    assert [len(j.result(timeout=60)) for j in jobs] == [len(shared_apple_segmenter("color")(im))
                                                         for im in (render.left, render.right,
                                                                    render.left)]


def test_the_child_runs_the_model_at_the_locators_input_scale(pair):
    pytest.importorskip("onnxruntime")
    scene, render = pair
    here = shared_apple_segmenter("yolo", None, 0.8)(render.right)
    there = view_process("yolo", 0.8).submit(render.right).result(timeout=60)
    assert len(there) == len(here) and (there.boxes_xyxy == here.boxes_xyxy).all()
    assert view_process("yolo", 0.8) is not view_process("yolo")   # one process per scale
    locator = StereoLocator(scene.rig, StereoConfig(segmenter="yolo+refine", input_scale=0.8,
                                                    parallel_views=False))
    assert locator.segmenter.detector.input_scale == 0.8
    # the segmenter that eval stereo checks first is the locators' own (loaded once)
    assert locator.segmenter is locator_segmenter(locator.config)
    with pytest.raises(InputError, match="runs a YOLO model"):
        StereoLocator(scene.rig, StereoConfig(segmenter="color", input_scale=0.8))


def test_bad_input_raises_the_segmenters_error(pair):
    with pytest.raises(InputError, match="uint8"):
        view_process("color").submit(np.zeros((10, 10, 3), np.float64)).result(timeout=60)


def test_unknown_segmenter_fails_every_request():
    process = ViewProcess("no-such-segmenter")
    try:
        assert not process.wait_ready(60)
        with pytest.raises(InputError, match="no-such-segmenter"):
            process.submit(np.zeros((8, 8, 3), np.uint8)).result(timeout=60)
        assert not process.alive
    finally:
        process.close()


def test_locator_same_fruits_with_and_without_the_process(pair):
    scene, render = pair
    locator = StereoLocator(scene.rig)
    assert locator.wait_ready(60)
    a = locator.locate(render.left, render.right)
    b = StereoLocator(scene.rig, StereoConfig(parallel_views=False)).locate(render.left,
                                                                           render.right)
    assert len(a.fruits) == len(b.fruits) > 0
    for fa, fb in zip(a.fruits, b.fruits):
        assert np.array_equal(fa.position_m, fb.position_m)


def test_a_dead_process_is_replaced(pair):
    scene, render = pair
    locator = StereoLocator(scene.rig)
    first = locator.locate(render.left, render.right)
    dead = locator._view_process
    dead._child.kill()
    dead._child.wait()
    second = locator.locate(render.left, render.right)  # on a thread: the new one is starting
    assert locator._view_process is not dead and locator._view_process.wait_ready(60)
    assert len(second.fruits) == len(first.fruits)


def test_a_failed_request_is_segmented_here(pair, monkeypatch):
    from concurrent.futures import Future

    scene, render = pair
    locator = StereoLocator(scene.rig)
    assert locator.wait_ready(60)
    first = locator.locate(render.left, render.right)
    failed = Future()
    failed.set_exception(RuntimeError("the view process is gone"))
    monkeypatch.setattr(locator._view_process, "submit", lambda image: failed)
    with pytest.warns(RuntimeWarning, match="segmenting the right view in this process"):
        second = locator.locate(render.left, render.right)
    assert len(second.fruits) == len(first.fruits)


def test_no_view_process_for_a_segmenter_object_or_when_off(pair):
    scene, render = pair
    assert not StereoLocator(scene.rig, segmenter=shared_apple_segmenter("color")).wait_ready(0)
    assert not StereoLocator(scene.rig, StereoConfig(parallel_views=False)).wait_ready(0)


def test_close_twice_and_submit_after_close(pair):
    _, render = pair
    process = ViewProcess("color")
    assert process.wait_ready(60)
    assert len(process.submit(render.right).result(timeout=60)) > 0
    process.close()
    process.close()
    with pytest.raises(RuntimeError):
        process.submit(render.right).result(timeout=60)


def test_the_views_split_the_cores_only_when_side_by_side():
    from fruitloc.camera import StereoRig
    from fruitloc.pipeline._view_process import VIEW_THREADS, _cores

    pytest.importorskip("onnxruntime")
    K = np.array([[300.0, 0, 160], [0, 300, 120], [0, 0, 1]])
    rig = StereoRig((320, 240), K, np.zeros(5), K, np.zeros(5), np.eye(3), [-0.06, 0, 0])

    def threads(config):
        session = StereoLocator(rig, config).segmenter._session
        return session.get_session_options().intra_op_num_threads

    assert VIEW_THREADS == max(1, _cores() // 2)
    assert threads(StereoConfig(segmenter="yolo")) == VIEW_THREADS
    assert threads(StereoConfig(segmenter="yolo", parallel_views=False)) == 0  # every core
