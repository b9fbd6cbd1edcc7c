"""Property-based tests of the reading layer: random and mutated files give a valid result or
one clean :class:`~fruitloc.errors.FruitlocError`, never another exception (issue 17).

Each property is bounded (``max_examples`` 50-80, no deadline, no example database written
into the repository) so that the whole file runs in well under a minute. The readers go
through their public entry points: :func:`fruitloc._readers.read_image`,
:func:`fruitloc.camera.load_rig`, :func:`fruitloc.datasets.read_dataset` and
:func:`fruitloc.datasets.rle_decode`.
"""

from __future__ import annotations

import copy
import json
import os
import re
import shutil
import tempfile
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from fruitloc._readers import read_image  # noqa: E402
from fruitloc.camera import StereoRig, load_rig  # noqa: E402
from fruitloc.datasets import (Annotation, Dataset, LabelledImage, read_dataset,  # noqa: E402
                               rle_decode, write_dataset)
from fruitloc.errors import FruitlocError, FruitlocWarning  # noqa: E402

#: Examples per property; FRUITLOC_FUZZ_EXAMPLES=2000 searches deeper (minutes).
EXAMPLES = int(os.environ.get("FRUITLOC_FUZZ_EXAMPLES", "60"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
W, H = 32, 24


def _image() -> np.ndarray:
    y, x = np.mgrid[0:H, 0:W]
    image = np.stack([x * 8, y * 10, (x + y) * 4], axis=-1).astype(np.uint8)
    cv2.circle(image, (16, 12), 6, (30, 30, 200), -1)
    return image


ENCODED = {suffix: cv2.imencode(suffix, _image())[1].tobytes()
           for suffix in (".png", ".jpg", ".bmp", ".tif")}


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _fresh(scratch: Path) -> Path:
    return Path(tempfile.mkdtemp(dir=scratch))


# ----------------------------------------------------------------------------- mutations
@st.composite
def mutated(draw, data: bytes, max_ops: int = 4) -> bytes:
    """``data`` with a few random edits: truncation, byte flips, inserted or deleted runs,
    garbage appended."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, max_ops))):
        op = draw(st.sampled_from(["truncate", "flip", "insert", "delete", "append", "zero"]))
        pos = draw(st.integers(0, max(len(out) - 1, 0)))
        if op == "truncate":
            del out[pos:]
        elif op == "flip" and out:
            out[pos] ^= draw(st.integers(1, 255))
        elif op == "insert":
            out[pos:pos] = draw(st.binary(min_size=1, max_size=16))
        elif op == "delete":
            del out[pos:pos + draw(st.integers(1, 64))]
        elif op == "append":
            out += draw(st.binary(min_size=1, max_size=64))
        elif op == "zero":
            out[pos:pos + 8] = bytes(len(out[pos:pos + 8]))
    return bytes(out)


def _clean_or_error(call, check=None):
    """Run ``call()``; a FruitlocError is fine, any other exception fails the test; a result
    is handed to ``check``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FruitlocWarning)
        try:
            result = call()
        except FruitlocError as exc:
            assert str(exc) and "\n" not in str(exc).strip(), repr(exc)
            return None
    if check is not None:
        check(result)
    return result


def _valid_image(image) -> None:
    assert isinstance(image, np.ndarray) and image.dtype == np.uint8
    assert image.ndim == 3 and image.shape[2] == 3 and min(image.shape[:2]) >= 1


# ----------------------------------------------------------------------------- images
@FUZZ
@given(data=st.binary(max_size=4096), suffix=st.sampled_from([".png", ".jpg", ".bmp", ".tif"]))
def test_random_bytes_as_image(scratch, data, suffix):
    path = _fresh(scratch) / f"x{suffix}"
    path.write_bytes(data)
    _clean_or_error(lambda: read_image(path), _valid_image)


@FUZZ
@given(st.data())
def test_mutated_png_jpeg_bmp_tiff(scratch, data):
    suffix = data.draw(st.sampled_from(sorted(ENCODED)))
    path = _fresh(scratch) / f"x{suffix}"
    path.write_bytes(data.draw(mutated(ENCODED[suffix])))
    _clean_or_error(lambda: read_image(path), _valid_image)


def test_image_reader_corner_cases(scratch):
    folder = _fresh(scratch)
    (folder / "dir.png").mkdir()
    (folder / "empty.png").write_bytes(b"")
    for name in ("dir.png", "empty.png", "missing.png"):
        with pytest.raises(FruitlocError):
            read_image(folder / name)
    # bytes after IEND: OpenCV reads the image, so fruitloc does too
    (folder / "tail.png").write_bytes(ENCODED[".png"] + b"trailing bytes")
    assert read_image(folder / "tail.png").shape == (H, W, 3)
    # greyscale: accepted as three equal channels, with a warning
    cv2.imwrite(str(folder / "grey.png"), _image()[..., 1])
    with pytest.warns(FruitlocWarning, match="greyscale"):
        grey = read_image(folder / "grey.png")
    assert grey.shape == (H, W, 3) and (grey[..., 0] == grey[..., 2]).all()


# ----------------------------------------------------------------------------- rigs
def _rig_texts(scratch: Path) -> list[str]:
    K = np.array([[30.0, 0, 16], [0, 30, 12], [0, 0, 1]])
    R = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0]
    rig = StereoRig((W, H), K, np.array([-0.1, 0.01, 0, 0, 0]), K, np.zeros(5), R,
                    np.array([-0.06, 0.001, 0.0]))
    out = []
    for suffix in (".yaml", ".xml"):
        rig.save(scratch / f"base{suffix}")
        out.append((suffix, (scratch / f"base{suffix}").read_text()))
    out.append((".yaml", f"%YAML:1.0\nimage_width: {W}\nimage_height: {H}\nfx: 30.\n"
                         "cx: 16.\ncy: 12.\nbaseline_m: 0.06\n"))
    return out


TOKENS = ["1e-300", "1e6", "4000000000", "-1", "0", ".nan", ".inf", "-.inf", "none", "[1, 2, 3]",
          "{}", "[]", "''", "1e308", "!!opencv-matrix", "3.5", "\"text\"", "{rows: 3}", "- 1"]
NUMBER = re.compile(rb"-?\d+(\.\d*)?(e[-+]?\d+)?|\.nan|\.inf")


@st.composite
def mutated_rig(draw, texts) -> tuple[str, bytes]:
    suffix, text = draw(st.sampled_from(texts))
    data = text.encode()
    kind = draw(st.sampled_from(["token", "token", "lines", "bytes"]))
    if kind == "token":  # replace a few numbers with extreme or wrong-kind values
        spans = [m.span() for m in NUMBER.finditer(data)]
        for _ in range(draw(st.integers(1, 3))):
            a, b = draw(st.sampled_from(spans))
            data = data[:a] + draw(st.sampled_from(TOKENS)).encode() + data[b:]
            spans = [m.span() for m in NUMBER.finditer(data)]
    elif kind == "lines":  # drop, duplicate or swap lines
        lines = data.split(b"\n")
        for _ in range(draw(st.integers(1, 3))):
            i = draw(st.integers(0, len(lines) - 1))
            op = draw(st.sampled_from(["drop", "dup", "swap"]))
            if op == "drop":
                del lines[i]
            elif op == "dup":
                lines.insert(i, lines[i])
            else:
                j = draw(st.integers(0, len(lines) - 1))
                lines[i], lines[j] = lines[j], lines[i]
            if not lines:
                lines = [b""]
        data = b"\n".join(lines)
    else:
        data = draw(mutated(data))
    return suffix, data


@pytest.fixture(scope="module")
def rig_texts(scratch):
    return _rig_texts(scratch)


@FUZZ
@given(st.data())
def test_mutated_rig_files(scratch, rig_texts, data):
    suffix, text = data.draw(mutated_rig(rig_texts))
    path = _fresh(scratch) / f"rig{suffix}"
    path.write_bytes(text)

    def check(rig):
        assert isinstance(rig, StereoRig)
        w, h = rig.image_wh
        if w * h <= 1_000_000:  # the tables of a huge (but allowed) size are not worth a test
            _clean_or_error(lambda: rig.rectification)

    _clean_or_error(lambda: load_rig(path), check)


@FUZZ
@given(data=st.binary(max_size=2048))
def test_random_bytes_as_rig(scratch, data):
    path = _fresh(scratch) / "rig.yaml"
    path.write_bytes(data)
    _clean_or_error(lambda: load_rig(path))


# ----------------------------------------------------------------------------- annotations
def _dataset(folder: Path) -> Dataset:
    image = folder / "img" / "a.png"
    image.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(image), _image())
    mask = np.zeros((H, W), bool)
    mask[5:15, 4:20] = True
    polygon = np.array([[2.0, 2.0], [12.0, 3.0], [10.0, 11.0]])
    anns = (Annotation("apple", (2.0, 2.0, 12.0, 11.0), polygon=polygon),
            Annotation("apple", (4.0, 5.0, 20.0, 15.0), mask=mask),
            Annotation("calyx", (20.0, 14.0, 30.0, 22.0)))
    return Dataset((LabelledImage(image, (W, H), anns),), ("apple", "calyx"))


def _annotation_files(fmt: str, root: Path) -> tuple[Path, list[Path]]:
    """Write the small dataset in ``fmt``: (what read_dataset reads, the files to mutate)."""
    out = root / fmt
    write_dataset(fmt, _dataset(root), out)
    if fmt in ("coco", "via"):
        target = next(out.glob("*.json")) if out.is_dir() else out
        return target, [target]
    files = sorted(p for p in out.rglob("*") if p.is_file() and p.suffix in (".json", ".xml",
                                                                              ".txt"))
    return out, files


@st.composite
def json_value(draw):
    return draw(st.recursive(
        st.none() | st.booleans() | st.integers(-10**12, 10**12)
        | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=8),
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                       max_size=3),
        max_leaves=6))


EXTREME = [-1, 0, -5, 1e300, -1e300, 10**12, 4000000000, 0.5, "", "x", None, [], {}, [-5, 20],
           True, [1, 2], "0", [0, 0, 0, 0]]


def _node_paths(node, trail: tuple = ()) -> list[tuple]:
    """The key paths of every node of a JSON value, the root's ``()`` first."""
    paths = [trail]
    items = (node.items() if isinstance(node, dict)
             else enumerate(node) if isinstance(node, list) else ())
    for k, v in items:
        paths += _node_paths(v, trail + (k,))
    return paths


@st.composite
def mutated_json(draw, text: str) -> bytes:
    """A JSON document with a few nodes replaced or deleted (structure-aware), or its bytes
    mutated."""
    if draw(st.integers(0, 3)) == 0:
        return draw(mutated(text.encode()))
    doc = json.loads(text)
    for _ in range(draw(st.integers(1, 3))):
        paths = _node_paths(doc)
        trail = draw(st.sampled_from(paths[1:] or [()]))
        if not trail:
            break
        parent = doc
        for k in trail[:-1]:
            parent = parent[k]
        if draw(st.booleans()):
            parent[trail[-1]] = copy.deepcopy(draw(st.sampled_from(EXTREME) | json_value()))
        elif isinstance(parent, dict):
            del parent[trail[-1]]
        else:
            parent.pop(trail[-1])
    return json.dumps(doc).encode()


@st.composite
def mutated_text(draw, text: str) -> bytes:
    """Line/token-level edits of a text format (YOLO lines, VOC XML), or byte mutations."""
    if draw(st.integers(0, 3)) == 0:
        return draw(mutated(text.encode()))
    tokens = re.split(r"(\s+|<|>)", text)
    numeric = [i for i, t in enumerate(tokens) if re.fullmatch(r"-?\d+(\.\d+)?", t)]
    for _ in range(draw(st.integers(1, 3))):
        if not numeric:
            break
        i = draw(st.sampled_from(numeric))
        tokens[i] = draw(st.sampled_from(["-5", "1e300", "nan", "inf", "-0.5", "2", "4000000000",
                                          "", "x", "0", "1e-300", "99999999"]))
    return "".join(tokens).encode()


def _valid_dataset(ds) -> None:
    assert isinstance(ds, Dataset)
    for im in ds.images:
        w, h = im.size_wh
        assert w >= 1 and h >= 1
        for a in im.annotations:
            x1, y1, x2, y2 = a.box_xyxy
            assert 0 <= x1 < x2 <= w and 0 <= y1 < y2 <= h, (a.box_xyxy, im.size_wh)
            assert a.label in ds.class_names
            if a.polygon is not None:
                assert a.polygon.ndim == 2 and a.polygon.shape[1] == 2
                assert np.isfinite(a.polygon).all()
            if a.mask is not None:
                assert a.mask.shape == (h, w) and a.mask.dtype == bool


@pytest.fixture(scope="module")
def annotation_bases(scratch):
    root = scratch / "bases"
    return {fmt: (root, *_annotation_files(fmt, root))
            for fmt in ("coco", "via", "voc", "labelme", "yolo")}


def _mutated_copy(scratch, annotation_bases, fmt, data) -> Path:
    """A copy of the format's dataset folder with one of its annotation files mutated."""
    root, target, files = annotation_bases[fmt]
    work = _fresh(scratch)
    shutil.copytree(root, work / "bases")
    victim = data.draw(st.sampled_from(files))
    target_copy = work / "bases" / victim.relative_to(root)
    text = victim.read_text(encoding="utf-8")
    strategy = mutated_json(text) if victim.suffix == ".json" else mutated_text(text)
    target_copy.write_bytes(data.draw(strategy))
    return work / "bases" / target.relative_to(root)


@pytest.mark.parametrize("fmt", ["coco", "via", "voc", "labelme", "yolo"])
def test_unmutated_annotation_files_read_back(annotation_bases, fmt):
    _, target, _ = annotation_bases[fmt]
    ds = read_dataset(fmt, target)
    _valid_dataset(ds)
    assert len(ds) == 1 and not ds.skipped


@pytest.mark.parametrize("fmt", ["coco", "via", "voc", "labelme", "yolo"])
@settings(max_examples=max(EXAMPLES * 5 // 6, 1), deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_annotation_files(scratch, annotation_bases, fmt, data):
    target = _mutated_copy(scratch, annotation_bases, fmt, data)
    _clean_or_error(lambda: read_dataset(fmt, target), _valid_dataset)


# ----------------------------------------------------------------------------- COCO RLE
@FUZZ
@given(h=st.integers(0, 40), w=st.integers(0, 40),
       counts=st.lists(st.integers(-2**40, 2**40), max_size=12)
       | st.lists(st.integers(0, 60), max_size=40) | st.text(max_size=30)
       | st.text(alphabet=[chr(c) for c in range(48, 112)], max_size=30))
def test_rle_decode_random_counts(h, w, counts):
    def check(mask):
        assert mask.shape == (h, w) and mask.dtype == bool

    _clean_or_error(lambda: rle_decode({"size": [h, w], "counts": counts}), check)


def test_rle_negative_counts_are_an_input_error():
    with pytest.raises(FruitlocError, match="RLE counts"):
        rle_decode({"size": [3, 5], "counts": [-5, 20]})
    with pytest.raises(FruitlocError, match="adding up"):
        rle_decode({"size": [3, 5], "counts": [5, 20]})
    assert rle_decode({"size": [3, 5], "counts": [5, 10]}).sum() == 10
