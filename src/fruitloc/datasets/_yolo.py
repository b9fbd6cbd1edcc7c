"""YOLO txt (Darknet / Ultralytics): one ``labels/NAME.txt`` per ``images/NAME.EXT``.

Each line is a box ``cls cx cy w h`` or a polygon ``cls x1 y1 x2 y2 ...`` (at least three
points), every coordinate normalised to the image's width or height (0..1), ``cls`` a 0-based
class index. The label file of ``.../images/.../NAME.jpg`` is ``.../labels/.../NAME.txt``
(the last ``images`` folder swapped for ``labels``, as Ultralytics does), or ``NAME.txt``
beside the image when the path has no ``images`` folder. An image without a label file has
no objects (Ultralytics' rule); an empty label file the same. A set in which no image has a
label file is refused (its labels are elsewhere, not all absent).

The input is a folder (``images/`` inside it, or images directly in it) or an image-list file
such as ``val.txt`` (one image path a line, relative to the list file's folder). Class names
come from ``class_names``, else ``data.yaml`` / ``dataset.yaml`` (``names``), ``classes.txt``
or ``obj.names`` in the dataset folder, else fruitloc's own ``("apple", "calyx")`` then
``class{i}``.
"""

from __future__ import annotations

import os
import shutil
import warnings
from pathlib import Path

import numpy as np

from fruitloc._io import write_atomic
from fruitloc.datasets._types import (IMAGE_SUFFIXES, Annotation, Dataset, LabelledImage,
                                      check_unique_names,
                                      DegenerateBox, SkippedFile, box_from_points,
                                      check_class_names,
                                      file_error, image_size_wh, new_dataset, shape_polygon)
from fruitloc.errors import FruitlocWarning, InputError
from fruitloc.types import APPLE_LABEL_NAMES

NORMALISED_TOLERANCE = 1e-6  # rounding slack on the 0..1 range of normalised coordinates
NAME_FILES = ("data.yaml", "dataset.yaml", "classes.txt", "obj.names")
DIGITS = 6  # decimals the writer keeps (a micro-fraction of the image: < 0.01 px at 4K)


def label_path_for(image_path: Path) -> Path:
    """The label file of an image: the last ``images`` folder swapped for ``labels``."""
    parts = list(image_path.parts)
    for i in range(len(parts) - 2, -1, -1):
        if parts[i] == "images":
            parts[i] = "labels"
            return Path(*parts).with_suffix(".txt")
    return image_path.with_suffix(".txt")


def read_class_names(folder: Path) -> tuple[str, ...] | None:
    """Class names from ``data.yaml``/``dataset.yaml``/``classes.txt``/``obj.names`` in
    ``folder`` (None when there is none)."""
    import yaml

    for name in NAME_FILES:
        p = folder / name
        if not p.is_file():
            continue
        if p.suffix == ".yaml":
            try:
                doc = yaml.safe_load(p.read_text(encoding="utf-8"))
            except yaml.YAMLError as exc:
                raise file_error(p, "valid YAML", str(exc).splitlines()[0]) from None
            names = doc.get("names") if isinstance(doc, dict) else None
            if isinstance(names, dict):
                names = [names[k] for k in sorted(names)]
            if not isinstance(names, list):
                raise file_error(p, "'names' to be a list or an index -> name map",
                                 type(names).__name__)
            return check_class_names(str(n) for n in names)
        return check_class_names(line.strip() for line in
                                 p.read_text(encoding="utf-8").splitlines() if line.strip())
    return None


def _default_names(n: int) -> tuple[str, ...]:
    return tuple(APPLE_LABEL_NAMES[i] if i < len(APPLE_LABEL_NAMES) else f"class{i}"
                 for i in range(n))


def _parse_labels(text: str, path: Path, size_wh: tuple[int, int]
                  ) -> tuple[list[tuple[int, tuple, np.ndarray | None]], list[str]]:
    """The objects of one label file and why each degenerate box in it was left out."""
    w, h = size_wh
    out, dropped = [], []
    for n, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        where = f"line {n}"
        if len(tokens) < 5 or (len(tokens) != 5 and len(tokens) % 2 == 0):
            raise file_error(path, f"'cls cx cy w h' or 'cls x1 y1 x2 y2 x3 y3 ...' on {where}",
                             f"{len(tokens)} values")
        try:
            cls, values = int(tokens[0]), np.array([float(t) for t in tokens[1:]])
        except ValueError:
            raise file_error(path, f"an integer class and numbers on {where}",
                             repr(line.strip()[:60])) from None
        if cls < 0:
            raise file_error(path, f"a class index >= 0 on {where}", cls)
        if not (np.isfinite(values).all() and (values >= -NORMALISED_TOLERANCE).all()
                and (values <= 1 + NORMALISED_TOLERANCE).all()):
            raise file_error(path, f"normalised coordinates in [0, 1] on {where}",
                             repr(line.strip()[:60]))
        values = np.clip(values, 0, 1)
        try:
            if len(values) == 4:
                cx, cy, bw, bh = values * (w, h, w, h)
                corners = np.array([[cx - bw / 2, cy - bh / 2], [cx + bw / 2, cy + bh / 2]])
                out.append((cls, box_from_points(corners, size_wh, path, where), None))
            else:
                poly = values.reshape(-1, 2) * (w, h)
                out.append((cls, box_from_points(poly, size_wh, path, where), poly))
        except DegenerateBox as exc:
            dropped.append(str(exc))
    return out, dropped


def read_image_list(path: str | os.PathLike) -> list[Path]:
    """The image paths of a list file such as ``val.txt`` (one a line, relative to the list
    file's folder; ``#`` comments and blank lines skipped)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"expected an image-list file, got no file at {path}")
    return _image_list(path)[0]


def _image_list(path: Path) -> tuple[list[Path], Path]:
    """Image paths and the dataset folder of a folder or a list file."""
    if path.is_file():
        lines = [ln.strip() for ln in path.read_text(encoding="utf-8-sig").splitlines()]
        images = [Path(ln) if Path(ln).is_absolute() else path.parent / ln
                  for ln in lines if ln and not ln.startswith("#")]
        if not images:
            raise InputError(f"expected image paths in the list file {path}, got none")
        return images, path.parent
    if not path.is_dir():
        raise InputError(f"expected a YOLO dataset folder or an image-list file, got no file at "
                         f"{path}")
    root = path / "images" if (path / "images").is_dir() else path
    images = sorted(p for p in root.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES
                    and p.is_file())
    if not images:
        raise InputError(f"expected images in {root}, got none")
    return images, path


def read_yolo(path: str | os.PathLike, *, class_names=None) -> Dataset:
    """A YOLO dataset folder or image-list file (e.g. ``applebbch81/val.txt``) as a
    :class:`Dataset`.

    An image that is missing or unreadable, or whose label file is malformed, is recorded in
    ``Dataset.skipped`` with the reason and the rest are read.

    >>> ds = read_yolo("../shared/data/applebbch81/val.txt")     # doctest: +SKIP
    >>> len(ds), ds.class_names[0]                               # doctest: +SKIP
    (268, 'apple')
    """
    images, root = _image_list(Path(path))
    names = check_class_names(class_names) if class_names is not None else read_class_names(root)
    parsed, skipped, any_label = [], [], False
    for image_path in images:
        label_path = label_path_for(image_path)
        any_label = any_label or label_path.exists()
        try:
            size_wh = image_size_wh(image_path)
            if label_path.exists() and not label_path.is_file():
                raise file_error(label_path, "a label file", "a directory")
            # utf-8-sig: a byte-order mark (Windows editors) is not part of the first line
            text = label_path.read_text(encoding="utf-8-sig") if label_path.is_file() else ""
            parsed.append((image_path, size_wh, *_parse_labels(text, label_path, size_wh)))
        except InputError as exc:
            skipped.append(SkippedFile(str(image_path), str(exc)))
        except (OSError, UnicodeDecodeError) as exc:
            skipped.append(SkippedFile(str(label_path), f"expected a readable text file, got "
                                       f"{type(exc).__name__}: {exc}"))
    if not any_label:
        raise InputError(f"expected YOLO label files (such as {label_path_for(images[0])}) "
                         f"for the images of {path}, got none for any of its {len(images)} "
                         "images (an image without one has no objects, so this set has no "
                         "ground truth: is the labels folder elsewhere?)")
    top = max((c for _, _, objs, _ in parsed for c, _, _ in objs), default=-1)
    if names is None:
        names = _default_names(top + 1)
        if top >= len(APPLE_LABEL_NAMES):
            warnings.warn(f"{path}: class indices up to {top} and no names file "
                          f"({', '.join(NAME_FILES)}): named {', '.join(names)}",
                          FruitlocWarning, stacklevel=2)
    labelled = []
    for image_path, size_wh, objs, dropped in parsed:
        bad = [c for c, _, _ in objs if c >= len(names)]
        if bad:
            skipped.append(SkippedFile(str(label_path_for(image_path)), str(file_error(
                label_path_for(image_path), f"class indices below {len(names)} ({list(names)})",
                bad[0]))))
            continue
        labelled.append(LabelledImage(image_path, size_wh, tuple(
            Annotation(names[c], box, poly) for c, box, poly in objs), tuple(dropped)))
    return new_dataset(labelled, names, skipped)


def yolo_lines(image: LabelledImage, class_names: tuple[str, ...]) -> list[str]:
    """The label lines of one image (a polygon where known, else a box)."""
    w, h = image.size_wh
    lines = []
    for ann in image.annotations:
        cls = class_names.index(ann.label)
        poly = shape_polygon(ann)
        if poly is not None:
            values = (poly / (w, h)).reshape(-1)
        else:
            x1, y1, x2, y2 = ann.box_xyxy
            values = np.array([(x1 + x2) / 2 / w, (y1 + y2) / 2 / h, (x2 - x1) / w, (y2 - y1) / h])
        values = np.clip(values, 0, 1)
        lines.append(" ".join([str(cls)] + [f"{v:.{DIGITS}f}" for v in values]))
    return lines


def _place_image(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.exists() and dst.resolve() == src.resolve():
        return
    if dst.exists():
        dst.unlink()
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def write_yolo(dataset: Dataset, out_dir: str | os.PathLike) -> Path:
    """Write ``OUT/images/NAME.EXT`` (hard link, else copy), ``OUT/labels/NAME.txt``,
    ``OUT/classes.txt``, ``OUT/data.yaml`` and ``OUT/images.txt`` (the image list); returns
    the list file, which :func:`read_yolo` reads back."""
    import yaml

    out_dir = Path(out_dir)
    names = tuple(dataset.class_names)
    check_unique_names(dataset)
    listed = []
    for image in dataset.images:
        if not image.image_path.is_file():
            raise InputError(f"expected the image {image.image_path} to copy into the YOLO "
                             "dataset, got no file")
        dst = out_dir / "images" / image.image_path.name
        _place_image(image.image_path, dst)
        text = "\n".join(yolo_lines(image, names))
        write_atomic(out_dir / "labels" / f"{image.name}.txt",
                lambda tmp, text=text: Path(tmp).write_text(text + ("\n" if text else ""),
                                                            encoding="utf-8"))
        listed.append(f"images/{dst.name}")
    write_atomic(out_dir / "classes.txt", lambda tmp: Path(tmp).write_text(
        "".join(f"{n}\n" for n in names), encoding="utf-8"))
    data = {"path": ".", "train": "images.txt", "val": "images.txt",
            "names": dict(enumerate(names))}
    write_atomic(out_dir / "data.yaml", lambda tmp: Path(tmp).write_text(
        yaml.safe_dump(data, sort_keys=False), encoding="utf-8"))
    list_path = out_dir / "images.txt"
    write_atomic(list_path, lambda tmp: Path(tmp).write_text("".join(f"{p}\n" for p in listed),
                                                        encoding="utf-8"))
    return list_path
