"""Milliseconds per applebbch81 ``val.txt`` tile of the shipped ``yolo`` segmenter, with and
without its calyx stage and its mirrored second pass (medians; the configurations take turns on
each tile, so a drift of the host's speed slows them alike). Not run by CI.

Usage (from the repository root)::

    .venv/bin/python bench/yolo_time.py                  # 60 tiles
    .venv/bin/python bench/yolo_time.py --tiles 20 --compare other_apple_model.onnx
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import cv2

from fruitloc.segmentation import (DEFAULT_CALYX_MODEL, DEFAULT_YOLO_AUGMENT,
                                   DEFAULT_YOLO_INPUT_SCALE, DEFAULT_YOLO_MODEL, make_segmenter)
from timing import host_speed_ms  # bench/timing.py, beside this file


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("../shared/data/applebbch81"))
    parser.add_argument("--tiles", type=int, default=60)
    parser.add_argument("--compare", type=Path, help="another apple model, timed beside it")
    args = parser.parse_args(argv)
    listed = (args.data / "val.txt").read_text().split()[:args.tiles]
    images = [cv2.imread(str(args.data / name)) for name in listed]
    models = {"shipped": DEFAULT_YOLO_MODEL, **({"compared": args.compare} if args.compare else {})}
    segmenters = {}
    for name, path in models.items():
        for stage, calyx, augment in (
                ("apple model alone, one pass", None, False),
                ("apple model alone, mirrored pass", None, True),
                ("with the calyx stage (photos' default)", DEFAULT_CALYX_MODEL,
                 DEFAULT_YOLO_AUGMENT)):
            segmenters[f"{name}, {stage}"] = make_segmenter(
                "yolo", model_path=path, input_scale=DEFAULT_YOLO_INPUT_SCALE,
                calyx_model_path=calyx, augment=augment)
    for segment in segmenters.values():  # warm-up
        segment(images[0])
    ms = {name: [] for name in segmenters}
    for image in images:
        for name, segment in segmenters.items():
            start = time.perf_counter()
            segment(image)
            ms[name].append((time.perf_counter() - start) * 1e3)
    for name, values in ms.items():
        print(f"{name}: {statistics.median(values):.1f} ms per tile (median of {len(values)})")
    print(f"host yardstick (bench/timing.py's host_speed_ms) after the run: {host_speed_ms():.0f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
