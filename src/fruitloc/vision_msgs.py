"""``--format vision_msgs``: a ``locate`` or ``pose`` document as a JSON whose fields map one to
one onto ROS 2 ``vision_msgs/msg/Detection3DArray`` (vision_msgs 4), so that a ROS 2 node is a
thin wrapper: ``message_converter``-style field copying, no arithmetic.

::

    {"header": {"stamp": {"sec", "nanosec"}, "frame_id"},
     "detections": [{"header": (the same),
                     "results": [{"hypothesis": {"class_id": "apple", "score"},
                                  "pose": {"pose": {"position": {x, y, z},
                                                    "orientation": {x, y, z, w}},
                                           "covariance": [36 floats, row-major 6x6]}}],
                     "bbox": {"center": (the pose), "size": {x, y, z}},
                     "id": "0"}]}

- ``frame_id``: the base frame when the document has one (``--base-from-camera``: positions,
  poses and covariances are then the base frame's), else the camera's optical frame with
  REP-103's ``_optical_frame`` suffix (``left_camera_optical_frame``).
- ``position``: the apple's centre, metres. ``orientation``: the rotation that takes the frame's
  x axis onto the apple's pose (centre -> calyx), the shortest one; identity where the apple
  has no pose.
- ``covariance``: position block the apple's ``position_cov_m2``; the rotation block, radians^2,
  :data:`POSE_VARIANCE_RAD2` on its diagonal for an apple with a pose and
  :data:`UNKNOWN_VARIANCE` without (the ROS convention for "not measured" being a very large
  variance); -1 on the diagonal of a block that is unknown because the document has no
  covariance at all (an RGB-D document).
- ``bbox.size``: the diameter along each axis (the sphere's box).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Rotation variance of a pose (radians^2): (5 degrees)^2, about the stereo benchmark's mean
#: angle error on partly visible basins (bench/results/pose.md).
POSE_VARIANCE_RAD2 = math.radians(5.0) ** 2
#: Rotation variance where an apple has no pose: it is not measured.
UNKNOWN_VARIANCE = 1e6
CLASS_ID = "apple"


def _quaternion_from_x(axis) -> dict[str, float]:
    """The shortest rotation taking (1, 0, 0) onto the unit vector ``axis``, as x y z w."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    w = 1.0 + a[0]
    if w < 1e-12:                                     # opposite: half a turn about z
        return {"x": 0.0, "y": 0.0, "z": 1.0, "w": 0.0}
    q = np.array([0.0, -a[2], a[1], w])               # (x, y, z) = (1,0,0) x a, w = 1 + a.x
    q /= np.linalg.norm(q)
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _covariance(fruit: dict, base: bool, has_pose: bool) -> list[float]:
    cov = np.full((6, 6), 0.0)
    pos = fruit.get("position_base_cov_m2" if base else "position_cov_m2")
    if pos is not None and all(v is not None for row in pos for v in row):
        cov[:3, :3] = np.asarray(pos, dtype=np.float64)
    else:
        cov[:3, :3] = np.diag([-1.0, -1.0, -1.0])
    cov[3:, 3:] = np.eye(3) * (POSE_VARIANCE_RAD2 if has_pose else UNKNOWN_VARIANCE)
    return [float(v) for v in cov.ravel()]


def to_vision_msgs(doc: dict[str, Any]) -> dict[str, Any]:
    """The ``Detection3DArray`` form of a ``locate`` or ``pose`` document (see the module
    docstring)."""
    base = "base_frame" in doc
    frame_id = doc["base_frame"] if base else f"{doc['frame']}_frame"
    stamp = float(doc.get("stamp") or 0.0)
    sec = int(math.floor(stamp))
    header = {"stamp": {"sec": sec, "nanosec": int(round((stamp - sec) * 1e9)) % 1_000_000_000},
              "frame_id": frame_id}
    detections = []
    for fruit in doc["fruits"]:
        position = fruit["position_base_m" if base else "position_m"]
        pose = fruit.get("pose_base" if base else "pose")
        orientation = (_quaternion_from_x(pose) if pose is not None
                       else {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0})
        centre = {"position": dict(zip("xyz", (float(v) for v in position))),
                  "orientation": orientation}
        d = float(fruit["diameter_m"]) if fruit.get("diameter_m") is not None else 0.0
        detections.append({
            "header": header,
            "results": [{"hypothesis": {"class_id": CLASS_ID, "score": float(fruit["score"])},
                         "pose": {"pose": centre,
                                  "covariance": _covariance(fruit, base, pose is not None)}}],
            "bbox": {"center": centre, "size": {"x": d, "y": d, "z": d}},
            "id": str(fruit["id"]),
        })
    return {"header": header, "detections": detections}


__all__ = ["CLASS_ID", "POSE_VARIANCE_RAD2", "UNKNOWN_VARIANCE", "to_vision_msgs"]
