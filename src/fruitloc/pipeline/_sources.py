"""Stereo pairs as they come (``StereoLocator.stream``, ``fruitloc locate --source``).

A source is one of:

- a **folder of pairs** (``fruitloc locate --pairs``' layouts: ``NAME_left.EXT`` +
  ``NAME_right.EXT``, or a folder per pair), in name order; a pair that cannot be read is
  skipped with a :class:`~fruitloc.errors.FruitlocWarning` and the stream goes on;
- a **side-by-side stereo video file** (``.mp4``, ``.avi``, ``.mkv``, ...): each frame is the
  left view beside the right one, twice the rig's width (how a ZED records);
- a **UVC side-by-side camera**: its index (``0``, ``"0"``) or device path (``/dev/video0``),
  as a ZED presents itself to OpenCV; frames are read as fast as they come, until the camera
  stops or the caller stops iterating.

Each item is ``(name, left_bgr, right_bgr)``: the pair's name, or ``frame_000123`` for a video
or camera frame.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from fruitloc.errors import FruitlocError, FruitlocWarning, InputError

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v", ".mjpeg", ".mjpg")


def _camera_index(source) -> int | None:
    if isinstance(source, (int, np.integer)) and not isinstance(source, bool):
        return int(source)
    if isinstance(source, str) and source.isdigit():
        return int(source)
    return None


def describe(source) -> str:
    """What kind of source ``source`` is: ``pairs``, ``video`` or ``camera`` (raises
    :class:`InputError` for anything else)."""
    if _camera_index(source) is not None or str(source).startswith("/dev/video"):
        return "camera"
    path = Path(source)
    if path.is_dir():
        return "pairs"
    if path.suffix.lower() in VIDEO_SUFFIXES:
        if not path.is_file():
            raise InputError(f"expected a video file, got no file at {path}")
        return "video"
    raise InputError(f"expected a source: a folder of pairs, a side-by-side video file "
                     f"({', '.join(VIDEO_SUFFIXES)}) or a camera index / /dev/videoN, got "
                     f"{str(source)!r}")


def _split(frame: np.ndarray, image_wh: tuple[int, int] | None, where: str
           ) -> tuple[np.ndarray, np.ndarray]:
    h, w2 = frame.shape[:2]
    if w2 % 2 or (image_wh is not None and (w2 // 2, h) != tuple(image_wh)):
        want = (f"{2 * image_wh[0]}x{image_wh[1]} (two {image_wh[0]}x{image_wh[1]} views side by "
                f"side)" if image_wh is not None else "an even width (two views side by side)")
        raise InputError(f"expected side-by-side frames of {want}, got {w2}x{h}: {where}")
    return frame[:, : w2 // 2], frame[:, w2 // 2:]


def _capture_frames(source, where: str, image_wh) -> Iterator[tuple[str, np.ndarray, np.ndarray]]:
    import cv2

    index = _camera_index(source)
    cap = cv2.VideoCapture(index if index is not None else str(source))
    try:
        if not cap.isOpened():
            raise InputError(f"expected a video OpenCV can open, got one it cannot: {where}")
        if index is not None or str(source).startswith("/dev/video"):
            if image_wh is not None:   # ask the camera for the side-by-side mode
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, 2 * image_wh[0])
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, image_wh[1])
        k = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                return
            left, right = _split(frame, image_wh, where)
            yield f"frame_{k:06d}", np.ascontiguousarray(left), np.ascontiguousarray(right)
            k += 1
    finally:
        cap.release()


def _pair_frames(folder: Path) -> Iterator[tuple[str, np.ndarray, np.ndarray]]:
    from fruitloc._readers import read_image
    from fruitloc._pairs import find_pairs

    pairs = find_pairs(folder)
    if not pairs:
        raise InputError(f"expected pairs (NAME_left/NAME_right images or folders with "
                         f"left/right images) in {folder}, got none")
    for name, left, right, _rig in pairs:
        try:
            images = read_image(left), read_image(right)
        except FruitlocError as exc:
            warnings.warn(f"skipped pair {name}: {exc}", FruitlocWarning, stacklevel=2)
            continue
        yield (name, *images)


def stereo_frames(source: str | os.PathLike | int, image_wh: tuple[int, int] | None = None
                  ) -> Iterator[tuple[str, np.ndarray, np.ndarray]]:
    """``(name, left_bgr, right_bgr)`` of each pair of ``source`` (see the module docstring);
    ``image_wh`` (the rig's) is the size each view of a video or camera frame must have."""
    kind = describe(source)
    if kind == "pairs":
        return _pair_frames(Path(source))
    return _capture_frames(source, str(source), image_wh)


__all__ = ["VIDEO_SUFFIXES", "describe", "stereo_frames"]
