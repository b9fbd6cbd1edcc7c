"""Instances: validation on construction, boxes from masks, selection, empty input."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.types import Instances, boxes_from_masks


def test_boxes_from_masks_are_pixel_edges():
    m = np.zeros((2, 6, 8), bool)
    m[0, 1:4, 2:5] = True
    assert boxes_from_masks(m).tolist() == [[2, 1, 5, 4], [0, 0, 0, 0]]


def test_from_masks_drops_empty_masks_and_handles_none():
    m = np.zeros((2, 6, 8), bool)
    m[1, 2, 3] = True
    inst = Instances.from_masks(m, scores=np.array([0.1, 0.9]))
    assert len(inst) == 1 and inst.scores.tolist() == [0.9] and inst.image_hw == (6, 8)
    assert len(Instances.from_masks(np.zeros((0, 6, 8), bool))) == 0


def test_empty_and_select():
    empty = Instances.empty((4, 5))
    assert len(empty) == 0 and empty.boxes_xyxy.shape == (0, 4) and empty.image_hw == (4, 5)
    m = np.zeros((3, 4, 5), bool)
    m[:, 1, 1] = True
    inst = Instances.from_masks(m, labels=np.array([0, 1, 0]))
    assert len(inst.of_label("apple")) == 2 and len(inst.of_label("calyx")) == 1
    assert len(inst.select([2])) == 1


@pytest.mark.parametrize("kwargs, needle", [
    ({"boxes_xyxy": [[0, 0, 9, 2]]}, "boxes with"),
    ({"scores": [0.5, 0.5]}, "1 scores"),
    ({"labels": [5]}, "labels in"),
    ({"masks": np.zeros((1, 4, 5), np.uint8)}, "bool masks"),
])
def test_validation(kwargs, needle):
    args = {"boxes_xyxy": [[0, 0, 2, 2]], "masks": np.ones((1, 4, 5), bool), "scores": [1.0],
            "labels": [0]}
    args.update(kwargs)
    with pytest.raises(InputError, match=needle):
        Instances(**args)
