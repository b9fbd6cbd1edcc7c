"""LabelMe JSON: one file per image with ``shapes`` (polygons, rectangles, circles).

A file looks like::

    {"version": "5.4.1", "flags": {}, "imagePath": "IMG.jpg", "imageData": null,
     "imageHeight": 480, "imageWidth": 640,
     "shapes": [{"label": "apple", "shape_type": "polygon", "points": [[u, v], ...],
                 "group_id": null, "flags": {}}]}

``imagePath`` is relative to the JSON's folder. A ``rectangle`` has two corner points, a
``circle`` its centre and a point on its rim (read as a 32-gon).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from fruitloc._io import write_json
from fruitloc.datasets._types import (Annotation, Dataset, DegenerateBox, LabelledImage,
                                      box_from_points,
                                      check_unique_names,
                                      check_image, file_error, files_in, get_field, load_json,
                                      numbers, polygon_array, read_each, relative, shape_polygon)

LABELME_VERSION = "5.4.1"  # the LabelMe release whose file layout the writer follows
CIRCLE_VERTICES = 32
SHAPE_TYPES = ("polygon", "rectangle", "circle")


def read_labelme_file(path: str | os.PathLike, *, check_images: bool = True) -> LabelledImage:
    """One LabelMe JSON file as a :class:`LabelledImage`; a malformed file raises
    :class:`~fruitloc.errors.InputError` naming the file and the field."""
    path = Path(path)
    doc = load_json(path)
    if not isinstance(doc, dict):
        raise file_error(path, "a JSON object", "a list" if isinstance(doc, list) else doc)
    shapes = get_field(doc, "shapes", list, path)
    image_path = path.parent / get_field(doc, "imagePath", str, path)
    w = get_field(doc, "imageWidth", int, path)
    h = get_field(doc, "imageHeight", int, path)
    if w <= 0 or h <= 0:
        raise file_error(path, "positive 'imageWidth' and 'imageHeight'", f"{w}x{h}")
    if check_images:
        check_image(image_path, path)
    anns, dropped = [], []
    for i, shape in enumerate(shapes):
        where = f"shapes[{i}]"
        try:
            anns.append(_shape_annotation(shape, (w, h), path, where))
        except DegenerateBox as exc:
            dropped.append(str(exc))
    return LabelledImage(image_path, (w, h), tuple(anns), tuple(dropped))


def _shape_annotation(shape, size_wh: tuple[int, int], path: Path, where: str) -> Annotation:
    label = get_field(shape, "label", str, path, where)
    kind = shape.get("shape_type") or "polygon"
    if kind not in SHAPE_TYPES:
        raise file_error(path, f"'shape_type' of {where} among {list(SHAPE_TYPES)}", repr(kind))
    points = get_field(shape, "points", list, path, where)
    if kind == "polygon":
        poly = polygon_array(points, path, f"'points' of {where}")
        return Annotation(label, box_from_points(poly, size_wh, path, where), poly)
    flat = numbers([v for p in points for v in (p if isinstance(p, list) else [p])], 4, path,
                   f"'points' of {where} ({kind}: two [x, y] points)")
    corners = flat.reshape(2, 2)
    if kind == "rectangle":
        return Annotation(label, box_from_points(corners, size_wh, path, where))
    centre, rim = corners
    r = float(np.hypot(*(rim - centre)))
    t = np.linspace(0, 2 * np.pi, CIRCLE_VERTICES, endpoint=False)
    poly = centre + r * np.stack([np.cos(t), np.sin(t)], axis=1)
    return Annotation(label, box_from_points(poly, size_wh, path, where), poly)


def read_labelme(path: str | os.PathLike, *, class_names=None, check_images: bool = True
                 ) -> Dataset:
    """A LabelMe JSON file, or every ``*.json`` of a folder, as a :class:`Dataset`.

    A bad file is recorded in ``Dataset.skipped`` (with the reason) and the rest are read.
    ``class_names`` fixes the class order (default: order of first appearance).
    """
    files = files_in(path, ".json", "a LabelMe JSON")
    return read_each(files, lambda p: read_labelme_file(p, check_images=check_images),
                     class_names)


def labelme_document(image: LabelledImage, json_dir: Path) -> dict:
    """The LabelMe JSON object of one image (polygons where known, else rectangles)."""
    shapes = []
    for ann in image.annotations:
        poly = shape_polygon(ann)
        if poly is not None:
            kind, points = "polygon", np.round(poly, 3).tolist()
        else:
            x1, y1, x2, y2 = ann.box_xyxy
            kind, points = "rectangle", [[x1, y1], [x2, y2]]
        shapes.append({"label": ann.label, "points": points, "group_id": None,
                       "description": "", "shape_type": kind, "flags": {}})
    w, h = image.size_wh
    return {"version": LABELME_VERSION, "flags": {}, "shapes": shapes,
            "imagePath": relative(image.image_path, json_dir), "imageData": None,
            "imageHeight": int(h), "imageWidth": int(w)}


def write_labelme(dataset: Dataset, out_dir: str | os.PathLike) -> list[Path]:
    """Write ``OUT/NAME.json`` per image (``imagePath`` relative to OUT); returns the paths."""
    out_dir = Path(out_dir)
    paths = []
    check_unique_names(dataset)
    for image in dataset.images:
        p = out_dir / f"{image.name}.json"
        write_json(p, labelme_document(image, out_dir))
        paths.append(p)
    return paths
