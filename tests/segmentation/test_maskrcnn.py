"""torchvision Mask R-CNN backend: random-init weights saved to a file, loaded via the registry."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from fruitloc.errors import InputError, ModelError
from fruitloc.segmentation import SEGMENTERS, make_segmenter
from fruitloc.types import Instances

from fruitloc.segmentation._maskrcnn import (
    COCO_APPLE_ID,
    AnchorPreset,
    MaskRCNNSegmenter,
    build_maskrcnn,
)


def test_without_torch_raises_model_error_naming_the_extra(tmp_path, monkeypatch):
    # runs in every venv: torch made unimportable
    monkeypatch.setitem(sys.modules, "torch", None)
    monkeypatch.setitem(sys.modules, "torchvision", None)
    path = tmp_path / "weights.pth"
    path.write_bytes(b"")
    with pytest.raises(ModelError, match=r"fruitloc\[train\].*make train-venv"):
        make_segmenter("maskrcnn:" + str(path))


@pytest.fixture(scope="module")
def torch():
    pytest.importorskip("torchvision", reason="torchvision not installed (fruitloc[train], "
                        "make train-venv)")
    import torch

    return torch

IMAGE_HW = (96, 128)
# The box head's cost grows with the proposals and the mask head's (~1 GFLOP) with the
# detections: few of each keep a call well under a second on 2 shared cores.
FEW_PROPOSALS = 50


@pytest.fixture(scope="module")
def weights_path(tmp_path_factory, torch):
    torch.manual_seed(0)
    model = build_maskrcnn(num_classes=3, min_size=96, max_size=128)
    path = tmp_path_factory.mktemp("maskrcnn") / "random3.pth"
    torch.save(model.state_dict(), path)
    return path


@pytest.fixture(scope="module")
def seg(weights_path):
    """Paper 002 anchors, no score threshold (random heads score about 1/3 a class)."""
    return make_segmenter("maskrcnn:" + str(weights_path), anchors="paper002",
                          score_threshold=0.0, max_det=3, max_proposals=FEW_PROPOSALS)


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


def test_registry_spec_loads_weights_and_segments(seg, image):
    assert "maskrcnn" in SEGMENTERS
    assert isinstance(seg, MaskRCNNSegmenter)
    assert seg.class_names == ("background", "apple", "calyx")
    found = seg(image)
    check_instances(found, IMAGE_HW)
    assert 1 <= len(found) <= 3  # no threshold: detections, at most max_det
    assert set(found.labels.tolist()) <= {0, 1}
    # run at the image's own size (no upscaling to torchvision's 800 px)
    assert seg.model.transform.min_size == (96.0,) and seg.model.transform.max_size == 128.0
    assert not any(p.is_meta for p in seg.model.parameters())


def test_large_images_shrink_to_torchvision_sizes(seg):
    try:
        seg._set_input_size((1600, 2000))  # short side 800
        assert seg.model.transform.min_size == (800.0,)
        assert seg.model.transform.max_size == 1000.0
        seg._set_input_size((500, 2666))  # long side 1333
        assert seg.model.transform.max_size == 1333.0
    finally:
        seg._set_input_size(IMAGE_HW)


def test_input_scale_resizes_every_image_by_its_fraction(weights_path, image):
    scaled = MaskRCNNSegmenter(weights_path, score_threshold=0.0, max_det=2,
                               max_proposals=FEW_PROPOSALS, min_size=64, input_scale=0.5)
    found = scaled(image)
    check_instances(found, IMAGE_HW)  # masks at full resolution although run at half size
    assert scaled.model.transform.min_size == (48.0,) and scaled.model.transform.max_size == 64.0
    scaled._set_input_size((960, 1280))  # min_size is unused where a scale is given
    assert scaled.model.transform.min_size == (480.0,)
    assert scaled.model.transform.max_size == 640.0
    for bad in (0, 5, "half"):
        with pytest.raises(InputError, match="input_scale"):
            MaskRCNNSegmenter(weights_path, input_scale=bad)


def test_paper002_anchors_are_applied(seg):
    generator = seg.model.rpn.anchor_generator
    assert generator.sizes == ((16,), (32,), (64,), (128,), (256,))
    assert generator.aspect_ratios == ((0.5, 1.0, 2.0),) * 5
    assert seg.anchors is AnchorPreset.PAPER002
    assert generator.num_anchors_per_location() == [3] * 5  # same RPN head as the default


def test_default_anchors_fixed_size_and_class_names(weights_path, image):
    other = MaskRCNNSegmenter(weights_path, class_names=("background", "calyx", "leaf"),
                              score_threshold=0.0, max_det=4, max_proposals=FEW_PROPOSALS,
                              min_size=64, max_size=100)
    assert other.model.rpn.anchor_generator.sizes == AnchorPreset.DEFAULT.sizes
    assert AnchorPreset.DEFAULT.sizes == ((32,), (64,), (128,), (256,), (512,))
    found = other(image)
    check_instances(found, IMAGE_HW)  # masks at full resolution although run at 64 px
    assert set(found.labels.tolist()) <= {1}  # "leaf" dropped, "calyx" is label 1
    assert other.model.transform.min_size == (64,) and other.model.transform.max_size == 100
    other.model.roi_heads.score_thresh = 1.0  # above every score: a valid empty result
    empty = other(image[:32, :32])
    check_instances(empty, (32, 32))
    assert len(empty) == 0


def test_coco_file_keeps_only_apple(tmp_path, weights_path, torch):
    # a 91-class file made from the 3-class one (predictors widened), in a references checkpoint
    state = torch.load(weights_path, weights_only=True)
    for key, per_class in (("roi_heads.box_predictor.cls_score", 1),
                           ("roi_heads.box_predictor.bbox_pred", 4),
                           ("roi_heads.mask_predictor.mask_fcn_logits", 1)):
        for part in ("weight", "bias"):
            t = state[f"{key}.{part}"]
            state[f"{key}.{part}"] = t[:per_class].repeat(91, *[1] * (t.ndim - 1))
    path = tmp_path / "coco.pth"
    torch.save({"model": state, "epoch": 3}, path)
    coco = MaskRCNNSegmenter(path, max_proposals=FEW_PROPOSALS)
    assert coco.class_names[COCO_APPLE_ID] == "apple"
    assert sum(name == "apple" for name in coco.class_names) == 1
    assert coco._label_of_class.tolist().count(0) == 1 and coco._label_of_class[COCO_APPLE_ID] == 0
    assert (coco._label_of_class >= 0).sum() == 1


def test_missing_or_bad_file_raises_model_error(tmp_path, weights_path, torch):
    with pytest.raises(ModelError, match="not found"):
        make_segmenter("maskrcnn:" + str(tmp_path / "absent.pth"))
    with pytest.raises(ModelError, match="a directory"):
        MaskRCNNSegmenter(tmp_path)
    (tmp_path / "empty.pth").write_bytes(b"")
    with pytest.raises(ModelError, match="empty file"):
        MaskRCNNSegmenter(tmp_path / "empty.pth")
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(ModelError, match="cannot load"):
        MaskRCNNSegmenter(junk)
    torch.save({"weights": [1, 2]}, tmp_path / "other.pth")
    with pytest.raises(ModelError, match="state_dict"):
        MaskRCNNSegmenter(tmp_path / "other.pth")
    with pytest.raises(ModelError, match="num_classes"):
        MaskRCNNSegmenter(weights_path, num_classes=2)


def test_bad_parameters_raise_input_error(weights_path, seg):
    with pytest.raises(InputError, match="no_such"):
        make_segmenter("maskrcnn:" + str(weights_path), no_such=1)
    with pytest.raises(InputError, match="model_path"):
        make_segmenter("maskrcnn")
    with pytest.raises(InputError, match="anchors"):
        MaskRCNNSegmenter(weights_path, anchors="paper001")
    with pytest.raises(InputError, match="class names"):
        MaskRCNNSegmenter(weights_path, class_names=("background", "apple"))
    with pytest.raises(InputError, match="score_threshold"):
        MaskRCNNSegmenter(weights_path, score_threshold=1.5)
    with pytest.raises(InputError, match="uint8"):
        seg(np.zeros((8, 8, 3), np.float32))


def test_resnet_densenet_backbone_shapes(torch):
    """Paper 002's backbone: a dense block after every ResNet-50 stage (3 layers, growth 4),
    the FPN's levels at strides 4-64 with 256 channels, and an untrained block the identity."""
    from fruitloc.segmentation._maskrcnn import (DENSE_GROWTH, DENSE_LAYERS,
                                                 RESNET50_STAGE_CHANNELS, _dense_unit,
                                                 _resnet_densenet_fpn)

    unit = _dense_unit(torch, 64).eval()
    assert [layer[2].in_channels for layer in unit.layers] == [64 + i * DENSE_GROWTH
                                                               for i in range(DENSE_LAYERS)]
    assert all(layer[2].out_channels == DENSE_GROWTH == 4 for layer in unit.layers)
    assert unit.transition.in_channels == 64 + 3 * 4 and unit.transition.out_channels == 64
    x = torch.randn(1, 64, 9, 11)
    with torch.no_grad():
        assert torch.equal(unit(x), x)                       # zero-initialised transition
        torch.nn.init.normal_(unit.transition.weight)
        assert not torch.equal(unit(x), x)
    backbone = _resnet_densenet_fpn(torch).eval()
    with torch.no_grad():
        levels = backbone(torch.zeros(1, 3, 512, 512))
    assert list(levels) == ["0", "1", "2", "3", "pool"]
    assert [tuple(v.shape[1:]) for v in levels.values()] == [
        (256, 512 // s, 512 // s) for s in (4, 8, 16, 32, 64)]
    units = [getattr(backbone.body, f"dense{k}") for k in range(1, 5)]
    assert [u.transition.out_channels for u in units] == list(RESNET50_STAGE_CHANNELS)


def test_resnet_densenet_takes_resnet_weights_by_name(torch):
    """The stages keep ResNet's names, so a torchvision Mask R-CNN's (or COCO file's) backbone
    tensors reach them (what ``train: init_weights:`` copies by name and shape)."""
    plain = build_maskrcnn(num_classes=2).state_dict()
    own = build_maskrcnn(num_classes=2, backbone="resnet-densenet").state_dict()
    stages = [k for k in plain if k.startswith("backbone.body.layer")]
    assert len(stages) > 300
    assert all(k in own and own[k].shape == plain[k].shape for k in stages)


def test_resnet_densenet_round_trips_through_a_file(tmp_path, torch, image):
    """A single-class (paper 002) ResNet-DenseNet file loads with its backbone from the file;
    read as the other backbone it is refused by name."""
    torch.manual_seed(0)
    model = build_maskrcnn(num_classes=2, backbone="resnet-densenet", min_size=96, max_size=128)
    path = tmp_path / "rd.pth"
    torch.save({"model": model.state_dict(), "backbone": "resnet-densenet",
                "class_names": ["background", "apple"]}, path)
    seg = make_segmenter("maskrcnn:" + str(path), score_threshold=0.0, max_det=2,
                         max_proposals=FEW_PROPOSALS)
    assert seg.backbone.value == "resnet-densenet" and "resnet-densenet" in repr(seg)
    found = seg(image)
    check_instances(found, IMAGE_HW)
    assert set(found.labels.tolist()) <= {0}                 # apples only
    with pytest.raises(ModelError, match="resnet50-fpn Mask R-CNN"):
        MaskRCNNSegmenter(path, backbone="resnet50-fpn")
    with pytest.raises(InputError, match="backbone in"):
        build_maskrcnn(num_classes=2, backbone="vgg")
