"""``fruitloc train``: a segmentation model from a recipe, offline (the ``train`` extra)."""

from __future__ import annotations

import argparse
from pathlib import Path

from fruitloc import _names

#: ``--backend`` choices (:class:`fruitloc.train._yolo.TrainBackend`: a test checks they agree)
BACKENDS = ("yolo", "maskrcnn")


def add_parser(sub) -> None:
    tr = sub.add_parser("train", help="train a segmentation model (needs the train extra)",
                        description="Train an instance segmenter (apple, calyx) offline from a "
                        "recipe, then export it to ONNX. Resumes from OUT's last checkpoint.")
    tr.add_argument("--backend", default=BACKENDS[0],
                    choices=BACKENDS,
                    help="training backend: yolo (Ultralytics YOLO-seg, exported to ONNX; "
                    "default) or maskrcnn (torchvision Mask R-CNN, a .pth state_dict)")
    tr.add_argument("--data", type=Path, required=True, metavar="CONFIG_OR_DIR",
                    help="recipe YAML (src/fruitloc/train/yolo_default.yaml or "
                    "maskrcnn_default.yaml), a built dataset (folder with data.yaml) or, for "
                    "yolo, a real set (folder with train.txt)")
    tr.add_argument("--out", type=Path, required=True, help="output folder (dataset, run, "
                    "model.onnx or model.pth, train.json)")
    tr.add_argument("--epochs", type=int, help="override the recipe's epochs")
    tr.add_argument("--imgsz", type=int, help="input size (default: recipe's imgsz on a GPU, "
                    "imgsz_cpu on the CPU)")
    tr.add_argument("--batch", type=int, help="override the recipe's batch size")
    tr.add_argument("--device", help="cpu or a CUDA index such as 0 (default: the GPU if any)")
    tr.add_argument("--backbone", choices=_names.MASKRCNN_BACKBONES,
                    help="maskrcnn only: torchvision's ResNet-50-FPN or paper 002's "
                    "ResNet-DenseNet (default: the recipe's, resnet50-fpn)")
    tr.add_argument("--max-steps", type=int, metavar="N",
                    help="maskrcnn only: stop after N training steps, the learning-rate decay "
                    "fitted to them (default: the recipe's max_steps, or every epoch)")


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from fruitloc.train._yolo import TrainBackend, recipe_for_data, train_yolo

    backend = TrainBackend.parse(args.backend, "backend")
    overrides = {k: v for k, v in (("epochs", args.epochs), ("batch", args.batch)) if v is not None}
    for flag, value in (("--backbone", args.backbone), ("--max-steps", args.max_steps)):
        if value is not None and backend is not TrainBackend.MASKRCNN:
            from fruitloc.errors import InputError

            raise InputError(f"expected {flag} with --backend maskrcnn, got --backend "
                             f"{backend.value}")
    if backend is TrainBackend.MASKRCNN:
        from fruitloc.train._maskrcnn import load_recipe, train_maskrcnn

        if args.backbone is not None:
            overrides["backbone"] = args.backbone
        if args.max_steps is not None:
            overrides["max_steps"] = args.max_steps

        config = dataclasses.replace(load_recipe(args.data), **overrides)
        result = train_maskrcnn(config, args.out, device=args.device, imgsz=args.imgsz)
        s = result.summary
        epochs = f"{s['epochs_run']} epoch{'' if s['epochs_run'] == 1 else 's'}"
        print(f"trained Mask R-CNN for {s['steps_run']} steps ({epochs}) at {s['imgsz']} px on "
              f"{s['device']}; wrote {result.weights_path} (use --segmenter "
              f"maskrcnn:{result.weights_path})")
        return 0
    config = dataclasses.replace(recipe_for_data(args.data), **overrides)
    result = train_yolo(config, args.out, device=args.device, imgsz=args.imgsz)
    s = result.summary
    print(f"trained {s['model']} for {s['epochs_run']} epochs at {s['imgsz']} px on {s['device']}; "
          f"wrote {result.onnx_path} (from {result.best_pt})")
    return 0
