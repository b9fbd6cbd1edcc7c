"""VIA reader and writer: export and project files, region shapes, malformed entries."""

from __future__ import annotations

import json

import numpy as np
import pytest
from dataset_helpers import same_annotations, write_png

from fruitloc.datasets import read_via, write_via


def region(shape, label="apple"):
    return {"shape_attributes": shape, "region_attributes": {"label": label}}


POLY = {"name": "polygon", "all_points_x": [10, 30, 25], "all_points_y": [5, 8, 30]}
RECT = {"name": "rect", "x": 40, "y": 10, "width": 10, "height": 10}


def via(tmp_path, entries, project=False, name="via.json"):
    doc = {f"{k}.png123": {"filename": f"{k}.png", "size": 123, "regions": regions,
                           "file_attributes": {}} for k, regions in entries.items()}
    for k in entries:
        write_png(tmp_path / f"{k}.png")
    if project:
        doc = {"_via_settings": {}, "_via_img_metadata": doc, "_via_attributes": {}}
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("project", [False, True])
def test_reads_polygon_rect_circle(tmp_path, project):
    circle = {"name": "circle", "cx": 20, "cy": 20, "r": 5}
    ds = read_via(via(tmp_path, {"a": [region(POLY), region(RECT, "calyx"), region(circle)]},
                      project=project))
    (im,) = ds.images
    assert im.size_wh == (64, 48) and ds.class_names == ("apple", "calyx")
    poly, rect, circ = im.annotations
    np.testing.assert_array_equal(poly.polygon, [[10, 5], [30, 8], [25, 30]])
    assert rect.box_xyxy == (40, 10, 50, 20) and rect.label == "calyx"
    np.testing.assert_allclose(circ.box_xyxy, (15, 15, 25, 25), atol=0.1)


def test_via1_regions_dict_and_other_label_keys(tmp_path):
    regions = {"0": {"shape_attributes": RECT, "region_attributes": {"class": "apple"}},
               "1": {"shape_attributes": RECT, "region_attributes": {"fruit": "pear"}}}
    (im,) = read_via(via(tmp_path, {"a": regions})).images
    assert [a.label for a in im.annotations] == ["apple", "pear"]


@pytest.mark.parametrize("bad, message", [
    ({"name": "polygon", "all_points_x": [1, 2, 3], "all_points_y": [1, 2]},
     "'all_points_y' of regions[0]"),
    ({"name": "polygon", "all_points_x": [1, "b", 3], "all_points_y": [1, 2, 3]},
     "'all_points_x' of regions[0] of image entry 'a.png123' to be finite numbers"),
    ({"name": "rect", "x": 1, "y": 2, "width": 5}, "field 'height' of regions[0]"),
    ({"name": "point", "cx": 1, "cy": 2}, "region shape among polygon"),
])
def test_malformed_region_skips_that_image(tmp_path, bad, message):
    path = via(tmp_path, {"a": [region(bad)], "b": [region(RECT)]})
    ds = read_via(path)
    assert [im.name for im in ds.images] == ["b"]
    (skip,) = ds.skipped
    assert message in skip.error and str(path) in skip.error


def test_missing_label_and_missing_image(tmp_path):
    path = via(tmp_path, {"a": [{"shape_attributes": RECT, "region_attributes": {}}],
                          "b": [region(RECT)]})
    (tmp_path / "b.png").unlink()
    ds = read_via(path)
    assert not ds.images and len(ds.skipped) == 2
    assert "region attribute one of" in ds.skipped[0].error
    assert "expected an image file, got no file at" in ds.skipped[1].error


def test_not_via_json(tmp_path):
    (tmp_path / "x.json").write_text("[1, 2]")
    ds = read_via(tmp_path / "x.json")
    assert not ds.images and "VIA JSON object" in ds.skipped[0].error


def test_round_trip(tmp_path, sample_dataset):
    out = write_via(sample_dataset, tmp_path / "out")
    assert out.name == "via.json"
    back = read_via(out, class_names=sample_dataset.class_names)
    assert not back.skipped
    for a, b in zip(sample_dataset.images, back.images):
        same_annotations(a, b)
