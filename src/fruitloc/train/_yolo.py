"""The Ultralytics YOLO-seg training recipe (``fruitloc train --backend yolo``), offline.

A recipe is a YAML file (the default: ``yolo_default.yaml`` beside this module) with the
model architecture, the dataset (:class:`~fruitloc.train._data.YoloSegDataConfig`), the
training arguments and the ONNX export opset. :func:`train_yolo` then, in ``OUT``:

1. writes ``OUT/recipe.yaml`` (the resolved recipe, for the record);
2. builds (or reuses) the dataset in ``OUT/dataset`` (:func:`build_yolo_seg_dataset`);
3. makes Ultralytics run offline (:func:`prepare_offline`, DESIGN.md): ``YOLO_OFFLINE=1``,
   ``YOLO_AUTOINSTALL=False``, ``YOLO_CONFIG_DIR=OUT/.cache/ultralytics`` holding its settings
   (sync off) and local ``Arial.ttf`` / ``Arial.Unicode.ttf`` copies of matplotlib's DejaVuSans,
   ``plots=False``, ``amp=False`` (AMP's check downloads weights), and ``pretrained`` only a
   local file;
4. trains the architecture into ``OUT/run`` (``weights/last.pt`` every epoch,
   ``weights/best.pt``): from scratch, or from ``init_weights``, a LOCAL checkpoint of an
   earlier run (a second stage at a larger image size, say); or it resumes from
   ``OUT/run/weights/last.pt`` when an earlier run was interrupted (the checkpoint's own
   arguments then apply);
5. exports ``best.pt`` (or ``last.pt``, the recipe's ``export.weights``) to ONNX
   (``simplify=False``, dynamic input size, the recipe's opset) as
   ``OUT/model.onnx``, which :mod:`fruitloc.segmentation._yolo_onnx` runs with onnxruntime;
6. writes ``OUT/train.json``: device, image size, epochs, seconds per epoch, final metrics.

Needs the ``train`` extra (torch, torchvision, ultralytics installed ``--no-deps`` beside
opencv-python-headless, onnx); imported only by ``fruitloc train``. Ultralytics is AGPL-3.0.
"""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import json
import os
import shutil
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from fruitloc.errors import FruitlocWarning, InputError, ModelError, expect
from fruitloc.types import Choice
from fruitloc.train._data import BUILD_FILE, YoloSegDataConfig, build_yolo_seg_dataset

DEFAULT_RECIPE = Path(__file__).with_name("yolo_default.yaml")
INSTALL_HINT = ("install the train extra into its own venv: pip install torch==2.14.1 "
                "torchvision==0.29.1 && pip install --no-deps ultralytics && pip install "
                "matplotlib polars psutil requests ultralytics-thop onnx && pip install -e .")
RUN_NAME = "run"
# Ultralytics' logger integrations (they run when their package is installed): all off.
INTEGRATIONS_OFF = ("clearml", "comet", "dvc", "mlflow", "raytune", "tensorboard", "wandb")


class TrainBackend(Choice):
    """Training backends of ``fruitloc train``: ``yolo`` (Ultralytics YOLO-seg, this module)
    and ``maskrcnn`` (torchvision Mask R-CNN, :mod:`fruitloc.train._maskrcnn`)."""

    YOLO = "yolo"
    MASKRCNN = "maskrcnn"


@dataclass(frozen=True)
class YoloTrainConfig:
    """A YOLO-seg recipe (see ``yolo_default.yaml`` for every field's meaning).

    ``data`` builds a dataset; ``data_yaml`` instead names an Ultralytics ``data.yaml`` of a
    dataset built before (exactly one of them is set).
    """

    model: str = "yolo11n-seg.yaml"
    data: YoloSegDataConfig | None = None
    data_yaml: str | None = None
    epochs: int = 100
    imgsz: int = 640
    imgsz_cpu: int = 416
    batch: int = 16
    seed: int = 0
    deterministic: bool = True
    workers: int = 2
    patience: int = 30
    extra: dict = field(default_factory=dict)
    opset: int = 17
    init_weights: str | None = None
    #: which checkpoint is exported: ``best`` (Ultralytics' pick on the monitoring set) or
    #: ``last`` (the final epoch: no choice made on the monitoring data at all)
    export_weights: str = "best"

    def __post_init__(self) -> None:
        expect((self.data is None) != (self.data_yaml is None),
               "exactly one of data (to build) or data_yaml (built)",
               f"data={self.data}, data_yaml={self.data_yaml}")
        for name in ("epochs", "imgsz", "imgsz_cpu", "batch", "workers", "opset"):
            v = getattr(self, name)
            expect(isinstance(v, int) and not isinstance(v, bool) and v >= (0 if name == "workers"
                                                                           else 1),
                   f"{name} as a positive integer", repr(v))
        for name in ("imgsz", "imgsz_cpu"):
            expect(getattr(self, name) % 32 == 0, f"{name} a multiple of 32 (the YOLO stride)",
                   getattr(self, name))
        expect(self.export_weights in ("best", "last"), "export weights 'best' or 'last'",
               repr(self.export_weights))
        expect(not str(self.model).endswith(".pt"),
               "a model architecture (.yaml); start from a local checkpoint with init_weights",
               self.model)
        if self.init_weights is not None:
            expect(str(self.init_weights).endswith((".pt", ".onnx")), "init_weights as a local "
                   ".pt checkpoint of an earlier run or a shipped .onnx model",
                   self.init_weights)


def _section(doc: dict, key: str) -> dict:
    value = doc.get(key) or {}
    expect(isinstance(value, dict), f"a mapping under '{key}'", type(value).__name__)
    return value


def recipe_from_dict(doc: dict) -> YoloTrainConfig:
    """A :class:`YoloTrainConfig` from a recipe mapping (sections ``model``, ``data``,
    ``train``, ``export``); unknown keys raise InputError."""
    expect(isinstance(doc, dict), "a recipe mapping", type(doc).__name__)
    unknown = set(doc) - {"model", "data", "data_yaml", "train", "export"}
    expect(not unknown, "recipe sections among model, data, data_yaml, train, export",
           sorted(unknown))
    data_fields = {f.name for f in dataclasses.fields(YoloSegDataConfig)}
    train_fields = {f.name for f in dataclasses.fields(YoloTrainConfig)} - {
        "model", "data", "data_yaml", "opset", "export_weights"}
    data, train, export = _section(doc, "data"), _section(doc, "train"), _section(doc, "export")
    for name, section, allowed in (("data", data, data_fields), ("train", train, train_fields),
                                   ("export", export, {"opset", "weights"})):
        bad = set(section) - allowed
        expect(not bad, f"'{name}' keys among {sorted(allowed)}", sorted(bad))
    extra = train.get("extra") or {}
    auto = isinstance(extra, dict) and str(extra.get("optimizer", "auto")).lower() == "auto"
    if auto and "lr0" in extra:
        # Ultralytics' 'auto' picks the optimizer and its rate itself (AdamW at
        # 0.002 * 5 / (4 + classes) for short runs), so the recipe's lr0 never reaches it.
        warnings.warn(f"train.extra lr0 {extra['lr0']} is ignored by Ultralytics' optimizer "
                      "'auto': name one (e.g. optimizer: AdamW) to set the rate",
                      FruitlocWarning, stacklevel=2)
    try:
        return YoloTrainConfig(
            model=str(doc.get("model", "yolo11n-seg.yaml")),
            data=None if doc.get("data_yaml") else YoloSegDataConfig(**data),
            data_yaml=str(doc["data_yaml"]) if doc.get("data_yaml") else None,
            **train, opset=export.get("opset", 17),
            export_weights=export.get("weights", "best"))
    except TypeError as exc:
        raise InputError(f"expected a valid recipe, got {exc}") from None


def load_recipe(path: str | os.PathLike | None = None) -> YoloTrainConfig:
    """Read a recipe YAML file (None: the default recipe)."""
    path = Path(path) if path is not None else DEFAULT_RECIPE
    expect(path.is_file(), "a recipe YAML file", f"none at {path}")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise InputError(f"expected a YAML recipe in {path}, got {exc}") from None
    return recipe_from_dict(doc)


def recipe_for_data(path: str | os.PathLike) -> YoloTrainConfig:
    """What ``--data CONFIG_OR_DIR`` means.

    - a recipe YAML (a mapping with ``model``/``data``/``train`` sections): that recipe;
    - an Ultralytics ``data.yaml`` (``names`` and ``train`` keys), or a folder holding one:
      the default recipe trained on that built dataset;
    - a folder with ``train.txt`` (an applebbch81-style real set): the default recipe with
      that folder as ``data.real_root``.
    """
    path = Path(path)
    default = load_recipe()
    if path.is_dir():
        if (path / "data.yaml").is_file():
            return dataclasses.replace(default, data=None, data_yaml=str(path / "data.yaml"))
        if (path / "train.txt").is_file():
            data = dataclasses.replace(default.data, real_root=str(path))
            return dataclasses.replace(default, data=data)
        raise InputError(f"expected a recipe YAML, a dataset folder with data.yaml or a real set "
                         f"with train.txt, got the folder {path} with neither")
    expect(path.is_file(), "a recipe YAML file or a dataset folder", f"nothing at {path}")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise InputError(f"expected YAML in {path}, got {exc}") from None
    if isinstance(doc, dict) and "names" in doc and "train" in doc and "model" not in doc:
        return dataclasses.replace(default, data=None, data_yaml=str(path))
    return recipe_from_dict(doc)


def recipe_to_dict(config: YoloTrainConfig) -> dict:
    """The recipe mapping of ``config`` (what :func:`recipe_from_dict` reads back)."""
    train = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)
             if f.name not in ("model", "data", "data_yaml", "opset", "export_weights")}
    doc: dict = {"model": config.model}
    if config.data is not None:
        doc["data"] = dataclasses.asdict(config.data)
    else:
        doc["data_yaml"] = config.data_yaml
    doc["train"] = train
    doc["export"] = {"opset": config.opset, "weights": config.export_weights}
    return doc


# ------------------------------------------------------------------------------ offline

def _font_source() -> Path:
    import matplotlib

    font = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
    expect(font.is_file(), "matplotlib's DejaVuSans.ttf", f"none at {font}", ModelError)
    return font


def prepare_offline(cache_dir: str | os.PathLike) -> Path:
    """Set Ultralytics' offline environment (call before ``import ultralytics``) with its
    config dir in ``cache_dir``; returns that dir. Fonts and settings go in after import
    (:func:`import_ultralytics`)."""
    cache_dir = Path(cache_dir).absolute()
    cache_dir.mkdir(parents=True, exist_ok=True)
    os.environ["YOLO_OFFLINE"] = "1"
    os.environ["YOLO_AUTOINSTALL"] = "False"
    os.environ["YOLO_CONFIG_DIR"] = str(cache_dir)
    return cache_dir


def ultralytics_available() -> bool:
    """True when ultralytics and torch can be imported (the ``train`` extra)."""
    return all(importlib.util.find_spec(m) is not None for m in ("ultralytics", "torch"))


def import_ultralytics(cache_dir: Path):
    """Import ultralytics offline with its settings, integrations and fonts in ``cache_dir``
    (call :func:`prepare_offline` first); returns the module."""
    if not ultralytics_available():
        raise ModelError(f"expected ultralytics and torch for training (the train extra), got "
                         f"them not installed; {INSTALL_HINT}")
    if "ultralytics" in sys.modules and os.environ.get("YOLO_CONFIG_DIR") != str(cache_dir):
        raise ModelError("expected ultralytics not yet imported in this process (its offline "
                         "settings are read at import), got it imported already")
    import ultralytics
    from ultralytics import settings
    from ultralytics.utils import USER_CONFIG_DIR

    settings.update({"sync": False, **dict.fromkeys(INTEGRATIONS_OFF, False),
                     **{k: str(cache_dir / k) for k in ("datasets_dir", "weights_dir", "runs_dir")}})
    font = _font_source()
    for name in ("Arial.ttf", "Arial.Unicode.ttf"):
        for folder in {Path(USER_CONFIG_DIR), cache_dir}:
            folder.mkdir(parents=True, exist_ok=True)
            if not (folder / name).is_file():
                shutil.copyfile(font, folder / name)
    return ultralytics


# ------------------------------------------------------------------------------ training

@dataclass(frozen=True)
class YoloTrainResult:
    """What :func:`train_yolo` produced: ``onnx_path``, ``best_pt``, ``summary`` (the content
    of ``train.json``)."""

    onnx_path: Path
    best_pt: Path
    summary: dict


def _init_weights(config: YoloTrainConfig, out: Path, data_yaml: Path, imgsz: int) -> str | bool:
    """Ultralytics' ``pretrained`` argument: the recipe's local ``init_weights`` file (its
    tensors are copied by name and shape), or False (from scratch). Never a hub name. An
    ``.onnx`` file (a shipped model) is first turned into ``OUT/init_from_onnx.pt``
    (:func:`fruitloc.train._warm_start.checkpoint_from_onnx`, calibrated on training images)."""
    if config.init_weights is None:
        return False
    path = Path(config.init_weights).absolute()
    expect(path.is_file(), "init_weights as an existing local file", f"none at {path}")
    if path.suffix != ".onnx":
        return str(path)
    from fruitloc.train._data import CLASS_NAMES
    from fruitloc.train._warm_start import CALIBRATION_IMAGES, checkpoint_from_onnx

    train_images = sorted((data_yaml.parent / "images" / "train").iterdir())
    step = max(1, len(train_images) // CALIBRATION_IMAGES)     # spread over every source
    return str(checkpoint_from_onnx(path, out / "init_from_onnx.pt", model_yaml=config.model,
                                    class_names=CLASS_NAMES, calibration=train_images[::step],
                                    imgsz=imgsz))


#: Credit lines of the real datasets fruitloc knows, by folder name (both CC BY 4.0).
DATASET_CREDITS = {"applebbch81": "AppleBBCH81, LatHort / CC BY 4.0",
                   "applebbch76": "AppleBBCH76, LatHort / CC BY 4.0"}


def training_credit(data_yaml: Path) -> str:
    """The credit line of a model trained on ``data_yaml``: each real dataset its training
    folders were built from (the ``build.json`` that :func:`build_yolo_seg_dataset` writes
    beside each of them; a folder without one is not known), then Ultralytics.

    >>> training_credit(Path("no/such/data.yaml"))
    'trained with Ultralytics (AGPL-3.0)'
    """
    doc = yaml.safe_load(data_yaml.read_text()) if data_yaml.is_file() else {}
    train = (doc or {}).get("train") or []
    base = Path((doc or {}).get("path") or data_yaml.parent)
    roots: dict[str, None] = {}
    for folder in [train] if isinstance(train, str) else train:
        build = (base / folder).parent.parent / BUILD_FILE    # DATASET/images/train
        if build.is_file():
            config = json.loads(build.read_text()).get("config", {})
            for root in [config.get("real_root"), *(config.get("more_real_roots") or [])]:
                if root:
                    roots[Path(root).name] = None
    credits = [DATASET_CREDITS.get(name.lower(), f"{name} (see its licence)") for name in roots]
    return "; ".join(credits + ["trained with Ultralytics (AGPL-3.0)"])


def _every_core(trainer) -> None:
    """An Ultralytics callback: on the CPU, torch computes on every core. Ultralytics sets one
    thread fewer than the cores (its ``NUM_THREADS``: one of a 2-core machine's two) and loads
    the data in the same process, so half of this machine stayed idle (docs/segmentation.md)."""
    import torch

    if trainer.device.type == "cpu":
        torch.set_num_threads(os.cpu_count() or 1)


def _default_device() -> str:
    import torch

    return "0" if torch.cuda.is_available() else "cpu"


def _epoch_rows(results_csv: Path) -> list[dict]:
    if not results_csv.is_file():
        return []
    with results_csv.open() as f:
        return [{k.strip(): v.strip() for k, v in row.items()} for row in csv.DictReader(f)]


def _resumable(last_pt: Path) -> bool:
    """True when ``last_pt`` is a mid-training checkpoint (optimizer state, epoch >= 0);
    Ultralytics strips both from ``last.pt`` when training ends, and resuming such a file
    would silently start a new run on its default dataset."""
    import torch

    ckpt = torch.load(last_pt, map_location="cpu", weights_only=False)
    return ckpt.get("optimizer") is not None and int(ckpt.get("epoch", -1)) >= 0


def _seconds_per_epoch(rows: list[dict]) -> list[float]:
    """Per-epoch wall time (train + val) from results.csv's ``time`` column, cumulative within
    one session (it restarts from 0 in a resumed run)."""
    times = [float(r["time"]) for r in rows if r.get("time")]
    return [round(b - a if b >= a else b, 1) for a, b in zip([0.0, *times[:-1]], times)]


def train_yolo(config: YoloTrainConfig, out_dir: str | os.PathLike, *, device: str | None = None,
               imgsz: int | None = None, progress: bool = True) -> YoloTrainResult:
    """Run the recipe ``config`` into ``out_dir`` (see the module docstring for the steps).

    Parameters
    ----------
    config : YoloTrainConfig
    out_dir : output folder; a second call with the same folder resumes or, when training has
        finished, only exports what is missing.
    device : ``"cpu"`` or a CUDA index such as ``"0"``; None: the GPU when there is one.
    imgsz : training and export input size, pixels; None: ``config.imgsz`` on a GPU,
        ``config.imgsz_cpu`` on the CPU.
    progress : progress bars while building the dataset (on a terminal only).

    Raises
    ------
    ModelError
        When ultralytics/torch are missing, or training or export fails.
    InputError
        On a bad dataset or recipe.
    """
    from fruitloc._io import write_json

    expect(isinstance(config, YoloTrainConfig), "a YoloTrainConfig", type(config).__name__)
    if not ultralytics_available():
        import_ultralytics(Path())          # raises ModelError with the install hint
    out = Path(out_dir).absolute()
    out.mkdir(parents=True, exist_ok=True)
    cache = prepare_offline(out / ".cache" / "ultralytics")
    import_ultralytics(cache)
    from ultralytics import YOLO

    device = device if device is not None else _default_device()
    on_cpu = device == "cpu"
    imgsz = imgsz if imgsz is not None else (config.imgsz_cpu if on_cpu else config.imgsz)
    expect(imgsz % 32 == 0, "imgsz a multiple of 32", imgsz)
    (out / "recipe.yaml").write_text(yaml.safe_dump(
        {**recipe_to_dict(config), "resolved": {"device": device, "imgsz": imgsz}},
        sort_keys=False))
    if config.data is not None:
        data_yaml = build_yolo_seg_dataset(out / "dataset", config.data, progress=progress)
    else:
        data_yaml = Path(config.data_yaml).absolute()
        expect(data_yaml.is_file(), "a data.yaml", f"none at {data_yaml}")

    run_dir = out / RUN_NAME
    last, best = run_dir / "weights" / "last.pt", run_dir / "weights" / "best.pt"
    done_file = out / "train.json"
    t_train = time.perf_counter()
    if not done_file.is_file():
        try:
            if last.is_file():
                if _resumable(last):
                    model = YOLO(str(last))
                    model.add_callback("on_pretrain_routine_start", _every_core)
                    model.train(resume=True)
                # else: the run finished (Ultralytics strips the optimizer at the end) but
                # this folder's export or train.json is missing: go on to those.
            else:
                model = YOLO(config.model, task="segment")
                model.add_callback("on_pretrain_routine_start", _every_core)
                model.train(data=str(data_yaml), epochs=config.epochs, imgsz=imgsz,
                            batch=config.batch, device=device, workers=config.workers,
                            seed=config.seed, deterministic=config.deterministic,
                            patience=config.patience, project=str(out), name=RUN_NAME,
                            exist_ok=True, pretrained=_init_weights(config, out, data_yaml, imgsz), plots=False,
                            amp=False, **config.extra)
        except (FileNotFoundError, RuntimeError, AssertionError, ValueError) as exc:
            raise ModelError(f"expected YOLO training to finish, got {type(exc).__name__}: "
                             f"{exc}") from exc
    expect(best.is_file() or last.is_file(), "trained weights in " + str(run_dir / "weights"),
           "none", ModelError)
    weights = best if best.is_file() and config.export_weights == "best" else last
    onnx_path = out / "model.onnx"
    if not onnx_path.is_file():
        try:
            # A dynamic input size, so the model can run at its training scale on images of any
            # size (YoloOnnxSegmenter's input_scale); imgsz stays the default in the metadata.
            exported = YOLO(str(weights)).export(format="onnx", imgsz=imgsz, simplify=False,
                                                 opset=config.opset, dynamic=True,
                                                 device=device)
        except Exception as exc:  # noqa: BLE001 - any export failure is a model error here
            raise ModelError(f"expected an ONNX export of {weights}, got {type(exc).__name__}: "
                             f"{exc}") from exc
        tmp = onnx_path.with_suffix(".onnx.tmp")
        shutil.copyfile(exported, tmp)
        os.replace(tmp, onnx_path)
    rows = _epoch_rows(run_dir / "results.csv")
    if done_file.is_file():
        summary = json.loads(done_file.read_text())
    else:
        summary = {"backend": TrainBackend.YOLO.value, "model": config.model, "device": device,
                   "imgsz": imgsz, "data_yaml": str(data_yaml), "epochs_run": len(rows),
                   "seconds_this_call": round(time.perf_counter() - t_train, 1),
                   "seconds_per_epoch": _seconds_per_epoch(rows),
                   "final_metrics": rows[-1] if rows else {}, "weights": str(weights),
                   "onnx": str(onnx_path),
                   "credit": training_credit(data_yaml)}
        write_json(done_file, summary)
    return YoloTrainResult(onnx_path, weights, summary)
