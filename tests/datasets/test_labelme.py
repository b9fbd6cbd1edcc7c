"""LabelMe reader and writer: polygons, rectangles, circles; malformed files; folders."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fruitloc.datasets import read_labelme, read_labelme_file, write_labelme
from fruitloc.errors import InputError

from dataset_helpers import same_annotations, write_png


def labelme(tmp_path, name="a", **overrides):
    write_png(tmp_path / f"{name}.png")
    doc = {"version": "5.4.1", "flags": {}, "imagePath": f"{name}.png", "imageData": None,
           "imageWidth": 64, "imageHeight": 48,
           "shapes": [{"label": "apple", "shape_type": "polygon",
                       "points": [[10, 5], [30, 8], [25, 30]]},
                      {"label": "calyx", "shape_type": "rectangle", "points": [[50, 20], [40, 10]]},
                      {"label": "apple", "shape_type": "circle", "points": [[20, 20], [25, 20]]}]}
    doc.update(overrides)
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(doc))
    return path


def test_reads_polygon_rectangle_circle(tmp_path):
    im = read_labelme_file(labelme(tmp_path))
    assert im.size_wh == (64, 48) and im.image_path == tmp_path / "a.png"
    poly, rect, circle = im.annotations
    assert poly.label == "apple" and poly.box_xyxy == (10, 5, 30, 30)
    np.testing.assert_array_equal(poly.polygon, [[10, 5], [30, 8], [25, 30]])
    assert rect.label == "calyx" and rect.box_xyxy == (40, 10, 50, 20) and rect.polygon is None
    np.testing.assert_allclose(circle.box_xyxy, (15, 15, 25, 25), atol=0.1)


@pytest.mark.parametrize("overrides, message", [
    ({"shapes": {}}, "expected 'shapes' to be a list in"),
    ({"imagePath": None}, "expected 'imagePath' to be a string in"),
    ({"imageWidth": "64"}, "expected 'imageWidth' to be an integer in"),
    ({"imageWidth": 0}, "positive 'imageWidth'"),
    ({"shapes": [{"label": "apple", "points": [[1, "x"], [2, 3], [4, 5]]}]},
     "'points' of shapes[0] to be finite numbers"),
    ({"shapes": [{"label": "apple", "points": [[1, 2], [3, 4]]}]}, ">= 3 [x, y] points"),
    ({"shapes": [{"points": [[1, 2], [3, 4], [5, 6]]}]}, "field 'label' of shapes[0]"),
    ({"shapes": [{"label": "a", "shape_type": "line", "points": [[1, 2], [3, 4]]}]},
     "'shape_type' of shapes[0]"),
])
def test_malformed_file_names_file_and_field(tmp_path, overrides, message):
    path = labelme(tmp_path, **overrides)
    with pytest.raises(InputError, match="expected") as err:
        read_labelme_file(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_missing_field_and_bad_json(tmp_path):
    path = labelme(tmp_path)
    doc = json.loads(path.read_text())
    del doc["shapes"]
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"expected field 'shapes' in .*a\.json, got none"):
        read_labelme_file(path)
    path.write_text("{not json")
    with pytest.raises(InputError, match="expected valid JSON in"):
        read_labelme_file(path)


def test_image_missing(tmp_path):
    path = labelme(tmp_path)
    (tmp_path / "a.png").unlink()
    with pytest.raises(InputError, match="a.png named in .*a.json, got no file"):
        read_labelme_file(path)
    assert len(read_labelme_file(path, check_images=False).annotations) == 3


def test_folder_goes_on_past_bad_files(tmp_path):
    labelme(tmp_path, "a")
    labelme(tmp_path, "b", shapes="oops")
    (tmp_path / "c.json").write_text("[]")
    ds = read_labelme(tmp_path)
    assert [im.name for im in ds.images] == ["a"] and ds.class_names == ("apple", "calyx")
    assert [s.path.rsplit("/", 1)[-1] for s in ds.skipped] == ["b.json", "c.json"]
    assert "'shapes' to be a list" in ds.skipped[0].error


def test_empty_folder_raises(tmp_path):
    with pytest.raises(InputError, match="LabelMe JSON files"):
        read_labelme(tmp_path)


def test_round_trip(tmp_path, sample_dataset):
    write_labelme(sample_dataset, tmp_path / "out")
    back = read_labelme(tmp_path / "out", class_names=sample_dataset.class_names)
    assert back.class_names == sample_dataset.class_names and not back.skipped
    for a, b in zip(sample_dataset.images, back.images):
        same_annotations(a, b)
    assert back.images[0].annotations[1].polygon is None  # rectangle stays a rectangle
