"""torchvision Mask R-CNN backend: random-init weights saved to a file, loaded via the registry."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.errors import InputError, ModelError
from fruitloc.segmentation import SEGMENTERS, make_segmenter
from fruitloc.types import Instances

torch = pytest.importorskip("torch", reason="torch not installed (fruitloc[train], make train-venv)")
pytest.importorskip("torchvision", reason="torchvision not installed (fruitloc[train])")

from fruitloc.segmentation._maskrcnn import (  # noqa: E402
    COCO_APPLE_ID,
    AnchorPreset,
    MaskRCNNSegmenter,
    build_maskrcnn,
)

IMAGE_HW = (96, 128)


@pytest.fixture(scope="module")
def weights_path(tmp_path_factory):
    torch.manual_seed(0)
    model = build_maskrcnn(num_classes=3, min_size=96, max_size=128)
    path = tmp_path_factory.mktemp("maskrcnn") / "random3.pth"
    torch.save(model.state_dict(), path)
    return path


@pytest.fixture(scope="module")
def image():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (*IMAGE_HW, 3), dtype=np.uint8)
    img[20:70, 30:90] = (50, 30, 190)
    return img


def check_instances(found, image_hw):
    assert isinstance(found, Instances)
    assert found.image_hw == image_hw
    assert found.label_names == ("apple", "calyx")
    assert found.masks.dtype == bool and found.boxes_xyxy.shape == (len(found), 4)
    for box, mask in zip(found.boxes_xyxy, found.masks):
        assert mask.any()
        rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
        assert cols[0] >= np.floor(box[0]) - 1 and cols[-1] < np.ceil(box[2]) + 1
        assert rows[0] >= np.floor(box[1]) - 1 and rows[-1] < np.ceil(box[3]) + 1
    assert np.all(np.diff(found.scores) <= 1e-9)


def test_registry_spec_loads_weights_and_segments(weights_path, image):
    assert "maskrcnn" in SEGMENTERS
    seg = make_segmenter("maskrcnn:" + str(weights_path), score_threshold=0.0, max_det=5)
    assert isinstance(seg, MaskRCNNSegmenter)
    assert seg.class_names == ("background", "apple", "calyx")
    found = seg(image)
    check_instances(found, IMAGE_HW)
    # random heads score about 1/3 per class: with no threshold there are detections
    assert 1 <= len(found) <= 5
    assert set(found.labels.tolist()) <= {0, 1}
    # a threshold over every random score leaves a valid empty result
    check_instances(MaskRCNNSegmenter(weights_path, score_threshold=1.0)(image), IMAGE_HW)


def test_native_input_size_by_default(weights_path, image):
    seg = MaskRCNNSegmenter(weights_path, score_threshold=0.0, max_det=1)
    seg(image)
    assert seg.model.transform.min_size == (96.0,) and seg.model.transform.max_size == 128.0
    # large images shrink to torchvision's 800 px short side
    seg._set_input_size((1600, 2000))
    assert seg.model.transform.min_size == (800.0,)
    fixed = MaskRCNNSegmenter(weights_path, min_size=64, max_size=100)
    fixed(image)
    assert fixed.model.transform.min_size == (64,) and fixed.model.transform.max_size == 100


def test_paper002_anchors_are_applied(weights_path):
    seg = MaskRCNNSegmenter(weights_path, anchors="paper002")
    generator = seg.model.rpn.anchor_generator
    assert generator.sizes == ((16,), (32,), (64,), (128,), (256,))
    assert generator.aspect_ratios == ((0.5, 1.0, 2.0),) * 5
    assert seg.anchors is AnchorPreset.PAPER002
    default = build_maskrcnn(num_classes=2).rpn.anchor_generator
    assert default.sizes == ((32,), (64,), (128,), (256,), (512,))


def test_class_names_map_to_fruitloc_labels(weights_path, image):
    seg = MaskRCNNSegmenter(weights_path, class_names=("background", "calyx", "leaf"),
                            score_threshold=0.0, max_det=20)
    found = seg(image)
    check_instances(found, IMAGE_HW)
    assert set(found.labels.tolist()) <= {1}  # "leaf" dropped, "calyx" is label 1


def test_coco_file_keeps_only_apple(tmp_path):
    torch.manual_seed(0)
    model = build_maskrcnn(num_classes=91, min_size=96, max_size=128)
    path = tmp_path / "coco.pth"
    torch.save({"model": model.state_dict(), "epoch": 3}, path)  # references checkpoint
    seg = MaskRCNNSegmenter(path)
    assert seg.class_names[COCO_APPLE_ID] == "apple"
    assert sum(name == "apple" for name in seg.class_names) == 1
    assert seg._label_of_class.tolist().count(0) == 1 and seg._label_of_class[COCO_APPLE_ID] == 0


def test_missing_or_bad_file_raises_model_error(tmp_path, weights_path):
    with pytest.raises(ModelError, match="not found"):
        make_segmenter("maskrcnn:" + str(tmp_path / "absent.pth"))
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(ModelError, match="cannot load"):
        MaskRCNNSegmenter(junk)
    with pytest.raises(ModelError, match="num_classes"):
        MaskRCNNSegmenter(weights_path, num_classes=2)


def test_bad_parameters_raise_input_error(weights_path):
    with pytest.raises(InputError, match="no_such"):
        make_segmenter("maskrcnn:" + str(weights_path), no_such=1)
    with pytest.raises(InputError, match="model_path"):
        make_segmenter("maskrcnn")
    with pytest.raises(InputError, match="anchors"):
        MaskRCNNSegmenter(weights_path, anchors="paper001")
    with pytest.raises(InputError, match="class names"):
        MaskRCNNSegmenter(weights_path, class_names=("background", "apple"))
    with pytest.raises(InputError, match="uint8"):
        MaskRCNNSegmenter(weights_path)(np.zeros((8, 8, 3), np.float32))
