"""Evaluate :class:`~fruitloc.rgbd.PoseLocator` on rendered RGB-D frames against their truth.

>>> report = evaluate_pose(find_frame_dirs("frames"), PoseConfig())      # doctest: +SKIP
>>> write_pose_report(report, "out/eval_pose")   # .json, .md, .png      # doctest: +SKIP

A frame folder is what ``fruitloc synth rgbd`` writes (:func:`fruitloc.synth.write_rgbd_frame`):
``color.png``, ``depth.png``, ``intrinsics.yaml``, ``truth.json`` (and the truth's label maps
``apple_visible.png``, ``calyx_visible.png``, which the ``oracle`` segmenter reads). The report
is :class:`~fruitloc.metrics.PoseEval`'s, with ``config``, ``n_failed`` and ``failures``
(frames that could not be read or posed: listed, skipped).
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fruitloc.errors import FruitlocError, InputError
from fruitloc.evaluation._stereo import write_report
from fruitloc.metrics._pose import PoseEval, markdown_pose, plot_pose
from fruitloc.types import Instances

_FRAME_ERRORS = (FruitlocError, OSError, ValueError, KeyError, TypeError)
#: ``segmenter_for_frame`` name that reads the truth's own masks (geometry errors alone).
ORACLE = "oracle"


def find_frame_dirs(data_dir: str | os.PathLike) -> list[Path]:
    """The frame folders of ``data_dir`` (sub-folders holding a ``truth.json``), sorted."""
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise InputError(f"expected a folder of RGB-D frame folders, got no folder at {data_dir}")
    dirs = [p for p in sorted(data_dir.iterdir()) if p.is_dir() and not p.name.startswith(".")
            and (p / "truth.json").is_file()]
    if not dirs:
        raise InputError(f"expected frame folders (with color.png, depth.png, intrinsics.yaml, "
                         f"truth.json, as `fruitloc synth rgbd` writes) in {data_dir}, got none")
    return dirs


def oracle_instances(frame_dir: Path) -> Instances:
    """The truth's visible apple and calyx masks of one frame as ``apple`` / ``calyx``
    instances (score 1)."""
    masks, labels = [], []
    for name, label in (("apple_visible.png", 0), ("calyx_visible.png", 1)):
        ids = cv2.imread(str(frame_dir / name), cv2.IMREAD_UNCHANGED)
        if ids is None:
            raise InputError(f"expected the truth label map {frame_dir / name}, got none")
        for i in np.unique(ids[ids > 0]):
            masks.append(ids == i)
            labels.append(label)
    h, w = ids.shape[:2]
    masks_arr = np.array(masks, bool).reshape(-1, h, w)
    return Instances.from_masks(masks_arr, labels=np.array(labels, np.int64),
                                label_names=("apple", "calyx"))


def evaluate_pose(frame_dirs: Iterable[str | os.PathLike], config=None, *,
                  segmenter: str | Callable | None = None, progress: bool = True
                  ) -> dict[str, Any]:
    """Run :class:`~fruitloc.rgbd.PoseLocator` on every frame and compare with its truth.

    config : :class:`~fruitloc.rgbd.PoseConfig` (default ``PoseConfig()``).
    segmenter : a registry name, :data:`ORACLE` (the truth's masks), a callable, or None (the
        default segmenter); built once.
    """
    from tqdm import tqdm

    from fruitloc.rgbd import PoseConfig, PoseLocator, load_frame
    from fruitloc.schema import pose_result_to_json
    from fruitloc.segmentation import DEFAULT_SEGMENTER, rgbd_segmenter

    config = PoseConfig() if config is None else config
    name = DEFAULT_SEGMENTER if segmenter is None else (
        segmenter if isinstance(segmenter, str) else "custom")
    seg = (None if name == ORACLE else
           rgbd_segmenter(name) if isinstance(segmenter, str) or segmenter is None else segmenter)
    ev, failures = PoseEval(), []
    frame_dirs = [Path(p) for p in frame_dirs]
    for frame_dir in tqdm(frame_dirs, desc=f"eval pose {name}", unit="frame",
                          disable=not (progress and sys.stderr.isatty())):
        try:
            frame = load_frame(frame_dir / "color.png", frame_dir / "depth.png",
                               frame_dir / "intrinsics.yaml", name=frame_dir.name)
            truth = json.loads((frame_dir / "truth.json").read_text(encoding="utf-8"))
            if seg is None:
                instances = oracle_instances(frame_dir)
                frame_seg: Callable = lambda _image, inst=instances: inst  # noqa: E731
            else:
                frame_seg = seg
            result = PoseLocator(frame.intrinsics, config, segmenter=frame_seg).locate(
                frame.color_bgr, frame.depth_m)
            doc = pose_result_to_json(result, segmenter=name, method=config.method.value)
            ev.update(doc["fruits"], truth["apples"], frame=frame_dir.name,
                      timing_ms=result.timing_ms)
        except _FRAME_ERRORS as exc:
            failures.append({"frame": frame_dir.name, "path": str(frame_dir),
                             "error": f"{type(exc).__name__}: {exc}"})
    report = ev.compute()
    report["config"] = {"segmenter": name, "method": config.method.value,
                        "voxel_m": config.voxel_m, "n_neighbors": config.n_neighbors,
                        "std_ratio": config.std_ratio}
    report["n_failed"] = len(failures)
    report["failures"] = failures
    return report


def write_pose_report(report: dict[str, Any], out_path_stem: str | os.PathLike
                      ) -> dict[str, Path]:
    """The pose report as ``STEM.json``, ``STEM.md`` and ``STEM.png``."""
    return write_report(report, out_path_stem, markdown_pose, plot_pose)


__all__ = ["ORACLE", "evaluate_pose", "find_frame_dirs", "oracle_instances", "write_pose_report"]
