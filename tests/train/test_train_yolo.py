"""Tests of fruitloc.train._yolo (recipe parsing runs everywhere; training only with the
``train`` extra installed) and of the ``fruitloc train`` command."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import pytest

from fruitloc.cli import main
from fruitloc.errors import InputError
from fruitloc.train._yolo import (DEFAULT_RECIPE, YoloTrainConfig, load_recipe, recipe_for_data,
                                  recipe_from_dict, recipe_to_dict, ultralytics_available)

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
    ({"data": {"synthetic_count": 1}, "train": {"init_weights": "w.onnx"}}, "local .pt"),
    ({"data": {"synthetic_count": 1}, "export": {"weights": "middle"}}, "'best' or 'last'"),
    ({"data": {"synthetic_count": 1}, "train": {"epochz": 3}}, "'train' keys"),
    ({"data": {"synthetic_count": 1}, "optimizer": {}}, "recipe sections"),
    ({"data": {"synthetic_count": 1}, "train": {"imgsz": 500}}, "multiple of 32"),
])
def test_bad_recipes_raise(doc, match):
    with pytest.raises(InputError, match=match):
        recipe_from_dict(doc)


def test_init_weights_must_be_a_local_file(tmp_path):
    from fruitloc.train._yolo import _init_weights

    config = recipe_from_dict({"data": {"synthetic_count": 1},
                               "train": {"init_weights": str(tmp_path / "none.pt")}})
    with pytest.raises(InputError, match="existing local checkpoint"):
        _init_weights(config)
    (tmp_path / "w.pt").write_bytes(b"")
    config = recipe_from_dict({"data": {"synthetic_count": 1},
                               "train": {"init_weights": str(tmp_path / "w.pt")}})
    assert _init_weights(config) == str(tmp_path / "w.pt")
    assert _init_weights(recipe_from_dict({"data": {"synthetic_count": 1}})) is False


def test_shipped_recipes_load():
    for name in ("yolo_default.yaml", "yolo_cpu.yaml", "yolo_cpu_stage2.yaml",
                 "yolo_cpu_stage3.yaml"):
        config = load_recipe(DEFAULT_RECIPE.with_name(name))
        assert config.data is not None
    stage2 = load_recipe(DEFAULT_RECIPE.with_name("yolo_cpu_stage2.yaml"))
    assert stage2.init_weights.endswith("best.pt") and stage2.export_weights == "last"
    assert recipe_from_dict(recipe_to_dict(stage2)) == stage2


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


def test_config_is_frozen():
    config = load_recipe()
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.epochs = 3  # type: ignore[misc]
    assert isinstance(config, YoloTrainConfig)
