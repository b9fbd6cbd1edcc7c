"""A stereo rig as ROS camera_info YAML: one file per camera (``left.yaml``, ``right.yaml``), as
ROS 2's ``camera_calibration`` writes them, so a rig calibrated there works here as is::

    image_width: 640
    image_height: 480
    camera_name: left
    camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
    distortion_model: plumb_bob
    distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}
    rectification_matrix: {rows: 3, cols: 3, data: [...]}     # R1 (left) or R2 (right)
    projection_matrix: {rows: 3, cols: 4, data: [...]}         # P1 or P2; P2[0, 3] = -fx' B

``sensor_msgs/CameraInfo``'s own field names (``width``, ``height``, ``k``, ``d``, ``r``, ``p``,
flat lists) are read as well. The rig's ``R``, ``T`` come back from the two rectifications:
``R = R2^T R1`` and ``T = R2^T (P2[0, 3] / P2[0, 0], P2[1, 3] / P2[1, 1], 0)``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from fruitloc._readers import MAX_TEXT_FILE_BYTES, read_bytes
from fruitloc.errors import CalibrationError

#: The two files of a camera_info rig folder (camera_calibration's stereo output).
CAMERA_INFO_NAMES: tuple[str, str] = ("left.yaml", "right.yaml")
_FIELDS = {"K": ("camera_matrix", "k", "K"), "D": ("distortion_coefficients", "d", "D"),
           "R": ("rectification_matrix", "r", "R"), "P": ("projection_matrix", "p", "P")}
_SHAPES = {"K": (3, 3), "R": (3, 3), "P": (3, 4)}


def _matrix(doc: dict, name: str, path: Path) -> np.ndarray:
    key = next((k for k in _FIELDS[name] if k in doc), None)
    if key is None:
        raise CalibrationError(f"expected {' or '.join(_FIELDS[name])} in camera_info {path}, "
                               "got none")
    value = doc[key]
    data = value.get("data") if isinstance(value, dict) else value
    try:
        m = np.asarray(data, np.float64).ravel()
    except (TypeError, ValueError):
        raise CalibrationError(f"expected numbers in '{key}' of {path}, got {str(data)[:60]}") from None
    shape = _SHAPES.get(name)
    if not np.isfinite(m).all() or (shape is not None and m.size != shape[0] * shape[1]):
        raise CalibrationError(f"expected '{key}' of {path} as {shape or 'a list'} finite "
                               f"numbers, got {m.size} values")
    return m.reshape(shape) if shape else m


def _read(path: Path) -> tuple[tuple[int, int], dict[str, np.ndarray]]:
    import yaml

    text = read_bytes(path, "a camera_info file", MAX_TEXT_FILE_BYTES)
    try:
        doc = yaml.safe_load(text.decode("utf-8-sig"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"expected camera_info YAML in {path}, got a file YAML cannot "
                               f"parse ({' '.join(str(exc).split())[:120]})") from None
    if not isinstance(doc, dict):
        raise CalibrationError(f"expected camera_info YAML (a mapping) in {path}, got "
                               f"{type(doc).__name__}")
    model = doc.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial", ""):
        raise CalibrationError(f"expected the pinhole distortion model plumb_bob or "
                               f"rational_polynomial in {path}, got {model!r}")
    try:
        wh = (int(doc.get("image_width", doc.get("width"))),
              int(doc.get("image_height", doc.get("height"))))
    except (TypeError, ValueError):
        raise CalibrationError(f"expected image_width and image_height in {path}") from None
    return wh, {name: _matrix(doc, name, path) for name in _FIELDS}


def read_camera_info_pair(left_path: str | os.PathLike, right_path: str | os.PathLike
                          ) -> tuple[tuple[int, int], np.ndarray, np.ndarray, np.ndarray,
                                     np.ndarray, np.ndarray, np.ndarray]:
    """``(image_wh, K1, D1, K2, D2, R, T)`` of a camera_info pair (the module docstring's
    reconstruction); :func:`fruitloc.camera.load_rig` makes the rig of a folder of them."""
    (wh, left), (wh_right, right) = _read(Path(left_path)), _read(Path(right_path))
    if wh != wh_right:
        raise CalibrationError(f"expected both cameras of one image size, got {wh} in "
                               f"{left_path} and {wh_right} in {right_path}")
    P2 = right["P"]
    if not P2[0, 0] > 0 or P2[0, 3] == 0:
        raise CalibrationError(f"expected the right camera's projection_matrix in {right_path} "
                               f"with fx > 0 and P[0, 3] = -fx x baseline, got {P2.tolist()}")
    t_rect = np.array([P2[0, 3] / P2[0, 0], P2[1, 3] / P2[1, 1], 0.0])
    return (wh, left["K"], left["D"], right["K"], right["D"], right["R"].T @ left["R"],
            right["R"].T @ t_rect)


def _camera_info_text(name: str, wh: tuple[int, int], K, D, R, P) -> str:
    def block(m) -> str:
        m = np.atleast_2d(np.asarray(m, np.float64))
        return (f"{{rows: {m.shape[0]}, cols: {m.shape[1]}, data: "
                f"[{', '.join(repr(float(v)) for v in m.ravel())}]}}")

    D = np.asarray(D, np.float64).ravel()
    model = "plumb_bob" if D.size <= 5 else "rational_polynomial"
    D = np.pad(D, (0, (5 if D.size <= 5 else 8) - D.size)) if D.size in range(9) else D
    return (f"image_width: {wh[0]}\nimage_height: {wh[1]}\ncamera_name: {name}\n"
            f"camera_matrix: {block(K)}\ndistortion_model: {model}\n"
            f"distortion_coefficients: {block(D)}\nrectification_matrix: {block(R)}\n"
            f"projection_matrix: {block(P)}\n")


def write_camera_info(rig, folder: str | os.PathLike) -> tuple[Path, Path]:
    """Write a :class:`~fruitloc.camera.StereoRig` as ``left.yaml`` and ``right.yaml`` in
    ``folder`` (made if needed); returns their paths."""
    from fruitloc._io import write_text

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    R1, R2, P1, P2, _ = rig.rectify_matrices
    paths = tuple(folder / n for n in CAMERA_INFO_NAMES)
    for path, name, K, D, R, P in zip(paths, ("left", "right"), (rig.K1, rig.K2),
                                      (rig.D1, rig.D2), (R1, R2), (P1, P2)):
        write_text(path, _camera_info_text(name, rig.image_wh, K, D, R, P))
    return paths  # type: ignore[return-value]


__all__ = ["CAMERA_INFO_NAMES", "read_camera_info_pair", "write_camera_info"]
