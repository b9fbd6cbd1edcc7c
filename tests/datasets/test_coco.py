"""COCO reader and writer: boxes, polygons, compressed and uncompressed RLE, bad entries."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from dataset_helpers import IMAGE_WH, same_annotations, write_png

from fruitloc.datasets import Annotation, read_coco, rle_decode, rle_encode, write_coco


def disc_mask(cx=20, cy=20, r=6):
    h, w = IMAGE_WH[1], IMAGE_WH[0]
    v, u = np.mgrid[:h, :w]
    return (u - cx) ** 2 + (v - cy) ** 2 <= r * r


def coco(tmp_path, annotations, images=None, name="ann.json"):
    write_png(tmp_path / "a.png")
    doc = {"images": images or [{"id": 7, "file_name": "a.png", "width": 64, "height": 48}],
           "categories": [{"id": 3, "name": "calyx"}, {"id": 1, "name": "apple"}],
           "annotations": annotations}
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def ann(**kw):
    base = {"id": 1, "image_id": 7, "category_id": 1, "bbox": [10, 5, 20, 25], "iscrowd": 0}
    base.update(kw)
    return base


def test_reads_box_polygon_and_rle(tmp_path):
    mask = disc_mask()
    rle = rle_encode(mask)
    uncompressed = {"size": [48, 64], "counts": [0, 64 * 48]}  # all background: then all set
    path = coco(tmp_path, [ann(), ann(id=2, segmentation=[[10, 5, 30, 8, 25, 30]]),
                           ann(id=3, category_id=3, bbox=[14, 14, 13, 13], segmentation=rle),
                           ann(id=4, segmentation=uncompressed, bbox=[0, 0, 64, 48])])
    ds = read_coco(path)
    assert ds.class_names == ("apple", "calyx") and not ds.skipped
    box, poly, rle_ann, full = ds.images[0].annotations
    assert box.box_xyxy == (10, 5, 30, 30) and not box.has_shape
    np.testing.assert_array_equal(poly.polygon, [[10, 5], [30, 8], [25, 30]])
    assert rle_ann.label == "calyx" and np.array_equal(rle_ann.mask, mask)
    assert full.mask.all()


def test_rle_helpers_round_trip():
    mask = disc_mask()
    assert np.array_equal(rle_decode(rle_encode(mask)), mask)
    assert isinstance(rle_encode(mask)["counts"], str)


@pytest.mark.parametrize("bad, message", [
    (ann(bbox=[1, 2, 3]), "'bbox' of annotations[0] to be 4 finite numbers"),
    (ann(bbox=[1, 2, "x", 4]), "'bbox' of annotations[0] to be 4 finite numbers"),
    (ann(category_id=9), "'category_id' of annotations[0] among [1, 3]"),
    (ann(segmentation=[[1, 2, 3, 4]]), "polygons of >= 3"),
    (ann(segmentation={"size": [10, 10], "counts": "abc"}), "the image's [48, 64]"),
    (ann(segmentation=7), "'segmentation' of annotations[0] to be a list or an RLE object"),
])
def test_bad_annotation_skips_its_image(tmp_path, bad, message):
    path = coco(tmp_path, [bad])
    ds = read_coco(path)
    assert not ds.images
    (skip,) = ds.skipped
    assert message in skip.error and str(path) in skip.error


def test_missing_fields_and_image(tmp_path):
    path = tmp_path / "x.json"
    path.write_text(json.dumps({"images": [], "categories": []}))
    ds = read_coco(path)
    assert "expected field 'annotations' in" in ds.skipped[0].error
    path = coco(tmp_path, [], images=[{"id": 1, "file_name": "gone.png", "width": 64,
                                       "height": 48},
                                      {"id": 2, "file_name": "a.png", "width": 64}])
    ds = read_coco(path)
    assert "gone.png named in" in ds.skipped[0].error
    assert "field 'height' of images[1]" in ds.skipped[1].error


def test_round_trip_with_mask(tmp_path, sample_dataset):
    first = sample_dataset.images[0]
    extra = Annotation("apple", (14.0, 14.0, 27.0, 27.0), mask=disc_mask())
    dataset = replace(sample_dataset, images=(replace(first, annotations=first.annotations
                                                      + (extra,)),) + sample_dataset.images[1:])
    out = write_coco(dataset, tmp_path / "out" / "val.json")
    back = read_coco(out)
    assert back.class_names == dataset.class_names and not back.skipped
    for a, b in zip(dataset.images, back.images):
        same_annotations(a, b)


def test_multi_part_polygon_becomes_mask(tmp_path):
    parts = [[2, 2, 10, 2, 10, 10, 2, 10], [20, 20, 30, 20, 30, 30, 20, 30]]
    ds = read_coco(coco(tmp_path, [ann(bbox=[2, 2, 28, 28], segmentation=parts)]))
    (a,) = ds.images[0].annotations
    assert a.polygon is None and a.mask.shape == (48, 64) and a.mask[5, 5] and a.mask[25, 25]
    assert not a.mask[15, 15]


def test_repeated_image_ids_refuse_the_file_and_boxes_print_as_numbers(tmp_path):
    write_png(tmp_path / "b.png")
    images = [{"id": 7, "file_name": "a.png", "width": 64, "height": 48},
              {"id": 7, "file_name": "b.png", "width": 64, "height": 48}]
    ds = read_coco(coco(tmp_path, [ann()], images=images))
    assert not ds.images and "each image 'id' once" in ds.skipped[0].error
    assert "got id 7 on 2 images" in ds.skipped[0].error
    ds = read_coco(coco(tmp_path, [ann(bbox=[10.0, 10, -5, 3])]))
    assert "[10.0, 10.0, -5.0, 3.0]" in ds.images[0].dropped[0]
