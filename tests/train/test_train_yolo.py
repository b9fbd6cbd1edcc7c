"""Tests of fruitloc.train._yolo (recipe parsing runs everywhere; training only with the
``train`` extra installed) and of the ``fruitloc train`` command."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import warnings
from types import SimpleNamespace

import pytest

from fruitloc.cli import main
from fruitloc.errors import FruitlocWarning, InputError
from fruitloc.train._yolo import (DEFAULT_RECIPE, YoloTrainConfig, _every_core, load_recipe,
                                  recipe_for_data, recipe_from_dict, recipe_to_dict,
                                  ultralytics_available)

needs_ultralytics = pytest.mark.skipif(not ultralytics_available(),
                                       reason="ultralytics/torch (the train extra) not installed")


def test_default_recipe_trains_from_scratch_offline_sizes():
    config = load_recipe()
    assert DEFAULT_RECIPE.is_file()
    assert config.model == "yolo11n-seg.yaml" and config.data is not None
    assert (config.imgsz, config.imgsz_cpu, config.workers) == (640, 416, 2)
    assert config.data.real_root.endswith("applebbch81") and config.data.synthetic_count > 0


def test_recipe_round_trip():
    config = load_recipe()
    assert recipe_from_dict(recipe_to_dict(config)) == config


def test_data_argument_forms(tmp_path):
    built = tmp_path / "built"
    built.mkdir()
    (built / "data.yaml").write_text("path: /x\ntrain: images/train\nval: images/val\n"
                                     "names:\n  0: apple\n")
    assert recipe_for_data(built).data_yaml == str(built / "data.yaml")
    assert recipe_for_data(built / "data.yaml").data is None
    real = tmp_path / "real"
    real.mkdir()
    (real / "train.txt").write_text("images/a.jpg\n")
    assert recipe_for_data(real).data.real_root == str(real)
    recipe = tmp_path / "r.yaml"
    recipe.write_text("model: yolo11n-seg.yaml\ndata:\n  synthetic_count: 3\ntrain:\n  epochs: 2\n")
    config = recipe_for_data(recipe)
    assert config.epochs == 2 and config.data.synthetic_count == 3 and config.data.real_root is None


@pytest.mark.parametrize("doc, match", [
    ({"model": "yolo11n-seg.pt", "data": {"synthetic_count": 1}}, "init_weights"),
    ({"data": {"synthetic_count": 1}, "train": {"init_weights": "w.pth"}}, "local .pt"),
    ({"data": {"synthetic_count": 1}, "export": {"weights": "middle"}}, "'best' or 'last'"),
    ({"data": {"synthetic_count": 1}, "train": {"epochz": 3}}, "'train' keys"),
    ({"data": {"synthetic_count": 1}, "optimizer": {}}, "recipe sections"),
    ({"data": {"synthetic_count": 1}, "train": {"imgsz": 500}}, "multiple of 32"),
])
def test_bad_recipes_raise(doc, match):
    with pytest.raises(InputError, match=match):
        recipe_from_dict(doc)


def test_lr0_without_an_optimizer_warns():
    # Ultralytics' optimizer 'auto' ignores lr0: a recipe that sets one alone is told so
    with pytest.warns(FruitlocWarning, match="optimizer 'auto'") as said:
        recipe = recipe_from_dict({"data": {"synthetic_count": 1},
                                   "train": {"extra": {"lr0": 0.002}}})
        dataclasses.replace(recipe, epochs=2)                # --epochs: not said again
    assert len(said) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        recipe_from_dict({"data": {"synthetic_count": 1},
                          "train": {"extra": {"lr0": 0.002, "optimizer": "AdamW"}}})


def test_init_weights_must_be_a_local_file(tmp_path):
    from fruitloc.train._yolo import _init_weights

    config = recipe_from_dict({"data": {"synthetic_count": 1},
                               "train": {"init_weights": str(tmp_path / "none.pt")}})
    args = (tmp_path, tmp_path / "data.yaml", 64)
    with pytest.raises(InputError, match="existing local file"):
        _init_weights(config, *args)
    (tmp_path / "w.pt").write_bytes(b"")
    config = recipe_from_dict({"data": {"synthetic_count": 1},
                               "train": {"init_weights": str(tmp_path / "w.pt")}})
    assert _init_weights(config, *args) == str(tmp_path / "w.pt")
    assert _init_weights(recipe_from_dict({"data": {"synthetic_count": 1}}), *args) is False


def test_shipped_recipes_load():
    for name in ("yolo_default.yaml", "yolo_cpu.yaml", "yolo_cpu_stage2.yaml",
                 "yolo_cpu_stage3.yaml", "yolo_varieties.yaml", "yolo_varieties_stage4.yaml"):
        config = load_recipe(DEFAULT_RECIPE.with_name(name))
        assert config.data is not None
    stage4 = load_recipe(DEFAULT_RECIPE.with_name("yolo_varieties_stage4.yaml"))
    assert stage4.init_weights.endswith(".onnx") and stage4.extra["optimizer"] == "AdamW"
    stage2 = load_recipe(DEFAULT_RECIPE.with_name("yolo_cpu_stage2.yaml"))
    assert stage2.init_weights.endswith("best.pt") and stage2.export_weights == "last"
    assert recipe_from_dict(recipe_to_dict(stage2)) == stage2
    stage5 = load_recipe(DEFAULT_RECIPE.with_name("yolo_varieties_stage5.yaml"))
    assert stage5.data is None and stage5.data_yaml.endswith("yolo_var5_data/data.yaml")
    assert stage5.init_weights.endswith("init_from_onnx.pt")
    stage6 = load_recipe(DEFAULT_RECIPE.with_name("yolo_varieties_stage6.yaml"))
    assert stage6.data_yaml == stage5.data_yaml and stage6.init_weights.endswith("var5/run/weights/last.pt")
    assert stage6.extra["lr0"] == stage5.extra["lr0"] / 2
    stage8 = load_recipe(DEFAULT_RECIPE.with_name("yolo_varieties_stage8.yaml"))
    assert stage8.data_yaml.endswith("yolo_var8_data/data.yaml")
    assert stage8.init_weights.endswith("var6/run/weights/last.pt")


def test_every_core_callback_sets_torch_to_all_cores_on_the_cpu_only():
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        _every_core(SimpleNamespace(device=SimpleNamespace(type="cuda")))
        assert torch.get_num_threads() == 1
        _every_core(SimpleNamespace(device=torch.device("cpu")))
        assert torch.get_num_threads() == (os.cpu_count() or 1)
    finally:
        torch.set_num_threads(before)


def test_bad_data_argument_raises(tmp_path):
    with pytest.raises(InputError, match="neither"):
        recipe_for_data(tmp_path)
    with pytest.raises(InputError, match="nothing at"):
        recipe_for_data(tmp_path / "missing.yaml")


def test_cli_train_maskrcnn_rejects_a_yolo_recipe(tmp_path, capsys):
    assert main(["train", "--backend", "maskrcnn", "--data", str(DEFAULT_RECIPE),
                 "--out", str(tmp_path / "o")]) == 2
    assert "recipe sections among backend, data" in capsys.readouterr().err


@pytest.mark.skipif(ultralytics_available(), reason="the train extra is installed")
def test_cli_train_without_ultralytics_says_how_to_install(tmp_path, capsys):
    assert main(["train", "--data", str(DEFAULT_RECIPE), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "train extra" in err and "--no-deps ultralytics" in err
    assert not (tmp_path / "o").exists()


def test_core_imports_do_not_import_torch():
    code = ("import sys, fruitloc.cli, fruitloc.train, fruitloc.train._yolo; "
            "fruitloc.cli.build_parser(); print('torch' in sys.modules, 'ultralytics' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


@needs_ultralytics
def test_train_smoke_offline_to_onnx_and_resume_is_a_no_op(tmp_path):
    """One epoch on 4 tiny synthetic views, in a fresh process (ultralytics reads its offline
    settings at import), then ONNX export; a second call finds the run finished."""
    recipe = tmp_path / "tiny.yaml"
    recipe.write_text("model: yolo11n-seg.yaml\ndata:\n  synthetic_count: 4\n  tile_px: 96\n"
                      "train:\n  epochs: 1\n  imgsz_cpu: 64\n  batch: 2\n  workers: 0\n")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "fruitloc", "train", "--data", str(recipe), "--out", str(out),
           "--device", "cpu"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    summary = json.loads((out / "train.json").read_text())
    assert summary["epochs_run"] == 1 and summary["imgsz"] == 64 and summary["device"] == "cpu"
    assert (out / "model.onnx").stat().st_size > 1e6
    assert (out / ".cache" / "ultralytics" / "Ultralytics" / "Arial.ttf").is_file()
    settings = json.loads((out / ".cache" / "ultralytics" / "Ultralytics" / "settings.json")
                          .read_text())
    assert settings["sync"] is False
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert json.loads((out / "train.json").read_text()) == summary
    # its checkpoint runs with ultralytics itself, at an input scale and with augment
    check = ("import numpy as np; from fruitloc.segmentation._yolo_onnx import make_yolo_segmenter;"
             f"seg = make_yolo_segmenter(model_path={str(out / 'run/weights/last.pt')!r}, "
             "input_scale=0.5, augment=True, conf=0.0);"
             "print(type(seg).__name__, seg(np.zeros((96, 128, 3), np.uint8)).masks.shape[1:])")
    ran = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True,
                         timeout=300, env={**os.environ, "YOLO_CONFIG_DIR": str(tmp_path / "cfg")})
    assert ran.returncode == 0, ran.stderr[-2000:]
    assert ran.stdout.splitlines()[-1].split() == ["UltralyticsSegmenter", "(96,", "128)"]


def test_config_is_frozen():
    config = load_recipe()
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.epochs = 3  # type: ignore[misc]
    assert isinstance(config, YoloTrainConfig)


@needs_ultralytics
def test_checkpoint_from_onnx_computes_what_the_onnx_model_computes(tmp_path):
    """The shipped ONNX model (BatchNorm folded) back as a trainable checkpoint: the same
    outputs in eval mode, and in train mode on the calibration batch."""
    import cv2
    import numpy as np
    import onnxruntime as ort

    from fruitloc.train import import_ultralytics, prepare_offline

    if "ultralytics" not in sys.modules:
        import_ultralytics(prepare_offline(tmp_path / "cache"))
    import torch

    from fruitloc.segmentation import DEFAULT_YOLO_MODEL
    from fruitloc.train._warm_start import _calibration_batch, checkpoint_from_onnx

    rng = np.random.default_rng(0)
    images = []
    for k in range(3):
        path = tmp_path / f"{k}.png"
        cv2.imwrite(str(path), (rng.random((96, 96, 3)) * 255).astype(np.uint8))
        images.append(path)
    pt = checkpoint_from_onnx(DEFAULT_YOLO_MODEL, tmp_path / "w.pt", model_yaml="yolo11n-seg.yaml",
                              class_names=("apple", "calyx"), calibration=images, imgsz=96)
    model = torch.load(pt, weights_only=False)["model"]
    x = _calibration_batch(images, 96)
    session = ort.InferenceSession(str(DEFAULT_YOLO_MODEL))
    expected = session.run(None, {session.get_inputs()[0].name: x.numpy()})[0]
    with torch.no_grad():
        got = model.eval()(x)
    while isinstance(got, (list, tuple)):       # (predictions, protos), nested by version
        got = got[0]
    got = got.numpy()
    scale = np.abs(expected).max()
    assert np.abs(got - expected).max() < 1e-4 * scale
    assert all(p.requires_grad for p in model.parameters())
    with pytest.raises(Exception, match="folded conv|tensor"):
        checkpoint_from_onnx(DEFAULT_YOLO_MODEL, tmp_path / "x.pt", model_yaml="yolo11s-seg.yaml",
                             class_names=("apple", "calyx"), calibration=images, imgsz=96)


def test_training_credit_names_each_real_dataset_the_training_folders_were_built_from(tmp_path):
    import json

    from fruitloc.train._yolo import training_credit

    for name, roots in (("a", ["../data/applebbch81", ["../data/applebbch76"]]),
                        ("b", [None, ["/farm/MyOrchard"]])):
        (tmp_path / name / "images" / "train").mkdir(parents=True)
        config = {"real_root": roots[0], "more_real_roots": roots[1]}
        (tmp_path / name / "build.json").write_text(json.dumps({"config": config}))
    data = tmp_path / "data.yaml"
    data.write_text(f"path: {tmp_path}\ntrain: [a/images/train, b/images/train, c/images/train]\n")
    assert training_credit(data) == ("AppleBBCH81, LatHort / CC BY 4.0; AppleBBCH76, LatHort / CC BY "
                                     "4.0; MyOrchard (see its licence); trained with Ultralytics "
                                     "(AGPL-3.0)")
