"""VGG Image Annotator (VIA 1.x / 2.x) JSON: a project file or an exported annotation file.

An exported file maps a key (``filename`` + ``size``) to one image's entry; a project file holds
the same map under ``_via_img_metadata`` (and the attribute definitions under
``_via_attributes``)::

    {"IMG.jpg12345": {"filename": "IMG.jpg", "size": 12345, "file_attributes": {},
                      "regions": [{"shape_attributes": {"name": "polygon",
                                                        "all_points_x": [...],
                                                        "all_points_y": [...]},
                                   "region_attributes": {"label": "apple"}}]}}

Region shapes read: ``polygon`` (and ``polyline``, closed), ``rect`` (x, y, width, height),
``circle`` (cx, cy, r) and
``ellipse`` (cx, cy, rx, ry, theta), the last two as 32-gons. VIA stores no image size, so the
reader opens each image; ``filename`` is relative to ``image_root`` (default: the JSON's
folder). The label is the region attribute ``label_key``; by default the first of
``label``, ``class``, ``name``, ``type`` that is present, else the only attribute there is.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from fruitloc._io import write_json
from fruitloc.datasets._types import (Annotation, Dataset, LabelledImage, SkippedFile,
                                      DegenerateBox, box_from_points, box_from_xywh,
                                      file_error, files_in, get_field,
                                      image_size_wh, load_json, new_dataset, numbers, relative,
                                      shape_polygon, type_name)
from fruitloc.errors import InputError

LABEL_KEYS = ("label", "class", "name", "type")
ELLIPSE_VERTICES = 32
DEFAULT_LABEL_KEY = "label"  # what the writer names the region attribute


def _label(attrs: object, label_key: str | None, path: Path, where: str) -> str:
    if not isinstance(attrs, dict):
        raise file_error(path, f"'region_attributes' of {where} to be an object", type_name(attrs))
    present = [label_key] if label_key else [k for k in LABEL_KEYS if k in attrs]
    if not label_key and not present and len(attrs) == 1:
        present = list(attrs)
    if not present or present[0] not in attrs:
        want = repr(label_key) if label_key else f"one of {list(LABEL_KEYS)} (or a single one)"
        raise file_error(path, f"a region attribute {want} in {where}", sorted(attrs) or "none")
    keys = present
    value = attrs[keys[0]]
    if isinstance(value, dict):  # checkbox attribute: {"apple": true}
        value = [k for k, v in value.items() if v]
        value = value[0] if len(value) == 1 else value
    if not isinstance(value, str) or not value:
        raise file_error(path, f"region attribute '{keys[0]}' of {where} to be a non-empty "
                         "string", repr(value))
    return value


def _polygon(shape: dict, path: Path, where: str) -> np.ndarray | None:
    name = get_field(shape, "name", str, path, where)

    def num(key: str) -> float:
        value = get_field(shape, key, (int, float), path, where)
        return float(numbers([value], 1, path, f"'{key}' of {where}")[0])

    if name in ("polygon", "polyline"):
        xs = numbers(get_field(shape, "all_points_x", list, path, where), None, path,
                     f"'all_points_x' of {where}")
        ys = numbers(get_field(shape, "all_points_y", list, path, where), len(xs), path,
                     f"'all_points_y' of {where} (as many as all_points_x)")
        if len(xs) < 3:
            raise file_error(path, f">= 3 points in {where}", len(xs))
        return np.stack([xs, ys], axis=1)
    if name == "rect":
        return None
    if name in ("circle", "ellipse"):
        cx, cy = num("cx"), num("cy")
        rx, ry = (num("r"), num("r")) if name == "circle" else (num("rx"), num("ry"))
        theta = num("theta") if name == "ellipse" and "theta" in shape else 0.0
        t = np.linspace(0, 2 * np.pi, ELLIPSE_VERTICES, endpoint=False)
        x, y = rx * np.cos(t), ry * np.sin(t)
        c, s = np.cos(theta), np.sin(theta)
        return np.stack([cx + c * x - s * y, cy + s * x + c * y], axis=1)
    raise file_error(path, f"a region shape among polygon, rect, circle, ellipse in {where}",
                     repr(name))


def _entry(entry: object, key: str, path: Path, root: Path, label_key: str | None
           ) -> LabelledImage:
    where = f"image entry '{key}'"
    if not isinstance(entry, dict):
        raise file_error(path, f"{where} to be an object", type_name(entry))
    image_path = root / get_field(entry, "filename", str, path, where)
    size_wh = image_size_wh(image_path)
    regions = get_field(entry, "regions", (list, dict), path, where)
    regions = list(regions.values()) if isinstance(regions, dict) else regions  # VIA 1.x
    anns, dropped = [], []
    for i, region in enumerate(regions):
        rwhere = f"regions[{i}] of {where}"
        shape = get_field(region, "shape_attributes", dict, path, rwhere)
        label = _label(region.get("region_attributes", {}), label_key, path, rwhere)
        poly = _polygon(shape, path, rwhere)
        try:
            if poly is None:
                x, y, w, h = (float(numbers([get_field(shape, k, (int, float), path, rwhere)], 1,
                                            path, f"'{k}' of {rwhere}")[0])
                              for k in ("x", "y", "width", "height"))
                box = box_from_xywh(x, y, w, h, size_wh, path, rwhere)
            else:
                box = box_from_points(poly, size_wh, path, rwhere)
        except DegenerateBox as exc:
            dropped.append(str(exc))
            continue
        anns.append(Annotation(label, box, poly))
    return LabelledImage(image_path, size_wh, tuple(anns), tuple(dropped))


def read_via(path: str | os.PathLike, *, class_names=None, label_key: str | None = None,
             image_root: str | os.PathLike | None = None) -> Dataset:
    """A VIA project/export JSON (or every ``*.json`` of a folder) as a :class:`Dataset`.

    An image entry that is malformed or whose image is missing is recorded in
    ``Dataset.skipped`` and the others are read; a file that is not VIA JSON at all is too.
    """
    images, skipped = [], []
    for file in files_in(path, ".json", "a VIA JSON"):
        try:
            doc = load_json(file)
            if isinstance(doc, dict) and "_via_img_metadata" in doc:
                doc = get_field(doc, "_via_img_metadata", dict, file)
            if not isinstance(doc, dict):
                raise file_error(file, "a VIA JSON object (image key -> entry)", type_name(doc))
        except InputError as exc:
            skipped.append(SkippedFile(str(file), str(exc)))
            continue
        root = Path(image_root) if image_root is not None else file.parent
        for key, entry in doc.items():
            if key.startswith("_via_"):
                continue
            try:
                images.append(_entry(entry, key, file, root, label_key))
            except InputError as exc:
                skipped.append(SkippedFile(f"{file}:{key}", str(exc)))
    return new_dataset(images, class_names, skipped)


def via_document(dataset: Dataset, json_dir: Path) -> dict:
    """The VIA 2 export object of a dataset (polygons where known, else rects)."""
    doc = {}
    for image in dataset.images:
        name = relative(image.image_path, json_dir)
        size = image.image_path.stat().st_size if image.image_path.is_file() else -1
        regions = []
        for ann in image.annotations:
            poly = shape_polygon(ann)
            if poly is not None:
                shape = {"name": "polygon", "all_points_x": np.round(poly[:, 0], 3).tolist(),
                         "all_points_y": np.round(poly[:, 1], 3).tolist()}
            else:
                x1, y1, x2, y2 = ann.box_xyxy
                shape = {"name": "rect", "x": x1, "y": y1, "width": x2 - x1, "height": y2 - y1}
            regions.append({"shape_attributes": shape,
                            "region_attributes": {DEFAULT_LABEL_KEY: ann.label}})
        doc[f"{name}{size}"] = {"filename": name, "size": size, "regions": regions,
                                "file_attributes": {}}
    return doc


def write_via(dataset: Dataset, out_path: str | os.PathLike) -> Path:
    """Write a VIA 2 export JSON (``out_path``, or ``out_path/via.json`` for a folder)."""
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".json":
        out_path = out_path / "via.json"
    write_json(out_path, via_document(dataset, out_path.parent))
    return out_path
