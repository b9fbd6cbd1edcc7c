"""Writing result files safely (atomic writes, the user's umask, clear errors); reading images
is :func:`fruitloc._readers.read_image`, re-exported here under its old name.

Every file is written to a hidden temporary sibling ``.NAME.fruitloc-tmp.XXXXXXXX.SUFFIX`` and
renamed into place, so an interrupted run leaves no half-written result; the temporary file
gets the mode an ordinary ``open`` would give (``0666 & ~umask``) before the rename, and an
error names the target, never the temporary file. :func:`remove_stale_temp_files` removes what
a killed run left behind.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from fruitloc._readers import read_image  # noqa: F401  (the one image reader; old import path)
from fruitloc.errors import InputError

#: Marks the atomic writer's temporary files: ``.NAME.fruitloc-tmp.XXXXXXXX.SUFFIX``.
TEMP_MARK = ".fruitloc-tmp."
# Temporary files of earlier versions: ``.NAME.XXXXXXXX.SUFFIX`` (tempfile's 8 characters),
# where NAME ends in SUFFIX.
_OLD_TEMP = re.compile(r"^\.(?P<name>.+)\.[a-z0-9_]{8}(?P<suffix>\.[^.]*)?$")


def _umask() -> int:
    """The process's umask: from /proc where Linux shows it (no race with other threads),
    else by setting it and putting it back."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """The mode a new file gets from ``open``: ``0o666 & ~umask``."""
    return 0o666 & ~_umask()


def _target_error(exc: OSError, path: Path) -> OSError:
    """The same OS error, naming ``path`` (the target) instead of the temporary file."""
    if exc.errno is None:
        return exc
    return OSError(exc.errno, exc.strerror, str(path))


def check_image_suffix(path: str | os.PathLike, option: str = "an image path") -> Path:
    """``path``, checked to end in a suffix OpenCV can write (.png, .jpg, ...), so that a run
    fails before it computes anything rather than after writing its other outputs."""
    import cv2

    path = Path(path)
    if not path.suffix or not cv2.haveImageWriter(str(path)):
        raise InputError(f"expected {option} ending in an image format OpenCV can write "
                         f"(.png, .jpg, .bmp, .tif, .webp), got {str(path)!r}")
    return path


#: ``--json -``: the document goes to standard output instead of a file.
STDOUT = "-"


def check_regular_target(path: str | os.PathLike, option: str = "an output path") -> Path:
    """``path``, refused unless it is a regular file or nothing yet: an output is never written
    through a symbolic link, a device (``/dev/stdout``: replacing it as root would replace the
    device node) or a folder (use ``-`` for standard output)."""
    path = Path(path)
    kind = ("a symbolic link" if path.is_symlink() else "a folder" if path.is_dir()
            else None if not path.exists() or path.is_file() else "a device or other special file")
    if kind is not None:
        raise InputError(f"expected {option} to be a regular file or a new path, got {kind} at "
                         f"{path} (fruitloc does not write through one; '-' writes to stdout)")
    return path


def write_atomic(path: Path, write) -> None:
    """Call ``write(tmp_path)`` on a temporary sibling of ``path``, then rename it into place
    with mode ``0666 & ~umask``; the temporary file is removed on any error or interrupt. A
    target that is a symbolic link, a device or a folder is refused (:func:`check_regular_target`)."""
    path = check_regular_target(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{TEMP_MARK}", suffix=path.suffix,
                                   dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise _target_error(exc, path) from None
    try:
        write(tmp)
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except OSError as exc:
        raise _target_error(exc, path) from None
    finally:
        if os.path.lexists(tmp):
            try:
                os.remove(tmp)
            except OSError:
                pass


def remove_stale_temp_files(folder: str | os.PathLike) -> list[Path]:
    """Remove the atomic writer's temporary files in ``folder`` (not below it) that a killed
    run left behind (this version's and earlier ones'); returns what was removed. Only for a
    folder no other run is writing into at the same time."""
    folder = Path(folder)
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    for entry in folder.iterdir():
        name = entry.name
        old = _OLD_TEMP.match(name)
        stale = TEMP_MARK in name or (old is not None
                                      and old["name"].endswith(old["suffix"] or ""))
        if name.startswith(".") and stale and entry.is_file() and not entry.is_symlink():
            try:
                entry.unlink()
                removed.append(entry)
            except OSError:
                pass
    return removed


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically (temporary file, then rename); ``"-"``
    (:data:`STDOUT`) writes it to standard output."""
    if str(path) == STDOUT:
        import sys

        json.dump(obj, sys.stdout, indent=2)
        sys.stdout.write("\n")
        sys.stdout.flush()
        return

    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(obj, f, indent=2)
            f.write("\n")
    write_atomic(Path(path), write)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write UTF-8 text, atomically."""
    write_atomic(Path(path), lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write an image with OpenCV (format from the suffix), atomically; an unknown suffix
    raises :class:`InputError` before anything is written."""
    import cv2

    path = check_image_suffix(path) if Path(path).suffix else Path(path)
    try:
        ok, buf = cv2.imencode(path.suffix or ".png", image)
    except cv2.error as exc:
        raise InputError(f"expected an image OpenCV can write as {path.suffix or '.png'}, "
                         f"got shape {getattr(image, 'shape', None)} ({exc}): {path}") from None
    if not ok:
        raise InputError(f"expected an image format OpenCV can write, got {path.suffix!r}")
    write_atomic(path, lambda tmp: Path(tmp).write_bytes(buf.tobytes()))


@contextmanager
def atomic_dir(out_dir: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary sibling folder to fill; on success it replaces ``out_dir`` by renames
    (an existing ``out_dir`` is swapped out, then deleted), on an error it is deleted, so
    ``out_dir`` is never left half-written. The folder gets ``0777 & ~umask``."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        os.chmod(tmp, 0o777 & ~_umask())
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


def write_ply(path: str | os.PathLike, points_m: np.ndarray, colours_rgb: np.ndarray) -> None:
    """Write a coloured point cloud as an ASCII PLY (``x y z`` float metres, ``red green blue``
    uint8: what Open3D, MeshLab and CloudCompare read), atomically."""
    points_m = np.asarray(points_m, np.float64).reshape(-1, 3)
    colours = np.broadcast_to(np.asarray(colours_rgb, np.uint8).reshape(-1, 3), points_m.shape)
    header = ("ply\nformat ascii 1.0\n"
              f"element vertex {len(points_m)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    rows = "".join(f"{x:.6f} {y:.6f} {z:.6f} {r} {g} {b}\n"
                   for (x, y, z), (r, g, b) in zip(points_m.tolist(), colours.tolist()))
    write_text(path, header + rows)
