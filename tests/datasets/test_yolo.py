"""YOLO txt reader and writer: boxes, polygons, list files, class names; applebbch81."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dataset_helpers import same_annotations, write_png

from fruitloc.datasets import label_path_for, read_yolo, write_yolo
from fruitloc.errors import FruitlocWarning, InputError

DATA = Path(__file__).resolve().parents[3] / "shared" / "data"


def yolo(tmp_path, labels: dict[str, str], names: str | None = None):
    for name, text in labels.items():
        write_png(tmp_path / "images" / f"{name}.png")
        if text is not None:
            (tmp_path / "labels").mkdir(exist_ok=True)
            (tmp_path / "labels" / f"{name}.txt").write_text(text)
    if names is not None:
        (tmp_path / "classes.txt").write_text(names)
    return tmp_path


def test_label_path_rule():
    assert label_path_for(Path("d/images/x/a.jpg")) == Path("d/labels/x/a.txt")
    assert label_path_for(Path("d/a.jpg")) == Path("d/a.txt")


def test_reads_boxes_and_polygons(tmp_path):
    yolo(tmp_path, {"a": "0 0.3125 0.375 0.3125 0.5\n1 0.1 0.1 0.5 0.1 0.3 0.5\n",
                    "b": "", "c": None}, names="apple\ncalyx\n")
    ds = read_yolo(tmp_path)
    assert ds.class_names == ("apple", "calyx") and [im.name for im in ds.images] == ["a", "b", "c"]
    box, poly = ds.images[0].annotations
    np.testing.assert_allclose(box.box_xyxy, (10, 6, 30, 30))
    assert poly.label == "calyx"
    np.testing.assert_allclose(poly.polygon, [[6.4, 4.8], [32, 4.8], [19.2, 24]])
    assert ds.images[1].annotations == () and ds.images[2].annotations == ()


def test_list_file_and_data_yaml_names(tmp_path):
    yolo(tmp_path, {"a": "1 0.5 0.5 0.2 0.2\n", "b": "0 0.5 0.5 0.2 0.2\n"})
    (tmp_path / "data.yaml").write_text("path: .\nnames:\n  0: red\n  1: green\n")
    (tmp_path / "val.txt").write_text("images/b.png\n")
    ds = read_yolo(tmp_path / "val.txt")
    assert ds.class_names == ("red", "green") and [im.name for im in ds.images] == ["b"]


def test_default_names_are_apple_calyx(tmp_path):
    yolo(tmp_path, {"a": "0 0.5 0.5 0.2 0.2\n1 0.5 0.5 0.2 0.2\n"})
    assert read_yolo(tmp_path).class_names == ("apple", "calyx")
    # a class beyond them, without a names file, is named, with a warning that says so
    yolo(tmp_path, {"a": "0 0.5 0.5 0.2 0.2\n2 0.5 0.5 0.2 0.2\n"})
    with pytest.warns(FruitlocWarning, match="class indices up to 2 and no names file"):
        assert read_yolo(tmp_path).class_names == ("apple", "calyx", "class2")


def test_no_label_file_for_any_image_is_an_error_not_an_empty_truth(tmp_path):
    write_png(tmp_path / "images" / "a.png")
    write_png(tmp_path / "images" / "b.png")
    with pytest.raises(InputError, match="got none for any of its 2 images"):
        read_yolo(tmp_path)


def test_a_byte_order_mark_and_a_label_path_that_is_a_folder(tmp_path):
    yolo(tmp_path, {"a": "\ufeff0 0.5 0.5 0.2 0.2\n", "b": "0 0.5 0.5 0.2 0.2\n"})
    (tmp_path / "labels" / "a.txt").write_text("\ufeff0 0.5 0.5 0.2 0.2\n", encoding="utf-8")
    (tmp_path / "val.txt").write_text("\ufeffimages/a.png\nimages/b.png\n", encoding="utf-8")
    ds = read_yolo(tmp_path / "val.txt")
    assert [len(im.annotations) for im in ds.images] == [1, 1] and not ds.skipped
    (tmp_path / "labels" / "b.txt").unlink()
    (tmp_path / "labels" / "b.txt").mkdir()
    ds = read_yolo(tmp_path)
    assert [im.name for im in ds.images] == ["a"]
    assert "expected a label file" in ds.skipped[0].error and "a directory" in ds.skipped[0].error


@pytest.mark.parametrize("line, message", [
    ("0 0.5 0.5 0.2", "'cls cx cy w h' or"),
    ("0 0.5 0.5 0.2 0.2 0.9", "6 values"),
    ("x 0.5 0.5 0.2 0.2", "an integer class and numbers on line 1"),
    ("0 0.5 nan 0.2 0.2", "normalised coordinates in [0, 1] on line 1"),
    ("0 1.5 0.5 0.2 0.2", "normalised coordinates in [0, 1] on line 1"),
    ("-1 0.5 0.5 0.2 0.2", "a class index >= 0"),
])
def test_bad_label_line_skips_image(tmp_path, line, message):
    yolo(tmp_path, {"a": line + "\n", "b": "0 0.5 0.5 0.2 0.2\n"})
    ds = read_yolo(tmp_path)
    assert [im.name for im in ds.images] == ["b"]
    (skip,) = ds.skipped
    assert message in skip.error and "a.txt" in skip.error


def test_missing_image_and_class_out_of_range(tmp_path):
    yolo(tmp_path, {"a": "0 0.5 0.5 0.2 0.2\n", "b": "3 0.5 0.5 0.2 0.2\n"}, names="apple\n")
    (tmp_path / "val.txt").write_text("images/a.png\nimages/gone.png\nimages/b.png\n")
    ds = read_yolo(tmp_path / "val.txt")
    assert [im.name for im in ds.images] == ["a"]
    assert "no file at" in ds.skipped[0].error and "gone.png" in ds.skipped[0].error
    assert "class indices below 1" in ds.skipped[1].error


def test_bad_inputs_raise(tmp_path):
    with pytest.raises(InputError, match="no file at"):
        read_yolo(tmp_path / "nothing")
    with pytest.raises(InputError, match="expected images in"):
        read_yolo(tmp_path)
    (tmp_path / "empty.txt").write_text("\n")
    with pytest.raises(InputError, match="image paths in the list file"):
        read_yolo(tmp_path / "empty.txt")


def test_round_trip(tmp_path, sample_dataset):
    list_file = write_yolo(sample_dataset, tmp_path / "out")
    assert (tmp_path / "out" / "labels" / "a.txt").is_file()
    assert (tmp_path / "out" / "images" / "a.png").is_file()
    back = read_yolo(list_file)
    assert back.class_names == sample_dataset.class_names and not back.skipped
    for a, b in zip(sample_dataset.images, back.images):
        same_annotations(a, b, tol_px=1e-3)
    assert read_yolo(tmp_path / "out").class_names == ("apple", "calyx")


@pytest.mark.skipif(not (DATA / "applebbch81" / "val.txt").is_file(),
                    reason=f"real data absent: no {DATA / 'applebbch81' / 'val.txt'} "
                           "(../shared/data beside the repository)")
def test_applebbch81_val_counts():
    ds = read_yolo(DATA / "applebbch81" / "val.txt")
    assert len(ds) == 268 and not ds.skipped
    assert ds.class_names == ("apple",)
    assert all(im.size_wh == (640, 640) for im in ds.images)
    n_lines = sum(len(label_path_for(im.image_path).read_text().split()) // 5
                  for im in ds.images)
    assert ds.n_annotations == n_lines > 1000
