"""COCO JSON (detection / instance segmentation): boxes, polygons and RLE masks.

::

    {"images": [{"id": 1, "file_name": "IMG.jpg", "width": 640, "height": 480}],
     "categories": [{"id": 1, "name": "apple"}],
     "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [x, y, w, h],
                      "segmentation": [[u1, v1, u2, v2, ...]]   # or {"size": [h, w], "counts"}
                      , "area": a, "iscrowd": 0}]}

``file_name`` is relative to ``image_root`` (default: the JSON's folder; ``images/`` beside it
is tried too). A one-part polygon is kept as a polygon; several parts or an RLE become a mask
(pycocotools decodes them). Class names follow category ids in increasing order.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from fruitloc._io import write_json
from fruitloc._readers import check_image_size
from fruitloc.datasets._types import (Annotation, Dataset, LabelledImage, SkippedFile,
                                      DegenerateBox, box_from_xywh, file_error, files_in, get_field, load_json,
                                      new_dataset, numbers, relative, type_name)
from fruitloc.errors import InputError


def _mask_api():
    try:
        from pycocotools import mask as mask_api
    except ImportError:  # pragma: no cover - pycocotools is in the eval/dev extras
        raise InputError("expected pycocotools for COCO masks (pip install fruitloc[eval]), "
                         "got none installed") from None
    return mask_api


def rle_encode(mask: np.ndarray) -> dict:
    """COCO compressed RLE ``{"size": [h, w], "counts": str}`` of a bool (H, W) mask."""
    rle = _mask_api().encode(np.asfortranarray(np.asarray(mask).astype(np.uint8)))
    return {"size": [int(v) for v in rle["size"]], "counts": rle["counts"].decode("ascii")}


_RLE_MAX_COUNT = (1 << 32) - 1  # pycocotools keeps counts as uint32


def _rle_string_counts(counts: bytes) -> list[int]:
    """The run lengths of a compressed COCO RLE string, decoded as pycocotools'
    ``rleFrString`` does (6-bit groups from ``chr(48)``, runs after the second stored as a
    difference from the run two back), so that they can be checked before its C code runs."""
    runs: list[int] = []
    p = 0
    while p < len(counts):
        x, k, more = 0, 0, True
        while more:
            if p >= len(counts):
                raise InputError("expected a COCO RLE string, got one cut off inside a count")
            c = counts[p] - 48
            if not 0 <= c < 64:
                raise InputError(f"expected a COCO RLE string of characters '0' to 'o', got "
                                 f"{chr(counts[p])!r} at {p}")
            if k >= 7:
                raise InputError(f"expected a COCO RLE string of 32-bit counts, got a count "
                                 f"longer than 7 characters at {p}")
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            p += 1
            k += 1
            if not more and c & 0x10:
                x -= 1 << (5 * k)
        if len(runs) > 2:
            x += runs[-2]
        runs.append(x)
    return runs


def _check_rle(h: object, w: object, counts: object) -> None:
    """Raise :class:`InputError` unless ``counts`` are run lengths pycocotools can decode
    into an ``h x w`` mask: whole numbers from 0 to 2**32 - 1 that add up to ``h * w``
    (pycocotools' decoder writes as many pixels as the runs add up to, whatever the size)."""
    if (not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (h, w))
            or h < 0 or w < 0):
        raise InputError(f"expected an RLE 'size' of two whole numbers >= 0, got {[h, w]}")
    if h * w:
        check_image_size(w, h, "the RLE 'size'")
    if isinstance(counts, list):
        if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in counts):
            raise InputError("expected RLE 'counts' of whole numbers, got "
                             f"{[type(v).__name__ for v in counts][:5]}")
        runs = [int(v) for v in counts]
    elif isinstance(counts, (str, bytes)):
        try:
            runs = _rle_string_counts(counts.encode("ascii") if isinstance(counts, str)
                                      else counts)
        except UnicodeEncodeError:
            raise InputError("expected an ASCII COCO RLE string, got other characters") from None
    else:
        raise InputError(f"expected RLE 'counts' as a string or a list, got "
                         f"{type(counts).__name__}")
    bad = next((v for v in runs if not 0 <= v <= _RLE_MAX_COUNT), None)
    if bad is not None:
        raise InputError(f"expected RLE counts from 0 to {_RLE_MAX_COUNT}, got {bad}")
    if sum(runs) != h * w:
        raise InputError(f"expected RLE counts adding up to the mask's {h} x {w} = {h * w} "
                         f"pixels, got {sum(runs)}")


def rle_decode(rle: dict) -> np.ndarray:
    """A bool (H, W) mask from a COCO RLE (compressed ``counts`` str or uncompressed list).

    The size and counts are checked first (:class:`InputError` for negative, oversized or
    non-integer runs, or runs that do not add up to ``H * W``): pycocotools' C decoder does
    not check them.
    """
    api = _mask_api()
    if not isinstance(rle, dict) or "size" not in rle or "counts" not in rle:
        raise InputError(f"expected a COCO RLE object with 'size' and 'counts', got "
                         f"{type_name(rle)}")
    size = rle["size"]
    if not isinstance(size, (list, tuple)) or len(size) != 2:
        raise InputError(f"expected an RLE 'size' [h, w], got {size!r}"[:120])
    h, w = size
    _check_rle(h, w, rle["counts"])
    h, w = int(h), int(w)
    if isinstance(rle["counts"], list):
        rle = api.frPyObjects({"size": [h, w], "counts": [int(v) for v in rle["counts"]]}, h, w)
    else:
        counts = rle["counts"]
        rle = {"size": [h, w], "counts": counts if isinstance(counts, bytes)
               else counts.encode("ascii")}
    with warnings.catch_warnings():  # pycocotools' decode predates numpy 2's copy keyword
        warnings.simplefilter("ignore", DeprecationWarning)
        return api.decode(rle).astype(bool)


def _segmentation(seg: object, size_wh: tuple[int, int], path: Path, where: str):
    """``(polygon, mask)`` from a COCO segmentation (one of them None)."""
    w, h = size_wh
    if isinstance(seg, list):
        parts = [numbers(p, None, path, f"'segmentation' of {where}") for p in seg]
        if not parts or any(len(p) < 6 or len(p) % 2 for p in parts):
            raise file_error(path, f"'segmentation' of {where} to be polygons of >= 3 [x, y] "
                             "pairs", [len(p) for p in parts])
        # pycocotools rasterises a polygon edge by edge, in time and memory that grow with its
        # length: a point far outside the image is an error, not a polygon to draw
        far = [p for p in parts if not (np.all((p[0::2] >= -w) & (p[0::2] <= 2 * w))
                                        and np.all((p[1::2] >= -h) & (p[1::2] <= 2 * h)))]
        if far:
            raise file_error(path, f"'segmentation' of {where} with points within one image "
                             f"size of the {w}x{h} image", "points far outside it")
        if len(parts) == 1:
            return parts[0].reshape(-1, 2), None
        api = _mask_api()
        return None, rle_decode(api.merge(api.frPyObjects([p.tolist() for p in parts], h, w)))
    if isinstance(seg, dict):
        size = numbers(seg.get("size"), 2, path, f"'segmentation.size' of {where}")
        if tuple(size.astype(int)) != (h, w):
            raise file_error(path, f"'segmentation.size' of {where} to be the image's [{h}, {w}]",
                             size.astype(int).tolist())
        counts = seg.get("counts")
        if not isinstance(counts, (str, list)):
            raise file_error(path, f"'segmentation.counts' of {where} to be a string or list",
                             type_name(counts))
        try:
            return None, rle_decode({"size": [h, w], "counts": counts})
        except (ValueError, TypeError, UnicodeError, OverflowError) as exc:
            raise file_error(path, f"a valid RLE in {where}", exc) from None
    raise file_error(path, f"'segmentation' of {where} to be a list or an RLE object",
                     type_name(seg))


def _resolve_image(file_name: str, json_path: Path, image_root: Path | None) -> Path:
    roots = [image_root] if image_root is not None else [json_path.parent,
                                                         json_path.parent / "images"]
    candidates = [r / file_name for r in roots]
    return next((c for c in candidates if c.is_file()), candidates[0])


def _read_file(path: Path, image_root: Path | None, check_images: bool, images: list,
               skipped: list) -> list[tuple[int, str]]:
    doc = load_json(path)
    if not isinstance(doc, dict):
        raise file_error(path, "a COCO JSON object", type_name(doc))
    entries = get_field(doc, "images", list, path)
    anns = get_field(doc, "annotations", list, path)
    cats = get_field(doc, "categories", list, path)
    names: dict[int, str] = {}
    for i, c in enumerate(cats):
        names[get_field(c, "id", int, path, f"categories[{i}]")] = \
            get_field(c, "name", str, path, f"categories[{i}]")
    by_image: dict[int, list[tuple[int, dict]]] = {}
    for i, a in enumerate(anns):
        image_id = a.get("image_id") if isinstance(a, dict) else None
        if not isinstance(image_id, int) or isinstance(image_id, bool):
            skipped.append(SkippedFile(f"{path}:annotations[{i}]", str(file_error(
                path, f"'image_id' of annotations[{i}] to be an integer", type_name(image_id)))))
            continue
        by_image.setdefault(image_id, []).append((i, a))
    ids = [e.get("id") for e in entries if isinstance(e, dict)]
    twice = sorted({i for i in ids if isinstance(i, int) and ids.count(i) > 1})
    if twice:   # which image an annotation belongs to would be a guess
        raise file_error(path, "each image 'id' once", f"id {twice[0]} on "
                         f"{ids.count(twice[0])} images" + (f" ({len(twice)} ids repeated)"
                                                             if len(twice) > 1 else ""))
    image_ids = set()
    for k, entry in enumerate(entries):
        where = f"images[{k}]"
        try:
            image_id = get_field(entry, "id", int, path, where)
            image_ids.add(image_id)
            image_path = _resolve_image(get_field(entry, "file_name", str, path, where), path,
                                        image_root)
            w = get_field(entry, "width", int, path, where)
            h = get_field(entry, "height", int, path, where)
            if w <= 0 or h <= 0:
                raise file_error(path, f"positive 'width' and 'height' in {where}", f"{w}x{h}")
            check_image_size(w, h, f"{path} ({where})")
            if check_images and not image_path.is_file():
                raise InputError(f"expected the image {image_path} named in {path} ({where}), "
                                 "got no file")
            out, dropped = [], []
            for i, a in by_image.get(image_id, []):
                awhere = f"annotations[{i}]"
                cat = get_field(a, "category_id", int, path, awhere)
                if cat not in names:
                    raise file_error(path, f"'category_id' of {awhere} among {sorted(names)}", cat)
                x, y, bw, bh = numbers(get_field(a, "bbox", list, path, awhere), 4, path,
                                       f"'bbox' of {awhere}")
                try:
                    box = box_from_xywh(x, y, bw, bh, (w, h), path, f"'bbox' of {awhere}")
                except DegenerateBox as exc:
                    dropped.append(str(exc))
                    continue
                polygon = mask = None
                if a.get("segmentation"):
                    polygon, mask = _segmentation(a["segmentation"], (w, h), path, awhere)
                out.append(Annotation(names[cat], box, polygon, mask))
            images.append(LabelledImage(image_path, (w, h), tuple(out), tuple(dropped)))
        except InputError as exc:
            skipped.append(SkippedFile(f"{path}:{where}", str(exc)))
    orphans = sorted(k for k in by_image if k not in image_ids)
    if orphans:
        skipped.append(SkippedFile(str(path), str(file_error(
            path, "every annotation's 'image_id' among the images' ids", orphans[:5]))))
    return sorted(names.items())


def read_coco(path: str | os.PathLike, *, class_names=None,
              image_root: str | os.PathLike | None = None, check_images: bool = True) -> Dataset:
    """A COCO JSON file (or every ``*.json`` of a folder) as a :class:`Dataset`.

    A malformed image entry or annotation skips that image (recorded in ``skipped``, with the
    file and field); a file that is not COCO JSON is recorded and skipped as a whole.
    """
    images: list[LabelledImage] = []
    skipped: list[SkippedFile] = []
    cats: dict[int, str] = {}
    root = Path(image_root) if image_root is not None else None
    for file in files_in(path, ".json", "a COCO JSON"):
        try:
            cats.update(_read_file(file, root, check_images, images, skipped))
        except InputError as exc:
            skipped.append(SkippedFile(str(file), str(exc)))
    if class_names is None:
        class_names = tuple(dict.fromkeys(n for _, n in sorted(cats.items())))
    return new_dataset(images, class_names, skipped)


def _area(ann: Annotation) -> float:
    if ann.mask is not None:
        return float(ann.mask.sum())
    if ann.polygon is not None:
        x, y = ann.polygon[:, 0], ann.polygon[:, 1]
        return float(0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1))))
    x1, y1, x2, y2 = ann.box_xyxy
    return float((x2 - x1) * (y2 - y1))


def coco_document(dataset: Dataset, json_dir: Path) -> dict:
    """The COCO JSON object of a dataset: image ids and category ids count from 1."""
    cat_id = {n: i + 1 for i, n in enumerate(dataset.class_names)}
    images, anns = [], []
    for k, image in enumerate(dataset.images, start=1):
        w, h = image.size_wh
        images.append({"id": k, "file_name": relative(image.image_path, json_dir),
                       "width": int(w), "height": int(h)})
        for ann in image.annotations:
            x1, y1, x2, y2 = (round(float(v), 3) for v in ann.box_xyxy)
            entry = {"id": len(anns) + 1, "image_id": k, "category_id": cat_id[ann.label],
                     "bbox": [x1, y1, round(x2 - x1, 3), round(y2 - y1, 3)],
                     "area": round(_area(ann), 3), "iscrowd": 0}
            if ann.polygon is not None:
                entry["segmentation"] = [np.round(ann.polygon, 3).reshape(-1).tolist()]
            elif ann.mask is not None:
                entry["segmentation"] = rle_encode(ann.mask)
            anns.append(entry)
    return {"info": {"description": "written by fruitloc"}, "images": images,
            "annotations": anns,
            "categories": [{"id": i, "name": n, "supercategory": ""} for n, i in cat_id.items()]}


def write_coco(dataset: Dataset, out_path: str | os.PathLike) -> Path:
    """Write a COCO JSON (``out_path``, or ``out_path/annotations.json`` for a folder)."""
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".json":
        out_path = out_path / "annotations.json"
    write_json(out_path, coco_document(dataset, out_path.parent))
    return out_path
