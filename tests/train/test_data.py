"""Tests of fruitloc.train._data: the YOLO-seg dataset builder (no torch needed)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

import fruitloc.train._data as data_mod
from fruitloc.errors import InputError
from fruitloc.train import (YoloSegDataConfig, build_yolo_seg_dataset, polygon_line,
                            polygon_onto_box, simplified_polygon)

TILE = 96


def _tile(path: Path, discs: list[tuple[int, int, int]]) -> list[str]:
    """Green tile with red discs (cx, cy, r); writes it, returns its YOLO box lines."""
    rng = np.random.default_rng(len(discs))
    img = np.clip(np.array([40, 110, 50]) + rng.normal(0, 10, (TILE, TILE, 3)), 0, 255)
    img = img.astype(np.uint8)
    lines = []
    for cx, cy, r in discs:
        cv2.circle(img, (cx, cy), r, (35, 35, 190), -1)
        lines.append(f"0 {cx / TILE:.6f} {cy / TILE:.6f} {(2 * r + 1) / TILE:.6f} "
                     f"{(2 * r + 1) / TILE:.6f}")
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)
    return lines


@pytest.fixture
def real_root(tmp_path) -> Path:
    """Two train tiles (two apples; none) and one val tile, applebbch81 layout."""
    root = tmp_path / "real"
    for name, discs in (("p1_0", [(30, 30, 12), (66, 60, 14)]), ("p1_1", []),
                        ("p2_0", [(48, 48, 16)])):
        lines = _tile(root / "images" / f"{name}.jpg", discs)
        (root / "labels").mkdir(exist_ok=True)
        (root / "labels" / f"{name}.txt").write_text("".join(f"{ln}\n" for ln in lines))
    (root / "train.txt").write_text("images/p1_0.jpg\nimages/p1_1.jpg\n")
    (root / "val.txt").write_text("images/p2_0.jpg\n")
    return root


def _fake_synthetic(seed, tile_px, lighting, **_):
    img = np.full((tile_px, tile_px, 3), (40, 110, 50), np.uint8)
    apple = np.zeros((tile_px, tile_px), np.uint8)
    cv2.circle(apple, (40, 40), 15, 1, -1)
    calyx = np.zeros_like(apple)
    cv2.circle(calyx, (40, 40), 5, 1, -1)
    return img, [apple > 0], [calyx > 0]


def _labels(folder: Path) -> dict[str, list[list[float]]]:
    return {p.stem: [[float(v) for v in ln.split()] for ln in p.read_text().splitlines()]
            for p in sorted(folder.glob("*.txt"))}


def _check_line(values: list[float]) -> None:
    cls, coords = values[0], values[1:]
    assert cls in (0.0, 1.0)
    assert len(coords) >= 6 and len(coords) % 2 == 0
    assert all(0.0 <= v <= 1.0 for v in coords)


def test_builder_writes_polygons_and_data_yaml(tmp_path, real_root, monkeypatch):
    monkeypatch.setattr(data_mod, "synthetic_view", _fake_synthetic)
    config = YoloSegDataConfig(real_root=str(real_root), synthetic_count=1, tile_px=TILE)
    data_yaml = build_yolo_seg_dataset(tmp_path / "ds", config, progress=False)
    doc = yaml.safe_load(data_yaml.read_text())
    assert doc["names"] == {0: "apple", 1: "calyx"}
    assert Path(doc["path"]).is_absolute() and Path(doc["path"]) == (tmp_path / "ds").absolute()
    assert (doc["train"], doc["val"]) == ("images/train", "images/val")
    ds = Path(doc["path"])
    train = _labels(ds / "labels" / "train")
    val = _labels(ds / "labels" / "val")
    assert set(train) == {"real_p1_0", "real_p1_1", "synth_00000"}
    assert set(val) == {"real_p2_0"}                    # val.txt only in val
    assert sorted(p.stem for p in (ds / "images" / "train").iterdir()) == sorted(train)
    assert len(train["real_p1_0"]) == 2 and train["real_p1_1"] == []
    assert [v[0] for v in train["real_p1_0"]] == [0.0, 0.0]          # real: apple only
    assert sorted(v[0] for v in train["synth_00000"]) == [0.0, 1.0]  # synthetic: apple + calyx
    for lines in (*train.values(), *val.values()):
        for values in lines:
            _check_line(values)
    # The real apple's polygon hugs the disc: its centroid is the disc's centre.
    xy = np.array(train["real_p1_0"][0][1:]).reshape(-1, 2) * TILE
    assert np.allclose(xy.mean(axis=0), (30, 30), atol=1.5)
    # Ultralytics takes each training box from the polygon's extent: the labelled box, exactly.
    label = np.loadtxt(real_root / "labels" / "p1_0.txt", ndmin=2)[0, 1:] * TILE
    box = np.r_[label[:2] - label[2:] / 2, label[:2] + label[2:] / 2]
    assert np.allclose(np.r_[xy.min(axis=0), xy.max(axis=0)], box, atol=1e-3)


def test_builder_reuses_a_matching_build_and_replaces_another(tmp_path, real_root, monkeypatch):
    monkeypatch.setattr(data_mod, "synthetic_view", _fake_synthetic)
    config = YoloSegDataConfig(real_root=str(real_root), tile_px=TILE)
    path = build_yolo_seg_dataset(tmp_path / "ds", config, progress=False)
    marker = path.parent / "labels" / "train" / "real_p1_0.txt"
    marker.write_text("")
    build_yolo_seg_dataset(tmp_path / "ds", config, progress=False)
    assert marker.read_text() == ""                     # reused as it was
    build_yolo_seg_dataset(tmp_path / "ds", YoloSegDataConfig(
        real_root=str(real_root), tile_px=TILE, real_train_limit=1), progress=False)
    assert marker.read_text() != ""                     # rebuilt
    assert not (path.parent / "labels" / "train" / "real_p1_1.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "real"]   # no temporaries


def test_real_train_repeats_link_a_roots_tiles_again(tmp_path, real_root):
    config = YoloSegDataConfig(real_root=str(real_root), tile_px=TILE, real_train_repeats=[3])
    ds = build_yolo_seg_dataset(tmp_path / "ds", config, progress=False).parent
    train = _labels(ds / "labels" / "train")
    assert set(train) == {f"{p}_{s}" for p in ("real", "dup1", "dup2") for s in ("p1_0", "p1_1")}
    assert train["dup2_p1_0"] == train["real_p1_0"] and len(train["real_p1_0"]) == 2
    assert sorted(p.stem for p in (ds / "images" / "train").iterdir()) == sorted(train)
    assert set(_labels(ds / "labels" / "val")) == {"real_p2_0"}   # val tiles once
    with pytest.raises(InputError, match="one count per real root"):
        YoloSegDataConfig(real_root=str(real_root), real_train_repeats=[1, 2])
    with pytest.raises(InputError, match="integers >= 1"):
        YoloSegDataConfig(real_root=str(real_root), real_train_repeats=[0])


def test_a_build_from_before_an_option_existed_is_reused(tmp_path, real_root):
    config = YoloSegDataConfig(real_root=str(real_root), tile_px=TILE)
    path = build_yolo_seg_dataset(tmp_path / "ds", config, progress=False)
    build_file = path.parent / data_mod.BUILD_FILE
    record = json.loads(build_file.read_text())
    del record["config"]["real_train_repeats"]
    build_file.write_text(json.dumps(record))
    marker = path.parent / "labels" / "train" / "real_p1_0.txt"
    marker.write_text("")
    build_yolo_seg_dataset(tmp_path / "ds", config, progress=False)
    assert marker.read_text() == ""                     # reused, not rebuilt


def test_synthetic_only_validates_on_train(tmp_path, monkeypatch):
    monkeypatch.setattr(data_mod, "synthetic_view", _fake_synthetic)
    path = build_yolo_seg_dataset(tmp_path / "ds", YoloSegDataConfig(synthetic_count=2,
                                                                     tile_px=TILE), progress=False)
    assert sorted(p.name for p in (path.parent / "images" / "val").iterdir()) == [
        "synth_00000.jpg", "synth_00001.jpg"]


def test_real_synthetic_view_has_calyx_masks():
    image, apples, calyxes = data_mod.synthetic_view(3, 64, "day", n_apples=2)
    assert image.shape == (64, 64, 3) and len(apples) == len(calyxes) == 2
    for apple, calyx in zip(apples, calyxes):
        assert not (calyx & ~apple).any()


def test_synthetic_crops_centre_an_apple_and_label_calyxes_only(tmp_path):
    crops = data_mod.synthetic_crops(5, 320, 64, "day", n_apples=4, occluders=False,
                                     distance_range_m=(0.5, 0.7))
    assert crops and all(c.shape == (64, 64, 3) for c, _ in crops)
    assert any(len(calyxes) for _, calyxes in crops)
    path = build_yolo_seg_dataset(tmp_path / "ds", YoloSegDataConfig(
        synthetic_count=1, tile_px=320, crop_px=64,
        sampling_options={"n_apples": 4, "occluders": False, "distance_range_m": [0.5, 0.7]}),
        progress=False)
    names = sorted(p.stem for p in (path.parent / "images" / "train").iterdir())
    assert names == [f"synth_00000_{i:02d}" for i in range(len(crops))]
    classes = {line.split()[0] for n in names
               for line in (path.parent / "labels" / "train" / f"{n}.txt").read_text().splitlines()}
    assert classes == {"1"}                                   # calyx only
    # the floors: no apple, and no calyx, has 10**6 pixels
    assert not data_mod.synthetic_crops(5, 320, 64, "day", 10**6, n_apples=4)
    n_labels = lambda d: sum(len(p.read_text().splitlines())  # noqa: E731
                             for p in (d / "labels" / "train").iterdir())
    high = build_yolo_seg_dataset(tmp_path / "high", YoloSegDataConfig(
        synthetic_count=1, tile_px=320, crop_px=64, crop_min_calyx_px=10**6,
        sampling_options={"n_apples": 4, "occluders": False, "distance_range_m": [0.5, 0.7]}),
        progress=False)
    assert n_labels(path.parent) > 0 and n_labels(high.parent) == 0


def test_carved_scenes_are_spread_evenly_and_render_the_rgbd_colour():
    carved = [data_mod.is_carved(k, 0.5) for k in range(6)]
    assert carved == [False, True] * 3
    assert not any(data_mod.is_carved(k, 0.0) for k in range(5))
    assert all(data_mod.is_carved(k, 1.0) for k in range(5))
    assert sum(data_mod.is_carved(k, 0.25) for k in range(100)) == 25
    from fruitloc.synth import render_rgbd, sample_rgbd_scene

    image, apples, calyxes = data_mod.synthetic_view(4, 96, "day", carved=True, n_apples=2)
    scene = sample_rgbd_scene(4, image_wh=(96, 96), lighting="day", n_apples=2)
    render = render_rgbd(scene, np.random.default_rng([4, 1]), depth_model=None)
    assert np.array_equal(image, render.color)
    assert [m.sum() for m in calyxes] == [(render.calyx_visible == i).sum() for i in (1, 2)]
    with pytest.raises(InputError, match="carved_fraction"):
        YoloSegDataConfig(synthetic_count=1, carved_fraction=1.5)


def test_polygon_helpers():
    mask = np.zeros((50, 60), bool)
    cv2.circle(mask.view(np.uint8), (30, 25), 12, 1, -1)
    poly = simplified_polygon(mask)
    # fewer vertices than the outline's 68 corners, the same area (the outline is on the edges)
    assert poly is not None and 8 <= len(poly) < 68
    assert abs(cv2.contourArea(poly.astype(np.float32)) - mask.sum()) < 0.02 * mask.sum()
    line = polygon_line(1, np.array([[0.0, 0.0], [60.0, 0.0], [30.0, 50.0]]), (60, 50))
    assert line == "1 0.000000 0.000000 1.000000 0.000000 0.500000 1.000000"
    assert simplified_polygon(np.zeros((5, 5), bool)) is None
    onto = polygon_onto_box(poly, (10.0, 5.0, 50.0, 45.0))
    assert np.allclose(np.r_[onto.min(axis=0), onto.max(axis=0)], (10, 5, 50, 45))


def test_bad_configs_raise(tmp_path, real_root):
    with pytest.raises(InputError, match="some training images"):
        build_yolo_seg_dataset(tmp_path / "ds", YoloSegDataConfig())
    (real_root / "val.txt").unlink()
    with pytest.raises(InputError, match="val.txt"):
        build_yolo_seg_dataset(tmp_path / "ds", YoloSegDataConfig(real_root=str(real_root)))
    with pytest.raises(InputError, match="synthetic_count"):
        YoloSegDataConfig(synthetic_count=-1)
    with pytest.raises(InputError, match="crop_min_calyx_px"):
        YoloSegDataConfig(synthetic_count=1, crop_px=64, crop_min_calyx_px=-1)
    with pytest.raises(InputError, match="crop_px"):
        YoloSegDataConfig(synthetic_count=1, crop_px=16)
    with pytest.raises(InputError, match="real_root None with crop_px"):
        YoloSegDataConfig(real_root=str(real_root), crop_px=128)
    assert not (tmp_path / "ds").exists()
