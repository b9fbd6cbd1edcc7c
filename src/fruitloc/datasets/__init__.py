"""Datasets: annotation files of five formats read into one form and written back.

Readers and writers by format name (the ``--from``/``--to`` names of ``fruitloc data convert``):

===========  =======================================  ==================================
name         reads                                    writes
===========  =======================================  ==================================
``labelme``  one JSON per image: polygons, rectangles  ``OUT/NAME.json``
``via``      VIA 1/2 project or export JSON            ``OUT/via.json`` (or a .json path)
``voc``      Pascal VOC / LabelImg XML: boxes          ``OUT/NAME.xml`` (boxes only)
``coco``     COCO JSON: boxes, polygons, RLE           ``OUT/annotations.json`` (or .json)
``yolo``     YOLO txt: boxes or polygons, normalised   ``OUT/images``, ``OUT/labels``, lists
===========  =======================================  ==================================

Every reader returns a :class:`Dataset` of :class:`LabelledImage` and records the files (or
entries) it could not read in ``Dataset.skipped`` with the reason, naming file and field.

>>> ds = read_dataset("yolo", "../shared/data/applebbch81/val.txt")   # doctest: +SKIP
>>> write_dataset("coco", ds, "out/val.json")                          # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fruitloc.datasets._coco import (coco_document, read_coco, rle_decode, rle_encode,
                                     write_coco)
from fruitloc.datasets._labelme import read_labelme, read_labelme_file, write_labelme
from fruitloc.datasets._types import (Annotation, Dataset, LabelledImage, SkippedFile,
                                      mask_polygon)
from fruitloc.datasets._via import read_via, write_via
from fruitloc.datasets._voc import read_voc, read_voc_file, write_voc
from fruitloc.datasets._yolo import (label_path_for, read_class_names, read_image_list,
                                     read_yolo, write_yolo)
from fruitloc.errors import InputError

READERS: dict[str, Callable[..., Dataset]] = {
    "labelme": read_labelme, "via": read_via, "voc": read_voc, "coco": read_coco,
    "yolo": read_yolo,
}
"""Format name -> reader ``(path, *, class_names=None, ...) -> Dataset``."""

WRITERS: dict[str, Callable[[Dataset, Any], Any]] = {
    "labelme": write_labelme, "via": write_via, "voc": write_voc, "coco": write_coco,
    "yolo": write_yolo,
}
"""Format name -> writer ``(dataset, out_path)``."""

FORMATS: tuple[str, ...] = tuple(READERS)


def _check_format(fmt: str) -> None:
    if fmt not in READERS:
        raise InputError(f"expected an annotation format among {list(FORMATS)}, got {fmt!r}")


def read_dataset(fmt: str, path: str | os.PathLike, **options: Any) -> Dataset:
    """Read annotations of format ``fmt`` (a name in :data:`FORMATS`) from ``path``."""
    _check_format(fmt)
    return READERS[fmt](Path(path), **options)


def write_dataset(fmt: str, dataset: Dataset, out_path: str | os.PathLike) -> Any:
    """Write ``dataset`` in format ``fmt``; returns the path(s) written."""
    _check_format(fmt)
    return WRITERS[fmt](dataset, Path(out_path))


from fruitloc.datasets._pseudo_masks import PseudoMaskMethod, ellipse_mask, pseudo_masks  # noqa: E402

__all__ = ["Annotation", "Dataset", "FORMATS", "LabelledImage", "PseudoMaskMethod", "READERS",
           "SkippedFile", "WRITERS", "coco_document", "ellipse_mask", "label_path_for",
           "mask_polygon", "pseudo_masks", "read_class_names", "read_coco", "read_dataset",
           "read_image_list", "read_labelme", "read_labelme_file", "read_via", "read_voc",
           "read_voc_file", "read_yolo", "rle_decode", "rle_encode", "write_coco",
           "write_dataset", "write_labelme", "write_via", "write_voc", "write_yolo"]
