"""The one reading and validation layer at fruitloc's edges.

Whatever a user hands fruitloc from disk (images, rig files, annotation files) is read through
the functions here or built on them (:func:`fruitloc.camera.load_rig`, the dataset readers), so
that every way a file can be wrong - missing, a folder, unreadable, empty, truncated, corrupt,
absurdly large - becomes one :class:`~fruitloc.errors.FruitlocError` naming the file, never
another exception. Complaints that C libraries print on their own (``libpng error: ...``) are
caught and folded into that one message, so the CLI's stderr stays one line.

The bounds below are deliberately generous: they stop allocations no real input needs, not
unusual cameras.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from fruitloc.errors import FruitlocError, FruitlocWarning, InputError

#: Largest image side accepted anywhere (images, rig and annotation image sizes), pixels.
MAX_IMAGE_SIDE_PX = 32768
#: Largest image area accepted, pixels (2**28, about 268 Mpx; a 3-channel image of that size
#: is 805 MB, its rectification tables 3.2 GB).
MAX_IMAGE_PIXELS = 1 << 28
#: Largest text file (rig, annotation list) read whole, bytes.
MAX_TEXT_FILE_BYTES = 64 << 20
#: Largest image file read, bytes (2 GiB).
MAX_IMAGE_FILE_BYTES = 2 << 30

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_JPEG_SOI = b"\xff\xd8"
_JPEG_END = b"\xff\xd9"
_JPEG_TAIL_BYTES = 1024  # some cameras append a few bytes after the end-of-image marker
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_STDERR_LOCK = threading.Lock()


# ----------------------------------------------------------------------------- files
def check_file(path: str | os.PathLike, what: str = "a file") -> Path:
    """``path`` as a Path, checked to be an existing regular file (not a folder)."""
    path = Path(path)
    try:
        is_dir, is_file = path.is_dir(), path.is_file()
    except (OSError, ValueError) as exc:  # a name too long, a NUL byte
        raise InputError(f"expected {what}, got a path that cannot be looked up ({exc})") from None
    if is_dir:
        raise InputError(f"expected {what}, got a folder at {path}")
    if not is_file:
        raise InputError(f"expected {what}, got no file at {path}")
    return path


def read_bytes(path: str | os.PathLike, what: str = "a file",
               max_bytes: int | None = None) -> bytes:
    """The bytes of a file; missing, a folder, unreadable (permissions, I/O error) or larger
    than ``max_bytes`` raise :class:`InputError` naming the file."""
    path = check_file(path, what)
    try:
        if max_bytes is not None and path.stat().st_size > max_bytes:
            raise InputError(f"expected {what} of at most {max_bytes} bytes, got "
                             f"{path.stat().st_size} bytes: {path}")
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"expected {what} that can be read, got {exc.strerror or exc}: "
                         f"{path}") from None


def check_image_size(width: object, height: object, where: str,
                     error: type[FruitlocError] = InputError) -> tuple[int, int]:
    """``(width, height)`` as ints, checked to be whole numbers within
    :data:`MAX_IMAGE_SIDE_PX` and :data:`MAX_IMAGE_PIXELS`; ``where`` names the source."""
    try:
        w, h = float(width), float(height)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise error(f"expected an image size in pixels in {where}, got {width!r} x "
                    f"{height!r}") from None
    if not (np.isfinite([w, h]).all() and w == int(w) and h == int(h) and w >= 1 and h >= 1):
        raise error(f"expected a positive whole image size in pixels in {where}, got "
                    f"{width} x {height}")
    w, h = int(w), int(h)
    if max(w, h) > MAX_IMAGE_SIDE_PX or w * h > MAX_IMAGE_PIXELS:
        raise error(f"expected an image of at most {MAX_IMAGE_SIDE_PX} px a side and "
                    f"{MAX_IMAGE_PIXELS} px in all in {where}, got {w}x{h}")
    return w, h


# ----------------------------------------------------------------------------- C stderr
@contextmanager
def native_stderr() -> Iterator[list[str]]:
    """Capture what C code writes to file descriptor 2 inside the block (libpng, libjpeg and
    OpenCV print complaints there); the yielded list holds the text afterwards. Only in the
    main thread (a process-wide file descriptor cannot be swapped safely from two threads);
    elsewhere the text goes where it always went."""
    captured: list[str] = []
    if threading.current_thread() is not threading.main_thread():
        yield captured
        return
    with _STDERR_LOCK:
        try:
            sys.stderr.flush()
        except (AttributeError, OSError, ValueError):
            pass
        try:
            saved = os.dup(2)
            tmp = tempfile.TemporaryFile()
        except OSError:  # no fd 2, or no temporary folder: nothing to capture into
            yield captured
            return
        try:
            os.dup2(tmp.fileno(), 2)
            try:
                yield captured
            finally:
                os.dup2(saved, 2)
                tmp.seek(0)
                captured.append(tmp.read(4096).decode("utf-8", "replace"))
        finally:
            os.close(saved)
            tmp.close()


def native_reason(captured: list[str], exc: BaseException | None = None) -> str:
    """One short line from captured C output and/or an exception (an OpenCV assertion's last
    line), or ``""``."""
    lines = [line.strip() for text in captured for line in text.splitlines() if line.strip()]
    if exc is not None:
        tail = str(exc.__cause__ or exc).strip().splitlines()
        if tail:
            lines.append(tail[-1].strip())
    text = "; ".join(dict.fromkeys(lines))
    return text if len(text) <= 200 else text[:197] + "..."


# ----------------------------------------------------------------------------- images
def _png_scan(data: bytes) -> tuple[tuple[int, int] | None, bool]:
    """``(size_wh from IHDR or None, complete)``: walks the chunks to IEND. Bytes after IEND
    are allowed (OpenCV reads such files); a chunk running past the end is a truncation."""
    pos, size = len(_PNG_SIGNATURE), None
    while pos + 8 <= len(data):
        length = int.from_bytes(data[pos:pos + 4], "big")
        kind = data[pos + 4:pos + 8]
        if kind == b"IHDR" and pos + 16 <= len(data):
            size = (int.from_bytes(data[pos + 8:pos + 12], "big"),
                    int.from_bytes(data[pos + 12:pos + 16], "big"))
        if kind == b"IEND":
            return size, pos + 12 <= len(data)  # its CRC too: a tail after it is fine
        pos += 12 + length
    return size, False


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` from a JPEG's frame header, or None where it cannot be found."""
    pos = 2
    while pos + 4 <= len(data):
        if data[pos] != 0xFF:
            return None
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # no length field
            pos += 2
            continue
        if marker in _JPEG_SOF:
            if pos + 9 > len(data):
                return None
            return (int.from_bytes(data[pos + 7:pos + 9], "big"),
                    int.from_bytes(data[pos + 5:pos + 7], "big"))
        if marker == 0xDA:  # scan data: no frame header before it
            return None
        pos += 2 + int.from_bytes(data[pos + 2:pos + 4], "big")
    return None


def _is_grey(image: np.ndarray) -> bool:
    """True when all three channels are equal (a grey picture stored as colour, or expanded)."""
    sample = image[::8, ::8]
    if not (np.array_equal(sample[..., 0], sample[..., 1])
            and np.array_equal(sample[..., 1], sample[..., 2])):
        return False
    return bool(np.array_equal(image[..., 0], image[..., 1])
                and np.array_equal(image[..., 1], image[..., 2]))


def decode_image(data: bytes, source: str | os.PathLike = "<bytes>", *,
                 as_grey: bool = False) -> np.ndarray:
    """Decode an encoded image (PNG, JPEG, BMP, TIFF, ...) as BGR uint8 (H, W, 3), or
    (H, W) uint8 with ``as_grey``.

    Raises :class:`InputError` naming ``source`` for an empty, truncated (a PNG without its
    IEND chunk, a JPEG without its end marker: OpenCV would decode half an image silently),
    oversized (:data:`MAX_IMAGE_PIXELS`) or undecodable buffer. A greyscale image is accepted
    for a colour read: expanded to three equal channels, with a :class:`FruitlocWarning`
    (colour rules find no apples in it). Corruption the decoder recovered from is a warning
    too.
    """
    import cv2

    if not data:
        raise InputError(f"expected an image file, got an empty file (0 bytes): {source}")
    size = None
    if data[:8] == _PNG_SIGNATURE:
        size, complete = _png_scan(data)
        if not complete:
            raise InputError(f"expected a complete PNG, got a truncated file: {source}")
    elif data[:2] == _JPEG_SOI:
        if _JPEG_END not in data[-_JPEG_TAIL_BYTES:]:
            raise InputError(f"expected a complete JPEG, got a truncated file: {source}")
        size = _jpeg_size(data)
    if size is not None and min(size) >= 1:  # 0: a size given later (DNL), left to OpenCV
        check_image_size(*size, where=f"the header of {source}")
    flag = cv2.IMREAD_GRAYSCALE if as_grey else cv2.IMREAD_COLOR
    image, error = None, None
    with native_stderr() as captured:
        try:
            image = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
        except (cv2.error, MemoryError, OverflowError, SystemError) as exc:
            error = exc
    reason = native_reason(captured, error)
    if image is None or image.size == 0:
        raise InputError(f"expected an image OpenCV can read, got an unreadable file: {source}"
                         + (f" ({reason})" if reason else ""))
    if reason:
        warnings.warn(f"{source} is damaged but was decoded ({reason})", FruitlocWarning,
                      stacklevel=3)
    if as_grey:
        return image
    if image.ndim == 2:  # some decoders ignore IMREAD_COLOR for exotic files
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise InputError(f"expected an 8-bit colour image, got shape {image.shape} dtype "
                         f"{image.dtype}: {source}")
    if _is_grey(image):
        warnings.warn(f"{source} is a greyscale image: read as colour with three equal "
                      "channels, in which the colour rules (the 'color' segmenters) find no "
                      "apples", FruitlocWarning, stacklevel=3)
    return image


def read_image(path: str | os.PathLike, *, as_grey: bool = False) -> np.ndarray:
    """Read an image file as BGR uint8 (H, W, 3) (``as_grey``: (H, W) uint8); the one image
    reader every fruitloc command uses.

    Raises :class:`InputError` naming the file for a missing file, a folder, an unreadable or
    empty file, a truncated PNG/JPEG, an image larger than :data:`MAX_IMAGE_PIXELS` or one
    OpenCV cannot decode. A greyscale file is accepted with a :class:`FruitlocWarning` (see
    :func:`decode_image`).
    """
    path = Path(path)
    return decode_image(read_bytes(path, "an image file", MAX_IMAGE_FILE_BYTES), path,
                        as_grey=as_grey)


def image_size_wh(path: str | os.PathLike) -> tuple[int, int]:
    """``(width, height)`` of an image file as :func:`read_image` gives it: from the header of
    a complete PNG (no decoding), else by decoding it (a JPEG's EXIF orientation may swap its
    header's sides); errors as :func:`read_image`."""
    path = Path(path)
    data = read_bytes(path, "an image file", MAX_IMAGE_FILE_BYTES)
    size, complete = _png_scan(data) if data[:8] == _PNG_SIGNATURE else (None, False)
    if size is not None and complete and min(size) >= 1:
        return check_image_size(*size, where=str(path))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FruitlocWarning)
        image = decode_image(data, path)
    return int(image.shape[1]), int(image.shape[0])


__all__ = ["MAX_IMAGE_FILE_BYTES", "MAX_IMAGE_PIXELS", "MAX_IMAGE_SIDE_PX",
           "MAX_TEXT_FILE_BYTES", "check_file",
           "check_image_size", "decode_image", "image_size_wh", "native_reason",
           "native_stderr", "read_bytes", "read_image"]
