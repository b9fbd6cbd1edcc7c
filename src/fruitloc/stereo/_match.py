"""Apple stereo matching by template matching on the epipolar band (paper 000 s2.5).

For each left apple, its box crop of the rectified left image is the template. It slides over
the rectified right image inside the *epipolar band* (paper 000 s2.5, paper 001 s2.5): columns
``[0, X2)`` (a point's right-image column is left of its left-image column, ``d = uL - uR > 0``,
so the template stops a pixel short of zero disparity, an apple at infinity that would take a
right detection from the apple there; ``[X1 - max_disparity_px, X2)`` when a nearest depth
bounds the disparity) and rows
``[Y1, Y2]`` of the left box, widened by ``band_slack_px`` rows each way for imperfect
rectification; searched on the pair shrunk by ``downscale``. The cost is OpenCV's
``TM_SQDIFF_NORMED`` (paper 000 Eq. 5; 0 is a perfect match, and with a mask it can exceed
1); the minimum gives the *matched box* (the left box moved by the best offset). A
minimum above ``max_cost`` is refused: the apple is hidden or outside the right view
(``left_only``). Each matched box is then associated with the right detection of largest IoU
(paper 000 Eq. 6); below ``min_iou`` it is ``unmatched`` (matched, but not detected on the right).
Association is one-to-one: when several left apples pick the same right detection, the one
with the larger IoU keeps it (then the lower cost, then the lower index) and the others are
``unmatched``. Right detections no left apple took are ``right_only``. Beyond the paper,
:func:`match_apples` can take further looks at what is left over (``two_way``, the relaxed
second chance, ``mask_overlap``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import scipy.fft

from fruitloc._geometry import box_iou
from fruitloc.errors import expect
from fruitloc.stereo import _match_kernels
from fruitloc.stereo._threads import both, run_split

#: Default cost above which a template match is refused (0 is a perfect match; with a mask the
#: cost can exceed 1); chosen on the stereo development set (docs/tuning.md).
DEFAULT_MAX_COST = 0.3
# The second chance (match_apples' relaxed_*): chosen on the stereo development set, colour
# masks, ``sphere`` (docs/tuning.md).
DEFAULT_RELAXED_MAX_COST = 0.6
DEFAULT_RELAXED_MIN_IOU = 0.7
#: Default IoU below which a matched box is not the same apple as a right detection (paper 000
#: keeps the largest IoU without a floor; a floor stops a far-off detection being taken).
DEFAULT_MIN_IOU = 0.3
#: Default rows of slack above and below the left box's rows: a good rectification leaves
#: under 1 px of row error, so 2 px covers it while keeping the band narrow.
DEFAULT_BAND_SLACK_PX = 2
#: Default shrink factor of the band search, unrefined (the 4 px position only has to find the
#: right detection by IoU); chosen on the stereo development set (docs/tuning.md).
DEFAULT_DOWNSCALE = 4
#: Templates narrower or shorter than this many coarse pixels skip the coarse level (a few
#: pixels carry too little texture to find the apple); small templates are cheap anyway.
#: Masked templates of twice that are searched coarse-to-fine (:func:`_masked_coarse`), each
#: with the block-majority mask of :func:`~fruitloc.stereo._match_kernels.block_mask`.
_MIN_COARSE_TEMPLATE_PX = 8
# The coarse-to-fine search's candidates and their half-width in coarse pixels: checked against
# the whole band's search on the benchmark's and development set's pairs (docs/tuning.md).
_C2F_CANDIDATES = 2
_C2F_WINDOW_PX = 2
#: :func:`overlap_cost` compares only shifts where the pixels both masks cover are at least this
#: fraction of the smaller mask (fewer cannot tell one red apple from another); a choice, not
#: tuned (docs/tuning.md).
MIN_MASK_OVERLAP = 0.3
#: A box within this many pixels of the image's left or right border is cut by it.
BORDER_PX = 1.0


@dataclass(frozen=True)
class StereoPair:
    """One left apple matched to one right detection.

    ``matched_box_xyxy`` is where the left template matched in the right image (pixels), ``cost``
    its TM_SQDIFF_NORMED cost (0 is a perfect match; in [0, 1] for a whole-box template, and
    with a mask it can exceed 1: see the module docstring), ``iou`` its IoU with the right
    detection's box, ``disparity_px`` the shift of the match (left box ``x1`` minus matched box
    ``x1``, known to the coarse search's ``downscale`` pixels): about the apple's disparity.
    """

    left: int
    right: int
    matched_box_xyxy: tuple[float, float, float, float]
    cost: float
    iou: float
    disparity_px: float = math.nan  # the match's shift, left box x1 - matched box x1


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
                max_disparity_px: float | None = None,
                rightward: bool = False) -> tuple[int, int, int, int]:
    """The epipolar band of a left box in the right image, as half-open pixel bounds.

    Parameters
    ----------
    box_xyxy : ``(X1, Y1, X2, Y2)`` of the left box, pixels.
    image_wh : ``(W, H)`` of the right image.
    slack_px : rows added above and below (imperfect rectification), >= 0.
    max_disparity_px : optional; when given the band starts at ``X1 - max_disparity_px``
        instead of column 0 (a speed-up for a known nearest depth).
    rightward : the band of a *right* box in the left image instead, where the apple lies
        right of it: columns ``[X1 + 1, W)`` (``[X1 + 1, X2 + max_disparity_px)``).

    Returns
    -------
    ``(x0, x1, y0, y1)``: the band is ``image[y0:y1, x0:x1]``; ``x0 = 0``, ``x1 = ceil(X2) - 1``
    (a template placed there is at least 1 px of disparity away: none is an apple at infinity),
    ``y0 = floor(Y1) - slack``, ``y1 = ceil(Y2) + slack``, clipped to the image.

    >>> search_band((100.0, 50.5, 140.0, 90.2), (640, 480), 2)
    (0, 139, 48, 93)
    >>> search_band((100.0, 50.5, 140.0, 90.2), (640, 480), 2, 30, rightward=True)
    (101, 170, 48, 93)
    """
    expect(slack_px >= 0, "slack_px >= 0", slack_px)
    x0, x1, y0, y1 = _match_kernels.search_band(
        np.asarray(box_xyxy, np.float64), int(image_wh[0]), int(image_wh[1]), int(slack_px),
        math.nan if max_disparity_px is None else float(max_disparity_px), bool(rightward))
    return int(x0), int(x1), int(y0), int(y1)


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


def _best_position(image: np.ndarray, template: np.ndarray, x_lo: int, x_hi: int, y_lo: int,
                   y_hi: int, mask: np.ndarray | None = None) -> tuple[int, int, float]:
    """Minimum TM_SQDIFF_NORMED over template top-left positions ``[x_lo, x_hi] x [y_lo, y_hi]``
    (only the template pixels where ``mask`` is non-zero count, when a mask is given), by
    OpenCV."""
    th, tw = template.shape[:2]
    if mask is not None and mask.all():
        mask = None  # same cost, OpenCV's faster unmasked path
    region = image[y_lo:y_hi + th, x_lo:x_hi + tw]
    costs = cv2.matchTemplate(region, template, cv2.TM_SQDIFF_NORMED, mask=mask)
    min_cost, _, (bx, by), _ = cv2.minMaxLoc(costs)
    return x_lo + bx, y_lo + by, float(min_cost) if math.isfinite(min_cost) else math.nan


def _masked_coarse(coarse: tuple, masks: np.ndarray, boxes: np.ndarray, rows: np.ndarray,
                   slack_px: int, max_disparity_px, rightward: bool,
                   image_wh: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`match_template_in_band`'s masked search on the shrunk pair ``coarse`` for the
    templates ``rows`` (their boxes ``boxes[rows]`` and masks ``masks[rows]``, full
    resolution), all at once (:func:`fruitloc.stereo._match_kernels.match_in_bands`), on two threads
    where there are several (:mod:`fruitloc.stereo._threads`, the boxes' areas taken as the
    work). ``max_disparity_px``: None, one for all, or one per entry of ``rows``;
    ``image_wh`` the full-resolution size of the searched view.

    A template's mask at the shrunk scale is the majority of the block each of its pixels
    stands for (:func:`~fruitloc.stereo._match_kernels.block_mask`), and the search is
    :func:`~fruitloc.stereo._match_kernels.coarse_to_fine`: the band searched on the pair halved once
    more first, then at the coarse level only within ``_C2F_WINDOW_PX`` of the best
    ``_C2F_CANDIDATES`` columns found there, with direct sums
    (:func:`~fruitloc.stereo._match_kernels.sqdiff_normed`; OpenCV's masked matchTemplate takes about
    0.2 ms a template whatever its size, for the transforms it sets up).

    Returns ``(matched_boxes_xyxy (R, 4), costs (R,))``, NaN where nothing was found."""
    template_image, image, f = _as_3d(coarse[0]), _as_3d(coarse[1]), coarse[2]
    half = _as_3d(coarse[4] if len(coarse) > 4 else shrink(coarse[1], 2))
    limit = np.full(len(boxes), np.nan)  # by template, as the kernel reads it
    if max_disparity_px is not None:
        limit[rows] = max_disparity_px
    masks = np.ascontiguousarray(masks, bool)
    boxes = np.ascontiguousarray(boxes, np.float64)

    def run(part: np.ndarray) -> tuple:
        return _match_kernels.match_in_bands(template_image, image, half, masks, boxes, rows[part],
                                       limit, *image_wh, f, int(slack_px), bool(rightward),
                                       _MIN_COARSE_TEMPLATE_PX, _C2F_CANDIDATES, _C2F_WINDOW_PX)

    sizes = boxes[rows, 2:] - boxes[rows, :2]
    shift, costs = run_split(run, sizes[:, 0] * sizes[:, 1])
    return boxes[rows] + np.column_stack([shift, shift]), costs


def _on_coarse(boxes_xyxy: np.ndarray, coarse: tuple | None) -> np.ndarray:
    """Whether :func:`match_template_in_band` searches each template ``boxes_xyxy`` (N, 4) on
    the shrunk pair: there is one and the template is ``_MIN_COARSE_TEMPLATE_PX`` coarse
    pixels or more, (N,) bool."""
    if coarse is None:
        return np.zeros(len(boxes_xyxy), bool)
    sides = np.ceil(boxes_xyxy[:, 2:]) - np.floor(boxes_xyxy[:, :2])
    return sides.min(axis=1) >= _MIN_COARSE_TEMPLATE_PX * coarse[2]


def _match_templates(template_view: np.ndarray, view: np.ndarray, boxes: np.ndarray,
                     masks: np.ndarray | None, rows, slack_px: int, max_disparity_px,
                     coarse: tuple | None, rightward: bool = False
                     ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`match_template_in_band` of the templates ``boxes[rows]`` (with ``masks[rows]``)
    of ``template_view`` in ``view``, the masked ones on the shrunk pair all at once
    (:func:`_masked_coarse`). ``max_disparity_px``: None or one per template (> 0). Returns
    ``(matched_boxes_xyxy (R, 4), costs (R,))``."""
    rows = np.asarray(rows, np.int64)
    limits = None if max_disparity_px is None else np.asarray(max_disparity_px, np.float64)
    found, costs = np.full((len(rows), 4), np.nan), np.full(len(rows), np.nan)
    together = (_on_coarse(boxes[rows], coarse) if masks is not None
                else np.zeros(len(rows), bool))
    for k in np.flatnonzero(~together):
        mask = None if masks is None else masks[rows[k]]
        found[k], costs[k] = match_template_in_band(
            template_view, view, boxes[rows[k]], slack_px,
            None if limits is None else float(limits[k]), coarse, mask, rightward)
    if together.any():
        found[together], costs[together] = _masked_coarse(
            coarse, masks, boxes, rows[together], slack_px,
            None if limits is None else limits[together], rightward, view.shape[1::-1])
    return found, costs


def _as_3d(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 3 else image[:, :, None]


def shrink(image: np.ndarray, factor: int) -> np.ndarray:
    """``image`` shrunk by an integer ``factor`` by area averaging (OpenCV's INTER_AREA), to
    ``(W // factor, H // factor)``. When ``factor`` is a power of two dividing both sides the
    image is halved repeatedly instead: OpenCV's 2x area path is about 3x faster than one 4x
    resize of a 1280x960 colour image, and a mean of 2x2 means is the 4x4 mean (up to one grey
    level of rounding)."""
    h, w = image.shape[:2]
    if factor & (factor - 1) == 0 and h % factor == 0 and w % factor == 0:
        while factor > 1:
            image = cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2),
                               interpolation=cv2.INTER_AREA)
            factor //= 2
        return image
    return cv2.resize(image, (w // factor, h // factor), interpolation=cv2.INTER_AREA)


def match_template_in_band(left_image: np.ndarray, right_image: np.ndarray,
                           box_xyxy: np.ndarray, slack_px: int = DEFAULT_BAND_SLACK_PX,
                           max_disparity_px: float | None = None,
                           coarse: tuple | None = None,
                           template_mask: np.ndarray | None = None,
                           rightward: bool = False) -> tuple[np.ndarray, float]:
    """Best TM_SQDIFF_NORMED match of one left box crop inside its epipolar band.

    ``template_mask`` (H, W) bool, the apple's left mask: when given, only the apple's own
    pixels are compared, so a leaf or the background inside the box (at another disparity)
    does not raise the cost (beyond the paper, which compares the whole box). ``rightward``
    matches a right box into the left image (:func:`search_band`); the arguments then swap
    roles: ``left_image`` holds the template, ``right_image`` is searched.

    Images are already validated and of one size. ``coarse`` is ``(left_small, right_small,
    factor)``, the pair shrunk by an integer ``factor``, optionally followed by both halved
    once more ``(left_half, right_half)`` for masked templates (:func:`_masked_coarse`):
    templates of at least ``8 * factor`` px are then searched on the small pair only, and both
    the position (to ``factor`` px) and the cost are the small pair's. The position only has to
    find the right detection by IoU, and refining it at full resolution cost more than the
    search itself.

    Returns ``(matched_box_xyxy (4,), cost)``: the left box shifted by the best offset, and the
    minimum cost (NaN when OpenCV gives a non-finite one, e.g. an all-black template).
    """
    h, w = right_image.shape[:2]
    box = np.asarray(box_xyxy, np.float64)
    c0, r0, c1, r1 = _int_box(box)
    template = left_image[r0:r1, c0:c1]
    mask = (None if template_mask is None
            else np.ascontiguousarray(template_mask[r0:r1, c0:c1]).view(np.uint8))
    th, tw = template.shape[:2]
    x0, x1, y0, y1 = search_band(box, (w, h), slack_px, max_disparity_px, rightward)
    # Template top-left positions that keep the template inside the band (inclusive).
    px_lo, px_hi, py_lo, py_hi = x0, x1 - tw, y0, y1 - th
    if px_hi < px_lo or py_hi < py_lo:
        return np.full(4, np.nan), math.nan
    on_coarse = bool(_on_coarse(box[None], coarse)[0])
    if on_coarse and mask is not None:
        found, costs = _masked_coarse(coarse, template_mask[None], box[None],
                                      np.zeros(1, np.int64), slack_px, max_disparity_px,
                                      rightward, (w, h))
        return found[0], float(costs[0])
    if on_coarse:
        left_small, right_small, f = coarse[:3]
        sbox = box / f
        sc0, sr0, sc1, sr1 = _int_box(sbox)
        sc1, sr1 = min(sc1, left_small.shape[1]), min(sr1, left_small.shape[0])
        stemplate = left_small[sr0:sr1, sc0:sc1]
        sx0, sx1, sy0, sy1 = search_band(sbox, right_small.shape[1::-1], math.ceil(slack_px / f),
                                         None if max_disparity_px is None else max_disparity_px / f,
                                         rightward)
        sth, stw = stemplate.shape[:2]
        if sx1 - stw < sx0 or sy1 - sth < sy0:
            return np.full(4, np.nan), math.nan
        bx, by, cost = _best_position(right_small, stemplate, sx0, sx1 - stw, sy0, sy1 - sth)
        dx, dy = (bx - sc0) * f, (by - sr0) * f
    else:
        bx, by, cost = _best_position(right_image, template, px_lo, px_hi, py_lo, py_hi, mask)
        dx, dy = bx - c0, by - r0
    return box + np.array([dx, dy, dx, dy], np.float64), cost


def associate(matched_boxes_xyxy: np.ndarray, right_boxes_xyxy: np.ndarray,
              candidates: np.ndarray, costs: np.ndarray, min_iou: float = DEFAULT_MIN_IOU,
              iou: np.ndarray | None = None
              ) -> tuple[list[tuple[int, int, float]], list[int], list[int]]:
    """Associate matched boxes with right detections by largest IoU, one to one.

    Parameters
    ----------
    matched_boxes_xyxy : (N, 4) matched boxes, pixels.
    right_boxes_xyxy : (M, 4) right detections, pixels.
    candidates : (N,) bool, which matched boxes take part (the rest are ignored).
    costs : (N,) match costs, the tie-breaker after IoU.
    min_iou : an association needs IoU >= min_iou.
    iou : optional (N, M), the IoU of every matched box with every right detection, computed
        elsewhere (:func:`border_cut_iou`); None: :func:`~fruitloc._geometry.box_iou`.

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
        iou = (box_iou(matched_boxes_xyxy[idx], right_boxes_xyxy) if iou is None
               else np.asarray(iou, np.float64)[idx])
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


def _reverse_pairs(left: np.ndarray, right: np.ndarray, lboxes: np.ndarray, rboxes: np.ndarray,
                   left_idx: list[int], right_idx: list[int], right_masks: np.ndarray,
                   band_slack_px: int, max_cost: float, min_iou: float,
                   coarse: tuple | None,
                   max_disparity_px: float | None = None, border_cut: bool = True
                   ) -> list[tuple[int, int, tuple, float, float]]:
    """Match leftover *right* apples back into the left image, for leftover left apples.

    An apple whole in the left view but partly hidden in the right one fails the forward match
    (its template holds pixels the right view cannot show); its right mask, matched into the
    left image, shows only pixels both views see. The band lies right of the right box
    (``rightward``). ``coarse`` is the forward pass's shrunk ``(left, right, factor)``, reused
    with its views swapped. Returns ``(left, right, matched_right_box, cost, iou)`` pairs, one
    to one.
    """
    if coarse is not None:
        coarse = (coarse[1], coarse[0], coarse[2], *coarse[3:][::-1])
    lefts = lboxes[left_idx]
    reach = np.zeros(len(right_idx))
    for k, j in enumerate(right_idx):
        rx1, ry1, rx2, ry2 = rboxes[j]
        # Only shifts that can reach a leftover left apple sharing its rows are worth searching:
        # the band ends where the shifted box would pass the furthest such apple.
        rows_shared = (np.minimum(lefts[:, 3], ry2) - np.maximum(lefts[:, 1], ry1)) > 0
        reach[k] = (lefts[rows_shared, 2] - rx1).max() if rows_shared.any() else 0.0
    if max_disparity_px is not None:
        reach = np.minimum(reach, max_disparity_px)
    boxes_in_left, costs = np.full((len(right_idx), 4), np.nan), np.full(len(right_idx), np.nan)
    some = reach > 0
    if some.any():
        boxes_in_left[some], costs[some] = _match_templates(
            right, left, rboxes, right_masks, np.asarray(right_idx)[some], band_slack_px,
            reach[some], coarse, rightward=True)
    ok = np.isfinite(costs) & (costs <= max_cost)
    pairs, taken = [], set()
    if ok.any():
        iou = np.nan_to_num(border_cut_iou(boxes_in_left, rboxes[right_idx], lboxes[left_idx],
                                           left.shape[1]) if border_cut
                            else box_iou(boxes_in_left, lboxes[left_idx]))
        for k in np.argsort(costs):
            if not ok[k]:
                continue
            best = int(np.argmax(iou[k]))
            i = left_idx[best]
            if iou[k, best] >= min_iou and i not in taken:
                taken.add(i)
                shift = rboxes[right_idx[k]] - boxes_in_left[k]
                matched = tuple(float(v) for v in lboxes[i] + shift)  # left box moved into right
                pairs.append((i, right_idx[k], matched, float(costs[k]), float(iou[k, best])))
                iou[:, best] = -1
    return pairs


def border_cut_iou(moved_boxes_xyxy: np.ndarray, source_boxes_xyxy: np.ndarray,
                   other_boxes_xyxy: np.ndarray, image_width: int) -> np.ndarray:
    """IoU (R, N) of boxes matched from one view into the other (``moved_boxes_xyxy`` (R, 4),
    from ``source_boxes_xyxy`` (R, 4)) with the other view's boxes (N, 4), for an apple the
    image border cuts in one view only. Matching shifts a box sideways by the disparity, so
    a source box touching the border (within :data:`BORDER_PX`) covers only the part of the
    apple its own view shows, while the other view may show it whole; the IoU with that
    whole box would refuse the pair. For those rows the other view's boxes are first cut at
    the moved box's edge on the border's side: a left box at the left image's right border
    (its right view sees the apple further left, past the cut), or a right box at the right
    image's left border (matched back into the left image). Elsewhere it is :func:`box_iou`.

    A right box cut at column 0, matched 50 px into the left image, against the whole apple's
    left box (a plain IoU of 0.5):

    >>> border_cut_iou(np.array([[50, 0, 70, 40.]]), np.array([[0, 0, 20, 40.]]),
    ...                np.array([[30, 0, 70, 40.]]), 640).tolist()
    [[1.0]]
    """
    moved = np.asarray(moved_boxes_xyxy, np.float64).reshape(-1, 4)
    source = np.asarray(source_boxes_xyxy, np.float64).reshape(-1, 4)
    other = np.asarray(other_boxes_xyxy, np.float64).reshape(-1, 4)
    iou = box_iou(moved, other)
    for k in np.flatnonzero((source[:, 0] <= BORDER_PX) | (source[:, 2] >= image_width - BORDER_PX)):
        cut = other.copy()
        if source[k, 0] <= BORDER_PX:
            cut[:, 0] = np.maximum(cut[:, 0], moved[k, 0])
        if source[k, 2] >= image_width - BORDER_PX:
            cut[:, 2] = np.minimum(cut[:, 2], moved[k, 2])
        kept = cut[:, 0] < cut[:, 2]
        iou[k] = np.where(kept, box_iou(moved[k], np.where(kept[:, None], cut, other))[0], 0.0)
    return iou


def _relaxed_pairs(matched: np.ndarray, costs: np.ndarray, rboxes: np.ndarray, iou: np.ndarray,
                   left_only, right_only, max_cost: float, min_iou: float
                   ) -> list[tuple[int, int, float]]:
    """Second chance for refused template matches: :func:`associate` of the left apples whose
    cost is at most ``max_cost`` with the right detections nobody took, at IoU >= ``min_iou``
    (strong geometric agreement makes up for a cost raised by shading or a neighbour in the
    template). ``iou`` (N, M): every matched box's with every right detection. Returns
    ``(left, right, iou)`` with indices into the full lists."""
    right = np.asarray(right_only, np.int64)
    candidates = np.zeros(len(costs), bool)
    candidates[list(left_only)] = True
    candidates &= np.isfinite(costs) & (costs <= max_cost)
    if not candidates.any() or not len(right):
        return []
    pairs, _, _ = associate(matched, rboxes[right], candidates, costs, min_iou, iou[:, right])
    return [(i, int(right[j]), v) for i, j, v in pairs]


def _row_correlations(a: np.ndarray, b: np.ndarray, pairs) -> list[np.ndarray]:
    """For each ``(i, j)`` of ``pairs``, ``out[k] = sum over y, x of a[i, y, x + k - (Wb - 1)]
    * b[j, y, x]``: the correlation of two stacks of crops of the same rows over every
    horizontal shift, summed over the rows (one FFT of each crop; the row sum is taken before
    the inverse transform)."""
    n = a.shape[2] + b.shape[2] - 1
    size = scipy.fft.next_fast_len(n, real=True)
    fa = scipy.fft.rfft(a, size, axis=2)
    fb = scipy.fft.rfft(b[:, :, ::-1], size, axis=2)
    return [scipy.fft.irfft((fa[i] * fb[j]).sum(axis=0), size)[:n] for i, j in pairs]


def overlap_cost(left: np.ndarray, right: np.ndarray, left_mask: np.ndarray,
                 right_mask: np.ndarray, left_box: np.ndarray, right_box: np.ndarray,
                 max_disparity_px: float | None = None,
                 min_overlap: float = MIN_MASK_OVERLAP) -> tuple[float, float]:
    """``(cost, disparity_px)``: the best TM_SQDIFF_NORMED cost of one left apple against one
    right detection over the pixels *both masks* cover, the right mask shifted by each whole
    pixel of disparity (1 to ``max_disparity_px``) that makes the boxes overlap. Pixels one
    view hides (a leaf in front of one camera only, the image border) are left out, so an
    apple that each view sees a different part of still matches on the part both see. Shifts
    whose common part is under ``min_overlap`` of the smaller mask are skipped (too few pixels
    to tell one red apple from another). ``(nan, nan)`` when no shift qualifies. Every shift's
    sums are row correlations of the crops, so the cost of a pair does not grow with the
    number of shifts."""
    lx1, ly1, lx2, ly2 = _int_box(left_box)
    rx1, ry1, rx2, ry2 = _int_box(right_box)
    y0, y1 = max(ly1, ry1), min(ly2, ry2)
    need = min_overlap * min(left_mask[ly1:ly2, lx1:lx2].sum(), right_mask[ry1:ry2, rx1:rx2].sum())
    lm = left_mask[y0:y1, lx1:lx2].astype(np.float64)
    rm = right_mask[y0:y1, rx1:rx2].astype(np.float64)
    # no common part can reach ``need`` (each mask's pixels in the shared rows bound it), or
    # every shift that overlaps the boxes is under 1 px of disparity: nothing to compare
    if y1 <= y0 or min(lm.sum(), rm.sum()) < max(need, 1) or lx2 - rx1 - 1 < 1:
        return math.nan, math.nan
    lpix = _as_3d(left[y0:y1, lx1:lx2]).astype(np.float64) * lm[..., None]
    rpix = _as_3d(right[y0:y1, rx1:rx2]).astype(np.float64) * rm[..., None]
    # stacks: mask, squared norm, then each channel
    a = np.concatenate([lm[None], (lpix ** 2).sum(axis=2)[None], np.moveaxis(lpix, 2, 0)])
    b = np.concatenate([rm[None], (rpix ** 2).sum(axis=2)[None], np.moveaxis(rpix, 2, 0)])
    channels = range(2, a.shape[0])
    common, ll, rr, *products = _row_correlations(a, b, [(0, 0), (1, 0), (0, 1),
                                                         *((c, c) for c in channels)])
    lr = sum(products)
    # out[k] compares right crop column b with left crop column b + k - (Wr - 1), i.e. right
    # image column c with left column c + d: d = k - (Wr - 1) + lx1 - rx1
    d = np.arange(len(common)) - (rx2 - rx1 - 1) + lx1 - rx1
    ok = (d >= 1) & (common >= max(need, 1) - 0.5) & (ll > 0) & (rr > 0)
    if max_disparity_px is not None:
        ok &= d <= max_disparity_px
    if not ok.any():
        return math.nan, math.nan
    cost = np.full(len(d), np.inf)
    cost[ok] = np.maximum(ll[ok] + rr[ok] - 2 * lr[ok], 0) / np.sqrt(ll[ok] * rr[ok])
    k = int(np.argmin(cost))
    return float(cost[k]), float(d[k])


def _overlap_pairs(left: np.ndarray, right: np.ndarray, lmasks: np.ndarray, rmasks: np.ndarray,
                   lboxes: np.ndarray, rboxes: np.ndarray, left_idx, right_idx,
                   max_cost: float, max_disparity_px: float | None
                   ) -> list[tuple[int, int, tuple, float, float]]:
    """Pairs of leftover left apples and leftover right detections by :func:`overlap_cost`,
    the lowest cost first, one to one, at most ``max_cost``. Returns ``(left, right,
    matched_box, cost, iou)`` as :func:`_reverse_pairs` does."""
    found = []
    for i in left_idx:
        for j in right_idx:
            cost, d = overlap_cost(left, right, lmasks[i], rmasks[j], lboxes[i], rboxes[j],
                                   max_disparity_px)
            if math.isfinite(cost) and cost <= max_cost:
                found.append((cost, i, j, d))
    pairs, taken_l, taken_r = [], set(), set()
    for cost, i, j, d in sorted(found):
        if i in taken_l or j in taken_r:
            continue
        taken_l.add(i)
        taken_r.add(j)
        box = lboxes[i] - np.array([d, 0.0, d, 0.0])
        pairs.append((i, j, tuple(float(v) for v in box), cost,
                      float(box_iou(box[None], rboxes[j][None])[0, 0])))
    return pairs


def match_apples(left_image: np.ndarray, right_image: np.ndarray,
                 left_boxes_xyxy: np.ndarray, right_boxes_xyxy: np.ndarray, *,
                 max_cost: float = DEFAULT_MAX_COST, min_iou: float = DEFAULT_MIN_IOU,
                 band_slack_px: int = DEFAULT_BAND_SLACK_PX,
                 max_disparity_px: float | None = None,
                 grayscale: bool = False,
                 downscale: int = DEFAULT_DOWNSCALE,
                 left_masks: np.ndarray | None = None,
                 right_masks: np.ndarray | None = None,
                 two_way: bool = False,
                 relaxed_max_cost: float = DEFAULT_RELAXED_MAX_COST,
                 relaxed_min_iou: float = DEFAULT_RELAXED_MIN_IOU,
                 border_cut: bool = True,
                 mask_overlap: bool = False) -> StereoMatches:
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
    left_masks : optional ndarray (N, H, W) bool, the left apples' masks: each template then
        compares only its apple's pixels (see :func:`match_template_in_band`); None compares
        the whole box, as paper 000 does.
    right_masks : optional ndarray (M, H, W) bool, the right apples' masks, for ``two_way``.
    two_way : after the paper's left-to-right pass, match the right apples nobody took back
        into the left image and pair them with the left apples left over (beyond the paper:
        recovers apples partly hidden in the right view only).
    max_disparity_px : optional limit on the search band's width (None: search from column 0).
    relaxed_max_cost, relaxed_min_iou : a match refused by ``max_cost`` is still paired when
        its cost is at most ``relaxed_max_cost`` and its box overlaps a right detection that
        nobody took by IoU >= ``relaxed_min_iou`` (beyond the paper; ``relaxed_max_cost <=
        max_cost`` turns it off).
    border_cut : where the image border cuts an apple in one view, take every association's
        IoU with the other view's boxes cut at the same place (:func:`border_cut_iou`; beyond
        the paper; False: the plain IoU).
    mask_overlap : last, pair the left apples still refused (``left_only``) with the right
        detections still free by :func:`overlap_cost` (needs both views' masks), at most
        ``max_cost``, the lowest cost first, one to one: an apple each view sees a different
        part of, past a leaf or the image border (beyond the paper).
    grayscale : match on grey copies (about 3x less work; colour is the paper's choice).
    downscale : integer factor by which both views are shrunk (area averaging,
        :func:`shrink`) for the band search (:data:`DEFAULT_DOWNSCALE`). A template whose box
        is ``8 * downscale`` px or more on both sides is searched on the shrunk pair only,
        with no full-resolution refinement: its position is known to ``downscale`` px and its
        cost is the shrunk pair's. Of those, a masked template whose shrunk crop is 16 px or
        more on both sides is searched coarse-to-fine: on the shrunk pair halved once more,
        then on the shrunk pair within 2 px of the best 2 columns found there. Smaller
        templates, and every template when ``downscale`` is 1, are searched at full
        resolution.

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
    expect(isinstance(downscale, int) and downscale >= 1, "an integer downscale >= 1", downscale)
    n = len(lboxes)
    coarse = None
    matched = np.full((n, 4), np.nan)
    costs = np.full(n, np.nan)
    # Template matching runs even with no right detection, so that apples matched in the image
    # but not detected there are reported as ``unmatched`` (paper 000 s2.5, case 3).
    if n:
        if grayscale and left.ndim == 3:
            left = cv2.cvtColor(left, cv2.COLOR_BGR2GRAY)
            right = cv2.cvtColor(right, cv2.COLOR_BGR2GRAY)
        if downscale > 1:
            # both views at once: OpenCV's resize gains less from its own threads (0.62 -> 0.47 ms)
            small = both(lambda: shrink(left, downscale), lambda: shrink(right, downscale))
            masked = left_masks is not None or right_masks is not None  # (halves: masked only)
            coarse = (*small, downscale, *(shrink(image, 2) for image in small if masked))
        matched[:], costs[:] = _match_templates(
            left, right, lboxes, left_masks, np.arange(n), band_slack_px,
            None if max_disparity_px is None else np.full(n, float(max_disparity_px)), coarse)
    accepted = np.isfinite(costs) & (costs <= max_cost)
    left_only = tuple(int(i) for i in np.flatnonzero(~accepted))
    # an apple the left image's right border cuts is whole in the right view; the rows of the
    # matches left over stay as they are through the reverse pass, for the second chance
    iou_lr = border_cut_iou(matched, lboxes, rboxes, w) if border_cut else box_iou(matched, rboxes)
    pairs_ijv, unmatched, right_only = associate(matched, rboxes, accepted, costs, min_iou, iou_lr)

    def pair(i: int, j: int, iou: float) -> StereoPair:
        return StereoPair(i, j, tuple(float(v) for v in matched[i]), float(costs[i]), iou,
                          float(lboxes[i, 0] - matched[i, 0]))

    pairs = [pair(i, j, iou) for i, j, iou in pairs_ijv]

    def take(found) -> None:
        """Add a later pass's ``(left, right, matched_box, cost, iou)`` pairs."""
        nonlocal left_only, unmatched, right_only
        for i, j, box, cost, iou in found:
            matched[i], costs[i] = box, cost
            pairs.append(pair(i, j, iou))
        paired_left, paired_right = {p.left for p in pairs}, {p.right for p in pairs}
        left_only = tuple(i for i in left_only if i not in paired_left)
        unmatched = [i for i in unmatched if i not in paired_left]
        right_only = [j for j in right_only if j not in paired_right]

    leftover = sorted(set(left_only) | set(unmatched))
    if two_way and leftover and right_only:
        take(_reverse_pairs(left, right, lboxes, rboxes, leftover, list(right_only), right_masks,
                            band_slack_px, max_cost, min_iou, coarse, max_disparity_px,
                            border_cut))
    if relaxed_max_cost > max_cost and left_only and len(right_only):
        found = _relaxed_pairs(matched, costs, rboxes, iou_lr, left_only, right_only,
                               relaxed_max_cost, relaxed_min_iou)
        pairs += [pair(i, j, iou) for i, j, iou in found]
        left_only = tuple(i for i in left_only if i not in {i for i, _, _ in found})
        right_only = [j for j in right_only if j not in {j for _, j, _ in found}]
    if (mask_overlap and left_masks is not None and right_masks is not None and left_only
            and len(right_only)):
        take(_overlap_pairs(left, right, left_masks, right_masks, lboxes, rboxes, left_only,
                            list(right_only), max_cost, max_disparity_px))
    pairs = tuple(sorted(pairs, key=lambda p: p.left))
    return StereoMatches(pairs, left_only, tuple(right_only), tuple(unmatched), matched, costs)
