"""Pascal VOC (LabelImg) reader and writer."""

from __future__ import annotations

import pytest
from dataset_helpers import same_annotations, write_png

from fruitloc.datasets import read_voc, read_voc_file, write_voc
from fruitloc.errors import InputError

GOOD = """<annotation><folder>x</folder><filename>a.png</filename>
<size><width>64</width><height>48</height><depth>3</depth></size>
<object><name>apple</name><difficult>0</difficult>
<bndbox><xmin>10</xmin><ymin>5</ymin><xmax>30</xmax><ymax>30</ymax></bndbox></object>
<object><name>calyx</name><bndbox><xmin>40</xmin><ymin>10</ymin><xmax>50</xmax><ymax>20</ymax>
</bndbox></object></annotation>"""


def voc(tmp_path, text=GOOD, name="a"):
    write_png(tmp_path / "a.png")
    path = tmp_path / f"{name}.xml"
    path.write_text(text)
    return path


def test_reads_boxes(tmp_path):
    im = read_voc_file(voc(tmp_path))
    assert im.size_wh == (64, 48) and im.image_path == tmp_path / "a.png"
    assert [(a.label, a.box_xyxy) for a in im.annotations] == [
        ("apple", (10, 5, 30, 30)), ("calyx", (40, 10, 50, 20))]


def test_jpegimages_layout(tmp_path):
    (tmp_path / "Annotations").mkdir()
    write_png(tmp_path / "JPEGImages" / "a.png")
    path = tmp_path / "Annotations" / "a.xml"
    path.write_text(GOOD)
    assert read_voc_file(path).image_path == tmp_path / "JPEGImages" / "a.png"


@pytest.mark.parametrize("old, new, message", [
    ("<xmin>10</xmin>", "<xmin>ten</xmin>", "<xmin> of <object> 0 to be a number"),
    ("<xmin>10</xmin>", "", "<xmin> in <object> 0"),
    ("<width>64</width>", "<width>-1</width>", "positive integer <width>"),
    ("<name>apple</name>", "", "<name> in <object> 0"),
    ("</annotation>", "", "well-formed XML"),
])
def test_malformed(tmp_path, old, new, message):
    path = voc(tmp_path, GOOD.replace(old, new))
    with pytest.raises(InputError) as err:
        read_voc_file(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_image_missing_and_folder(tmp_path):
    voc(tmp_path)
    voc(tmp_path, GOOD.replace("a.png", "gone.png"), name="b")
    ds = read_voc(tmp_path)
    assert [im.name for im in ds.images] == ["a"]
    assert "gone.png named in" in ds.skipped[0].error


def test_round_trip_keeps_boxes(tmp_path, sample_dataset):
    write_voc(sample_dataset, tmp_path / "out")
    back = read_voc(tmp_path / "out", class_names=sample_dataset.class_names)
    assert not back.skipped and len(back) == 2
    for a, b in zip(sample_dataset.images, back.images):
        assert [(x.label, x.box_xyxy) for x in a.annotations] == \
               [(y.label, y.box_xyxy) for y in b.annotations]
    same_annotations(sample_dataset.images[1], back.images[1])
