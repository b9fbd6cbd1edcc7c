"""Apple stereo matching by template matching on the epipolar band (paper 000 s2.5).

For each left apple, its box crop of the rectified left image is the template. It slides over
the rectified right image inside the *epipolar band* (paper 000 s2.5, paper 001 s2.5): columns
``[0, X2]`` (a point's right-image column is left of its left-image column, ``d = uL - uR > 0``)
and rows ``[Y1, Y2]`` of the left box, widened by ``band_slack_px`` rows each way for imperfect
rectification. The cost is OpenCV's ``TM_SQDIFF_NORMED`` (paper 000 Eq. 5, in [0, 1], 0 is a
perfect match); the minimum gives the *matched box* (the left box moved by the best offset). A
minimum above ``max_cost`` is refused: the apple is hidden or outside the right view
(``left_only``). Each matched box is then associated with the right detection of largest IoU
(paper 000 Eq. 6); below ``min_iou`` it is ``unmatched`` (matched, but not detected on the right).
Association is one-to-one: when several left apples pick the same right detection, the one
with the larger IoU keeps it (then the lower cost, then the lower index) and the others are
``unmatched``. Right detections no left apple took are ``right_only``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from fruitloc.errors import expect
from fruitloc.metrics._detection import box_iou

#: Default cost above which a template match is refused. TM_SQDIFF_NORMED is
#: ``sum (T - I)^2 / sqrt(sum T^2 * sum I^2)``. A true match differs only by sensor noise and the
#: two cameras' small gain differences: for noise sigma 5 grey levels and a 10 % gain change on
#: a mean level of 100 it costs about ``(2 * 5**2 + 10**2) / 100**2 = 0.015``. An unrelated
#: patch of similar brightness (mean mu, contrast sigma) costs about
#: ``2 sigma^2 / (mu^2 + sigma^2)``, 0.2-0.3 for foliage (mu 100, sigma 40-50). 0.1 sits between
#: the two; the synthetic tests measure true matches below 0.02 and a hidden apple above 0.1.
DEFAULT_MAX_COST = 0.1
#: Default IoU below which a matched box is not the same apple as a right detection (paper 000
#: keeps the largest IoU without a floor; a floor stops a far-off detection being taken).
DEFAULT_MIN_IOU = 0.3
#: Default rows of slack above and below the left box's rows: a good rectification leaves
#: under 1 px of row error, so 2 px covers it while keeping the band narrow.
DEFAULT_BAND_SLACK_PX = 2


@dataclass(frozen=True)
class StereoPair:
    """One left apple matched to one right detection.

    ``matched_box_xyxy`` is where the left template matched in the right image (pixels), ``cost``
    its TM_SQDIFF_NORMED cost in [0, 1], ``iou`` its IoU with the right detection's box.
    """

    left: int
    right: int
    matched_box_xyxy: tuple[float, float, float, float]
    cost: float
    iou: float


@dataclass(frozen=True, eq=False)
class StereoMatches:
    """Result of :func:`match_apples`.

    Attributes
    ----------
    pairs : tuple of :class:`StereoPair`, sorted by left index.
    left_only : tuple of int, left indices whose template match was refused (cost > max_cost).
    right_only : tuple of int, right indices no left apple was associated with.
    unmatched : tuple of int, left indices that matched in the image but were associated with
        no right detection (IoU < min_iou, or lost the one-to-one rule).
    matched_boxes_xyxy : ndarray of shape (N, 4), float64, every left apple's best match
        position in the right image (also for refused ones), pixels.
    costs : ndarray of shape (N,), float64, every left apple's minimum cost (NaN if none).
    """

    pairs: tuple[StereoPair, ...]
    left_only: tuple[int, ...]
    right_only: tuple[int, ...]
    unmatched: tuple[int, ...]
    matched_boxes_xyxy: np.ndarray
    costs: np.ndarray

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)

    @property
    def n_left_only(self) -> int:
        return len(self.left_only)

    @property
    def n_right_only(self) -> int:
        return len(self.right_only)

    @property
    def n_unmatched(self) -> int:
        return len(self.unmatched)


def _int_box(box_xyxy: np.ndarray) -> tuple[int, int, int, int]:
    """The pixel rectangle ``[c0, c1) x [r0, r1)`` covering a float box."""
    return (math.floor(box_xyxy[0]), math.floor(box_xyxy[1]),
            math.ceil(box_xyxy[2]), math.ceil(box_xyxy[3]))


def search_band(box_xyxy: np.ndarray, image_wh: tuple[int, int],
                slack_px: int = DEFAULT_BAND_SLACK_PX,
                max_disparity_px: float | None = None) -> tuple[int, int, int, int]:
    """The epipolar band of a left box in the right image, as half-open pixel bounds.

    Parameters
    ----------
    box_xyxy : ``(X1, Y1, X2, Y2)`` of the left box, pixels.
    image_wh : ``(W, H)`` of the right image.
    slack_px : rows added above and below (imperfect rectification), >= 0.
    max_disparity_px : optional; when given the band starts at ``X1 - max_disparity_px``
        instead of column 0 (a speed-up for a known nearest depth).

    Returns
    -------
    ``(x0, x1, y0, y1)``: the band is ``image[y0:y1, x0:x1]``; ``x0 = 0``, ``x1 = ceil(X2)``,
    ``y0 = floor(Y1) - slack``, ``y1 = ceil(Y2) + slack``, clipped to the image.

    >>> search_band((100.0, 50.5, 140.0, 90.2), (640, 480), 2)
    (0, 140, 48, 93)
    """
    w, h = int(image_wh[0]), int(image_wh[1])
    expect(slack_px >= 0, "slack_px >= 0", slack_px)
    c0, r0, c1, r1 = _int_box(np.asarray(box_xyxy, np.float64))
    x0 = 0 if max_disparity_px is None else max(0, math.floor(box_xyxy[0] - max_disparity_px))
    return x0, min(w, c1), max(0, r0 - int(slack_px)), min(h, r1 + int(slack_px))


def _as_image(image: np.ndarray, name: str) -> np.ndarray:
    img = np.asarray(image)
    expect(img.ndim in (2, 3) and img.dtype in (np.uint8, np.float32),
           f"{name} as a uint8 or float32 image of shape (H, W) or (H, W, C)",
           f"{img.dtype} of shape {img.shape}")
    return img


def _as_boxes(boxes: object, name: str, wh: tuple[int, int]) -> np.ndarray:
    arr = np.asarray(boxes, np.float64)
    if arr.size == 0:
        return np.zeros((0, 4))
    expect(arr.ndim == 2 and arr.shape[1] == 4, f"{name} of shape (N, 4)", f"shape {arr.shape}")
    w, h = wh
    ok = (arr[:, 0] >= 0) & (arr[:, 1] >= 0) & (arr[:, 2] <= w) & (arr[:, 3] <= h)
    ok &= (arr[:, 0] < arr[:, 2]) & (arr[:, 1] < arr[:, 3])
    expect(bool(ok.all()), f"{name} with 0 <= x1 < x2 <= {w}, 0 <= y1 < y2 <= {h}",
           arr[~ok][:1].tolist())
    return arr


def match_template_in_band(left_image: np.ndarray, right_image: np.ndarray,
                           box_xyxy: np.ndarray, slack_px: int = DEFAULT_BAND_SLACK_PX,
                           max_disparity_px: float | None = None
                           ) -> tuple[np.ndarray, float]:
    """Best TM_SQDIFF_NORMED match of one left box crop inside its epipolar band.

    Images are already validated and of one size. Returns ``(matched_box_xyxy (4,), cost)``:
    the left box shifted by the best offset, and the minimum cost (NaN when OpenCV gives a
    non-finite one, e.g. an all-black template).
    """
    h, w = right_image.shape[:2]
    box = np.asarray(box_xyxy, np.float64)
    c0, r0, c1, r1 = _int_box(box)
    template = left_image[r0:r1, c0:c1]
    x0, x1, y0, y1 = search_band(box, (w, h), slack_px, max_disparity_px)
    band = right_image[y0:y1, x0:x1]
    if band.shape[0] < template.shape[0] or band.shape[1] < template.shape[1]:
        return np.full(4, np.nan), math.nan
    costs = cv2.matchTemplate(band, template, cv2.TM_SQDIFF_NORMED)
    min_cost, _, (bx, by), _ = cv2.minMaxLoc(costs)
    dx, dy = x0 + bx - c0, y0 + by - r0
    cost = float(min_cost) if math.isfinite(min_cost) else math.nan
    return box + np.array([dx, dy, dx, dy], np.float64), cost


def associate(matched_boxes_xyxy: np.ndarray, right_boxes_xyxy: np.ndarray,
              candidates: np.ndarray, costs: np.ndarray, min_iou: float = DEFAULT_MIN_IOU
              ) -> tuple[list[tuple[int, int, float]], list[int], list[int]]:
    """Associate matched boxes with right detections by largest IoU, one to one.

    Parameters
    ----------
    matched_boxes_xyxy : (N, 4) matched boxes, pixels.
    right_boxes_xyxy : (M, 4) right detections, pixels.
    candidates : (N,) bool, which matched boxes take part (the rest are ignored).
    costs : (N,) match costs, the tie-breaker after IoU.
    min_iou : an association needs IoU >= min_iou.

    Returns
    -------
    ``(pairs, unmatched, right_only)``: ``pairs`` as ``(left, right, iou)`` sorted by left,
    ``unmatched`` the candidate left indices without a right detection, ``right_only`` the
    right indices nobody took.
    """
    m = len(right_boxes_xyxy)
    idx = np.flatnonzero(candidates)
    chosen: dict[int, tuple[int, float]] = {}   # right index -> (left index, iou)
    unmatched: list[int] = []
    if m and len(idx):
        iou = box_iou(matched_boxes_xyxy[idx], right_boxes_xyxy)
        best = iou.argmax(axis=1)
        for k, i in enumerate(idx):
            j, value = int(best[k]), float(iou[k, best[k]])
            if value < min_iou:
                unmatched.append(int(i))
                continue
            if j in chosen:
                other, other_iou = chosen[j]
                # Keep the larger IoU, then the lower cost; the first index wins a full tie.
                if (value, -costs[i]) > (other_iou, -costs[other]):
                    unmatched.append(other)
                    chosen[j] = (int(i), value)
                else:
                    unmatched.append(int(i))
            else:
                chosen[j] = (int(i), value)
    else:
        unmatched = [int(i) for i in idx]
    pairs = sorted((i, j, v) for j, (i, v) in chosen.items())
    right_only = [j for j in range(m) if j not in chosen]
    return pairs, sorted(unmatched), right_only


def match_apples(left_image: np.ndarray, right_image: np.ndarray,
                 left_boxes_xyxy: np.ndarray, right_boxes_xyxy: np.ndarray, *,
                 max_cost: float = DEFAULT_MAX_COST, min_iou: float = DEFAULT_MIN_IOU,
                 band_slack_px: int = DEFAULT_BAND_SLACK_PX,
                 max_disparity_px: float | None = None,
                 grayscale: bool = False) -> StereoMatches:
    """Match left apples to right detections (paper 000 s2.5; see the module docstring).

    Parameters
    ----------
    left_image, right_image : ndarray (H, W, 3) uint8 BGR (or (H, W) grey), *rectified*.
    left_boxes_xyxy : ndarray (N, 4), left apple boxes, pixels.
    right_boxes_xyxy : ndarray (M, 4), right apple boxes, pixels.
    max_cost : refuse a template match whose minimum TM_SQDIFF_NORMED cost is above this
        (:data:`DEFAULT_MAX_COST`).
    min_iou : refuse an association below this IoU (:data:`DEFAULT_MIN_IOU`).
    band_slack_px : extra rows above and below the left box in the search band.
    max_disparity_px : optional limit on the search band's width (None: search from column 0).
    grayscale : match on grey copies (about 3x less work; colour is the paper's choice).

    Returns
    -------
    :class:`StereoMatches`. No left or no right boxes give empty results, not errors.
    """
    left = _as_image(left_image, "left_image")
    right = _as_image(right_image, "right_image")
    expect(left.shape == right.shape, "left and right images of the same shape",
           f"{left.shape} and {right.shape}")
    h, w = left.shape[:2]
    lboxes = _as_boxes(left_boxes_xyxy, "left_boxes_xyxy", (w, h))
    rboxes = _as_boxes(right_boxes_xyxy, "right_boxes_xyxy", (w, h))
    expect(0 <= max_cost, "max_cost >= 0", max_cost)
    expect(0 <= min_iou <= 1, "min_iou in [0, 1]", min_iou)
    n = len(lboxes)
    matched = np.full((n, 4), np.nan)
    costs = np.full(n, np.nan)
    if n and len(rboxes):
        if grayscale and left.ndim == 3:
            left = cv2.cvtColor(left, cv2.COLOR_BGR2GRAY)
            right = cv2.cvtColor(right, cv2.COLOR_BGR2GRAY)
        for i, box in enumerate(lboxes):
            matched[i], costs[i] = match_template_in_band(left, right, box, band_slack_px,
                                                          max_disparity_px)
    # With no right detection there is nothing to associate: every left apple is left_only.
    accepted = np.isfinite(costs) & (costs <= max_cost)
    left_only = tuple(int(i) for i in np.flatnonzero(~accepted))
    pairs_ijv, unmatched, right_only = associate(matched, rboxes, accepted, costs, min_iou)
    pairs = tuple(StereoPair(i, j, tuple(float(v) for v in matched[i]), float(costs[i]), iou)
                  for i, j, iou in pairs_ijv)
    return StereoMatches(pairs, left_only, tuple(right_only), tuple(unmatched), matched, costs)
