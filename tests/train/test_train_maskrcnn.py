"""Tests of fruitloc.train._maskrcnn (recipes and label reading run everywhere; training only
with torch/torchvision, the ``train`` extra)."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from fruitloc.cli import main
from fruitloc.errors import InputError
from fruitloc.train._maskrcnn import (DEFAULT_RECIPE, _Samples, load_recipe,
                                      polygons_to_target, recipe_from_dict)

needs_torch = pytest.mark.skipif(
    any(importlib.util.find_spec(m) is None for m in ("torch", "torchvision")),
    reason="torch/torchvision (the train extra) not installed")


def tiny_recipe(tmp_path, *, renders: int, epochs: int, batch: int):
    """A recipe file of a few 96 px renders with two apples each, trained at 96 px."""
    recipe = tmp_path / "r.yaml"
    recipe.write_text(f"backend: maskrcnn\ndata:\n  synthetic_count: {renders}\n  tile_px: 96\n"
                      "  sampling_options: {n_apples: 2}\ntrain:\n"
                      f"  epochs: {epochs}\n  batch: {batch}\n"
                      "  imgsz_cpu: 96\n  warmup_iters: 1\n  workers: 0\n")
    return recipe


def test_default_recipe():
    config = load_recipe()
    assert DEFAULT_RECIPE.is_file() and config.data is not None
    assert config.anchors == "paper002" and (config.imgsz, config.imgsz_cpu) == (640, 416)
    assert config.data.real_root.endswith("applebbch81")
    # the side-by-side recipe trains on the shipped YOLO model's data, with the default's settings
    var = load_recipe(DEFAULT_RECIPE.with_name("maskrcnn_varieties.yaml"))
    assert var.data.more_real_roots[0].endswith("applebbch76")
    assert var.data.real_train_repeats == (1, 2)                   # as the shipped model's stage 5
    assert var.max_steps is None
    assert {f: getattr(var, f) for f in ("epochs", "batch", "lr", "anchors", "imgsz_cpu")} == {
        f: getattr(config, f) for f in ("epochs", "batch", "lr", "anchors", "imgsz_cpu")}


def test_built_dataset_uses_the_default_training(tmp_path):
    (tmp_path / "data.yaml").write_text("path: /x\ntrain: images/train\nval: images/val\n"
                                        "names:\n  0: apple\n")
    config = load_recipe(tmp_path)
    assert config.data is None and config.data_yaml == str(tmp_path / "data.yaml")
    assert config.epochs == load_recipe().epochs


@pytest.mark.parametrize("doc, match", [
    ({"backend": "yolo", "data": {"synthetic_count": 1}}, "backend: maskrcnn"),
    ({"data": {"synthetic_count": 1}, "train": {"anchors": "tiny"}}, "anchors in"),
    ({"data": {"synthetic_count": 1}, "train": {"epochz": 3}}, "'train' keys"),
    ({"data": {"synthetic_count": 1}, "train": {"init_weights": "w.onnx"}}, "state_dict"),
    ({"data": {"synthetic_count": 1}, "train": {"lr": 0}}, "lr > 0"),
    ({"data": {"synthetic_count": 1}, "train": {"max_steps": 0}}, "max_steps"),
    ({"data": {"synthetic_count": 1}, "model": "x"}, "recipe sections"),
])
def test_bad_recipes_raise(doc, match):
    with pytest.raises(InputError, match=match):
        recipe_from_dict(doc)


def test_polygons_become_masks_boxes_and_labels_from_one(tmp_path):
    label = tmp_path / "a.txt"
    label.write_text("0 0.1 0.1 0.5 0.1 0.5 0.5 0.1 0.5\n1 0.6 0.6 0.9 0.6 0.9 0.9\n")
    boxes, labels, masks = polygons_to_target(label, (20, 40))
    assert labels.tolist() == [1, 2] and masks.shape == (2, 20, 40)
    assert boxes[0].tolist() == [4, 2, 21, 11]                 # vertices (4, 2) .. (20, 10)
    assert masks[0].sum() == 17 * 9
    empty = polygons_to_target(tmp_path / "none.txt", (20, 40))
    assert empty[0].shape == (0, 4) and empty[2].shape == (0, 20, 40)
    label.write_text("0 0.1 zero\n")
    with pytest.raises(InputError, match="a.txt line 1"):
        polygons_to_target(label, (20, 40))


@needs_torch
def test_flipped_samples_with_and_without_apples_become_tensors(tmp_path):
    import cv2

    image = np.zeros((20, 40, 3), np.uint8)
    image[:, :10] = 255                                      # white on the left
    cv2.imwrite(str(tmp_path / "a.png"), image)
    (tmp_path / "a.txt").write_text("0 0.1 0.1 0.5 0.1 0.5 0.5 0.1 0.5\n")
    pairs = [(tmp_path / "a.png", tmp_path / "a.txt"), (tmp_path / "a.png", tmp_path / "no.txt")]
    samples = _Samples(pairs, seed=0, flip=True)
    flipped = 0
    for epoch in range(8):                                   # each tile flipped in some epochs
        samples.epoch = epoch
        (rgb, target), (rgb_empty, empty) = samples[0], samples[1]
        assert rgb.shape == rgb_empty.shape == (3, 20, 40)
        assert empty["masks"].shape == (0, 20, 40) and empty["boxes"].shape == (0, 4)
        is_flipped = bool(rgb[0, 0, -1] > 0.5)
        flipped += is_flipped
        box = target["boxes"][0].tolist()
        assert box == ([19, 2, 36, 11] if is_flipped else [4, 2, 21, 11])
        assert target["masks"][0, 5, int(box[0]):int(box[2])].all()
        assert int(target["masks"][0].sum()) == 17 * 9
    assert 0 < flipped < 8


@needs_torch
def test_tiny_training_run_resumes_and_loads_as_a_segmenter(tmp_path):
    from fruitloc.segmentation import make_segmenter

    recipe = tiny_recipe(tmp_path, renders=2, epochs=1, batch=2)
    out = tmp_path / "out"
    assert main(["train", "--backend", "maskrcnn", "--data", str(recipe), "--out", str(out),
                 "--device", "cpu"]) == 0
    summary = json.loads((out / "train.json").read_text())
    assert summary["epochs_run"] == 1 and np.isfinite(summary["history"][0]["loss"])
    assert summary["imgsz"] == 96 and (out / "run" / "last.pth").is_file()
    # a second call with one more epoch resumes after the first
    assert main(["train", "--backend", "maskrcnn", "--data", str(recipe), "--out", str(out),
                 "--device", "cpu", "--epochs", "2"]) == 0
    assert [h["epoch"] for h in json.loads((out / "train.json").read_text())["history"]] == [1, 2]
    seg = make_segmenter(f"maskrcnn:{out / 'model.pth'}")          # its anchors from the file
    assert seg.anchors.value == "paper002"
    instances = seg(np.zeros((96, 96, 3), np.uint8))
    assert instances.label_names == ("apple", "calyx")
    # and its training size: a 192 px image runs with its long side at imgsz 96, as trained
    assert (seg.min_size, seg.max_size) == (96, 96)
    seg._set_input_size((150, 192))
    assert seg.model.transform.min_size == (96,) and seg.model.transform.max_size == 96
    scaled = make_segmenter(f"maskrcnn:{out / 'model.pth'}", input_scale=1.0)  # overrides it
    scaled._set_input_size((150, 192))
    assert scaled.model.transform.min_size == (150.0,) and scaled.min_size is None


@needs_torch
def test_paper002_backbone_trains_and_loads_with_it(tmp_path, capsys):
    from fruitloc.segmentation import make_segmenter

    recipe = tiny_recipe(tmp_path, renders=2, epochs=1, batch=2)
    out = tmp_path / "out"
    assert main(["train", "--backend", "maskrcnn", "--backbone", "resnet-densenet", "--data",
                 str(recipe), "--out", str(out), "--device", "cpu"]) == 0
    summary = json.loads((out / "train.json").read_text())
    assert summary["backbone"] == "resnet-densenet" and np.isfinite(summary["history"][0]["loss"])
    seg = make_segmenter(f"maskrcnn:{out / 'model.pth'}")          # its backbone from the file
    assert seg.backbone.value == "resnet-densenet"
    assert seg(np.zeros((96, 96, 3), np.uint8)).label_names == ("apple", "calyx")
    capsys.readouterr()
    assert main(["train", "--backend", "yolo", "--backbone", "resnet-densenet", "--data",
                 str(recipe), "--out", str(tmp_path / "y")]) == 2
    assert "--backbone with --backend maskrcnn" in capsys.readouterr().err


def test_a_split_may_list_several_image_folders(tmp_path):
    """Ultralytics' data.yaml may give ``train`` as a list of folders (the shipped YOLO model's
    data does): every folder's images are read."""
    from fruitloc.train._maskrcnn import read_split

    for name, n in (("a", 2), ("b", 3)):
        (tmp_path / name / "images").mkdir(parents=True)
        (tmp_path / name / "labels").mkdir()
        for k in range(n):
            (tmp_path / name / "images" / f"{name}{k}.png").write_bytes(b"")
    data = tmp_path / "data.yaml"
    data.write_text(f"path: {tmp_path}\ntrain: [a/images, b/images]\nval: a/images\n")
    train = read_split(data, "train")
    assert [p.name for p, _ in train] == ["a0.png", "a1.png", "b0.png", "b1.png", "b2.png"]
    assert train[3][1] == tmp_path / "b" / "labels" / "b1.txt"
    assert len(read_split(data, "val")) == 2
    data.write_text(f"path: {tmp_path}\ntrain: [a/images, missing/images]\nval: a/images\n")
    with pytest.raises(InputError, match="image folder"):
        read_split(data, "train")


@needs_torch
def test_a_run_stopped_within_an_epoch_resumes_at_its_step_to_the_same_weights(
        tmp_path, monkeypatch, capsys):
    import dataclasses

    import torch

    from fruitloc.train._maskrcnn import train_maskrcnn

    recipe = tiny_recipe(tmp_path, renders=4, epochs=1, batch=1)
    whole = load_recipe(recipe)
    a = train_maskrcnn(whole, tmp_path / "a", device="cpu", progress=False)
    # the same data, stopped after two of its four steps (a checkpoint after every step)
    config = dataclasses.replace(whole, data=None,
                                 data_yaml=str(tmp_path / "a" / "dataset" / "data.yaml"))
    step, calls = torch.optim.SGD.step, []

    def stop_at_the_third(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return step(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.SGD, "step", stop_at_the_third)
    with pytest.raises(KeyboardInterrupt):
        train_maskrcnn(config, tmp_path / "b", device="cpu", checkpoint_every_s=0.0)
    log = capsys.readouterr().err      # not a terminal: a line at each checkpoint
    assert "maskrcnn epoch 1/1: step 1/4, loss" in log and "step 2/4" in log
    ckpt = torch.load(tmp_path / "b" / "run" / "last.pth", weights_only=False)
    assert ckpt["epoch_steps"] == 2 and ckpt["history"] == []
    monkeypatch.setattr(torch.optim.SGD, "step", step)
    b = train_maskrcnn(config, tmp_path / "b", device="cpu", progress=False)
    assert b.summary["epochs_run"] == 1
    assert b.summary["history"][0]["loss"] == a.summary["history"][0]["loss"]
    wa = torch.load(a.weights_path, weights_only=False)["model"]
    wb = torch.load(b.weights_path, weights_only=False)["model"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


@needs_torch
def test_max_steps_ends_the_run_within_an_epoch_and_writes_the_model(tmp_path, capsys):
    recipe = tiny_recipe(tmp_path, renders=4, epochs=3, batch=1)
    out = tmp_path / "out"
    assert main(["train", "--backend", "maskrcnn", "--data", str(recipe), "--out", str(out),
                 "--device", "cpu", "--max-steps", "6"]) == 0
    summary = json.loads((out / "train.json").read_text())
    assert summary["steps_run"] == 6                # 4 a full epoch, then 2 of the second
    assert [(h["epoch"], h["steps"]) for h in summary["history"]] == [(1, 4), (2, 2)]
    assert (out / "model.pth").is_file() and "6 steps (2 epochs)" in capsys.readouterr().out
    assert main(["train", "--backend", "yolo", "--max-steps", "6", "--data", str(recipe),
                 "--out", str(tmp_path / "y")]) == 2
    assert "--max-steps with --backend maskrcnn" in capsys.readouterr().err
