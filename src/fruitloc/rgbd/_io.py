"""Reading RGB-D input: a colour image, its aligned depth image and the camera's intrinsics.

What an RGB-D camera such as a RealSense gives a user, as files, becomes one validated
:class:`RgbdFrame`: colour as BGR uint8 (the house image convention), depth as float32 metres
with NaN where the camera measured nothing, and :class:`~fruitloc.rgbd.CameraIntrinsics`.
Every way such input can be wrong (sizes that differ, a colour image given as depth, depths
in the wrong unit, a missing file, a frame without its depth) raises one
:class:`~fruitloc.errors.InputError` or :class:`~fruitloc.errors.CalibrationError` whose
one-line message says what was expected and what was found, so that the CLI can print it and
a batch can skip and count the frame.

Formats
-------
Depth: a 16-bit single-channel PNG of depth units (metres = units x ``depth_scale``, 0 = no
measurement, RealSense's convention) or a 2-D float ``.npy`` in metres (0, NaN or +-inf = no
measurement, as ROS REP 117 has it). The kind is told from the file's content.

Intrinsics: YAML or JSON (told from the content), one of

* plain: ``width``, ``height``, ``fx``, ``fy``, ``cx``, ``cy``, optional ``depth_scale``
  (metres per depth unit, default 0.001) and ``distortion`` (OpenCV's k1, k2, p1, p2[, k3...]);
* ROS ``camera_calibration`` / ``camera_calibration_parsers`` YAML: ``image_width``,
  ``image_height``, ``camera_matrix: {rows: 3, cols: 3, data: [9]}``,
  ``distortion_model``, ``distortion_coefficients: {rows: 1, cols: 5, data: [5]}``
  (OpenCV's calibration sample writes the same keys as ``!!opencv-matrix``, read too);
* a ``sensor_msgs/CameraInfo`` message as ``ros2 topic echo --once`` prints it (``width``,
  ``height``, ``k: [9]``, ``d: [...]``, ``distortion_model``; ROS 1's ``K``, ``D`` too); the
  first message of the file is read.

Unknown keys are ignored (``header``, ``r``, ``p``, ``roi``, ``camera_name``...).

Frame folders (:func:`discover_frames`): ``NAME_color.png`` + ``NAME_depth.png`` (or
``.npy``) with one intrinsics file for the folder, or a sub-folder per frame with
``color.png``, ``depth.png`` (or ``.npy``) and optionally its own intrinsics file.
"""

from __future__ import annotations

import functools
import io
import json
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fruitloc._names import IMAGE_SUFFIXES
from fruitloc._readers import (MAX_IMAGE_FILE_BYTES, MAX_TEXT_FILE_BYTES, check_image_size,
                               decode_image, native_reason, native_stderr, read_bytes)
from fruitloc._readers import _png_scan  # the PNG completeness check decode_image uses
from fruitloc.camera import check_intrinsics
from fruitloc.errors import CalibrationError, InputError, expect
from fruitloc.rgbd._intrinsics import DEFAULT_DEPTH_SCALE_M, CameraIntrinsics

#: Deepest plausible median depth, metres. The close-range RGB-D cameras an apple-picking
#: robot carries measure a few metres (a RealSense D400 at most about 10 m), though a 16-bit
#: image in millimetres could hold 65.5 m; a frame whose median is farther is in the wrong
#: unit (depths in millimetres in a metre .npy, a ``depth_scale`` 1000 times too large).
#: Single pixels beyond it (stereo depth at a sub-pixel disparity, the sky) become NaN.
MAX_DEPTH_M = 20.0
#: ``depth_scale`` range, metres per unit. RealSense D400 cameras accept depth units from
#: 0.0001 to 0.01 m (``RS2_OPTION_DEPTH_UNITS``); the bounds leave room below for finer units
#: and catch Open3D's inverse convention (``depth_scale=1000`` units per metre).
MIN_DEPTH_SCALE_M, MAX_DEPTH_SCALE_M = 1e-6, 0.01
#: Names of a folder's (or a frame folder's) intrinsics file, in order of preference.
INTRINSICS_NAMES: tuple[str, ...] = tuple(f"{stem}{suffix}" for stem in ("intrinsics",
                                                                         "camera_info")
                                          for suffix in (".yaml", ".yml", ".json"))
#: Depth files :func:`discover_frames` lists (lower-case suffixes); read by content, so an
#: image of another kind named ``_depth`` is listed and then refused with the reason.
DEPTH_SUFFIXES: tuple[str, ...] = (".png", ".npy") + tuple(s for s in IMAGE_SUFFIXES
                                                           if s != ".png")
#: ROS distortion models whose coefficients are OpenCV's pinhole model's (REP 104).
OPENCV_DISTORTION_MODELS: tuple[str, ...] = ("plumb_bob", "rational_polynomial")

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_NPY_MAGIC = b"\x93NUMPY"
_PNG_COLOUR_TYPES = {0: "single-channel (grey)", 2: "3-channel (RGB)", 3: "palette (colour)",
                     4: "2-channel (grey + alpha)", 6: "4-channel (RGBA)"}
_MATRIX_KEYS = ("camera_matrix", "k", "K")
_DISTORTION_KEYS = ("distortion", "distortion_coefficients", "d", "D")
_SKEW_TOL = 1e-6  # |K[0, 1]| / fx above this is a skewed camera, which CameraIntrinsics lacks


# ----------------------------------------------------------------------------- intrinsics
def load_intrinsics(path: str | os.PathLike) -> CameraIntrinsics:
    """Read a camera's intrinsics from YAML or JSON (plain, ROS ``camera_calibration`` or
    ``sensor_msgs/CameraInfo``; see the module docstring), told apart by content.

    A file with ``fx`` is read as plain intrinsics, else by its camera matrix
    (``camera_matrix``, ``k`` or ``K``). ``depth_scale`` (or ``depth_scale_m``) is optional in
    every layout (default :data:`~fruitloc.rgbd.DEFAULT_DEPTH_SCALE_M`, metres per unit).

    Raises :class:`CalibrationError` naming the file and key for a missing key, a value of
    the wrong kind, zero or non-finite numbers, an uncalibrated CameraInfo (``k[0]`` zero),
    a skewed or implausible camera matrix (:func:`fruitloc.camera.check_intrinsics`), a
    fisheye distortion model, a ``depth_scale`` outside [:data:`MIN_DEPTH_SCALE_M`,
    :data:`MAX_DEPTH_SCALE_M`], or a file neither YAML nor JSON; :class:`InputError` for a
    missing, unreadable or oversized file.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     p = Path(tmp) / "cam.yaml"
    ...     _ = p.write_text("width: 640\\nheight: 480\\nfx: 615\\nfy: 615\\ncx: 320\\ncy: 240\\n")
    ...     load_intrinsics(p).K[0].tolist()
    [615.0, 0.0, 320.0]
    """
    path = Path(path)
    doc = _read_document(path)
    width = _first(doc, ("width", "image_width"), path)
    height = _first(doc, ("height", "image_height"), path)
    w, h = check_image_size(width, height, f"the width and height of {path}", CalibrationError)
    if "fx" in doc:
        missing = [k for k in ("fy", "cx", "cy") if k not in doc]
        if missing:
            raise CalibrationError(f"expected key {', '.join(missing)} in {path} (plain "
                                   "intrinsics have width, height, fx, fy, cx, cy), got none")
        fx, fy, cx, cy = (_number(doc[k], k, path) for k in ("fx", "fy", "cx", "cy"))
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    else:
        key = next((k for k in _MATRIX_KEYS if k in doc), None)
        if key is None:
            raise CalibrationError(
                f"expected intrinsics in {path}: fx, fy, cx, cy (plain) or a camera matrix "
                f"camera_matrix, k or K (ROS camera_info), got the keys "
                f"{sorted(map(str, doc))[:12]}")
        K = _matrix3x3(doc[key], key, path)
        where = f"the camera matrix '{key}' of {path}"
        if K[0, 0] == 0:
            raise CalibrationError(f"expected a calibrated camera in {path}, got '{key}' "
                                   "starting with 0 (how a CameraInfo marks an uncalibrated "
                                   "camera)")
        check_intrinsics(K, (w, h), where)
        if abs(K[0, 1]) > _SKEW_TOL * abs(K[0, 0]) or K[1, 0] != 0:
            raise CalibrationError(f"expected {where} without skew ([0, 1] and [1, 0] zero, as "
                                   f"OpenCV calibrates), got {K.round(6).tolist()}")
    distortion = _distortion(doc, path)
    scale = _depth_scale(doc, path)
    try:
        return CameraIntrinsics(w, h, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]),
                                float(K[1, 2]), scale, distortion)
    except CalibrationError as exc:
        raise CalibrationError(f"{path}: {exc}") from None


def _read_document(path: Path) -> dict:
    """The first mapping in a YAML or JSON file (JSON tried first: it is stricter)."""
    import yaml

    data = read_bytes(path, "an intrinsics file", MAX_TEXT_FILE_BYTES)
    if not data.strip():
        raise CalibrationError(f"expected intrinsics as YAML or JSON in {path}, got an empty "
                               "file")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise CalibrationError(f"expected intrinsics as UTF-8 YAML or JSON text in {path}, got "
                               "bytes that are not UTF-8 text") from None
    try:
        doc = json.loads(text)
    except ValueError as json_error:
        if text.startswith("%YAML:"):  # OpenCV FileStorage's directive, which PyYAML refuses
            text = text.split("\n", 1)[1] if "\n" in text else ""
        try:
            documents = yaml.load_all(text, Loader=_yaml_loader())
            doc = next((d for d in documents if d is not None), None)  # `---` ends a message
        except (yaml.YAMLError, RecursionError) as exc:
            reason = (f"JSON: {json_error}" if path.suffix.lower() == ".json"
                      else f"YAML: {' '.join(str(exc).split())}")
            raise CalibrationError(f"expected intrinsics as YAML or JSON in {path}, got a file "
                                   f"neither can parse ({reason[:200]})") from None
    if not isinstance(doc, dict):
        got = "a list" if isinstance(doc, list) else repr(doc)[:40]
        raise CalibrationError(f"expected intrinsics as named entries (width: ..., fx: ...) "
                               f"in {path}, got {got}")
    return doc


@functools.cache
def _yaml_loader() -> type:
    """PyYAML's SafeLoader, reading OpenCV's ``!!opencv-matrix`` tag as a plain mapping."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_constructor("tag:yaml.org,2002:opencv-matrix",
                           lambda loader, node: loader.construct_mapping(node, deep=True))
    return Loader


def _kind(value: object) -> str:
    """What a parsed value is, for a message."""
    if isinstance(value, dict):
        return "a map"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, str):
        return f"the text {value[:40]!r}"
    if value is None:
        return "an empty value"
    return repr(value)[:40]


def _first(doc: dict, keys: tuple[str, ...], path: Path) -> object:
    for key in keys:
        if key in doc:
            return doc[key]
    raise CalibrationError(f"expected key {' or '.join(keys)} in {path}, got none")


def _number(value: object, key: str, path: Path) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CalibrationError(f"expected a number for '{key}' in {path}, got {_kind(value)}")
    number = float(value)
    if not math.isfinite(number):
        raise CalibrationError(f"expected a finite number for '{key}' in {path}, got {number}")
    return number


def _numbers(value: object, key: str, path: Path) -> list[float]:
    """A list of numbers, from a list (nested lists flattened) or a ``{data: [...]}`` map."""
    if isinstance(value, dict):
        if "data" not in value:
            raise CalibrationError(f"expected '{key}' in {path} as a list or a map with 'data', "
                                   f"got a map with keys {sorted(map(str, value))[:8]}")
        value = value["data"]
    if not isinstance(value, list):
        raise CalibrationError(f"expected a list of numbers for '{key}' in {path}, got "
                               f"{_kind(value)}")
    flat = [x for row in value for x in (row if isinstance(row, list) else [row])]
    return [_number(x, key, path) for x in flat]


def _matrix3x3(value: object, key: str, path: Path) -> np.ndarray:
    if isinstance(value, dict):
        shape = (value.get("rows", 3), value.get("cols", 3))
        if shape != (3, 3):
            raise CalibrationError(f"expected '{key}' in {path} with rows 3 and cols 3, got "
                                   f"rows {_kind(shape[0])} and cols {_kind(shape[1])}")
    numbers = _numbers(value, key, path)
    if len(numbers) != 9:
        raise CalibrationError(f"expected 9 numbers (a 3x3 matrix row by row) for '{key}' in "
                               f"{path}, got {len(numbers)}")
    return np.array(numbers, np.float64).reshape(3, 3)


def _distortion(doc: dict, path: Path) -> tuple[float, ...] | None:
    """The distortion coefficients (None where there are none), refusing a model that is not
    OpenCV's pinhole one unless every coefficient is zero."""
    key = next((k for k in _DISTORTION_KEYS if k in doc), None)
    if key is None or doc[key] is None:
        return None
    coefficients = tuple(_numbers(doc[key], key, path))
    model = doc.get("distortion_model", doc.get("camera_model"))
    if (isinstance(model, str) and model.strip() and any(coefficients)
            and model.strip().lower() not in OPENCV_DISTORTION_MODELS):
        raise CalibrationError(
            f"expected distortion_model {' or '.join(OPENCV_DISTORTION_MODELS)} (OpenCV's "
            f"pinhole model) in {path}, got {model!r} with non-zero coefficients: its "
            f"coefficients mean something else (undistort the images first)")
    return coefficients or None


def _depth_scale(doc: dict, path: Path) -> float:
    given = {k: _number(doc[k], k, path) for k in ("depth_scale", "depth_scale_m") if k in doc}
    if len(set(given.values())) > 1:
        raise CalibrationError(f"expected one depth scale in {path}, got depth_scale "
                               f"{given['depth_scale']:g} and depth_scale_m "
                               f"{given['depth_scale_m']:g}")
    scale = next(iter(given.values()), DEFAULT_DEPTH_SCALE_M)
    check_depth_scale(scale, f"depth_scale of {path}")
    return scale


def check_depth_scale(depth_scale_m: float, where: str = "depth_scale") -> None:
    """Raise :class:`CalibrationError` unless ``depth_scale_m`` (metres per depth unit) is
    finite and within [:data:`MIN_DEPTH_SCALE_M`, :data:`MAX_DEPTH_SCALE_M`]; the message
    names the likely mistake (units per metre, as Open3D's ``depth_scale``)."""
    ok = (isinstance(depth_scale_m, (int, float, np.floating, np.integer))
          and not isinstance(depth_scale_m, bool) and math.isfinite(depth_scale_m))
    expect(ok, f"{where} a finite number (metres per depth unit)", repr(depth_scale_m),
           CalibrationError)
    if MIN_DEPTH_SCALE_M <= depth_scale_m <= MAX_DEPTH_SCALE_M:
        return
    hint = (f" - units per metre, as Open3D's depth_scale? Then use 1 / {depth_scale_m:g} = "
            f"{1 / depth_scale_m:g}" if depth_scale_m >= 1 else "")
    raise CalibrationError(f"expected {where} in metres per depth unit between "
                           f"{MIN_DEPTH_SCALE_M:g} and {MAX_DEPTH_SCALE_M:g} (RealSense reports "
                           f"{DEFAULT_DEPTH_SCALE_M:g} for millimetre units), got "
                           f"{depth_scale_m:g}{hint}")


# ----------------------------------------------------------------------------- images
def _png_header(data: bytes) -> tuple[int, int]:
    """``(bit depth, colour type)`` from a PNG's IHDR chunk (the first one, fixed position)."""
    return data[24], data[25]


def read_color(path: str | os.PathLike) -> np.ndarray:
    """Read the colour image of an RGB-D frame as BGR uint8 (H, W, 3), through
    :func:`fruitloc._readers.decode_image` (its errors and its greyscale warning).

    A 16-bit single-channel PNG (a depth image given as colour) raises :class:`InputError`
    instead of being read as a dim grey picture.
    """
    path = Path(path)
    data = read_bytes(path, "a colour image file", MAX_IMAGE_FILE_BYTES)
    if data[:8] == _PNG_SIGNATURE and len(data) >= 26 and _png_header(data) == (16, 0):
        raise InputError(f"expected an 8-bit colour image, got a 16-bit single-channel PNG (a "
                         f"depth image given as colour?): {path}")
    return decode_image(data, path)


def read_depth_m(path: str | os.PathLike, depth_scale_m: float | None = None,
                 expected_wh: tuple[int, int] | None = None) -> np.ndarray:
    """Read a depth image in metres.

    Parameters
    ----------
    path : a 16-bit single-channel PNG of depth units, or a 2-D float ``.npy`` in metres (any
        float dtype); which one is told from the content.
    depth_scale_m : metres per unit of a PNG (the intrinsics' ``depth_scale_m``); None gives
        :data:`~fruitloc.rgbd.DEFAULT_DEPTH_SCALE_M`. Not used for a ``.npy``.
    expected_wh : (width, height) in pixels the depth must have (the colour image's, to which
        it is aligned), or None.

    Returns
    -------
    ndarray of shape (H, W), float32, metres along the optical axis (z); NaN where there is no
    measurement (0, NaN or +-inf in the file) and where a single pixel is beyond
    :data:`MAX_DEPTH_M`.

    Raises :class:`InputError` naming the file for a missing or unreadable file, a colour or
    8-bit image (a 3-channel, palette or 8-bit PNG, a JPEG), a ``.npy`` that is not 2-D float,
    a size other than ``expected_wh``, negative depths, no valid depth at all, or a median
    depth beyond :data:`MAX_DEPTH_M` (wrong units); :class:`CalibrationError` for a
    ``depth_scale_m`` outside [:data:`MIN_DEPTH_SCALE_M`, :data:`MAX_DEPTH_SCALE_M`].

    >>> import tempfile, cv2
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     p = Path(tmp) / "d.png"
    ...     _ = cv2.imwrite(str(p), np.array([[0, 1500]], np.uint16))
    ...     read_depth_m(p, 0.001).tolist()
    [[nan, 1.5]]
    """
    path = Path(path)
    depth = decode_depth_m(read_bytes(path, "a depth image file", MAX_IMAGE_FILE_BYTES),
                           depth_scale_m, path)
    if expected_wh is not None:
        w, h = expected_wh
        if depth.shape != (h, w):
            raise InputError(f"expected a depth image of {w}x{h} px (aligned to the colour "
                             f"image), got {depth.shape[1]}x{depth.shape[0]} px: {path}")
    return depth


def decode_depth_m(data: bytes, depth_scale_m: float | None = None,
                   source: str | os.PathLike = "<bytes>") -> np.ndarray:
    """:func:`read_depth_m` of a file's bytes (``source`` names it in errors), without the
    size check."""
    path = Path(source)
    if data[:6] == _NPY_MAGIC:
        depth, hint = _npy_depth(data, path), "are the depths in millimetres?"
    elif data[:8] == _PNG_SIGNATURE:
        scale = DEFAULT_DEPTH_SCALE_M if depth_scale_m is None else depth_scale_m
        check_depth_scale(scale, "depth_scale_m")
        units = _png_depth_units(data, path)
        depth = (units * float(scale)).astype(np.float32)  # 0 (no measurement): NaN below
        hint = (f"is the depth scale {scale:g} m per unit too large? (RealSense reports "
                f"{DEFAULT_DEPTH_SCALE_M:g} for millimetres)")
    else:
        raise InputError(f"expected a depth image as a 16-bit PNG or a float .npy, got "
                         f"{_file_kind(data)}: {path}")
    return _checked_depth_m(depth, path, hint)


def depth_from_array(depth: np.ndarray, depth_scale_m: float | None = None,
                     source: str = "<array>") -> np.ndarray:
    """A depth array checked as :func:`read_depth_m` checks a file's: uint16 units (times
    ``depth_scale_m``, default :data:`~fruitloc.rgbd.DEFAULT_DEPTH_SCALE_M`) or float metres,
    (H, W); returns float32 metres, NaN where there is no measurement."""
    depth = np.asarray(depth)
    if depth.ndim != 2 or not (depth.dtype == np.uint16 or np.issubdtype(depth.dtype, np.floating)):
        raise InputError(f"expected depth as a 2-D uint16 (units) or float (metres) array, got "
                         f"shape {depth.shape} dtype {depth.dtype}: {source}")
    if depth.dtype == np.uint16:
        scale = DEFAULT_DEPTH_SCALE_M if depth_scale_m is None else depth_scale_m
        check_depth_scale(scale, "depth_scale_m")
        return _checked_depth_m((depth * float(scale)).astype(np.float32), Path(source),
                                f"is the depth scale {scale:g} m per unit too large?")
    return _checked_depth_m(depth.astype(np.float32), Path(source),
                            "are the depths in millimetres?")


def _file_kind(data: bytes) -> str:
    if not data:
        return "an empty file (0 bytes)"
    if data[:2] == b"\xff\xd8":
        return "a JPEG (8-bit: a colour image?)"
    if data[:4] in (b"II*\0", b"MM\0*"):
        return "a TIFF (convert it to a 16-bit PNG)"
    if data[:2] == b"BM":
        return "a BMP (8-bit: a colour image?)"
    return "a file that is neither"


def _png_depth_units(data: bytes, path: Path) -> np.ndarray:
    """The uint16 (H, W) units of a 16-bit single-channel PNG."""
    import cv2

    size, complete = _png_scan(data)
    if not complete or len(data) < 26:
        raise InputError(f"expected a complete PNG, got a truncated file: {path}")
    bits, colour_type = _png_header(data)
    if (bits, colour_type) != (16, 0):
        kind = _PNG_COLOUR_TYPES.get(colour_type, f"colour type {colour_type}")
        guess = " - a colour image given as depth?" if colour_type != 0 else (
            " - a greyscale picture, or depth squeezed into 8 bits (no longer metric)?")
        article = "an" if bits == 8 else "a"
        raise InputError(f"expected a 16-bit single-channel PNG as depth (units of "
                         f"depth_scale), got {article} {bits}-bit {kind} PNG{guess}: {path}")
    if size is not None:
        check_image_size(*size, where=f"the header of {path}")
    units, error = None, None
    with native_stderr() as captured:
        try:
            units = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        except (cv2.error, MemoryError, OverflowError, SystemError) as exc:
            error = exc
    if units is None or units.dtype != np.uint16 or units.ndim != 2:
        reason = native_reason(captured, error)
        raise InputError(f"expected a 16-bit PNG OpenCV can read, got an unreadable file: "
                         f"{path}" + (f" ({reason})" if reason else ""))
    return units


def _npy_depth(data: bytes, path: Path) -> np.ndarray:
    """The float32 (H, W) array of a ``.npy`` holding a 2-D float array (header checked before
    anything is allocated)."""
    form = "a 2-D float .npy of depths in metres"
    stream = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(stream)
        if version in ((1, 0), (2, 0)):
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)
            shape, _, dtype = read_header(stream)
            _check_npy_form(shape, dtype, form, path)
            check_image_size(shape[1], shape[0], where=f"the shape of {path}")
        stream.seek(0)
        array = np.load(stream, allow_pickle=False)
    except InputError:
        raise
    except (ValueError, OSError, EOFError, TypeError) as exc:
        raise InputError(f"expected {form}, got a file NumPy cannot read ("
                         f"{' '.join(str(exc).split())[:160]}): {path}") from None
    _check_npy_form(array.shape, array.dtype, form, path)
    check_image_size(array.shape[1], array.shape[0], where=f"the shape of {path}")
    return array.astype(np.float32)


def _check_npy_form(shape: tuple, dtype: np.dtype, form: str, path: Path) -> None:
    if len(shape) == 2 and dtype.kind == "f":
        return
    hint = ""
    if len(shape) == 3 and shape[2] in (3, 4):
        hint = " - a colour image?"
    elif dtype.kind in "ui":
        hint = (" - integer depth units? Save units x depth_scale as float32 metres, or a "
                "16-bit PNG")
    raise InputError(f"expected {form}, got shape {tuple(shape)} dtype {dtype}{hint}: {path}")


def _checked_depth_m(depth: np.ndarray, path: Path, unit_hint: str) -> np.ndarray:
    """``depth`` (float32, modified in place) with no measurement as NaN, after the checks
    for negative, absent and implausibly far depths."""
    finite = np.isfinite(depth)
    negative = finite & (depth < 0)
    if negative.any():
        raise InputError(f"expected depths >= 0 m (0 or NaN: no measurement), got "
                         f"{int(negative.sum())} negative pixels (min "
                         f"{float(depth[negative].min()):.4g} m): {path}")
    depth[~finite | (depth == 0)] = np.nan
    valid = depth[np.isfinite(depth)]
    if valid.size == 0:
        raise InputError(f"expected a depth image with measurements, got none (every pixel 0 or "
                         f"NaN, no measurement): {path}")
    median_m = float(np.median(valid))
    if median_m > MAX_DEPTH_M:
        raise InputError(f"expected depths of at most {MAX_DEPTH_M:g} m (beyond a close-range "
                         f"depth camera's range), got a median of {median_m:.4g} m - "
                         f"{unit_hint}: {path}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # NaN > x
        depth[depth > MAX_DEPTH_M] = np.nan
    return depth


# ----------------------------------------------------------------------------- frames
@dataclass(frozen=True, eq=False)
class RgbdFrame:
    """One aligned RGB-D frame.

    name : str, what outputs are named after.
    color_bgr : ndarray of shape (H, W, 3), uint8, BGR.
    depth_m : ndarray of shape (H, W), float32, metres along the optical axis; NaN where there
        is no measurement. Pixel (u, v) of the depth is pixel (u, v) of the colour image.
    intrinsics : :class:`~fruitloc.rgbd.CameraIntrinsics` of both (width W, height H).
    """

    name: str
    color_bgr: np.ndarray
    depth_m: np.ndarray
    intrinsics: CameraIntrinsics

    def __post_init__(self) -> None:
        c, d = self.color_bgr, self.depth_m
        expect(isinstance(c, np.ndarray) and c.dtype == np.uint8 and c.ndim == 3
               and c.shape[2] == 3, "color_bgr as uint8 (H, W, 3)", _describe(c))
        expect(isinstance(d, np.ndarray) and d.dtype == np.float32 and d.ndim == 2,
               "depth_m as float32 (H, W)", _describe(d))
        expect(d.shape == c.shape[:2], "depth_m the size of color_bgr (aligned)",
               f"{_wh(d)} depth and {_wh(c)} colour")
        expect(isinstance(self.intrinsics, CameraIntrinsics), "intrinsics as CameraIntrinsics",
               type(self.intrinsics).__name__)
        w, h = self.intrinsics.size_wh
        expect(c.shape[:2] == (h, w), f"images of the intrinsics' size {w}x{h}",
               f"{_wh(c)}", CalibrationError)


def _describe(array: object) -> str:
    if isinstance(array, np.ndarray):
        return f"shape {array.shape} dtype {array.dtype}"
    return type(array).__name__


def _wh(array: np.ndarray) -> str:
    return f"{array.shape[1]}x{array.shape[0]}"


def load_frame(color: str | os.PathLike, depth: str | os.PathLike,
               intrinsics: CameraIntrinsics | str | os.PathLike, *,
               name: str | None = None) -> RgbdFrame:
    """Read one RGB-D frame: colour (:func:`read_color`), depth (:func:`read_depth_m`, with
    the intrinsics' ``depth_scale_m``) and intrinsics (a :class:`CameraIntrinsics` or a file
    for :func:`load_intrinsics`).

    ``name`` defaults to the colour file's stem without ``_color`` (``a_color.png`` -> ``a``),
    or its folder's name for ``NAME/color.png``.

    Raises :class:`CalibrationError` when the colour image is not the intrinsics' size, and
    :class:`InputError` when the depth is not the colour image's size, besides the errors of
    the three readers.
    """
    intr = intrinsics if isinstance(intrinsics, CameraIntrinsics) else load_intrinsics(intrinsics)
    color = Path(color)
    color_bgr = read_color(color)
    h, w = color_bgr.shape[:2]
    if (w, h) != intr.size_wh:
        source = "" if isinstance(intrinsics, CameraIntrinsics) else f" ({intrinsics})"
        raise CalibrationError(
            f"expected a colour image of the intrinsics' size {intr.width}x{intr.height} px"
            f"{source}, got {w}x{h} px: {color} - intrinsics for another resolution, or the "
            "depth camera's? (depth aligned to colour uses the colour camera's intrinsics)")
    depth_m = read_depth_m(depth, intr.depth_scale_m, expected_wh=(w, h))
    return RgbdFrame(_frame_name(color) if name is None else name, color_bgr, depth_m, intr)


def _frame_name(color: Path) -> str:
    if color.stem == "color":
        return color.resolve().parent.name if color.parent == Path() else color.parent.name
    return color.stem[:-len("_color")] if color.stem.endswith("_color") else color.stem


@dataclass(frozen=True)
class FrameFiles:
    """The files of one frame of a folder (:func:`discover_frames`).

    name : str, the frame's name (``NAME`` of ``NAME_color.png``, or the sub-folder's).
    color, depth : Path or None (None where the frame lacks it: then ``error`` says so).
    intrinsics : Path or None, the frame's own intrinsics file, else the folder's, else None
        (the caller's, e.g. ``--intrinsics``).
    error : str or None; a frame with an error cannot be read (a missing depth, two colour
        images for one name, two intrinsics files): a batch reports it, skips and counts it.
    """

    name: str
    color: Path | None
    depth: Path | None
    intrinsics: Path | None = None
    error: str | None = None

    @property
    def inputs(self) -> tuple[Path, ...]:
        """The files the frame reads (for a batch's ``--resume`` times)."""
        return tuple(p for p in (self.color, self.depth, self.intrinsics) if p is not None)


def _find_intrinsics(folder: Path) -> tuple[Path | None, str | None]:
    """``(the intrinsics file of folder or None, an error or None)``."""
    found = [folder / n for n in INTRINSICS_NAMES if (folder / n).is_file()]
    if len(found) > 1:
        return found[0], (f"expected one intrinsics file in {folder}, got "
                          f"{', '.join(p.name for p in found)}")
    return (found[0] if found else None), None


def discover_frames(folder: str | os.PathLike) -> list[FrameFiles]:
    """Every RGB-D frame of ``folder``, sorted by name (the order of ``locate --pairs``).

    Two layouts, which may be mixed: files ``NAME_color.EXT`` + ``NAME_depth.png`` (or
    ``.npy``), and sub-folders ``NAME/`` with ``color.EXT``, ``depth.png`` (or ``.npy``) and
    optionally their own intrinsics file. An intrinsics file is named one of
    :data:`INTRINSICS_NAMES`; the folder's applies to every frame without its own. Names
    starting with ``.`` are skipped; a sub-folder with neither colour nor depth is not a frame.

    A frame that cannot be read is returned with :attr:`FrameFiles.error` set, never dropped:
    a colour image without its depth, a depth without its colour image, two colour or depth
    images for one name (``a_color.png`` and ``a_color.jpg``, or ``a_color.png`` and
    ``a/``), two intrinsics files in one folder. Raises :class:`InputError` when ``folder``
    is not a folder or holds no frame at all.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     for n in ("a_color.png", "a_depth.png", "b_color.png", "intrinsics.yaml"):
    ...         _ = (Path(tmp) / n).write_bytes(b"")
    ...     [(f.name, f.depth is not None, f.error is None) for f in discover_frames(tmp)]
    [('a', True, True), ('b', False, False)]
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"expected a folder of RGB-D frames, got "
                         f"{'a file' if folder.exists() else 'no folder'} at {folder}")
    shared, shared_error = _find_intrinsics(folder)
    colors: dict[str, list[Path]] = {}
    depths: dict[str, list[Path]] = {}
    own: dict[str, tuple[Path | None, str | None]] = {}
    for path in sorted(folder.iterdir()):
        if path.name.startswith("."):
            continue
        if path.is_dir():
            c = [p for p in sorted(path.iterdir()) if p.stem == "color"
                 and p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
            d = [p for p in sorted(path.iterdir()) if p.stem == "depth"
                 and p.suffix.lower() in DEPTH_SUFFIXES and p.is_file()]
            if c or d:
                colors.setdefault(path.name, []).extend(c)
                depths.setdefault(path.name, []).extend(d)
                own[path.name] = _find_intrinsics(path)
        elif path.stem.endswith("_color") and path.suffix.lower() in IMAGE_SUFFIXES:
            colors.setdefault(path.stem[:-len("_color")], []).append(path)
        elif path.stem.endswith("_depth") and path.suffix.lower() in DEPTH_SUFFIXES:
            depths.setdefault(path.stem[:-len("_depth")], []).append(path)
    frames = [_frame_files(name, colors.get(name, []), depths.get(name, []),
                           *own.get(name, (None, None)), shared, shared_error)
              for name in sorted(set(colors) | set(depths))]
    if not frames:
        raise InputError(f"expected RGB-D frames in {folder} (NAME_color.png + NAME_depth.png "
                         f"or .npy, or folders with color.png + depth.png or .npy), got none")
    return frames


def _frame_files(name: str, colors: list[Path], depths: list[Path], own: Path | None,
                 own_error: str | None, shared: Path | None,
                 shared_error: str | None) -> FrameFiles:
    color = colors[0] if colors else None
    depth = depths[0] if depths else None
    intrinsics, error = (own, own_error) if own is not None else (shared, shared_error)
    if not name:
        error = f"expected a frame name before _color/_depth, got {(colors + depths)[0].name}"
    elif len(colors) > 1:
        error = (f"expected one colour image for frame '{name}', got "
                 f"{', '.join(str(p) for p in colors)}")
    elif len(depths) > 1:
        error = (f"expected one depth image for frame '{name}', got "
                 f"{', '.join(str(p) for p in depths)}")
    elif color is None:
        error = (f"expected a colour image for frame '{name}' ({name}_color.png, or color.png "
                 f"in {name}/), got only its depth {depth}")
    elif depth is None:
        where = (f"depth.png or depth.npy in {color.parent}" if color.stem == "color"
                 else f"{name}_depth.png or {name}_depth.npy beside it")
        error = f"expected a depth image for frame '{name}' ({where}), got none for {color}"
    return FrameFiles(name, color, depth, intrinsics, error)


def load_frame_files(files: FrameFiles,
                     intrinsics: CameraIntrinsics | str | os.PathLike | None = None) -> RgbdFrame:
    """Read a frame :func:`discover_frames` listed (:func:`load_frame`).

    The frame's intrinsics file (its own, else its folder's) wins over ``intrinsics`` (the
    caller's default, as ``locate --pairs`` prefers a pair's ``rig.yaml`` to ``--rig``).
    Raises :class:`InputError` with :attr:`FrameFiles.error` for a frame that has one, or
    when there are no intrinsics at all.
    """
    if files.error is not None:
        raise InputError(files.error)
    chosen = files.intrinsics if files.intrinsics is not None else intrinsics
    if chosen is None:
        raise InputError(f"expected intrinsics for frame '{files.name}' (a file named "
                         f"{' or '.join(INTRINSICS_NAMES[:2])} beside it, or given), got none")
    assert files.color is not None and files.depth is not None  # no error: both found
    return load_frame(files.color, files.depth, chosen, name=files.name)


__all__ = ["DEPTH_SUFFIXES", "INTRINSICS_NAMES", "MAX_DEPTH_M", "MAX_DEPTH_SCALE_M",
           "MIN_DEPTH_SCALE_M", "OPENCV_DISTORTION_MODELS", "FrameFiles", "RgbdFrame",
           "check_depth_scale", "discover_frames", "load_frame", "load_frame_files",
           "load_intrinsics", "read_color", "read_depth_m"]
