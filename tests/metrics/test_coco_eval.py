"""DetectionEval: known answers for COCO AP, P/R/F1 and IoU; empty input; bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fruitloc.datasets import Annotation, LabelledImage
from fruitloc.errors import InputError
from fruitloc.evaluation import markdown_detection, write_detection_report
from fruitloc.metrics import DetectionEval
from fruitloc.types import Instances

H, W = 40, 60
BOXES = [(5.0, 5.0, 20.0, 25.0), (30.0, 10.0, 50.0, 30.0)]


def truth(boxes=BOXES, label="apple") -> LabelledImage:
    return LabelledImage(Path("x.png"), (W, H), tuple(Annotation(label, b) for b in boxes))


def predicted(boxes, scores=None, labels=None) -> Instances:
    masks = np.zeros((len(boxes), H, W), bool)
    for m, (x1, y1, x2, y2) in zip(masks, boxes):
        m[int(y1):int(y2), int(x1):int(x2)] = True
    return Instances.from_masks(masks, scores, labels)


def test_perfect_predictions():
    ev = DetectionEval(("apple",))
    ev.update(predicted(BOXES), truth(), time_ms=3.0)
    r = ev.compute()
    assert r["box"]["ap"] == pytest.approx(1.0) and r["box"]["ap50"] == pytest.approx(1.0)
    assert (r["precision"], r["recall"], r["f1"], r["mean_iou"]) == (1, 1, 1, 1)
    assert r["ms_per_image"] == {"n": 1, "median": 3.0, "mean": 3.0}
    assert len(r["pr_curve"]["recall"]) == 101 and r["pr_curve"]["box_iou50"][-1] == 1


def test_one_miss_one_false_positive():
    ev = DetectionEval(("apple",))
    # the first truth found; a false positive with a higher score than the true positive
    ev.update(predicted([BOXES[0], (40.0, 32.0, 55.0, 39.0)], scores=[0.5, 0.9]), truth())
    r = ev.compute()
    assert (r["tp"], r["fp"], r["fn"]) == (1, 1, 1)
    assert r["precision"] == 0.5 and r["recall"] == 0.5
    # recall 0.5 reached at precision 0.5: AP50 = 0.5 * 51 / 101
    assert r["box"]["ap50"] == pytest.approx(0.5 * 51 / 101, abs=1e-3)


def test_shifted_box_iou_and_ap75():
    ev = DetectionEval(("apple",))
    x1, y1, x2, y2 = BOXES[1]
    ev.update(predicted([(x1 + 4, y1, x2 + 4, y2)]), truth([BOXES[1]]))  # IoU 16*20/(24*20)
    r = ev.compute()
    assert r["mean_iou"] == pytest.approx(16 / 24, abs=1e-4)
    assert r["box"]["ap50"] == pytest.approx(1.0) and r["box"]["ap75"] == 0


def test_labels_the_dataset_lacks_are_ignored():
    ev = DetectionEval(("apple",))
    ev.update(predicted(BOXES, labels=[0, 1]), truth())  # label 1 is "calyx"
    r = ev.compute()
    assert r["n_predicted"] == 1 and r["n_predicted_other_label"] == 1 and r["tp"] == 1


def test_empty_inputs():
    ev = DetectionEval(("apple",))
    ev.update(Instances.empty((H, W)), truth())
    r = ev.compute()
    assert r["box"]["ap"] == 0 and r["recall"] == 0 and r["mean_iou"] is None
    ev.reset()
    ev.update(Instances.empty((H, W)), truth(()))
    r = ev.compute()
    assert r["box"] is None and r["n_images"] == 1 and r["n_truth"] == 0
    assert "n/a" in markdown_detection(r)


def test_bad_input():
    with pytest.raises(InputError, match="at least one class name"):
        DetectionEval(())
    with pytest.raises(InputError, match="predictions of the image size"):
        DetectionEval(("apple",)).update(Instances.empty((10, 10)), truth())


def test_write_report(tmp_path):
    ev = DetectionEval(("apple",))
    ev.update(predicted(BOXES), truth(), time_ms=1.0)
    paths = write_detection_report(ev.compute(), tmp_path / "r.json")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "r.md", "r.png"]
    assert paths["png"].stat().st_size > 1000
