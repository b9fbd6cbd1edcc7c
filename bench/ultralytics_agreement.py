"""fruitloc's own YOLO post-processing against Ultralytics', on the shipped model.

Usage (from the repository root, in the training venv, which has ultralytics):

    .venv-train/bin/python bench/ultralytics_agreement.py [--tiles 20]

Runs the shipped ONNX model on the first ``--tiles`` applebbch81 ``val.txt`` tiles through
``make_segmenter("yolo")`` and through ``ultralytics.YOLO(...).predict`` (416 px input, conf
0.25, IoU 0.5, ``retina_masks``), pairs the instances by box IoU > 0.9 and prints the counts,
the largest box difference and the mask IoUs. Ultralytics runs offline (fruitloc.train).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from fruitloc.metrics import box_iou
from fruitloc.segmentation import DEFAULT_YOLO_INPUT_SCALE, DEFAULT_YOLO_MODEL, make_segmenter
from fruitloc.train import import_ultralytics, prepare_offline

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data" / "applebbch81"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiles", type=int, default=20)
    args = parser.parse_args(argv)
    import_ultralytics(prepare_offline(ROOT / "bench" / "out" / ".ultralytics"))
    from ultralytics import YOLO

    ours = make_segmenter("yolo")
    theirs = YOLO(str(DEFAULT_YOLO_MODEL), task="segment")
    imgsz = int(round(640 * DEFAULT_YOLO_INPUT_SCALE / 32)) * 32
    n_ours = n_theirs = 0
    box_diff, mask_iou = [], []
    for rel in (DATA / "val.txt").read_text().split()[: args.tiles]:
        image = cv2.imread(str(DATA / rel))
        a = ours(image)
        r = theirs.predict(image, imgsz=imgsz, conf=0.25, iou=0.5, retina_masks=True,
                           verbose=False)[0]
        boxes = r.boxes.xyxy.numpy()
        masks = (r.masks.data.numpy() > 0.5 if r.masks is not None
                 else np.zeros((0, *image.shape[:2]), bool))
        n_ours, n_theirs = n_ours + len(a), n_theirs + len(boxes)
        if not (len(a) and len(boxes)):
            continue
        iou = box_iou(a.boxes_xyxy, boxes)
        for k, j in enumerate(iou.argmax(axis=1)):
            if iou[k, j] > 0.9:
                box_diff.append(float(np.abs(a.boxes_xyxy[k] - boxes[j]).max()))
                mask_iou.append(float((a.masks[k] & masks[j]).sum() / (a.masks[k] | masks[j]).sum()))
    print(f"{args.tiles} tiles at {imgsz} px: fruitloc {n_ours} instances, ultralytics {n_theirs}, "
          f"paired {len(box_diff)}; largest box difference {max(box_diff, default=0):.2g} px; "
          f"mask IoU median {np.median(mask_iou):.3f}, min {min(mask_iou, default=0):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
