"""``fruitloc data convert|show``, ``segment`` and ``eval detect`` on tiny hand-made data.

The images are green fields with red discs, which the default ``color`` segmenter finds: the
answers (counts, AP50, P/R/F1) are known.
"""

from __future__ import annotations

import importlib.util
import json

import cv2
import numpy as np
import pytest
from pycocotools import mask as mask_api

from fruitloc.cli import main
from fruitloc.datasets import read_coco, read_yolo
from fruitloc.errors import InputError
from fruitloc.schema import (SEGMENT_SCHEMA_VERSION, instances_from_segment_json,
                             segment_result_to_json)
from fruitloc.types import Instances

W, H = 320, 240  # discs 56..80 px across: inside the segmenters' tuned apple sizes
GREEN_BGR, RED_BGR, BLUE_BGR = (40, 140, 40), (30, 30, 200), (200, 60, 30)
# (cx, cy, r, colour) per image; the blue disc is labelled but no colour segmenter finds it
SCENES = {"a": [(90, 110, 36, RED_BGR), (230, 100, 30, RED_BGR)],
          "b": [(110, 120, 40, RED_BGR), (250, 160, 28, BLUE_BGR)]}


def disc_image(discs) -> np.ndarray:
    image = np.full((H, W, 3), GREEN_BGR, np.uint8)
    for cx, cy, r, colour in discs:
        cv2.circle(image, (cx, cy), r, colour, -1)
    return image


@pytest.fixture
def disc_yolo(tmp_path):
    """A YOLO dataset (images/, labels/, classes.txt, val.txt) of the two disc scenes."""
    root = tmp_path / "discs"
    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    for name, discs in SCENES.items():
        cv2.imwrite(str(root / "images" / f"{name}.png"), disc_image(discs))
        lines = [f"0 {cx / W:.6f} {cy / H:.6f} {(2 * r + 1) / W:.6f} {(2 * r + 1) / H:.6f}"
                 for cx, cy, r, _ in discs]
        (root / "labels" / f"{name}.txt").write_text("\n".join(lines) + "\n")
    (root / "classes.txt").write_text("apple\n")
    (root / "val.txt").write_text("images/b.png\n")
    return root


def labelme_folder(tmp_path):
    folder = tmp_path / "lm"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), disc_image(SCENES["a"]))
    doc = {"version": "5.4.1", "imagePath": "a.png", "imageWidth": W, "imageHeight": H,
           "shapes": [{"label": "apple", "shape_type": "polygon",
                       "points": [[54, 74], [127, 74], [127, 147], [54, 147]]},
                      {"label": "calyx", "shape_type": "rectangle",
                       "points": [[200, 70], [261, 131]]}]}
    (folder / "a.json").write_text(json.dumps(doc))
    (folder / "broken.json").write_text(json.dumps({**doc, "shapes": {"oops": 1}}))
    return folder


def test_convert_labelme_to_coco_to_yolo(tmp_path, capsys):
    rc = main(["data", "convert", "--from", "labelme", "--to", "coco",
               "--input", str(labelme_folder(tmp_path)), "--output", str(tmp_path / "c.json")])
    captured = capsys.readouterr()
    assert rc == 0
    assert "converted 1 images (2 objects" in captured.out and "1 skipped" in captured.out
    assert "skipped" in captured.err and "expected 'shapes' to be a list in" in captured.err
    coco = json.loads((tmp_path / "c.json").read_text())
    assert [c["name"] for c in coco["categories"]] == ["apple", "calyx"]
    assert coco["annotations"][0]["bbox"] == [54, 74, 73, 73]
    assert coco["annotations"][0]["segmentation"] == [[54, 74, 127, 74, 127, 147, 54, 147]]
    assert read_coco(tmp_path / "c.json").n_annotations == 2

    rc = main(["data", "convert", "--from", "coco", "--to", "yolo",
               "--input", str(tmp_path / "c.json"), "--output", str(tmp_path / "y")])
    assert rc == 0
    back = read_yolo(tmp_path / "y")
    assert back.class_names == ("apple", "calyx")
    poly, rect = back.images[0].annotations
    assert poly.polygon is not None and rect.polygon is None
    np.testing.assert_allclose(rect.box_xyxy, (200, 70, 261, 131), atol=1e-3)


def test_convert_bad_input_is_one_line_error(tmp_path, capsys):
    rc = main(["data", "convert", "--from", "voc", "--to", "coco", "--input",
               str(tmp_path / "nothing"), "--output", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("fruitloc: error: expected")


def test_convert_all_bad_exits_1(tmp_path, capsys):
    (tmp_path / "x.json").write_text("[]")
    rc = main(["data", "convert", "--from", "labelme", "--to", "coco", "--input",
               str(tmp_path / "x.json"), "--output", str(tmp_path / "o")])
    assert rc == 1 and "no readable labelme annotations" in capsys.readouterr().err


def test_show_draws_labels(tmp_path, disc_yolo, capsys):
    rc = main(["data", "show", "--format", "yolo", "--input", str(disc_yolo), "--out",
               str(tmp_path / "show"), "--limit", "1"])
    assert rc == 0 and "drew 1 of 1 images" in capsys.readouterr().out
    (png,) = (tmp_path / "show").iterdir()
    assert png.name == "a.png"
    drawn = cv2.imread(str(png))
    assert drawn.shape == (H, W, 3)
    assert not np.array_equal(drawn, disc_image(SCENES["a"]))  # boxes and names drawn


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # pycocotools' decode vs numpy 2
def test_segment_one_image_writes_coco_rle(tmp_path, capsys):
    image = tmp_path / "apples.png"
    cv2.imwrite(str(image), disc_image(SCENES["a"]))
    assert main(["segment", "--image", str(image), "--out", str(tmp_path / "seg")]) == 0
    assert "2 instances" in capsys.readouterr().out
    doc = json.loads((tmp_path / "seg" / "apples.json").read_text())
    assert doc["schema_version"] == SEGMENT_SCHEMA_VERSION and doc["size_wh"] == [W, H]
    assert doc["image"] == str(image) and len(doc["instances"]) == 2
    for inst in doc["instances"]:
        assert set(inst) == {"label", "score", "box_xyxy", "mask_rle"}
        assert inst["label"] == "apple" and 0 <= inst["score"] <= 1
        rle = inst["mask_rle"]
        assert rle["size"] == [H, W] and isinstance(rle["counts"], str)
        mask = mask_api.decode({"size": rle["size"], "counts": rle["counts"].encode()})
        rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
        assert inst["box_xyxy"] == [cols[0], rows[0], cols[-1] + 1, rows[-1] + 1]
    boxes = sorted(tuple(i["box_xyxy"]) for i in doc["instances"])
    for box, (cx, cy, r, _) in zip(boxes, SCENES["a"]):  # a disc spans cx - r .. cx + r + 1
        np.testing.assert_allclose(box, (cx - r, cy - r, cx + r + 1, cy + r + 1), atol=3)
    assert len(instances_from_segment_json(doc)) == 2


def test_segment_annotate_draws_the_instances(tmp_path, capsys):
    folder = tmp_path / "imgs"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), disc_image(SCENES["a"]))
    assert main(["segment", "--image", str(folder), "--out", str(tmp_path / "seg"),
                 "--annotate"]) == 0
    assert sorted(p.name for p in (tmp_path / "seg").iterdir()) == ["a.json", "a.png",
                                                                     "summary.json"]
    drawn = cv2.imread(str(tmp_path / "seg" / "a.png"))
    assert drawn.shape == (H, W, 3) and not np.array_equal(drawn, disc_image(SCENES["a"]))


def test_segment_json_of_no_instances_round_trips():
    doc = segment_result_to_json(Instances.empty((H, W)), image="x.png", segmenter="color")
    assert doc["instances"] == [] and doc["size_wh"] == [W, H]
    back = instances_from_segment_json(json.loads(json.dumps(doc)))
    assert len(back) == 0 and back.image_hw == (H, W)
    with pytest.raises(InputError, match="expected a segment JSON document"):
        instances_from_segment_json({"size_wh": [W, H]})


def test_segment_folder_skips_bad_image(tmp_path, capsys):
    folder = tmp_path / "imgs"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), disc_image(SCENES["a"]))
    (folder / "bad.jpg").write_bytes(b"\xff\xd8 not a jpeg")
    rc = main(["segment", "--image", str(folder), "--out", str(tmp_path / "seg")])
    captured = capsys.readouterr()
    assert rc == 0 and "segmented 1 of 2 images, 2 instances, 1 failed" in captured.out
    assert "skipped" in captured.err and "bad.jpg" in captured.err
    summary = json.loads((tmp_path / "seg" / "summary.json").read_text())
    assert summary["failed"] == 1 and summary["segmented"] == 1
    assert sorted(p.name for p in (tmp_path / "seg").iterdir()) == ["a.json", "summary.json"]


def test_eval_detect_known_answer(tmp_path, disc_yolo, capsys):
    rc = main(["eval", "detect", "--data", str(disc_yolo), "--format", "yolo",
               "--report", str(tmp_path / "rep"), "--segmenter", "color"])
    assert rc == 0
    for suffix in (".json", ".md", ".png"):
        assert (tmp_path / f"rep{suffix}").is_file()
    report = json.loads((tmp_path / "rep.json").read_text())
    assert report["n_images"] == 2 and report["n_truth"] == 4 and report["n_predicted"] == 3
    assert (report["tp"], report["fp"], report["fn"]) == (3, 0, 1)
    assert report["precision"] == 1 and report["recall"] == 0.75
    assert report["f1"] == pytest.approx(6 / 7, abs=1e-4)
    assert report["box"]["ap50"] == pytest.approx(0.75, abs=0.01)  # 76 of 101 recall points
    assert report["mean_iou"] > 0.85 and report["mask"] is None
    assert report["ms_per_image"]["n"] == 2 and report["ms_per_image"]["median"] > 0
    assert report["config"]["segmenter"] == "color" and report["config"]["format"] == "yolo"
    assert "AP50" in capsys.readouterr().out


def test_eval_detect_split_and_masks(tmp_path, disc_yolo):
    rc = main(["eval", "detect", "--data", str(disc_yolo), "--format", "yolo", "--split",
               "val.txt", "--report", str(tmp_path / "rep.json")])
    assert rc == 0
    report = json.loads((tmp_path / "rep.json").read_text())
    assert report["n_images"] == 1 and report["config"]["split"].endswith("val.txt")
    # polygons in the truth (squares around the discs): mask AP and mask IoU too
    folder = tmp_path / "squares"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), disc_image(SCENES["a"]))
    squares = [[[cx - r, cy - r], [cx + r + 1, cy - r], [cx + r + 1, cy + r + 1],
                [cx - r, cy + r + 1]] for cx, cy, r, _ in SCENES["a"]]
    (folder / "a.json").write_text(json.dumps({
        "imagePath": "a.png", "imageWidth": W, "imageHeight": H,
        "shapes": [{"label": "apple", "shape_type": "polygon", "points": sq} for sq in squares]}))
    rc = main(["eval", "detect", "--data", str(folder), "--format", "labelme",
               "--report", str(tmp_path / "m")])
    report = json.loads((tmp_path / "m.json").read_text())
    assert rc == 0 and report["config"]["masks"] is True
    assert report["box"]["ap50"] == pytest.approx(1.0) and report["tp"] == 2
    # a disc in its square: mask IoU about pi / 4, less what the segmenter's opening takes
    assert 0.6 < report["mean_mask_iou"] < np.pi / 4 + 0.02
    assert report["mask"]["ap50"] == pytest.approx(1.0)
    assert report["mask"]["ap"] < report["box"]["ap"]


def test_eval_detect_bad_data(tmp_path, capsys):
    rc = main(["eval", "detect", "--data", str(tmp_path / "none"), "--format", "voc"])
    assert rc == 2 and "no file at" in capsys.readouterr().err


def test_eval_detect_ap_conf(tmp_path, disc_yolo, capsys):
    from fruitloc.cli._common import AP_NMS_IOU, threshold_params

    # the colour rules have no score threshold to lower
    for option in ("--ap-conf", "--conf"):
        rc = main(["eval", "detect", "--data", str(disc_yolo), "--format", "yolo", option,
                   "0.001", "--report", str(tmp_path / "rep"), "--segmenter", "color"])
        assert rc == 2 and "learned segmenter" in capsys.readouterr().err
    rc = main(["segment", "--image", str(disc_yolo), "--out", str(tmp_path / "s"), "--conf", "0.1",
               "--segmenter", "color"])
    assert rc == 2 and "learned segmenter" in capsys.readouterr().err
    rc = main(["segment", "--image", str(disc_yolo), "--out", str(tmp_path / "s"),
               "--input-scale", "0.5", "--segmenter", "color"])
    assert rc == 2 and "runs a YOLO model" in capsys.readouterr().err
    rc = main(["segment", "--image", str(disc_yolo), "--out", str(tmp_path / "s"),
               "--augment", "--segmenter", "color"])
    assert rc == 2 and "augment with a segmenter that runs a YOLO model" in capsys.readouterr().err
    if importlib.util.find_spec("onnxruntime"):  # a YOLO model takes it
        rc = main(["eval", "detect", "--data", str(disc_yolo), "--format", "yolo",
                   "--input-scale", "0.5", "--report", str(tmp_path / "rep"),
                   "--segmenter", "yolo"])
        assert rc == 0 and (tmp_path / "rep.json").is_file()
        rc = main(["eval", "detect", "--data", str(disc_yolo), "--format", "yolo",
                   "--no-augment", "--report", str(tmp_path / "one"), "--segmenter", "yolo"])
        assert rc == 0 and (tmp_path / "one.json").is_file()
    # each learned backend's own name for its threshold, the calyx stage's too, and the YOLO
    # models' NMS IoU as Ultralytics validates (--ap-conf) or their own (--conf)
    assert threshold_params("yolo:m.onnx", 0.001, AP_NMS_IOU) == {
        "conf": 0.001, "iou": 0.7, "calyx_conf": 0.001}
    assert threshold_params("yolo", 0.4) == {"conf": 0.4, "calyx_conf": 0.4}
    assert threshold_params("boxes+color", 0.01, 0.7) == {"detector_params": {"conf": 0.01,
                                                                              "iou": 0.7}}
    assert threshold_params("yolo+refine", 0.3) == {"detector_params": {"conf": 0.3}}
    assert threshold_params("maskrcnn:w.pth", 0.01) == {"score_threshold": 0.01}
    assert threshold_params("color", None) == {}
    with pytest.raises(InputError, match=r"--conf in \[0, 1\)"):
        threshold_params("yolo", 1.5)
