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
import tempfile
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from fruitloc.errors import CalibrationError, InputError

_MATRIX_SHAPES = {"K1": (3, 3), "K2": (3, 3), "R": (3, 3), "T": (3, 1)}
_ALIASES = {"K1": ("K1", "M1"), "K2": ("K2", "M2"), "D1": ("D1",), "D2": ("D2",),
            "R": ("R",), "T": ("T",)}
# A rig whose rotation and distortion are this close to none is treated as already rectified,
# so its images are used as they are instead of being resampled.
_RECTIFIED_TOL = 1e-9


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
        w, h = (int(v) for v in self.image_wh)
        if w <= 0 or h <= 0:
            raise CalibrationError(f"expected a positive image size, got {w}x{h}")
        object.__setattr__(self, "image_wh", (w, h))
        for name in ("K1", "D1", "K2", "D2", "R", "T"):
            value = np.asarray(getattr(self, name), np.float64)
            if name.startswith("D"):
                value = value.reshape(-1)
            elif name == "T":
                value = value.reshape(3)
            if name in ("K1", "K2", "R") and value.shape != (3, 3):
                raise CalibrationError(f"expected {name} of shape (3, 3), got {value.shape}")
            if not np.isfinite(value).all():
                raise CalibrationError(f"expected finite numbers in {name}, got {value.tolist()}")
            object.__setattr__(self, name, value)
        for name in ("K1", "K2"):
            K = getattr(self, name)
            if K[0, 0] <= 0 or K[1, 1] <= 0:
                raise CalibrationError(f"expected positive focal lengths in {name}, got {K.tolist()}")
        if abs(np.linalg.det(self.R) - 1) > 1e-3:
            raise CalibrationError(f"expected R to be a rotation (det 1), got det {np.linalg.det(self.R):.4f}")
        right_in_left = -self.R.T @ self.T
        if right_in_left[0] <= 0:
            raise CalibrationError(
                "expected the right camera to the right of the left one (baseline > 0, "
                f"T[0] < 0 in metres), got the right camera at x = {right_in_left[0]:.4f} m "
                "in the left frame; are left and right swapped?")

    @classmethod
    def rectified(cls, image_wh: tuple[int, int], fx: float, cx: float, cy: float,
                  baseline_m: float, fy: float | None = None) -> StereoRig:
        """A rig that is already rectified: identical pinhole cameras side by side."""
        if not (np.isfinite([fx, cx, cy, baseline_m]).all() and fx > 0):
            raise CalibrationError(f"expected finite fx > 0, cx, cy, baseline_m, got {fx}, {cx}, {cy}, {baseline_m}")
        if baseline_m <= 0:
            raise CalibrationError(f"expected baseline_m > 0, got {baseline_m}")
        K = np.array([[fx, 0, cx], [0, fx if fy is None else fy, cy], [0, 0, 1.0]])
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
    def rectification(self) -> Rectification:
        """``cv2.stereoRectify`` (zero disparity at infinity) and its remap tables."""
        w, h = self.image_wh
        if self.is_rectified:
            K, b = self.K1, float(-self.T[0])
            Q = np.array([[1, 0, 0, -K[0, 2]], [0, 1, 0, -K[1, 2]], [0, 0, 0, K[0, 0]],
                          [0, 0, 1 / b, 0]])
            return Rectification(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), b,
                                 np.eye(3), Q, (w, h))
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
            self.K1, self.D1, self.K2, self.D2, (w, h), self.R, self.T.reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY, alpha=self.alpha)
        if abs(P2[1, 3]) > abs(P2[0, 3]):
            raise CalibrationError("expected a horizontal stereo rig, got a vertical one "
                                   f"(T = {self.T.tolist()} m)")
        baseline_m = float(-P2[0, 3] / P2[0, 0])
        maps = (*cv2.initUndistortRectifyMap(self.K1, self.D1, R1, P1, (w, h), cv2.CV_16SC2),
                *cv2.initUndistortRectifyMap(self.K2, self.D2, R2, P2, (w, h), cv2.CV_16SC2))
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
        path = Path(path)
        suffix = path.suffix if path.suffix in (".xml", ".yaml", ".yml") else ".yaml"
        fd, tmp = tempfile.mkstemp(suffix=suffix, dir=path.parent or ".")
        os.close(fd)
        try:
            fs = cv2.FileStorage(tmp, cv2.FILE_STORAGE_WRITE)
            fs.write("image_width", self.image_wh[0])
            fs.write("image_height", self.image_wh[1])
            for name in ("K1", "D1", "K2", "D2", "R"):
                fs.write(name, getattr(self, name).reshape(_MATRIX_SHAPES.get(name, (1, -1))))
            fs.write("T", self.T.reshape(3, 1))
            fs.release()
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)


def _read_number(fs: cv2.FileStorage, key: str, path: Path) -> float | None:
    node = fs.getNode(key)
    if node.empty():
        return None
    if not node.isReal() and not node.isInt():
        raise CalibrationError(f"expected a number for '{key}' in {path}, got something else")
    return float(node.real())


def load_rig(path: str | os.PathLike, alpha: float = 0.0) -> StereoRig:
    """Read a :class:`StereoRig` from an OpenCV FileStorage YAML/XML file.

    Raises :class:`CalibrationError` naming the file and key for a missing key, a non-finite
    number, a non-positive baseline or a malformed file.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"expected a rig file, got no file at {path}")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # OpenCV 5 wraps parse errors in SystemError
        reason = str(exc.__cause__ or exc).strip().splitlines()[-1]
        raise CalibrationError(f"expected an OpenCV FileStorage YAML/XML rig in {path}, got a file "
                               f"OpenCV cannot parse ({reason})") from None
    try:
        if not fs.isOpened():
            raise CalibrationError(f"expected an OpenCV FileStorage YAML/XML rig in {path}, "
                                   "got a file OpenCV cannot open")
        width, height = _read_number(fs, "image_width", path), _read_number(fs, "image_height", path)
        missing = [k for k, v in (("image_width", width), ("image_height", height)) if v is None]
        if missing:
            raise CalibrationError(f"expected keys image_width and image_height in {path}, "
                                   f"got none for {', '.join(missing)}")
        image_wh = (int(width), int(height))
        if not fs.getNode("baseline_m").empty():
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
            node = next((fs.getNode(a) for a in aliases if not fs.getNode(a).empty()), None)
            if node is None:
                raise CalibrationError(f"expected key {' or '.join(aliases)} in {path}, got none "
                                       "(a rig needs K1, D1, K2, D2, R, T, image_width, "
                                       "image_height, or fx, cx, cy, baseline_m)")
            mat = node.mat()
            if mat is None:
                raise CalibrationError(f"expected an opencv-matrix for '{name}' in {path}")
            if name in _MATRIX_SHAPES and mat.size != np.prod(_MATRIX_SHAPES[name]):
                raise CalibrationError(f"expected {name} of shape {_MATRIX_SHAPES[name]} in {path}, "
                                       f"got shape {mat.shape}")
            mats[name] = mat.reshape(_MATRIX_SHAPES[name]) if name in _MATRIX_SHAPES else mat
    finally:
        fs.release()
    try:
        return StereoRig(image_wh, mats["K1"], mats["D1"], mats["K2"], mats["D2"], mats["R"],
                         mats["T"], alpha)
    except CalibrationError as exc:
        raise CalibrationError(f"{path}: {exc}") from None
