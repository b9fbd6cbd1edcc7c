"""Pascal VOC XML (as LabelImg writes it): one file per image with ``<object>`` boxes::

    <annotation><filename>IMG.jpg</filename>
      <size><width>640</width><height>480</height><depth>3</depth></size>
      <object><name>apple</name><difficult>0</difficult>
        <bndbox><xmin>10</xmin><ymin>20</ymin><xmax>50</xmax><ymax>60</ymax></bndbox>
      </object></annotation>

Coordinates are read as pixel-edge box corners, as LabelImg draws them (no 1-based shift).
The image is looked for as ``filename`` beside the XML, then in ``../JPEGImages/`` (the VOC
layout), then at ``<path>``.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

from fruitloc._io import write_atomic
from fruitloc.datasets._types import (Annotation, Dataset, DegenerateBox, LabelledImage,
                                      box_from_xyxy,
                                      check_unique_names,
                                      file_error, files_in, read_each, relative)
from fruitloc.errors import InputError


def _text(node: ET.Element, tag: str, path: Path, where: str) -> str:
    child = node.find(tag)
    if child is None or not (child.text or "").strip():
        raise file_error(path, f"<{tag}> in {where}", "none")
    return child.text.strip()


def _number(node: ET.Element, tag: str, path: Path, where: str) -> float:
    text = _text(node, tag, path, where)
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if value != value or value in (float("inf"), float("-inf")):
        raise file_error(path, f"<{tag}> of {where} to be a number", repr(text))
    return value


def read_voc_file(path: str | os.PathLike, *, check_images: bool = True) -> LabelledImage:
    """One VOC XML file as a :class:`LabelledImage` (malformed: InputError naming file, tag)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"expected a VOC XML file, got no file at {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise file_error(path, "well-formed XML", exc) from None
    if root.tag != "annotation":
        raise file_error(path, "an <annotation> root element", f"<{root.tag}>")
    filename = _text(root, "filename", path, "<annotation>")
    size = root.find("size")
    if size is None:
        raise file_error(path, "<size> in <annotation>", "none")
    w, h = (_number(size, t, path, "<size>") for t in ("width", "height"))
    if w <= 0 or h <= 0 or w != int(w) or h != int(h):
        raise file_error(path, "a positive integer <width> and <height>", f"{w}x{h}")
    size_wh = (int(w), int(h))
    candidates = [path.parent / filename, path.parent.parent / "JPEGImages" / filename]
    if (root.findtext("path") or "").strip():
        candidates.append(Path(root.findtext("path").strip()))
    image_path = next((c for c in candidates if c.is_file()), candidates[0])
    if check_images and not image_path.is_file():
        raise InputError(f"expected the image {filename} named in {path}, got no file at "
                         f"{', '.join(str(c) for c in candidates)}")
    anns, dropped = [], []
    for i, obj in enumerate(root.findall("object")):
        where = f"<object> {i}"
        label = _text(obj, "name", path, where)
        bb = obj.find("bndbox")
        if bb is None:
            raise file_error(path, f"<bndbox> in {where}", "none")
        x1, y1, x2, y2 = (_number(bb, t, path, where) for t in ("xmin", "ymin", "xmax", "ymax"))
        try:
            anns.append(Annotation(label, box_from_xyxy(x1, y1, x2, y2, size_wh, path, where)))
        except DegenerateBox as exc:
            dropped.append(str(exc))
    return LabelledImage(image_path, size_wh, tuple(anns), tuple(dropped))


def read_voc(path: str | os.PathLike, *, class_names=None, check_images: bool = True) -> Dataset:
    """A VOC XML file, or every ``*.xml`` of a folder, as a :class:`Dataset` (bad files are
    recorded in ``skipped`` and the rest are read)."""
    files = files_in(path, ".xml", "a Pascal VOC XML")
    return read_each(files, lambda p: read_voc_file(p, check_images=check_images), class_names)


def _num(v: float) -> str:
    return f"{round(float(v), 2):g}"


def voc_document(image: LabelledImage, xml_dir: Path) -> ET.Element:
    """The VOC ``<annotation>`` element of one image (boxes only)."""
    root = ET.Element("annotation")
    ET.SubElement(root, "folder").text = image.image_path.parent.name
    ET.SubElement(root, "filename").text = relative(image.image_path, xml_dir)
    ET.SubElement(root, "path").text = str(image.image_path.resolve())
    ET.SubElement(ET.SubElement(root, "source"), "database").text = "Unknown"
    size = ET.SubElement(root, "size")
    for tag, v in zip(("width", "height", "depth"), (*image.size_wh, 3)):
        ET.SubElement(size, tag).text = str(int(v))
    ET.SubElement(root, "segmented").text = "0"
    for ann in image.annotations:
        obj = ET.SubElement(root, "object")
        ET.SubElement(obj, "name").text = ann.label
        ET.SubElement(obj, "pose").text = "Unspecified"
        ET.SubElement(obj, "truncated").text = "0"
        ET.SubElement(obj, "difficult").text = "0"
        bb = ET.SubElement(obj, "bndbox")
        for tag, v in zip(("xmin", "ymin", "xmax", "ymax"), ann.box_xyxy):
            ET.SubElement(bb, tag).text = _num(v)
    ET.indent(root)
    return root


def write_voc(dataset: Dataset, out_dir: str | os.PathLike) -> list[Path]:
    """Write ``OUT/NAME.xml`` per image (boxes only: VOC has no polygons); returns the paths."""
    out_dir = Path(out_dir)
    paths = []
    check_unique_names(dataset)
    for image in dataset.images:
        p = out_dir / f"{image.name}.xml"
        tree = ET.ElementTree(voc_document(image, out_dir))
        write_atomic(p, lambda tmp, tree=tree: tree.write(tmp, encoding="utf-8", xml_declaration=False))
        paths.append(p)
    return paths
