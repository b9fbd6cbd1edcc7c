"""Reading images and writing result files safely (atomic writes, clear errors)."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fruitloc.errors import InputError

_PNG_END = b"IEND\xaeB`\x82"
_JPEG_END = b"\xff\xd9"
_JPEG_TAIL_BYTES = 1024  # some cameras append a few bytes after the end-of-image marker


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read a colour image as BGR uint8 (H, W, 3); grey images are expanded to 3 channels.

    Raises :class:`InputError` for a missing, unreadable or truncated file (a JPEG without its
    end marker or a PNG without its IEND chunk: OpenCV would decode half an image silently).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"expected an image file, got no file at {path}")
    data = path.read_bytes()
    if data[:8] == b"\x89PNG\r\n\x1a\n" and not data.rstrip(b"\0").endswith(_PNG_END):
        raise InputError(f"expected a complete PNG, got a truncated file: {path}")
    if data[:2] == b"\xff\xd8" and _JPEG_END not in data[-_JPEG_TAIL_BYTES:]:
        raise InputError(f"expected a complete JPEG, got a truncated file: {path}")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise InputError(f"expected an image OpenCV can read, got an unreadable file: {path}")
    return image


def write_atomic(path: Path, write) -> None:
    """Call ``write(tmp_path)`` on a temporary sibling of ``path``, then rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically (temporary file, then rename)."""
    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(obj, f, indent=2)
            f.write("\n")
    write_atomic(Path(path), write)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write UTF-8 text, atomically."""
    write_atomic(Path(path), lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write an image with OpenCV (format from the suffix), atomically."""
    path = Path(path)

    def write(tmp: str) -> None:
        ok, buf = cv2.imencode(path.suffix or ".png", image)
        if not ok:
            raise InputError(f"expected an image format OpenCV can write, got {path.suffix!r}")
        Path(tmp).write_bytes(buf.tobytes())
    write_atomic(path, write)


@contextmanager
def atomic_dir(out_dir: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary sibling folder to fill; on success it replaces ``out_dir`` by renames
    (an existing ``out_dir`` is swapped out, then deleted), on an error it is deleted, so
    ``out_dir`` is never left half-written."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        yield tmp
        if out_dir.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.old.", dir=out_dir.parent))
            os.replace(out_dir, old / out_dir.name)
            os.replace(tmp, out_dir)
            shutil.rmtree(old)
        else:
            os.replace(tmp, out_dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
