"""The robot's frames: ``base_from_camera``, the rigid transform that takes a point from the
camera's optical frame (x right, y down, z forward: REP-103's ``_optical`` convention) into
the robot's base frame (REP-105's ``base_link``: x forward, y left, z up).

A transform file (YAML or JSON; ``--base-from-camera FILE``) holds one of:

- ``translation`` [x, y, z] metres (or {x, y, z}) and ``rotation`` as a unit quaternion
  [x, y, z, w] (ROS ``geometry_msgs/Quaternion`` order; or {x, y, z, w});
- ``matrix``: the 4x4 homogeneous matrix, row by row (last row 0 0 0 1);
- a ROS ``geometry_msgs/TransformStamped`` as ``ros2 topic echo /tf_static`` prints one
  (``header: frame_id``, ``child_frame_id``, ``transform: translation, rotation``);

and optionally ``frame_id`` (the base frame's name; default ``base_link``).

>>> t = RigidTransform.from_dict({"translation": [0.1, 0, 0.5], "rotation": [0, 0, 0, 1]})
>>> t.apply([[0.0, 0.0, 1.0]]).tolist()
[[0.1, 0.0, 1.5]]
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fruitloc.errors import CalibrationError, FruitlocWarning

#: The base frame's name when the file gives none (REP-105).
DEFAULT_BASE_FRAME = "base_link"
#: A quaternion may be off unit length by this much (rounding in a file); it is normalised.
QUATERNION_NORM_TOL = 1e-3
#: A matrix's rotation part must be orthonormal to this (R^T R - I, max abs).
ORTHONORMAL_TOL = 1e-6
#: A translation longer than this gets a warning (millimetres given as metres): a robot's
#: camera is metres from its base, not tens (a map frame may be further: only a warning).
FAR_TRANSLATION_M = 20.0


def _vector(value, n: int, what: str, where: str) -> np.ndarray:
    if isinstance(value, dict):
        keys = "xyzw"[:n]
        try:
            value = [value[k] for k in keys]
        except KeyError:
            raise CalibrationError(f"expected {what} with keys {', '.join(keys)}, got "
                                   f"{sorted(value)}: {where}") from None
    if isinstance(value, bool) or (isinstance(value, (list, tuple))
                                   and any(isinstance(v, bool) for v in value)):
        raise CalibrationError(f"expected {what} as {n} numbers, got {value!r}: {where}")
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise CalibrationError(f"expected {what} as {n} numbers, got {value!r}: {where}") from None
    if arr.shape != (n,) or not np.isfinite(arr).all():
        raise CalibrationError(f"expected {what} as {n} finite numbers, got {value!r}: {where}")
    return arr


def rotation_from_quaternion(q_xyzw) -> np.ndarray:
    """The 3x3 rotation of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = (float(v) for v in q_xyzw)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def read_document(path: str | os.PathLike, what: str):
    """The YAML (or JSON, which is YAML) document of a small file; errors name the file."""
    import yaml

    from fruitloc._readers import MAX_TEXT_FILE_BYTES, read_bytes

    path = Path(path)
    text = read_bytes(path, what, MAX_TEXT_FILE_BYTES).decode("utf-8", "replace")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CalibrationError(f"expected YAML or JSON, got a parse error "
                               f"({' '.join(str(exc).split())[:120]}): {path}") from None


def quaternion_from_rotation(rotation) -> np.ndarray:
    """The unit quaternion ``(x, y, z, w)``, ``w >= 0``, of a 3x3 rotation (Shepperd's method:
    from the largest of the four squared components, for accuracy near 180 degrees)."""
    m = np.asarray(rotation, dtype=np.float64)
    t = np.trace(m)
    squares = np.array([1 + 2 * m[0, 0] - t, 1 + 2 * m[1, 1] - t, 1 + 2 * m[2, 2] - t, 1 + t])
    k = int(np.argmax(squares))
    q = np.empty(4)
    q[k] = 0.5 * np.sqrt(squares[k])
    f = 0.25 / q[k]
    if k == 3:
        q[:3] = f * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    else:
        i, j, n = k, (k + 1) % 3, (k + 2) % 3
        q[j] = f * (m[j, i] + m[i, j])
        q[n] = f * (m[n, i] + m[i, n])
        q[3] = f * (m[n, j] - m[j, n])
    return q if q[3] >= 0 else -q


@dataclass(frozen=True, eq=False)
class RigidTransform:
    """``p_parent = R p_child + t``: ``rotation`` (3, 3), ``translation_m`` (3,);
    ``parent_frame`` the frame it maps into (the base)."""

    rotation: np.ndarray
    translation_m: np.ndarray
    parent_frame: str = DEFAULT_BASE_FRAME

    @classmethod
    def from_dict(cls, doc: dict, where: str = "<dict>") -> RigidTransform:
        if not isinstance(doc, dict):
            raise CalibrationError(f"expected a transform as a mapping, got "
                                   f"{type(doc).__name__}: {where}")
        frame = doc.get("frame_id") or (doc.get("header") or {}).get("frame_id") \
            or DEFAULT_BASE_FRAME
        body = doc.get("transform", doc)
        if "matrix" in body:
            try:
                m = np.asarray(body["matrix"], dtype=np.float64)
            except (TypeError, ValueError):
                m = np.empty(0)
            if m.shape != (4, 4) or not np.isfinite(m).all():
                raise CalibrationError(f"expected matrix as 4x4 finite numbers, got "
                                       f"{body['matrix']!r}: {where}")
            rot, t = m[:3, :3], m[:3, 3]
            if not np.allclose(m[3], [0, 0, 0, 1]):
                raise CalibrationError(f"expected the matrix's last row 0 0 0 1, got "
                                       f"{m[3].tolist()}: {where}")
            err = float(np.abs(rot.T @ rot - np.eye(3)).max())
            if err > ORTHONORMAL_TOL or np.linalg.det(rot) < 0:
                raise CalibrationError(f"expected a rotation (orthonormal, determinant +1) in "
                                       f"the matrix, got R^T R off I by {err:.3g}, det "
                                       f"{np.linalg.det(rot):.3g}: {where}")
            return cls(rot, t, str(frame))
        if "translation" not in body or "rotation" not in body:
            raise CalibrationError(f"expected translation and rotation (quaternion x y z w), "
                                   f"or matrix, got keys {sorted(body)}: {where}")
        t = _vector(body["translation"], 3, "translation (metres)", where)
        if np.linalg.norm(t) > FAR_TRANSLATION_M:
            warnings.warn(f"{where}: the camera is {np.linalg.norm(t):.4g} m from "
                          f"{frame}: a translation in millimetres? (the file's unit is "
                          "metres)", FruitlocWarning, stacklevel=2)
        q = _vector(body["rotation"], 4, "rotation (quaternion x y z w)", where)
        norm = float(np.linalg.norm(q))
        if abs(norm - 1) > QUATERNION_NORM_TOL:
            raise CalibrationError(f"expected a unit quaternion (x y z w), got one of norm "
                                   f"{norm:.6g}: {where}")
        return cls(rotation_from_quaternion(q / norm), t, str(frame))

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> RigidTransform:
        """Read a transform file (see the module docstring)."""
        return cls.from_dict(read_document(path, "a transform file"), str(path))

    def to_dict(self) -> dict:
        """The file form :meth:`from_dict` reads (translation + quaternion x y z w)."""
        return {"frame_id": self.parent_frame,
                "translation": [float(v) for v in self.translation_m],
                "rotation": [float(v) for v in quaternion_from_rotation(self.rotation)]}

    @property
    def matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = self.rotation, self.translation_m
        return m

    def apply(self, points_m) -> np.ndarray:
        """Points (N, 3) or (3,) from the child frame into the parent frame."""
        p = np.asarray(points_m, dtype=np.float64)
        return p @ self.rotation.T + self.translation_m

    def rotate(self, vectors) -> np.ndarray:
        """Directions (N, 3) or (3,) (a pose axis): rotated, not translated."""
        return np.asarray(vectors, dtype=np.float64) @ self.rotation.T

    def rotate_covariance(self, cov_m2) -> np.ndarray:
        """A 3x3 position covariance in the parent frame: ``R C R^T``."""
        c = np.asarray(cov_m2, dtype=np.float64)
        return self.rotation @ c @ self.rotation.T


__all__ = ["DEFAULT_BASE_FRAME", "RigidTransform", "quaternion_from_rotation",
           "rotation_from_quaternion"]
