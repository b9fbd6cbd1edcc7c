"""A calibrated stereo rig: loading, saving and rectification.

File format: OpenCV FileStorage (YAML or XML), as ``cv2.stereoCalibrate`` users write it::

    %YAML:1.0
    image_width: 1280
    image_height: 960
    K1: !!opencv-matrix {rows: 3, cols: 3, dt: d, data: [...]}   # or M1
    D1: ...   K2: ...   D2: ...   R: ...   T: ...                  # T in metres

``R``, ``T`` map left-camera coordinates to right-camera coordinates
(``x_right = R @ x_left + T``), exactly as ``cv2.stereoCalibrate`` returns them. A rig that is
already rectified may instead give ``fx``, ``cx``, ``cy`` (optional ``fy``) and ``baseline_m``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from fruitloc._readers import (MAX_TEXT_FILE_BYTES, check_file, check_image_size, native_reason,
                               native_stderr)
from fruitloc.camera._camera_info import CAMERA_INFO_NAMES, read_camera_info_pair
from fruitloc.errors import CalibrationError, InputError

_MATRIX_SHAPES = {"K1": (3, 3), "K2": (3, 3), "R": (3, 3), "T": (3, 1)}
_ALIASES = {"K1": ("K1", "M1"), "K2": ("K2", "M2"), "D1": ("D1",), "D2": ("D2",),
            "R": ("R",), "T": ("T",)}
# A rig whose rotation and distortion are this close to none is treated as already rectified,
# so its images are used as they are instead of being resampled.
_RECTIFIED_TOL = 1e-9
# Distortion vector lengths OpenCV accepts (none, k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [tx ty]]]]).
_DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)

# Plausibility bounds (generous: they catch unit mistakes, not unusual cameras). A focal
# length between W/20 and 100 W pixels is a horizontal field of view between about 169 and
# 0.6 degrees; a focal length in millimetres (4 to 50) or one for another image size falls out.
MIN_FOCAL_PER_WIDTH = 1 / 20
MAX_FOCAL_PER_WIDTH = 100.0
MAX_PIXEL_ASPECT = 4.0          # fy / fx within [1/4, 4] (square pixels give 1)
#: Baseline range, metres: a baseline in millimetres (60 for 6 cm) falls out above.
MIN_BASELINE_M, MAX_BASELINE_M = 1e-3, 10.0
#: A point this far away has a disparity of at most the image width (fx B / Z <= W): a rig
#: whose two views share nothing within it sees no apple in both views.
OVERLAP_DEPTH_M = 10.0
ROTATION_TOL = 1e-3             # max |R^T R - I| element, and |det R - 1|


@dataclass(frozen=True)
class Rectification:
    """The virtual rectified pair: both cameras share ``fx, fy, cx, cy`` and rows.

    ``left_from_rect`` rotates a point from the rectified left frame into the physical left
    camera's optical frame (it is ``R1.T`` of ``cv2.stereoRectify``). A point at disparity
    ``d = uL - uR`` has depth ``z = fx * baseline_m / d``.
    """

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    left_from_rect: np.ndarray
    Q: np.ndarray
    image_wh: tuple[int, int]
    maps: tuple | None = field(default=None, repr=False)  # (left_map1, left_map2, right_...)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx_px, 0, self.cx_px], [0, self.fy_px, self.cy_px], [0, 0, 1.0]])


@dataclass(frozen=True, eq=False)
class StereoRig:
    """Intrinsics and extrinsics of a stereo camera, as ``cv2.stereoCalibrate`` returns them.

    Parameters
    ----------
    image_wh : (width, height) in pixels of both cameras' images.
    K1, K2 : ndarray (3, 3), camera matrices in pixels.
    D1, D2 : ndarray (N,), OpenCV distortion coefficients (k1, k2, p1, p2[, k3, ...]).
    R : ndarray (3, 3), ``right_from_left`` rotation.
    T : ndarray (3,), ``right_from_left`` translation in metres.
    alpha : float, ``cv2.stereoRectify`` free scaling (0 keeps only valid pixels).
    """

    image_wh: tuple[int, int]
    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    alpha: float = 0.0

    def __post_init__(self) -> None:
        w, h = check_image_size(*self.image_wh, where="the rig's image_width, image_height",
                                error=CalibrationError)
        object.__setattr__(self, "image_wh", (w, h))
        for name in ("K1", "D1", "K2", "D2", "R", "T"):
            try:
                value = np.asarray(getattr(self, name), np.float64)
                if name.startswith("D"):
                    value = value.reshape(-1)
                elif name == "T":
                    value = value.reshape(3)
            except (TypeError, ValueError) as exc:
                raise CalibrationError(f"expected {name} as numbers of the right shape, got "
                                       f"{exc}") from None
            if name in ("K1", "K2", "R") and value.shape != (3, 3):
                raise CalibrationError(f"expected {name} of shape (3, 3), got {value.shape}")
            if not np.isfinite(value).all():
                raise CalibrationError(f"expected finite numbers in {name}, got {value.tolist()}")
            if name.startswith("D") and len(value) not in _DISTORTION_LENGTHS:
                raise CalibrationError(f"expected {name} with {', '.join(map(str, _DISTORTION_LENGTHS[1:]))} "
                                       f"coefficients (OpenCV's models), got {len(value)}")
            object.__setattr__(self, name, value)
        for name in ("K1", "K2"):
            K = getattr(self, name)
            if K[0, 0] <= 0 or K[1, 1] <= 0:
                raise CalibrationError(f"expected positive focal lengths in {name}, got {K.tolist()}")
            check_intrinsics(K, (w, h), name)
        with np.errstate(all="ignore"):
            det = float(np.linalg.det(self.R))
            not_rotation = not (abs(det - 1) <= ROTATION_TOL
                                and np.abs(self.R.T @ self.R - np.eye(3)).max() <= ROTATION_TOL)
            shown = np.round(self.R, 4).tolist()
        if not_rotation:
            raise CalibrationError(f"expected R to be a rotation (R^T R = I, det 1), got det "
                                   f"{det:.4g}, R = {shown}")
        right_in_left = -self.R.T @ self.T
        if right_in_left[0] <= 0:
            raise CalibrationError(
                "expected the right camera to the right of the left one (baseline > 0, "
                f"T[0] < 0 in metres), got the right camera at x = {right_in_left[0]:.4f} m "
                "in the left frame; are left and right swapped?")
        check_baseline(float(np.linalg.norm(self.T)), "|T|")
        check_overlap(float(max(self.K1[0, 0], self.K2[0, 0])), float(np.linalg.norm(self.T)), w)

    @classmethod
    def rectified(cls, image_wh: tuple[int, int], fx: float, cx: float, cy: float,
                  baseline_m: float, fy: float | None = None) -> StereoRig:
        """A rig that is already rectified: identical pinhole cameras side by side."""
        if not (np.isfinite([fx, cx, cy, baseline_m]).all() and fx > 0):
            raise CalibrationError(f"expected finite fx > 0, cx, cy, baseline_m, got {fx}, {cx}, {cy}, {baseline_m}")
        if baseline_m <= 0:
            raise CalibrationError(f"expected baseline_m > 0, got {baseline_m}")
        check_baseline(float(baseline_m), "baseline_m")
        K = np.array([[fx, 0, cx], [0, fx if fy is None else fy, cy], [0, 0, 1.0]])
        w, h = check_image_size(*image_wh, where="the rig's image_width, image_height",
                                error=CalibrationError)
        check_intrinsics(K, (w, h), "the rectified rig (fx, fy, cx, cy)")
        return cls(image_wh, K, np.zeros(5), K.copy(), np.zeros(5), np.eye(3),
                   np.array([-baseline_m, 0.0, 0.0]))

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.T))

    @property
    def is_rectified(self) -> bool:
        """True when the images are already row-aligned and undistorted (no remap needed)."""
        return (np.allclose(self.R, np.eye(3), atol=_RECTIFIED_TOL)
                and not np.any(np.abs(self.D1) > _RECTIFIED_TOL)
                and not np.any(np.abs(self.D2) > _RECTIFIED_TOL)
                and np.allclose(self.K1, self.K2, atol=_RECTIFIED_TOL)
                and abs(self.T[1]) <= _RECTIFIED_TOL and abs(self.T[2]) <= _RECTIFIED_TOL)

    @cached_property
    def rectify_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(R1, R2, P1, P2, Q)`` of ``cv2.stereoRectify`` (zero disparity at infinity, this
        rig's ``alpha``); the identity and ``[K | 0]`` for a rig already rectified. Saved in
        the rig file and in ROS camera_info files (``R``, ``P``)."""
        w, h = self.image_wh
        if self.is_rectified:
            K, b = self.K1, float(-self.T[0])
            Q = np.array([[1, 0, 0, -K[0, 2]], [0, 1, 0, -K[1, 2]], [0, 0, 0, K[0, 0]],
                          [0, 0, 1 / b, 0]])
            P1 = np.column_stack([K, np.zeros(3)])
            P2 = P1.copy()
            P2[0, 3] = -K[0, 0] * b
            return np.eye(3), np.eye(3), P1, P2, Q
        try:
            R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
                self.K1, self.D1, self.K2, self.D2, (w, h), self.R, self.T.reshape(3, 1),
                flags=cv2.CALIB_ZERO_DISPARITY, alpha=self.alpha)
        except cv2.error as exc:
            raise CalibrationError(f"expected a rig cv2.stereoRectify accepts, got "
                                   f"{native_reason([], exc)}") from None
        if not all(np.isfinite(m).all() for m in (R1, R2, P1, P2, Q)) or P1[0, 0] <= 0:
            raise CalibrationError("expected a rig that can be rectified, got non-finite "
                                   "rectification matrices (check K, D, R, T)")
        if abs(P2[1, 3]) > abs(P2[0, 3]):
            raise CalibrationError("expected a horizontal stereo rig, got a vertical one "
                                   f"(T = {self.T.tolist()} m)")
        return R1, R2, P1, P2, Q

    @cached_property
    def rectification(self) -> Rectification:
        """``cv2.stereoRectify`` (:attr:`rectify_matrices`) and its remap tables."""
        w, h = self.image_wh
        R1, R2, P1, P2, Q = self.rectify_matrices
        if self.is_rectified:
            return Rectification(float(P1[0, 0]), float(P1[1, 1]), float(P1[0, 2]),
                                 float(P1[1, 2]), float(-self.T[0]), np.eye(3), Q, (w, h))
        baseline_m = float(-P2[0, 3] / P2[0, 0])
        try:
            maps = (*cv2.initUndistortRectifyMap(self.K1, self.D1, R1, P1, (w, h), cv2.CV_16SC2),
                    *cv2.initUndistortRectifyMap(self.K2, self.D2, R2, P2, (w, h), cv2.CV_16SC2))
        except (cv2.error, MemoryError) as exc:
            raise CalibrationError(f"expected rectification tables for {w}x{h} images, got "
                                   f"{native_reason([], exc) or type(exc).__name__}") from None
        return Rectification(float(P1[0, 0]), float(P1[1, 1]), float(P1[0, 2]), float(P1[1, 2]),
                             baseline_m, R1.T.copy(), Q, (w, h), maps)

    def check_images(self, left: np.ndarray, right: np.ndarray) -> None:
        """Raise unless both images are the same size as this rig's."""
        if left.shape[:2] != right.shape[:2]:
            raise InputError(f"expected left and right images of the same size, got "
                             f"{left.shape[1]}x{left.shape[0]} and {right.shape[1]}x{right.shape[0]}")
        w, h = self.image_wh
        if left.shape[:2] != (h, w):
            raise CalibrationError(f"expected images of the rig's size {w}x{h}, got "
                                   f"{left.shape[1]}x{left.shape[0]}")

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Undistort and row-align a pair (``cv2.remap``, bilinear); a no-op on rectified rigs."""
        self.check_images(left, right)
        rect = self.rectification
        if rect.maps is None:
            return left, right
        l1, l2, r1, r2 = rect.maps
        return (cv2.remap(left, l1, l2, cv2.INTER_LINEAR),
                cv2.remap(right, r1, r2, cv2.INTER_LINEAR))

    def save(self, path: str | os.PathLike) -> None:
        """Write as OpenCV FileStorage (``.yaml``/``.yml`` or ``.xml``), atomically."""
        from fruitloc._io import write_atomic

        path = Path(path)
        suffix = path.suffix if path.suffix in (".xml", ".yaml", ".yml") else ".yaml"

        def write(tmp: str) -> None:
            if Path(tmp).suffix != suffix:  # FileStorage picks the format from the suffix
                raise CalibrationError(f"expected a rig path ending in .yaml, .yml or .xml, "
                                       f"got {str(path)!r}")
            fs = cv2.FileStorage(tmp, cv2.FILE_STORAGE_WRITE)
            try:
                fs.write("image_width", self.image_wh[0])
                fs.write("image_height", self.image_wh[1])
                for name in ("K1", "D1", "K2", "D2", "R"):
                    fs.write(name, getattr(self, name).reshape(_MATRIX_SHAPES.get(name, (1, -1))))
                fs.write("T", self.T.reshape(3, 1))
                # cv2.stereoRectify's output, for other tools (fruitloc recomputes it on load)
                for name, m in zip(("R1", "R2", "P1", "P2", "Q"), self.rectify_matrices):
                    fs.write(name, np.asarray(m, np.float64))
            finally:
                fs.release()

        write_atomic(path, write)


def check_intrinsics(K: np.ndarray, image_wh: tuple[int, int], name: str = "K",
                     error: type[CalibrationError] = CalibrationError) -> None:
    """Raise unless the camera matrix ``K`` (3, 3) is plausible for ``image_wh`` images:
    last row ``[0, 0, 1]`` (not transposed), focal lengths in pixels within
    [:data:`MIN_FOCAL_PER_WIDTH`, :data:`MAX_FOCAL_PER_WIDTH`] x the image's side, square-ish
    pixels, and the principal point within one image size of the image. The message names
    the likely mistake (millimetres for pixels, another image size)."""
    with np.errstate(all="ignore"):  # products of huge entries are inf: they fail below
        _check_intrinsics(np.asarray(K, np.float64), image_wh, name, error)


def _check_intrinsics(K: np.ndarray, image_wh: tuple[int, int], name: str,
                      error: type[CalibrationError]) -> None:
    w, h = image_wh
    if not np.allclose(K[2], [0, 0, 1], atol=1e-6):
        hint = "; is it transposed (data is row by row)?" if np.allclose(K[:2, 2], 0) else ""
        raise error(f"expected {name} with last row [0, 0, 1], got {K.round(4).tolist()}{hint}")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    for axis, f, side in (("fx", fx, w), ("fy", fy, h)):
        low, high = MIN_FOCAL_PER_WIDTH * side, MAX_FOCAL_PER_WIDTH * side
        if not low <= f <= high:
            hint = (" - a focal length in millimetres? (f_px = f_mm x image width in px / "
                    "sensor width in mm)" if f < low else
                    " - a focal length in another unit, or for much larger images?")
            raise error(f"expected {axis} of {name} in pixels between {low:g} and {high:g} "
                        f"(a field of view of about 0.6 to 169 degrees for {w}x{h} images), "
                        f"got {f:g}{hint}")
    if not 1 / MAX_PIXEL_ASPECT <= fy / fx <= MAX_PIXEL_ASPECT:
        raise error(f"expected fy / fx of {name} between {1 / MAX_PIXEL_ASPECT:g} and "
                    f"{MAX_PIXEL_ASPECT:g} (square pixels give 1), got {fy:g} / {fx:g}")
    if not (-w <= cx <= 2 * w and -h <= cy <= 2 * h):
        raise error(f"expected the principal point (cx, cy) of {name} within one image size "
                    f"of the {w}x{h} image ([{-w}, {2 * w}] x [{-h}, {2 * h}] px), got "
                    f"({cx:g}, {cy:g}) - for another image size?")


def check_baseline(baseline_m: float, name: str = "baseline_m") -> None:
    """Raise unless a stereo baseline is within [:data:`MIN_BASELINE_M`,
    :data:`MAX_BASELINE_M`] metres; the message names the likely unit mistake."""
    if MIN_BASELINE_M <= baseline_m <= MAX_BASELINE_M:
        return
    units = [f"{unit} ({baseline_m * scale:g} m)"
             for unit, scale in (("millimetres", 1e-3), ("centimetres", 1e-2))
             if baseline_m > MAX_BASELINE_M
             and MIN_BASELINE_M <= baseline_m * scale <= MAX_BASELINE_M]
    hint = f" - in {' or '.join(units)}?" if units else ""
    raise CalibrationError(f"expected a stereo baseline ({name}) between {MIN_BASELINE_M:g} "
                           f"and {MAX_BASELINE_M:g} m (the rig's T and baseline_m are metres), "
                           f"got {baseline_m:g} m{hint}")


def check_overlap(fx_px: float, baseline_m: float, width_px: int) -> None:
    """Raise unless a point :data:`OVERLAP_DEPTH_M` away is seen in both views
    (``fx B / Z <= W``)."""
    if fx_px * baseline_m <= OVERLAP_DEPTH_M * width_px:
        return
    raise CalibrationError(
        f"expected a rig whose views overlap within {OVERLAP_DEPTH_M:g} m (fx x baseline <= "
        f"{OVERLAP_DEPTH_M:g} m x image width), got fx {fx_px:g} px x baseline "
        f"{baseline_m:g} m for {width_px} px wide images: a point {OVERLAP_DEPTH_M:g} m away "
        f"would be {fx_px * baseline_m / OVERLAP_DEPTH_M:g} px apart in the two views")


def _kind(node: cv2.FileNode) -> str:
    """What a FileStorage node holds, for a message."""
    if node.isMap():
        return "a map"
    if node.isSeq():
        return f"a list of {node.size()}"
    if node.isString():
        try:
            return f"the text {node.string()[:40]!r}"
        except UnicodeDecodeError:
            return "text that is not UTF-8"
    if node.isInt() or node.isReal():
        return f"the number {node.real():g}"
    return "an empty value"


def _node(fs: cv2.FileStorage, key: str, path: Path) -> cv2.FileNode | None:
    """The node for ``key`` at the top level of the file, or None where there is none."""
    try:
        node = fs.getNode(key)
    except cv2.error:  # the top level is not a map (a list, a scalar)
        raise CalibrationError(f"expected a rig file of named entries (image_width: ..., K1: "
                               f"...) in {path}, got another structure") from None
    return None if node.empty() else node


def _read_number(fs: cv2.FileStorage, key: str, path: Path) -> float | None:
    node = _node(fs, key, path)
    if node is None:
        return None
    if not node.isReal() and not node.isInt():
        raise CalibrationError(f"expected a number for '{key}' in {path}, got {_kind(node)}")
    value = float(node.real())
    if not np.isfinite(value):
        raise CalibrationError(f"expected a finite number for '{key}' in {path}, got {value}")
    return value


def _read_matrix(node: cv2.FileNode, name: str, path: Path) -> np.ndarray:
    """An ``!!opencv-matrix`` node as a float64 array (its rows and cols checked before
    OpenCV allocates them)."""
    form = ("an !!opencv-matrix {rows: R, cols: C, dt: d, data: [...]} for "
            f"'{name}' in {path}")
    if not node.isMap():
        raise CalibrationError(f"expected {form}, got {_kind(node)}")
    try:
        rows, cols = node.getNode("rows"), node.getNode("cols")
        shape = (rows.real(), cols.real()) if rows.isInt() and cols.isInt() else None
        if shape is None or not (1 <= shape[0] <= 16 and 1 <= shape[1] <= 16):
            raise CalibrationError(f"expected {form} with rows and cols from 1 to 16, got "
                                   f"rows {_kind(rows)}, cols {_kind(cols)}")
        with native_stderr() as captured:
            mat = node.mat()
    except cv2.error as exc:
        raise CalibrationError(f"expected {form}, got a map OpenCV cannot read as one "
                               f"({native_reason([], exc)})") from None
    if mat is None or not np.issubdtype(np.asarray(mat).dtype, np.number):
        reason = native_reason(captured)
        raise CalibrationError(f"expected {form}, got a map without a readable matrix"
                               + (f" ({reason})" if reason else ""))
    return np.asarray(mat, np.float64)


def load_rig(path: str | os.PathLike, alpha: float = 0.0) -> StereoRig:
    """Read a :class:`StereoRig` from an OpenCV FileStorage YAML/XML file.

    Raises :class:`CalibrationError` naming the file and key for a missing key, an entry of
    the wrong kind (a plain list or text where a matrix belongs), a non-finite number, values
    outside the plausibility bounds (:func:`check_intrinsics`, :func:`check_baseline`,
    :func:`check_overlap`, :data:`fruitloc._readers.MAX_IMAGE_SIDE_PX`) or a malformed file;
    :class:`InputError` for a missing, unreadable or oversized file. A folder holding
    ``left.yaml`` and ``right.yaml`` is read as ROS camera_info files
    (:mod:`fruitloc.camera._camera_info`).
    """
    folder = Path(path)
    if folder.is_dir() and all((folder / n).is_file() for n in CAMERA_INFO_NAMES):
        left, right = (folder / n for n in CAMERA_INFO_NAMES)
        try:
            return StereoRig(*read_camera_info_pair(left, right), alpha)
        except CalibrationError as exc:
            raise CalibrationError(f"{folder}: {exc}") from None
    path = check_file(path, "a rig file (or a folder of ROS camera_info left.yaml, right.yaml)")
    try:
        size = path.stat().st_size
        with open(path, "rb"):
            pass
    except OSError as exc:
        raise InputError(f"expected a rig file that can be read, got {exc.strerror or exc}: "
                         f"{path}") from None
    if size == 0:
        raise CalibrationError(f"expected an OpenCV FileStorage YAML/XML rig in {path}, got an "
                               "empty file (0 bytes)")
    if size > MAX_TEXT_FILE_BYTES:
        raise CalibrationError(f"expected a rig file of at most {MAX_TEXT_FILE_BYTES} bytes, "
                               f"got {size} bytes: {path}")
    with native_stderr() as captured:
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
            error = None
        except (cv2.error, SystemError) as exc:  # OpenCV 5 wraps parse errors in SystemError
            fs, error = None, exc
    if fs is None:
        raise CalibrationError(f"expected an OpenCV FileStorage YAML/XML rig in {path}, got a "
                               f"file OpenCV cannot parse ({native_reason(captured, error)})")
    try:
        return _parse_rig(fs, path, alpha)
    except UnicodeDecodeError:
        raise CalibrationError(f"expected a UTF-8 OpenCV FileStorage YAML/XML rig in {path}, got "
                               "text that is not UTF-8") from None
    finally:
        fs.release()


def _parse_rig(fs: cv2.FileStorage, path: Path, alpha: float) -> StereoRig:
    """The rig in an open FileStorage (load_rig's checks, key by key)."""
    if not fs.isOpened():
        raise CalibrationError(f"expected an OpenCV FileStorage YAML/XML rig in {path}, "
                               "got a file OpenCV cannot open")
    width, height = _read_number(fs, "image_width", path), _read_number(fs, "image_height", path)
    missing = [k for k, v in (("image_width", width), ("image_height", height)) if v is None]
    if missing:
        raise CalibrationError(f"expected keys image_width and image_height in {path}, "
                               f"got none for {', '.join(missing)}")
    image_wh = check_image_size(width, height, f"image_width, image_height of {path}",
                                CalibrationError)
    if _node(fs, "baseline_m", path) is not None:
        values = {k: _read_number(fs, k, path) for k in ("fx", "fy", "cx", "cy", "baseline_m")}
        missing = [k for k in ("fx", "cx", "cy", "baseline_m") if values[k] is None]
        if missing:
            raise CalibrationError(f"expected keys {', '.join(missing)} in rectified rig {path}")
        try:
            return StereoRig.rectified(image_wh, values["fx"], values["cx"], values["cy"],
                                       values["baseline_m"], values["fy"])
        except CalibrationError as exc:
            raise CalibrationError(f"{path}: {exc}") from None
    mats = {}
    for name, aliases in _ALIASES.items():
        node = next((n for n in (_node(fs, a, path) for a in aliases) if n is not None), None)
        if node is None:
            raise CalibrationError(f"expected key {' or '.join(aliases)} in {path}, got none "
                                   "(a rig needs K1, D1, K2, D2, R, T, image_width, "
                                   "image_height, or fx, cx, cy, baseline_m)")
        mat = _read_matrix(node, name, path)
        if name in _MATRIX_SHAPES and mat.size != np.prod(_MATRIX_SHAPES[name]):
            raise CalibrationError(f"expected {name} of shape {_MATRIX_SHAPES[name]} in {path}, "
                                   f"got shape {mat.shape}")
        mats[name] = mat.reshape(_MATRIX_SHAPES[name]) if name in _MATRIX_SHAPES else mat
    try:
        return StereoRig(image_wh, mats["K1"], mats["D1"], mats["K2"], mats["D2"], mats["R"],
                         mats["T"], alpha)
    except CalibrationError as exc:
        raise CalibrationError(f"{path}: {exc}") from None
