"""The one in-memory form every annotation format is read into and written from.

A :class:`Dataset` is a tuple of :class:`LabelledImage` (one per image: its path, its size and
its :class:`Annotation` records) plus the class names, and the files a reader skipped with the
reason why. Coordinates are pixels of the image, ``(u, v)`` with u right and v down; boxes are
float ``(x1, y1, x2, y2)`` pixel edges with ``0 <= x1 < x2 <= W`` (DESIGN.md), polygons are
float ``(K, 2)`` vertex arrays ``(u, v)``, masks are bool ``(H, W)``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from fruitloc._names import IMAGE_SUFFIXES  # noqa: F401 - the readers import it from here
from fruitloc.errors import InputError


@dataclass(frozen=True, eq=False)
class Annotation:
    """One labelled object.

    Attributes
    ----------
    label : str, class name
    box_xyxy : tuple of 4 float, pixels (pixel edges)
    polygon : ndarray of shape (K, 2), float64, pixels ``(u, v)``, K >= 3, or None
    mask : ndarray of shape (H, W), bool, or None (COCO RLE; a polygon is preferred when both
        are known)
    """

    label: str
    box_xyxy: tuple[float, float, float, float]
    polygon: np.ndarray | None = None
    mask: np.ndarray | None = None

    @property
    def has_shape(self) -> bool:
        """True when the object has a polygon or a mask, not only a box."""
        return self.polygon is not None or self.mask is not None


@dataclass(frozen=True, eq=False)
class LabelledImage:
    """The annotations of one image.

    Attributes
    ----------
    image_path : Path of the image file
    size_wh : (width, height) in pixels
    annotations : tuple of :class:`Annotation`
    """

    image_path: Path
    size_wh: tuple[int, int]
    annotations: tuple[Annotation, ...] = ()
    #: why each box of the file that had no area was left out (the rest of the image is kept)
    dropped: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """The image file name without its suffix (what writers name their files after)."""
        return self.image_path.stem


@dataclass(frozen=True)
class SkippedFile:
    """A file (or one image's entry in a file) a reader could not use, and why."""

    path: str
    error: str


@dataclass(frozen=True, eq=False)
class Dataset:
    """Labelled images plus class names; ``skipped`` lists what the reader left out.

    Class names are ordered (YOLO and COCO ids follow the order); every annotation's label is
    one of them.
    """

    images: tuple[LabelledImage, ...]
    class_names: tuple[str, ...]
    skipped: tuple[SkippedFile, ...] = ()

    def __len__(self) -> int:
        return len(self.images)

    @property
    def n_annotations(self) -> int:
        return sum(len(im.annotations) for im in self.images)

    @property
    def dropped_boxes(self) -> list[SkippedFile]:
        """The boxes of no area the reader left out of otherwise good images, and why."""
        return [SkippedFile(str(im.image_path), why) for im in self.images for why in im.dropped]

    @property
    def has_shapes(self) -> bool:
        """True when every annotation has a polygon or mask (so mask AP can be computed)."""
        anns = [a for im in self.images for a in im.annotations]
        return bool(anns) and all(a.has_shape for a in anns)

    def subset(self, image_paths) -> Dataset:
        """Only the images whose resolved path is in ``image_paths``, in that order."""
        by_path = {im.image_path.resolve(): im for im in self.images}
        wanted = [Path(p).resolve() for p in image_paths]
        return replace(self, images=tuple(by_path[p] for p in wanted if p in by_path))


# ----------------------------------------------------------------------------- helpers
def file_error(path: str | os.PathLike, what: str, got: object) -> InputError:
    """``InputError("expected {what} in {path}, got {got}")`` (the readers' one message form)."""
    return InputError(f"expected {what} in {path}, got {got}")


def type_name(value: object) -> str:
    return {dict: "an object", list: "a list", str: "a string", type(None): "null",
            bool: "a boolean", int: "a number", float: "a number"}.get(type(value),
                                                                     type(value).__name__)


def load_json(path: Path) -> Any:
    """Parse a JSON file; a missing or malformed file raises :class:`InputError` naming it."""
    if not path.is_file():
        raise InputError(f"expected a JSON file, got no file at {path}")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"expected valid JSON in {path}, got {exc}") from None


def get_field(obj: dict, key: str, kind: type | tuple[type, ...], path: Path | str,
              where: str = "") -> Any:
    """``obj[key]``, checked to be of ``kind`` (a missing key or another type raises)."""
    at = f"{where}'{key}'" if not where else f"'{key}' of {where}"
    if not isinstance(obj, dict) or key not in obj:
        raise file_error(path, f"field {at}", "none")
    value = obj[key]
    names = {list: "a list", dict: "an object", str: "a string", int: "an integer",
             float: "a number"}
    kinds = kind if isinstance(kind, tuple) else (kind,)
    bad_bool = isinstance(value, bool) and bool not in kinds
    if not isinstance(value, kinds) or bad_bool:
        raise file_error(path, f"{at} to be {' or '.join(names.get(k, k.__name__) for k in kinds)}",
                         type_name(value))
    return value


def numbers(values: Any, count: int | None, path: Path | str, what: str) -> np.ndarray:
    """A finite float64 vector from a JSON list (``count`` long when given)."""
    ok = isinstance(values, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                          for v in values)
    arr = np.asarray(values, np.float64) if ok else None
    if arr is None or (count is not None and len(arr) != count) or not np.isfinite(arr).all():
        n = f"{count} " if count is not None else ""
        raise file_error(path, f"{what} to be {n}finite numbers", _short(values))
    return arr


def _short(value: object, limit: int = 60) -> str:
    text = json.dumps(value) if isinstance(value, (list, dict, str, int, float)) else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def polygon_array(points: Any, path: Path | str, what: str) -> np.ndarray:
    """``(K, 2)`` float polygon from ``[[u, v], ...]``, K >= 3, finite."""
    ok = isinstance(points, list) and all(isinstance(p, list) and len(p) == 2 for p in points)
    flat = [v for p in points for v in p] if ok else points
    arr = numbers(flat, None, path, what).reshape(-1, 2) if ok else None
    if arr is None or len(arr) < 3:
        raise file_error(path, f"{what} to be a list of >= 3 [x, y] points", _short(points))
    return arr


class DegenerateBox(InputError):
    """A box of no area (zero or negative width or height, or wholly outside the image): a
    reader leaves that box out with a warning (:attr:`LabelledImage.dropped`), not its image."""


def box_from_points(points: np.ndarray, size_wh: tuple[int, int], path: Path | str,
                    what: str) -> tuple[float, float, float, float]:
    """The box spanning ``points`` (N, 2), clipped to the image; a box of no area raises
    :class:`DegenerateBox`."""
    w, h = size_wh
    x1, y1 = np.clip(points.min(axis=0), 0, (w, h))
    x2, y2 = np.clip(points.max(axis=0), 0, (w, h))
    if not (x1 < x2 and y1 < y2):
        raise DegenerateBox(str(file_error(
            path, f"{what} with a positive area inside the {w}x{h} image",
            [round(float(v), 2) for v in (x1, y1, x2, y2)])))
    return float(x1), float(y1), float(x2), float(y2)


def box_from_xyxy(x1: float, y1: float, x2: float, y2: float, size_wh: tuple[int, int],
                  path: Path | str, what: str) -> tuple[float, float, float, float]:
    """A checked, clipped box from corners; ``x2 <= x1`` or ``y2 <= y1`` raises
    :class:`DegenerateBox` (a swapped box is a labelling error, not a box to flip)."""
    if not (x1 < x2 and y1 < y2):
        raise DegenerateBox(str(file_error(path, f"{what} with x1 < x2 and y1 < y2",
                                           [x1, y1, x2, y2])))
    return box_from_points(np.array([[x1, y1], [x2, y2]], np.float64), size_wh, path, what)


def box_from_xywh(x: float, y: float, w: float, h: float, size_wh: tuple[int, int],
                  path: Path | str, what: str) -> tuple[float, float, float, float]:
    """A checked, clipped box from a corner and a size (COCO, VIA); a width or height <= 0
    raises :class:`DegenerateBox` (never flipped into another box)."""
    if not (w > 0 and h > 0):
        raise DegenerateBox(str(file_error(path, f"{what} with a positive width and height",
                                           [float(v) for v in (x, y, w, h)])))
    return box_from_points(np.array([[x, y], [x + w, y + h]], np.float64), size_wh, path, what)


def image_size_wh(image_path: Path) -> tuple[int, int]:
    """``(width, height)`` of an image file; a missing or unreadable image raises."""
    import cv2

    if not image_path.is_file():
        raise InputError(f"expected an image file, got no file at {image_path}")
    image = cv2.imread(str(image_path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(f"expected an image OpenCV can read, got an unreadable file: {image_path}")
    return int(image.shape[1]), int(image.shape[0])


def check_image(image_path: Path, source: Path | str) -> None:
    if not image_path.is_file():
        raise InputError(f"expected the image {image_path} named in {source}, got no file")


def check_class_names(class_names) -> tuple[str, ...]:
    names = tuple(class_names)
    if not all(isinstance(n, str) and n for n in names) or len(set(names)) != len(names):
        raise InputError(f"expected distinct non-empty class names, got {list(names)}")
    return names


def collect_names(images, class_names=None) -> tuple[str, ...]:
    """``class_names`` when given, else the labels in order of first appearance."""
    if class_names is not None:
        return check_class_names(class_names)
    seen: dict[str, None] = {}
    for im in images:
        for a in im.annotations:
            seen.setdefault(a.label, None)
    return tuple(seen)


def mask_polygon(mask: np.ndarray) -> np.ndarray | None:
    """The outline of a mask's largest blob (holes filled) as a ``(K, 2)`` polygon of
    pixel-edge coordinates, the COCO convention: pixel ``(u, v)`` is the square
    ``[u, u + 1] x [v, v + 1]``, so rasterising the polygon as pycocotools does gives the blob
    back exactly. None for a mask with no blob.

    ``cv2.findContours`` alone gives the boundary pixels' *centres*, half a pixel inside the
    outline: a 13-pixel disc comes back as 8 pixels (IoU 0.4). Traced on the mask scaled up 2x
    instead, each boundary sample lies a quarter pixel inside a pixel corner, and rounding it
    gives that corner.

    >>> mask_polygon(np.ones((2, 3), bool)).tolist()
    [[0.0, 0.0], [0.0, 2.0], [3.0, 2.0], [3.0, 0.0]]
    """
    import cv2

    contours, _ = cv2.findContours(np.asarray(mask).astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    blob = max(contours, key=cv2.contourArea)
    x0, y0, w, h = cv2.boundingRect(blob)
    filled = np.zeros((h, w), np.uint8)
    cv2.drawContours(filled, [blob], 0, 1, cv2.FILLED, offset=(-x0, -y0))
    doubled = np.kron(filled, np.ones((2, 2), np.uint8))
    outline, _ = cv2.findContours(doubled, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    corners = np.rint((outline[0].reshape(-1, 2) + 0.5) / 2.0) + (x0, y0)
    corners = corners[np.any(corners != np.roll(corners, 1, axis=0), axis=1)]
    # keep the turns: a corner on the straight line between its neighbours adds nothing
    (ax, ay) = (corners - np.roll(corners, 1, axis=0)).T
    (bx, by) = (np.roll(corners, -1, axis=0) - corners).T
    turn = ax * by - ay * bx != 0
    return corners[turn] if turn.sum() >= 3 else corners


def shape_polygon(ann: Annotation) -> np.ndarray | None:
    """The annotation's polygon, or one traced from its mask, or None (box only)."""
    if ann.polygon is not None:
        return ann.polygon
    return mask_polygon(ann.mask) if ann.mask is not None else None


def relative(path: Path, start: Path) -> str:
    """``path`` relative to folder ``start`` (POSIX separators), as annotation files store it."""
    return Path(os.path.relpath(Path(path).resolve(), Path(start).resolve())).as_posix()


def new_dataset(images, class_names, skipped) -> Dataset:
    images = tuple(images)
    names = collect_names(images, class_names)
    extra = sorted({a.label for im in images for a in im.annotations} - set(names))
    if extra:
        names = names + tuple(extra)
    return Dataset(images, names, tuple(skipped))


def check_unique_names(dataset: Dataset) -> None:
    """Writers name files after images: two images with one name would overwrite each other."""
    seen: dict[str, Path] = {}
    for im in dataset.images:
        key = im.name
        if key in seen and seen[key].resolve() != im.image_path.resolve():
            raise InputError(f"expected distinct image names to write one file each, got "
                             f"{seen[key]} and {im.image_path}")
        seen[key] = im.image_path


def read_each(paths, read_one, class_names=None) -> Dataset:
    """Read every file with ``read_one(path) -> LabelledImage``; a file that raises
    :class:`InputError` is recorded in ``skipped`` and the rest go on."""
    images, skipped = [], []
    for path in paths:
        try:
            images.append(read_one(Path(path)))
        except InputError as exc:
            skipped.append(SkippedFile(str(path), str(exc)))
    return new_dataset(images, class_names, skipped)


def files_in(path: str | os.PathLike, suffix: str, what: str) -> list[Path]:
    """``[path]`` for a file, else the sorted ``*suffix`` files of the folder ``path``."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise InputError(f"expected {what} file or a folder of them, got no file at {path}")
    files = sorted(p for p in path.iterdir() if p.suffix.lower() == suffix and p.is_file())
    if not files:
        raise InputError(f"expected {what} files (*{suffix}) in {path}, got none")
    return files


__all__ = ["Annotation", "Dataset", "LabelledImage", "SkippedFile"]
