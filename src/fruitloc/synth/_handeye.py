"""Rendered hand-eye calibration sets (``fruitloc synth handeye``): a checkerboard seen by a
camera on a robot's flange (eye-in-hand, the board fixed in the base) or fixed beside the robot
(eye-to-hand, the board on the flange), with the flange's pose at each view and the true
transform, so that ``fruitloc handeye`` can be tried, and checked, without an arm."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import yaml

from fruitloc._io import write_image, write_text
from fruitloc.camera._handeye import MODES
from fruitloc.camera._transform import DEFAULT_BASE_FRAME, RigidTransform
from fruitloc.errors import expect

#: The board of the rendered views: 9x6 inner corners, 25 mm squares.
BOARD = (9, 6)
SQUARE_M = 0.025
#: Board views tilted up to this much and this far away: hand-eye needs rotation between the
#: views (docs/guide.md, *Hand-eye*), and the board must fill a good part of the image.
VIEW_TILT_DEG = 35.0
VIEW_DISTANCE_M = (0.5, 0.7)


def render_checkerboard(K: np.ndarray, camera_from_board: np.ndarray, board: tuple[int, int],
                        square_m: float, image_wh: tuple[int, int] = (640, 480)) -> np.ndarray:
    """A grey view through ``K`` of a checkerboard with ``board`` inner corners (cols, rows) of
    ``square_m`` squares, its inner corner 0 at the board's origin, seen from
    ``camera_from_board`` (4x4)."""
    px, margin = 40, 40
    cols, rows = board[0] + 1, board[1] + 1
    tex = np.full((rows * px + 2 * margin, cols * px + 2 * margin), 255, np.uint8)
    for r in range(rows):
        for c in range(cols):
            if (r + c) % 2 == 0:
                tex[margin + r * px: margin + (r + 1) * px, margin + c * px: margin + (c + 1) * px] = 0
    s = square_m / px                     # texture pixel -> board metres, origin at corner 0
    # texture pixel centres are at integers: the first inner corner at margin + px - 0.5
    o = (margin + px - 0.5) * s
    A = np.array([[s, 0, -o], [0, s, -o], [0, 0, 1]])
    R, t = camera_from_board[:3, :3], camera_from_board[:3, 3]
    H = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ A
    return cv2.warpPerspective(tex, H, image_wh, flags=cv2.INTER_LINEAR, borderValue=128)


def random_pose(rng: np.random.Generator, tilt_deg: float, t_m) -> np.ndarray:
    """A 4x4 pose rotated about a random axis by up to ``tilt_deg``, translated by ``t_m``."""
    axis = rng.normal(size=3)
    m = np.eye(4)
    m[:3, :3] = cv2.Rodrigues(axis / np.linalg.norm(axis)
                              * np.radians(rng.uniform(-tilt_deg, tilt_deg)))[0]
    m[:3, 3] = t_m
    return m


def board_views(rng: np.random.Generator, n: int, board: tuple[int, int],
                square_m: float) -> list[np.ndarray]:
    """``n`` camera_from_board poses looking at the board's centre (:data:`VIEW_TILT_DEG`,
    :data:`VIEW_DISTANCE_M`)."""
    centre = np.array([(board[0] - 1) * square_m / 2, (board[1] - 1) * square_m / 2, 0])
    views = []
    for _ in range(n):
        m = random_pose(rng, VIEW_TILT_DEG, [0, 0, 0])
        m[:3, 3] = -m[:3, :3] @ centre + [rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03),
                                          rng.uniform(*VIEW_DISTANCE_M)]
        views.append(m)
    return views


def synth_handeye(out_dir: str | os.PathLike, count: int = 12, seed: int = 0, *,
                  mode: str = "eye-in-hand", image_wh: tuple[int, int] = (640, 480),
                  board: tuple[int, int] = BOARD, square_m: float = SQUARE_M) -> Path:
    """Write ``count`` board views into ``out_dir``: ``view_NN.png``, ``poses.yaml`` (the
    flange in the base at each view, ``fruitloc handeye --robot-poses``' form),
    ``intrinsics.yaml`` and ``truth.yaml``: the transform ``fruitloc handeye`` should find
    (``flange_from_camera``, frame ``tool0``, eye-in-hand; ``base_from_camera``, frame
    ``base_link``, eye-to-hand). Same seed, same files. Returns ``out_dir``."""
    expect(mode in MODES, f"mode among {list(MODES)}", repr(mode))
    expect(int(count) >= 3, "count >= 3 (hand-eye needs at least 3 views)", count)
    rng = np.random.default_rng(seed)
    w, h = image_wh
    f = 0.9375 * w                        # 600 px at 640: a 56-degree field of view
    K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]])
    views = board_views(rng, int(count), board, square_m)
    if mode == "eye-in-hand":
        truth = random_pose(rng, 60, [0.05, -0.02, 0.1])        # flange_from_camera
        base_from_board = random_pose(rng, 10, [0.8, 0.1, 0.2])
        flanges = [base_from_board @ np.linalg.inv(c) @ np.linalg.inv(truth) for c in views]
        frame = "tool0"
    else:
        truth = random_pose(rng, 60, [0.4, 0.0, 1.2])           # base_from_camera
        flange_from_board = random_pose(rng, 10, [0.0, 0.0, 0.05])
        flanges = [truth @ c @ np.linalg.inv(flange_from_board) for c in views]
        frame = DEFAULT_BASE_FRAME
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for k, c in enumerate(views):
        write_image(out / f"view_{k:02d}.png", render_checkerboard(K, c, board, square_m, (w, h)))
    poses = [RigidTransform(m[:3, :3], m[:3, 3]).to_dict() for m in flanges]
    write_text(out / "poses.yaml", yaml.safe_dump({"poses": poses}, sort_keys=False))
    write_text(out / "intrinsics.yaml", yaml.safe_dump(
        {"width": w, "height": h, "fx": float(f), "fy": float(f), "cx": w / 2, "cy": h / 2}))
    doc = {**RigidTransform(truth[:3, :3], truth[:3, 3], frame).to_dict(), "mode": mode,
           "board": f"{board[0]}x{board[1]}", "square_m": square_m}
    write_text(out / "truth.yaml", yaml.safe_dump(doc, sort_keys=False))
    return out


__all__ = ["BOARD", "SQUARE_M", "board_views", "random_pose", "render_checkerboard",
           "synth_handeye"]
