"""A rendered checkerboard shared by the calibration and hand-eye tests."""

from __future__ import annotations

import cv2
import numpy as np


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
