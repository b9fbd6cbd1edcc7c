"""The torchvision Mask R-CNN training recipe (``fruitloc train --backend maskrcnn``), offline.

A recipe is a YAML file (the default: ``maskrcnn_default.yaml`` beside this module) with the
dataset (``data``, the same :class:`~fruitloc.train._data.YoloSegDataConfig` as the YOLO
recipe, or ``data_yaml``, a dataset built before) and the training arguments (``train``, the
fields of :class:`MaskRCNNTrainConfig`). :func:`train_maskrcnn` then, in ``OUT``:

1. writes ``OUT/recipe.yaml`` and builds (or reuses) the dataset in ``OUT/dataset``: YOLO-seg
   polygons, drawn back into masks here (``cv2.fillPoly``), class ``k`` -> torchvision label
   ``k + 1`` (0 is the background);
2. builds :func:`fruitloc.segmentation._maskrcnn.build_maskrcnn` (the recipe's ``backbone``:
   ResNet-50-FPN or paper 002's ResNet-DenseNet; 3 classes, the recipe's anchors; nothing
   downloads) and copies in every tensor of ``init_weights``
   whose name and shape match (a local file: your own weights, or torchvision's COCO file,
   whose 91-class heads are then left random);
3. trains with SGD (momentum 0.9, linear warm-up, cosine decay), random horizontal flips,
   shuffled by ``seed``, a progress bar per epoch on a terminal (elsewhere, a line at each
   checkpoint), and ``OUT/run/last.pth`` (weights, optimizer, the step reached, the random
   state) after every epoch and every :data:`CHECKPOINT_EVERY_S` within one; a second call
   resumes from it, at that step;
4. writes ``OUT/model.pth`` (``{"model": state_dict, "anchors", "backbone", "class_names",
   "imgsz"}``), which ``--segmenter maskrcnn:OUT/model.pth`` loads with its anchors,
   backbone and training size, and ``OUT/train.json`` (device, input size, epochs, seconds
   and mean loss per epoch).

Needs the ``train`` extra (torch, torchvision); imported only by ``fruitloc train``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from fruitloc._names import IMAGE_SUFFIXES
from fruitloc.errors import InputError, ModelError, expect
from fruitloc.train._data import CLASS_NAMES, YoloSegDataConfig, build_yolo_seg_dataset

DEFAULT_RECIPE = Path(__file__).with_name("maskrcnn_default.yaml")
#: ``run/last.pth`` is also written within an epoch once this long has passed since the last
#: one: an epoch of the default recipe takes over an hour on a 2-core CPU, and a session can
#: end without warning.
CHECKPOINT_EVERY_S = 600.0


@dataclass(frozen=True)
class MaskRCNNTrainConfig:
    """A Mask R-CNN recipe (see ``maskrcnn_default.yaml`` for every field's meaning).

    ``data`` builds a dataset; ``data_yaml`` instead names the ``data.yaml`` of a YOLO-seg
    dataset built before (exactly one of them is set).
    """

    data: YoloSegDataConfig | None = None
    data_yaml: str | None = None
    epochs: int = 24
    max_steps: int | None = None
    batch: int = 4
    lr: float = 0.005
    weight_decay: float = 1e-4
    warmup_iters: int = 200
    anchors: str = "paper002"
    backbone: str = "resnet50-fpn"
    imgsz: int = 640
    imgsz_cpu: int = 416
    seed: int = 0
    workers: int = 2
    init_weights: str | None = None

    def __post_init__(self) -> None:
        expect((self.data is None) != (self.data_yaml is None),
               "exactly one of data (to build) or data_yaml (built)",
               f"data={self.data}, data_yaml={self.data_yaml}")
        for name in ("epochs", "batch", "imgsz", "imgsz_cpu", "warmup_iters", "workers", "seed"):
            v = getattr(self, name)
            low = 0 if name in ("warmup_iters", "workers", "seed") else 1
            expect(isinstance(v, int) and not isinstance(v, bool) and v >= low,
                   f"{name} as an integer >= {low}", repr(v))
        expect(self.max_steps is None or (isinstance(self.max_steps, int)
                                          and not isinstance(self.max_steps, bool)
                                          and self.max_steps >= 1),
               "max_steps as null or an integer >= 1", repr(self.max_steps))
        expect(self.lr > 0 and self.weight_decay >= 0, "lr > 0 and weight_decay >= 0",
               (self.lr, self.weight_decay))
        from fruitloc.segmentation._maskrcnn import AnchorPreset, Backbone

        AnchorPreset.parse(self.anchors, "anchors")
        Backbone.parse(self.backbone, "backbone")
        if self.init_weights is not None:
            expect(str(self.init_weights).endswith((".pt", ".pth")), "init_weights as a local "
                   ".pt/.pth state_dict", self.init_weights)


def recipe_from_dict(doc: dict) -> MaskRCNNTrainConfig:
    """A :class:`MaskRCNNTrainConfig` from a recipe mapping (sections ``data`` or
    ``data_yaml``, ``train``); unknown keys raise InputError."""
    expect(isinstance(doc, dict), "a recipe mapping", type(doc).__name__)
    unknown = set(doc) - {"backend", "data", "data_yaml", "train"}
    expect(not unknown, "recipe sections among backend, data, data_yaml, train", sorted(unknown))
    expect(doc.get("backend", "maskrcnn") == "maskrcnn", "backend: maskrcnn in a Mask R-CNN "
           "recipe", repr(doc.get("backend")))
    data, train = doc.get("data") or {}, doc.get("train") or {}
    expect(isinstance(data, dict) and isinstance(train, dict), "mappings under 'data' and "
           "'train'", (type(data).__name__, type(train).__name__))
    allowed = {f.name for f in dataclasses.fields(MaskRCNNTrainConfig)} - {"data", "data_yaml"}
    expect(not set(train) - allowed, f"'train' keys among {sorted(allowed)}",
           sorted(set(train) - allowed))
    try:
        return MaskRCNNTrainConfig(
            data=None if doc.get("data_yaml") else YoloSegDataConfig(**data),
            data_yaml=str(doc["data_yaml"]) if doc.get("data_yaml") else None, **train)
    except TypeError as exc:
        raise InputError(f"expected a valid recipe, got {exc}") from None


def load_recipe(path: str | os.PathLike | None = None) -> MaskRCNNTrainConfig:
    """Read a Mask R-CNN recipe YAML (None: the default recipe), or use a built dataset:
    a ``data.yaml`` file or a folder holding one, with the default recipe's training."""
    path = Path(path) if path is not None else DEFAULT_RECIPE
    if path.is_dir() and (path / "data.yaml").is_file():
        path = path / "data.yaml"
    expect(path.is_file(), "a recipe YAML file or a dataset folder with data.yaml",
           f"nothing usable at {path}")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise InputError(f"expected YAML in {path}, got {exc}") from None
    if isinstance(doc, dict) and "names" in doc and "train" in doc and "data" not in doc:
        return dataclasses.replace(load_recipe(), data=None, data_yaml=str(path))
    return recipe_from_dict(doc)


# ------------------------------------------------------------------------------ data

def read_split(data_yaml: Path, split: str) -> list[tuple[Path, Path]]:
    """(image, label file) pairs of a YOLO-seg dataset's ``split`` (``train``/``val``): one
    image folder or a list of them, as Ultralytics takes, each relative to ``path``."""
    doc = yaml.safe_load(data_yaml.read_text())
    expect(isinstance(doc, dict) and split in doc, f"a '{split}' entry in {data_yaml}",
           sorted(doc) if isinstance(doc, dict) else type(doc).__name__)
    root = Path(doc.get("path") or data_yaml.parent)
    folders = doc[split] if isinstance(doc[split], list) else [doc[split]]
    pairs = []
    for folder in folders:
        images_dir = root / folder
        expect(images_dir.is_dir(), f"an image folder for '{split}'", str(images_dir))
        labels_dir = Path(str(images_dir).replace(f"{os.sep}images", f"{os.sep}labels", 1))
        pairs += [(p, labels_dir / f"{p.stem}.txt") for p in sorted(images_dir.iterdir())
                  if p.suffix.lower() in IMAGE_SUFFIXES]
    return pairs


def polygons_to_target(label_path: Path, image_hw: tuple[int, int]):
    """A label file's polygons as (boxes (N, 4) float32 xyxy, labels (N,) int64 from 1,
    masks (N, H, W) uint8); a missing file is an image without apples."""
    h, w = image_hw
    boxes, labels, masks = [], [], []
    lines = label_path.read_text().splitlines() if label_path.is_file() else []
    for k, line in enumerate(lines):
        fields = line.split()
        if not fields:
            continue
        try:
            cls, xy = int(fields[0]), np.array(fields[1:], np.float64).reshape(-1, 2)
        except ValueError:
            raise InputError(f"expected 'class x1 y1 x2 y2 ...' in {label_path} line {k + 1}, "
                             f"got {line[:80]!r}") from None
        mask = np.zeros((h, w), np.uint8)
        cv2.fillPoly(mask, [np.round(xy * [w, h]).astype(np.int32)], 1)
        ys, xs = np.nonzero(mask)
        if len(xs) == 0:
            continue
        boxes.append([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1])
        labels.append(cls + 1)
        masks.append(mask)
    return (np.array(boxes, np.float32).reshape(-1, 4), np.array(labels, np.int64),
            np.array(masks, np.uint8).reshape(-1, h, w))


class _Samples:
    """torch Dataset of (image tensor RGB in [0, 1], target dict), flipped at random."""

    def __init__(self, pairs: list[tuple[Path, Path]], seed: int, flip: bool) -> None:
        self.pairs, self.seed, self.flip, self.epoch = pairs, seed, flip, 0

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, i: int):
        import torch

        image_path, label_path = self.pairs[i]
        image = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
        if image is None:
            raise InputError(f"expected an image at {image_path}, got an unreadable file")
        boxes, labels, masks = polygons_to_target(label_path, image.shape[:2])
        if self.flip and np.random.default_rng([self.seed, self.epoch, i]).random() < 0.5:
            image, masks = image[:, ::-1], masks[:, :, ::-1]
            boxes = np.stack([image.shape[1] - boxes[:, 2], boxes[:, 1],
                              image.shape[1] - boxes[:, 0], boxes[:, 3]], axis=1)
        # copies, not np.ascontiguousarray: that keeps an empty array's negative strides (a
        # flipped tile without apples), which torch refuses
        rgb = image[..., ::-1].transpose(2, 0, 1).copy()
        return (torch.from_numpy(rgb).float().div_(255.0),
                {"boxes": torch.from_numpy(boxes.copy()), "labels": torch.from_numpy(labels),
                 "masks": torch.from_numpy(masks.copy())})


def _collate(batch):
    return tuple(zip(*batch))


# ------------------------------------------------------------------------------ training

@dataclass(frozen=True)
class MaskRCNNTrainResult:
    """What :func:`train_maskrcnn` produced: ``weights_path`` (``model.pth``), ``summary``."""

    weights_path: Path
    summary: dict


def _copy_matching(model: Any, path: str) -> int:
    """Copy the tensors of a local state_dict whose name and shape match; returns how many."""
    from fruitloc.segmentation._maskrcnn import load_state_dict

    own = model.state_dict()
    given = load_state_dict(Path(path).absolute())
    matching = {k: v for k, v in given.items() if k in own and own[k].shape == v.shape}
    model.load_state_dict(matching, strict=False)
    return len(matching)


def _learning_rate(config: MaskRCNNTrainConfig, step: int, total: int) -> float:
    warm = min(1.0, (step + 1) / config.warmup_iters) if config.warmup_iters else 1.0
    return config.lr * warm * 0.5 * (1 + math.cos(math.pi * min(step / max(total, 1), 1.0)))


def train_maskrcnn(config: MaskRCNNTrainConfig, out_dir: str | os.PathLike, *,
                   device: str | None = None, imgsz: int | None = None,
                   progress: bool = True,
                   checkpoint_every_s: float = CHECKPOINT_EVERY_S) -> MaskRCNNTrainResult:
    """Run the recipe ``config`` into ``out_dir`` (see the module docstring for the steps).

    Parameters
    ----------
    device : ``"cpu"`` or a CUDA index such as ``"0"``; None: the GPU when there is one.
    imgsz : the short side images are resized to (torchvision's ``min_size``, and the cap on
        the long side); None: ``config.imgsz`` on a GPU, ``config.imgsz_cpu`` on the CPU.
    checkpoint_every_s : ``run/last.pth`` is also written within an epoch, after the first
        step that ends this many seconds after the last one (and after every epoch); a run
        stopped anywhere resumes from the step of its last checkpoint.

    Raises
    ------
    ModelError
        When torch/torchvision are missing or training fails.
    InputError
        On a bad dataset or recipe.
    """
    from fruitloc._io import write_json
    from fruitloc.segmentation._maskrcnn import _import_torchvision, build_maskrcnn

    expect(isinstance(config, MaskRCNNTrainConfig), "a MaskRCNNTrainConfig",
           type(config).__name__)
    torch, _ = _import_torchvision()
    from tqdm import tqdm

    out = Path(out_dir).absolute()
    out.mkdir(parents=True, exist_ok=True)
    device = device if device is not None else ("0" if torch.cuda.is_available() else "cpu")
    on_cpu = device == "cpu"
    imgsz = imgsz if imgsz is not None else (config.imgsz_cpu if on_cpu else config.imgsz)
    expect(imgsz >= 32, "imgsz >= 32", imgsz)
    torch_device = torch.device("cpu" if on_cpu else f"cuda:{device}")
    (out / "recipe.yaml").write_text(yaml.safe_dump(
        {"backend": "maskrcnn", "data": None if config.data is None
         else dataclasses.asdict(config.data), "data_yaml": config.data_yaml,
         "train": {f.name: getattr(config, f.name) for f in dataclasses.fields(config)
                   if f.name not in ("data", "data_yaml")},
         "resolved": {"device": device, "imgsz": imgsz}}, sort_keys=False))
    if config.data is not None:
        data_yaml = build_yolo_seg_dataset(out / "dataset", config.data, progress=progress)
    else:
        data_yaml = Path(config.data_yaml).absolute()
        expect(data_yaml.is_file(), "a data.yaml", f"none at {data_yaml}")
    pairs = read_split(data_yaml, "train")
    expect(len(pairs) > 0, "training images", f"none in {data_yaml}")

    torch.manual_seed(config.seed)
    model = build_maskrcnn(num_classes=len(CLASS_NAMES) + 1, anchors=config.anchors,
                           min_size=imgsz, max_size=imgsz, backbone=config.backbone)
    copied = _copy_matching(model, config.init_weights) if config.init_weights else 0
    model.to(torch_device).train()
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.SGD(params, lr=config.lr, momentum=0.9,
                                weight_decay=config.weight_decay)
    last = out / "run" / "last.pth"
    history: list[dict] = []
    done, losses, seconds = 0, [], 0.0   # of the epoch under way: steps, their losses, time
    if last.is_file():
        ckpt = torch.load(last, map_location="cpu", weights_only=False)
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        history = ckpt["history"]
        done, losses, seconds = (ckpt.get("epoch_steps", 0), ckpt.get("epoch_losses", []),
                                 ckpt.get("epoch_seconds", 0.0))
        if "torch_rng" in ckpt:   # the RPN's and heads' sampling continue as if never stopped
            torch.set_rng_state(ckpt["torch_rng"])
    samples = _Samples(pairs, config.seed, flip=True)
    steps_per_epoch = math.ceil(len(samples) / config.batch)
    # max_steps ends the run early: the warm-up and cosine decay span the steps it allows
    total = steps_per_epoch * config.epochs
    if config.max_steps is not None:
        total = min(total, config.max_steps)
    show = progress and sys.stderr.isatty()

    def save(epoch_steps: int, epoch_seconds: float) -> None:
        last.parent.mkdir(parents=True, exist_ok=True)
        torch.save({"model": model.state_dict(), "optimizer": optimizer.state_dict(),
                    "history": history, "epoch_steps": epoch_steps, "epoch_losses": losses,
                    "epoch_seconds": epoch_seconds, "torch_rng": torch.get_rng_state()},
                   last.with_suffix(".tmp"))
        os.replace(last.with_suffix(".tmp"), last)

    for epoch in range(len(history), math.ceil(total / steps_per_epoch)):
        samples.epoch = epoch
        epoch_steps = min(steps_per_epoch, total - epoch * steps_per_epoch)
        # the epoch's order fixed by the seed, so that a resumed epoch skips what it has done
        order = torch.randperm(len(samples), generator=torch.Generator().manual_seed(
            config.seed + epoch)).tolist()
        # (its own generator: the loader's base seed must not draw from the global one)
        loader = torch.utils.data.DataLoader(
            samples, batch_size=config.batch,
            sampler=order[done * config.batch:epoch_steps * config.batch],
            num_workers=config.workers, collate_fn=_collate,
            generator=torch.Generator().manual_seed(config.seed + epoch))
        t0 = saved = time.perf_counter()
        for k, (images, targets) in enumerate(tqdm(loader, desc=f"epoch {epoch + 1}/"
                                                   f"{config.epochs}", disable=not show,
                                                   initial=done, total=epoch_steps),
                                              start=done):
            for group in optimizer.param_groups:
                group["lr"] = _learning_rate(config, epoch * steps_per_epoch + k, total)
            images = [im.to(torch_device) for im in images]
            targets = [{key: v.to(torch_device) for key, v in t.items()} for t in targets]
            loss = sum(model(images, targets).values())
            if not torch.isfinite(loss):
                raise ModelError(f"expected a finite training loss, got {loss.item()} at epoch "
                                 f"{epoch + 1} step {k + 1}: lower lr in the recipe")
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(float(loss.item()))
            if time.perf_counter() - saved >= checkpoint_every_s and k + 1 < epoch_steps:
                save(k + 1, seconds + time.perf_counter() - t0)
                saved = time.perf_counter()
                if progress and not show:   # a log file's progress line, at each checkpoint
                    print(f"maskrcnn epoch {epoch + 1}/{config.epochs}: step {k + 1}/"
                          f"{epoch_steps}, loss {np.mean(losses[-50:]):.4f} (last 50), "
                          f"{seconds + saved - t0:.0f} s, checkpoint {last}", file=sys.stderr)
        history.append({"epoch": epoch + 1, "steps": epoch_steps,
                        "loss": round(float(np.mean(losses)), 4),
                        "seconds": round(seconds + time.perf_counter() - t0, 1)})
        print(f"maskrcnn epoch {epoch + 1}/{config.epochs}: loss {history[-1]['loss']:.4f}, "
              f"{history[-1]['seconds']:.0f} s", file=sys.stderr)
        done, losses, seconds = 0, [], 0.0
        save(0, 0.0)
    weights = out / "model.pth"
    # the anchors, backbone, class names and training size go with the weights:
    # `maskrcnn:model.pth` needs no options
    torch.save({"model": model.state_dict(), "anchors": config.anchors,
                "backbone": config.backbone, "class_names": ["background", *CLASS_NAMES],
                "imgsz": imgsz}, weights.with_suffix(".tmp"))
    os.replace(weights.with_suffix(".tmp"), weights)
    summary = {"backend": "maskrcnn", "model": f"maskrcnn {config.backbone}", "device": device,
               "imgsz": imgsz, "anchors": config.anchors, "backbone": config.backbone,
               "data_yaml": str(data_yaml),
               "train_images": len(pairs), "init_tensors_copied": copied,
               "epochs_run": len(history), "steps_run": sum(h.get("steps", steps_per_epoch)
                                                           for h in history),
               "history": history, "weights": str(weights),
               "class_names": ["background", *CLASS_NAMES]}
    write_json(out / "train.json", summary)
    return MaskRCNNTrainResult(weights, summary)
