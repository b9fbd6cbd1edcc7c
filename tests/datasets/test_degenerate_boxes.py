"""A box of no area (zero or negative width or height) is left out of its image with a reason;
the image and its other boxes are kept, in every reader (the Fuji tiles case)."""

from __future__ import annotations

import json

import pytest
from dataset_helpers import write_png

from fruitloc.datasets import read_dataset

GOOD_XYXY = (10.0, 5.0, 30.0, 30.0)


def _yolo(tmp_path, bad: str):
    write_png(tmp_path / "images" / "a.png")
    (tmp_path / "labels").mkdir()
    (tmp_path / "labels" / "a.txt").write_text(f"0 0.3125 0.364583 0.3125 0.520833\n{bad}\n")
    return "yolo", tmp_path


def _coco(tmp_path, bbox):
    write_png(tmp_path / "a.png")
    anns = [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [10, 5, 20, 25]},
            {"id": 2, "image_id": 1, "category_id": 1, "bbox": bbox}]
    doc = {"images": [{"id": 1, "file_name": "a.png", "width": 64, "height": 48}],
           "categories": [{"id": 1, "name": "apple"}], "annotations": anns}
    (tmp_path / "a.json").write_text(json.dumps(doc))
    return "coco", tmp_path / "a.json"


def _via(tmp_path, wh):
    write_png(tmp_path / "a.png")
    rect = {"name": "rect", "x": 10, "y": 5, "width": 20, "height": 25}
    bad = {"name": "rect", "x": 40, "y": 10, "width": wh[0], "height": wh[1]}
    doc = {"a.png1": {"filename": "a.png", "size": 1, "file_attributes": {}, "regions": [
        {"shape_attributes": s, "region_attributes": {"label": "apple"}} for s in (rect, bad)]}}
    (tmp_path / "via.json").write_text(json.dumps(doc))
    return "via", tmp_path / "via.json"


def _voc(tmp_path, xyxy):
    write_png(tmp_path / "a.png")
    obj = "<object><name>apple</name><bndbox><xmin>{}</xmin><ymin>{}</ymin><xmax>{}</xmax>" \
          "<ymax>{}</ymax></bndbox></object>"
    (tmp_path / "a.xml").write_text(
        "<annotation><filename>a.png</filename><size><width>64</width><height>48</height>"
        f"</size>{obj.format(10, 5, 30, 30)}{obj.format(*xyxy)}</annotation>")
    return "voc", tmp_path


def _labelme(tmp_path, points):
    write_png(tmp_path / "a.png")
    shapes = [{"label": "apple", "shape_type": "rectangle", "points": [[10, 5], [30, 30]]},
              {"label": "apple", "shape_type": "rectangle", "points": points}]
    (tmp_path / "a.json").write_text(json.dumps({
        "imagePath": "a.png", "imageWidth": 64, "imageHeight": 48, "shapes": shapes}))
    return "labelme", tmp_path


CASES = [
    (_yolo, "0 0.5 0.5 0 0.2"),                 # zero width
    (_yolo, "0 0.5 0.5 0.2 0.0"),               # zero height
    (_coco, [40, 10, 0, 10]),                   # zero width
    (_coco, [40, 10, -10, 10]),                 # negative width: never flipped
    (_coco, [40, 10, 10, -5]),
    (_via, (0, 10)),
    (_via, (10, -10)),
    (_voc, (40, 10, 40, 20)),                   # xmax == xmin
    (_voc, (50, 10, 40, 20)),                   # swapped: never flipped
    (_labelme, [[40, 10], [40, 20]]),
]


@pytest.mark.parametrize("make, bad", CASES)
def test_degenerate_box_is_dropped_with_a_reason(tmp_path, make, bad):
    fmt, path = make(tmp_path, bad)
    ds = read_dataset(fmt, path)
    assert not ds.skipped, ds.skipped
    assert len(ds.images) == 1
    (im,) = ds.images
    assert [a.box_xyxy for a in im.annotations] == [pytest.approx(GOOD_XYXY, abs=0.01)]
    assert len(im.dropped) == 1 and "expected" in im.dropped[0]
    assert ds.dropped_boxes[0].path == str(im.image_path)


def test_eval_detect_warns_and_keeps_the_image(tmp_path, capsys):
    from fruitloc.cli import main

    _, root = _yolo(tmp_path, "0 0.5 0.5 0 0.2")
    code = main(["eval", "detect", "--data", str(root), "--format", "yolo",
                 "--segmenter", "chromatic", "--report", str(tmp_path / "rep")])
    err = capsys.readouterr().err
    assert code == 0
    assert "warning: left out a box" in err
    report = json.loads((tmp_path / "rep.json").read_text())
    assert report["n_images"] == 1 and len(report["config"]["dropped_boxes"]) == 1
