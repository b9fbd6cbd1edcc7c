"""Annotated stereo pictures in the style of the papers' figures.

Left and right rectified views side by side: each localized apple's mask tinted and box drawn
in its own colour in both views, its feature points joined across the views by lines, its depth
written beside it; apples that were dropped are outlined in red with the reason.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from fruitloc.types import Fruit, Instances

_DROPPED_BGR = (0, 0, 255)
_FONT = cv2.FONT_HERSHEY_SIMPLEX  # built into OpenCV: no font file is needed


def _colour(i: int) -> tuple[int, int, int]:
    """A distinct bright colour per index (golden-angle hue steps)."""
    hsv = np.uint8([[[int(i * 137.5) % 180, 200, 255]]])
    return tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0])


def _label(canvas: np.ndarray, text: str, org: tuple[int, int], colour, scale: float) -> None:
    thick = max(1, round(2 * scale))
    (tw, th), base = cv2.getTextSize(text, _FONT, scale, thick)
    x = int(np.clip(org[0], 0, canvas.shape[1] - tw - 1))
    y = int(np.clip(org[1], th + 2, canvas.shape[0] - base - 1))
    cv2.rectangle(canvas, (x - 1, y - th - 2), (x + tw + 1, y + base), (0, 0, 0), -1)
    cv2.putText(canvas, text, (x, y), _FONT, scale, colour, thick, cv2.LINE_AA)


def _box(canvas, box, colour, dx: int, thick: int) -> None:
    x1, y1, x2, y2 = (int(round(v)) for v in box)
    cv2.rectangle(canvas, (x1 + dx, y1), (x2 - 1 + dx, y2 - 1), colour, thick)


def annotate_stereo(left_rect: np.ndarray, right_rect: np.ndarray, left: Instances,
                    right: Instances, fruits: Sequence[Fruit], *, left_only: Sequence[int] = (),
                    right_only: Sequence[int] = (), unmatched: Sequence[int] = (),
                    unlocalized: Sequence[int] = ()) -> np.ndarray:
    """Draw a localization result on the rectified pair.

    Parameters
    ----------
    left_rect, right_rect : ndarray (H, W, 3) uint8 BGR, the rectified images.
    left, right : Instances of each view; ``Fruit.left_index``/``right_index`` point into them.
    fruits : the localized apples (points and boxes in rectified pixels).
    left_only, right_only, unmatched, unlocalized : indices of dropped apples (left, right,
        left and left indices; ``unlocalized`` pairs were refused by the centre fit).

    Returns
    -------
    ndarray (H, 2W, 3) uint8 BGR: left view on the left, right view on the right.
    """
    h, w = left_rect.shape[:2]
    canvas = np.concatenate([left_rect, right_rect], axis=1).copy()
    scale = max(0.4, w / 1600)
    thick = max(1, round(w / 640))
    tint = canvas.copy()
    for k, fruit in enumerate(fruits):
        colour = _colour(k)
        for inst, index, dx in ((left, fruit.left_index, 0), (right, fruit.right_index, w)):
            if 0 <= index < len(inst):
                tint[:, dx:dx + w][inst.masks[index]] = colour
    canvas = cv2.addWeighted(tint, 0.35, canvas, 0.65, 0)
    for k, fruit in enumerate(fruits):
        colour = _colour(k)
        _box(canvas, fruit.box_left, colour, 0, thick)
        _box(canvas, fruit.box_right, colour, w, thick)
        for (ul, vl), (ur, vr) in zip(fruit.points_left, fruit.points_right):
            pl, pr = (int(round(ul)), int(round(vl))), (int(round(ur)) + w, int(round(vr)))
            cv2.line(canvas, pl, pr, colour, 1, cv2.LINE_AA)
            for p in (pl, pr):
                cv2.circle(canvas, p, thick + 2, (255, 255, 255), -1, cv2.LINE_AA)
                cv2.circle(canvas, p, thick + 1, colour, -1, cv2.LINE_AA)
        x1, y1 = fruit.box_left[0], fruit.box_left[1]
        _label(canvas, f"#{fruit.id} z={fruit.position_m[2]:.3f}m", (int(x1), int(y1) - 4),
               colour, scale)
    for reason, inst, indices, dx in (("no match", left, left_only, 0),
                                      ("not detected R", left, unmatched, 0),
                                      ("not one apple", left, unlocalized, 0),
                                      ("right only", right, right_only, w)):
        for i in indices:
            _box(canvas, inst.boxes_xyxy[i], _DROPPED_BGR, dx, thick)
            x1, _, _, y2 = inst.boxes_xyxy[i]
            _label(canvas, f"x {reason}", (int(x1) + dx, int(y2) + int(18 * scale)),
                   _DROPPED_BGR, scale * 0.8)
    _label(canvas, "left (rectified)", (8, 8), (255, 255, 255), scale)
    _label(canvas, "right (rectified)", (w + 8, 8), (255, 255, 255), scale)
    return canvas


def mark_target(canvas: np.ndarray, centre_rect_m: np.ndarray, radius_m: float, K: np.ndarray,
                caption: str, ok: bool) -> np.ndarray:
    """``canvas`` (an :func:`annotate_stereo` picture) with a named apple's true outline and
    centre drawn in its left half: ``centre_rect_m`` in the rectified left frame, ``K`` its
    camera matrix; green where ``ok``, else magenta, and ``caption`` beside it. Returns a copy."""
    out = canvas.copy()
    colour = (0, 220, 0) if ok else (255, 0, 255)
    scale = max(0.4, canvas.shape[1] / 3200)
    thick = max(1, round(canvas.shape[1] / 1280))
    z = float(centre_rect_m[2])
    if z > 0:
        u, v = _project(centre_rect_m, K)
        r_px = max(3, int(round(K[0, 0] * radius_m / z)))
        cv2.circle(out, (u, v), r_px, colour, thick, cv2.LINE_AA)
        cv2.drawMarker(out, (u, v), colour, cv2.MARKER_CROSS, 2 * thick + 8, thick, cv2.LINE_AA)
        _label(out, caption, (u - r_px, v + r_px + int(22 * scale)), colour, scale)
    else:
        _label(out, caption + " (behind the camera)", (8, int(40 * scale)), colour, scale)
    return out


def _project(point_m: np.ndarray, K: np.ndarray) -> tuple[int, int]:
    u, v, w = K @ np.asarray(point_m, float)
    return int(round(u / w)), int(round(v / w))


def annotate_pose(color_bgr: np.ndarray, instances: Instances, apples: Sequence, K: np.ndarray
                  ) -> np.ndarray:
    """Draw an RGB-D pose result on the colour image: each apple's outline in its own colour,
    its centre, and its pose as an arrow from the centre, one radius long, projected with the
    camera matrix ``K``; apples without a pose get a cross and "no calyx".

    apples : :class:`~fruitloc.rgbd.ApplePose` records (``index`` points into the
        ``apple`` instances of ``instances``).
    """
    canvas = color_bgr.copy()
    h, w = canvas.shape[:2]
    scale, thick = max(0.4, w / 1600), max(1, round(w / 640))
    masks = instances.of_label("apple").masks if "apple" in instances.label_names else instances.masks
    for k, apple in enumerate(apples):
        colour = _colour(k)
        if 0 <= apple.index < len(masks):
            contours, _ = cv2.findContours(masks[apple.index].astype(np.uint8), cv2.RETR_EXTERNAL,
                                           cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(canvas, contours, -1, colour, thick, cv2.LINE_AA)
        centre = _project(apple.position_m, K)
        cv2.circle(canvas, centre, thick + 2, colour, -1, cv2.LINE_AA)
        if apple.pose is not None:
            tip = _project(apple.position_m + apple.radius_m * 1.5 * np.asarray(apple.pose), K)
            cv2.arrowedLine(canvas, centre, tip, (255, 255, 255), thick + 2, cv2.LINE_AA,
                            tipLength=0.25)
            cv2.arrowedLine(canvas, centre, tip, colour, thick, cv2.LINE_AA, tipLength=0.25)
            text = f"#{apple.id} z={apple.position_m[2]:.3f}m"
        else:
            d = 3 * thick + 3
            for a, b in (((-d, -d), (d, d)), ((-d, d), (d, -d))):
                cv2.line(canvas, (centre[0] + a[0], centre[1] + a[1]),
                         (centre[0] + b[0], centre[1] + b[1]), _DROPPED_BGR, thick, cv2.LINE_AA)
            text = f"#{apple.id} no calyx"
        x1, y1 = apple.box[0], apple.box[1]
        _label(canvas, text, (int(x1), int(y1) - 4), colour, scale)
    return canvas
