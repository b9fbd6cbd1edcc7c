"""From a binary apple mask to one instance per apple: clean, split touching apples, score.

Steps of :func:`split_instances`:

1. clean: morphological opening (removes specks and thin stalks), closing (bridges hairline
   gaps such as specular highlights and thin twigs across a fruit), hole filling;
2. drop connected blobs smaller than ``min_area_px``;
3. seeds: local maxima of the Euclidean distance transform (fruit centres); a maximum starts
   a new seed only if the distance transform *dips* between it and every stronger seed of
   its blob (to below ``saddle_fraction`` of the weaker one's value), so two touching discs
   give two seeds while one elongated or dented blob gives one;
4. watershed by steepest ascent of the distance transform: each pixel goes to the seed whose
   maximum it drains to, so blobs part along the necks between fruit (the inverted distance
   transform's watershed lines); leftover pixels (on plateaus) go to the nearest instance,
   so the instances tile the cleaned mask exactly and keep its edges (the stereo stage takes
   extreme mask points);
5. circles: a piece whose outline holds two or more apple-sized circles is split by them
   (:func:`find_circles`, then each pixel to the circle of least power distance). One apple
   partly in front of another leaves no neck for step 3, but both rims stay on the outline;
   the cut between them need not be exact, since the stereo stage fits each apple's rim
   robustly and ignores the cut;
6. drop pieces smaller than ``min_area_px``; score each instance by its circularity.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from fruitloc._geometry import kasa_circle
from fruitloc.errors import expect
from fruitloc.types import APPLE_LABEL_NAMES, Instances

# Defaults for applebbch81-sized fruit (640 x 640 tiles, apples about 30..90 px across in its
# labels) unless stated otherwise; tuned on its train split by bench/segmentation.py
# (docs/tuning.md).
DEFAULT_MIN_AREA_PX: int = 1000
DEFAULT_OPEN_RADIUS_PX: int = 3
DEFAULT_CLOSE_RADIUS_PX: int = 7
DEFAULT_SADDLE_FRACTION: float = 0.8
_SADDLE_SAMPLES: int = 16  # points sampled on the segment between two seeds
# Circle search on a piece's outline (step 5). A rim point is within CIRCLE_INLIER_PX of its
# circle (edge quantisation is +-0.5 px); a circle counts when its rim points cover
# MIN_ARC_FRACTION of its circumference, one unbroken run of them MIN_RUN_FRACTION, and
# MIN_DISC_INSIDE of its disc lies in the blob (an apple hidden behind another is still covered
# by the front one, while an arc of a leaf's edge bends the other way and puts its disc
# outside). A split is refused when a part exceeds MAX_PIECE_TO_DISC times its circle's disc.
# Contour points of a digital circle number about CONTOUR_POINTS_PER_RADIUS per pixel of
# radius. Chosen on the stereo development set, not the benchmark (docs/tuning.md).
CIRCLE_INLIER_PX: float = 1.0
# Below this radius the inlier band is too wide to tell a rim from two straight edges.
MIN_CIRCLE_RADIUS_PX: float = 8.0
MIN_ARC_FRACTION: float = 0.3
MIN_RUN_FRACTION: float = 0.15
MIN_DISC_INSIDE: float = 0.85
MAX_PIECE_TO_DISC: float = 2.0
# A piece whose area is under this multiple of its largest inscribed disc's is one apple (a
# disc is 1, a disc with a leaf bite less); the circle search is skipped there (it is costly).
ONE_DISC_AREA_RATIO: float = 1.2
CONTOUR_POINTS_PER_RADIUS: float = 5.7
_CIRCLE_TRIPLES: int = 200
_SCORE_POINTS: int = 150
_MAX_CIRCLES: int = 8
_CIRCLE_SEED: int = 0


def _disc(radius_px: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius_px + 1, 2 * radius_px + 1))


def clean_mask(mask: np.ndarray, *, open_radius_px: int = DEFAULT_OPEN_RADIUS_PX,
               close_radius_px: int = DEFAULT_CLOSE_RADIUS_PX, fill_holes: bool = True
               ) -> np.ndarray:
    """Open, close and fill holes of a bool (H, W) mask; a radius of 0 skips that step."""
    out = mask.astype(np.uint8)
    if open_radius_px > 0:
        out = cv2.morphologyEx(out, cv2.MORPH_OPEN, _disc(open_radius_px))
    if close_radius_px > 0:
        out = cv2.morphologyEx(out, cv2.MORPH_CLOSE, _disc(close_radius_px))
    if fill_holes:
        # Background is what a 4-connected flood from the border reaches (as in
        # scipy.ndimage.binary_fill_holes, ~10x faster); everything else is fruit.
        padded = np.pad(out, 1)
        cv2.floodFill(padded, None, (0, 0), 2, flags=4)
        out = padded[1:-1, 1:-1] != 2
    return out.astype(bool)


def _seeds(dist: np.ndarray, blobs: np.ndarray, saddle_fraction: float
           ) -> tuple[np.ndarray, np.ndarray, int]:
    """Label the distance-transform maxima with the seed (fruit) each one belongs to.

    Candidates are the 3 x 3 local maxima of ``dist`` (a plateau counts once, at its first
    pixel), taken strongest first. A candidate starts a new seed unless, for some seed already
    kept in the same blob, ``dist`` on the segment between them never drops below
    ``saddle_fraction`` times the candidate's value; then it joins that seed. Seeds in
    different blobs are never compared: the segment between them crosses background.

    Returns
    -------
    plateaus : ndarray of shape (H, W), int32
        The candidates' plateaus, numbered 1.., 0 elsewhere.
    plateau_seed : ndarray of shape (n_plateaus + 1,), int32
        Each plateau's seed number (1..n); ``plateau_seed[plateaus]`` labels every candidate
        pixel with its seed (0 elsewhere).
    n : int
        Number of seeds.
    """
    is_peak = (dist == cv2.dilate(dist, np.ones((3, 3), np.uint8))) & (dist > 0)  # 3 x 3 maxima
    n_plateaus, plateaus = cv2.connectedComponents(is_peak.view(np.uint8), connectivity=8,
                                                  ltype=cv2.CV_32S)
    n_plateaus -= 1  # less the background
    if n_plateaus == 0:
        return plateaus, np.zeros(1, np.int32), 0
    # each plateau's first pixel in raster order; strongest first, then in raster order
    at = np.flatnonzero(plateaus)
    _, first = np.unique(plateaus.ravel()[at], return_index=True)
    rows, cols = np.unravel_index(at[first], dist.shape)
    order = np.lexsort((at[first], -dist[rows, cols]))
    t = np.linspace(0.0, 1.0, _SADDLE_SAMPLES)
    kept_in_blob: dict[int, list[tuple[int, int, int]]] = {}
    plateau_seed = np.zeros(n_plateaus + 1, np.int32)
    n = 0
    for i in order:
        r, c = int(rows[i]), int(cols[i])
        floor = saddle_fraction * dist[r, c]
        same_blob = kept_in_blob.setdefault(int(blobs[r, c]), [])
        joined = 0
        for kr, kc, k in same_blob:
            line_r = np.rint(r + t * (kr - r)).astype(int)
            line_c = np.rint(c + t * (kc - c)).astype(int)
            if dist[line_r, line_c].min() >= floor:
                joined = k
                break
        if not joined:
            n += 1
            joined = n
            same_blob.append((r, c, n))
        plateau_seed[i + 1] = joined
    return plateaus, plateau_seed, n


def _ascent_roots(dist: np.ndarray) -> np.ndarray:
    """Flat index of the pixel each pixel reaches by steepest ascent of ``dist`` (3 x 3)."""
    h, w = dist.shape
    padded = np.pad(dist, 1, constant_values=-1.0)
    # Offset 0 first, so a pixel with no higher neighbour (a maximum or plateau) keeps itself.
    offsets = [(0, 0)] + [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
    stack = np.stack([padded[1 + dr:1 + dr + h, 1 + dc:1 + dc + w] for dr, dc in offsets])
    best = np.argmax(stack, axis=0)
    d_r = np.array([o[0] for o in offsets])[best]
    d_c = np.array([o[1] for o in offsets])[best]
    rr, cc = np.mgrid[:h, :w]
    pointer = ((rr + d_r) * w + (cc + d_c)).ravel()
    while True:  # pointer jumping: log2(longest path) rounds
        jumped = pointer[pointer]
        if np.array_equal(jumped, pointer):
            return pointer.reshape(h, w)
        pointer = jumped


def _drain_to_seeds(dist: np.ndarray, plateaus: np.ndarray, plateau_seed: np.ndarray,
                    blobs: np.ndarray, blob_stats: np.ndarray) -> np.ndarray:
    """The seed (:func:`_seeds`) of the maximum each pixel of ``dist > 0`` drains to, blob by
    blob.

    Steepest ascent never leaves a blob (its 8-neighbours are the blob or background at 0),
    so each blob's bounding box is worked on alone: the cost follows the apples' area, not the
    image's.
    """
    markers = np.zeros(dist.shape, np.int32)
    for k, (x, y, w, h, _) in enumerate(blob_stats[1:], start=1):
        window = (slice(y, y + h), slice(x, x + w))
        sub = dist[window]
        inside = (sub > 0) & (blobs[window] == k)  # other blobs' pixels in the box: not ours
        if inside.any():
            drained = plateau_seed[plateaus[window]].ravel()[_ascent_roots(sub)]
            markers[window][inside] = drained[inside]
    return markers


def _outline_points(blob: np.ndarray, origin_xy: tuple[int, int],
                    image_wh: tuple[int, int]) -> np.ndarray:
    """Outline pixels ``(x, y)`` of a bool mask, in its own coordinates, shape (N, 2), float, in
    contour order; none on the image border (the image cuts the outline there). ``blob`` is
    the part of an image of size ``image_wh`` whose top-left pixel is ``origin_xy``."""
    contours, _ = cv2.findContours(blob.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2))
    pts = np.concatenate([c[:, 0] for c in contours]).astype(np.float64)
    x, y = pts[:, 0] + origin_xy[0], pts[:, 1] + origin_xy[1]
    keep = (x > 0) & (y > 0) & (x < image_wh[0] - 1) & (y < image_wh[1] - 1)
    return pts[keep]


def _circles_through(p3: np.ndarray) -> np.ndarray:
    """Circumcircles ``(xc, yc, r)`` of triples of points (T, 3, 2); NaN where collinear."""
    a, b, c = p3[:, 0], p3[:, 1], p3[:, 2]
    ab, ac = b - a, c - a
    d = 2 * (ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(np.abs(d) > 1e-6, d, np.nan)
        nab, nac = (ab ** 2).sum(axis=1), (ac ** 2).sum(axis=1)
        ox = (ac[:, 1] * nab - ab[:, 1] * nac) / d
        oy = (ab[:, 0] * nac - ac[:, 0] * nab) / d
    return np.column_stack([a[:, 0] + ox, a[:, 1] + oy, np.hypot(ox, oy)])


def _longest_run(flags: np.ndarray, max_gap: int = 2) -> int:
    """Length of the longest run of True in a circular sequence, bridging gaps of up to
    ``max_gap`` False entries. An apple's rim is one run of outline points along its circle;
    a straight edge only touches a circle in short runs (tangents), however many."""
    on = np.flatnonzero(flags)
    n = len(flags)
    if len(on) == 0:
        return 0
    # Steps from each True to the next one around the circle; a step over max_gap Falses
    # breaks the run.
    step = np.diff(np.append(on, on[0] + n))
    breaks = np.flatnonzero(step > max_gap + 1)
    if len(breaks) == 0:
        return n
    # Runs go from just after one break to the next break (circularly), in entries.
    starts = on[(breaks + 1) % len(on)]
    ends = on[np.roll(breaks, -1)]
    return int(((ends - starts) % n + 1).max())


def _disc_inside(blob: np.ndarray, circle: np.ndarray) -> float:
    """Share of the circle's disc (sampled on a polar grid, inside the frame) in ``blob``."""
    rho = np.sqrt(np.linspace(0.05, 1.0, 6))[:, None] * circle[2]
    phi = np.linspace(0, 2 * np.pi, 24, endpoint=False)[None]
    x = np.rint(circle[0] + rho * np.cos(phi)).astype(int).ravel()
    y = np.rint(circle[1] + rho * np.sin(phi)).astype(int).ravel()
    h, w = blob.shape
    inside = (x >= 0) & (y >= 0) & (x < w) & (y < h)
    return float(blob[y[inside], x[inside]].mean()) if inside.any() else 0.0


def find_circles(blob: np.ndarray, min_radius_px: float, max_radius_px: float, *,
                 origin_xy: tuple[int, int] = (0, 0), image_wh: tuple[int, int] | None = None
                 ) -> np.ndarray:
    """Apple-sized circles on the outline of one blob (bool (H, W)), shape (K, 3) ``(xc, yc,
    r)`` pixels in the blob's coordinates, strongest first. ``origin_xy`` and ``image_wh``
    place the blob in its image (default: the blob is the whole image), so that no outline
    point is taken on the image border.

    Sequential RANSAC: of the circles through three nearby outline points, the strongest few
    (most inliers within :data:`CIRCLE_INLIER_PX`) are refitted by least squares on their
    inliers, and the first whose radius is in ``[min_radius_px, max_radius_px]``, whose
    inliers cover :data:`MIN_ARC_FRACTION` of its circumference (one run of
    :data:`MIN_RUN_FRACTION`) and whose disc lies in the blob (:data:`MIN_DISC_INSIDE`) is
    kept; its inliers are removed and the search repeats. Reproducible (fixed seed).
    """
    image_wh = image_wh if image_wh is not None else blob.shape[::-1]
    remaining = _outline_points(blob, origin_xy, image_wh)
    rng = np.random.default_rng(_CIRCLE_SEED)
    found: list[np.ndarray] = []
    for _ in range(_MAX_CIRCLES):
        min_points = MIN_ARC_FRACTION * CONTOUR_POINTS_PER_RADIUS * min_radius_px
        if len(remaining) < max(3, min_points):
            break
        # Triples of nearby points along the outline (its order is kept): three points of one
        # rim are then likely even when the outline holds several apples.
        n = len(remaining)
        step = rng.integers(max(2, int(0.05 * CONTOUR_POINTS_PER_RADIUS * min_radius_px)),
                            max(3, min(n // 3, int(0.25 * CONTOUR_POINTS_PER_RADIUS
                                                   * max_radius_px))) + 1, _CIRCLE_TRIPLES)
        first = rng.integers(0, n, _CIRCLE_TRIPLES)
        triples = (first[:, None] + step[:, None] * np.arange(3)[None]) % n
        hyp = _circles_through(remaining[triples])
        ok = (hyp[:, 2] >= min_radius_px) & (hyp[:, 2] <= max_radius_px)
        hyp = hyp[ok]
        if not len(hyp):
            break
        # Votes from at most _SCORE_POINTS evenly spread points, scaled to the whole outline.
        every = max(1, n // _SCORE_POINTS)
        sub = remaining[::every]
        # |distance - r| <= tol, as squared distances (no square roots on T x N values).
        dx, dy = sub[None, :, 0] - hyp[:, :1], sub[None, :, 1] - hyp[:, 1:2]
        d2 = dx * dx + dy * dy
        near = ((d2 >= np.clip(hyp[:, 2:] - CIRCLE_INLIER_PX, 0, None) ** 2)
                & (d2 <= (hyp[:, 2:] + CIRCLE_INLIER_PX) ** 2))
        votes = near.sum(axis=1) * (n / len(sub))
        best = None
        for k in np.argsort(-votes, kind="stable")[:5]:  # the strongest few that are apples
            if votes[k] < MIN_ARC_FRACTION * CONTOUR_POINTS_PER_RADIUS * hyp[k, 2]:
                break
            inliers = np.abs(np.linalg.norm(remaining - hyp[k, :2], axis=1) - hyp[k, 2]) \
                <= CIRCLE_INLIER_PX
            circle = kasa_circle(remaining[inliers]) if inliers.sum() >= 3 else hyp[k]
            inliers = np.abs(np.linalg.norm(remaining - circle[:2], axis=1) - circle[2]) \
                <= CIRCLE_INLIER_PX
            if (min_radius_px <= circle[2] <= max_radius_px
                    and inliers.sum() >= MIN_ARC_FRACTION * CONTOUR_POINTS_PER_RADIUS * circle[2]
                    and _longest_run(inliers) >= MIN_RUN_FRACTION * CONTOUR_POINTS_PER_RADIUS
                    * circle[2]
                    and _disc_inside(blob, circle) >= MIN_DISC_INSIDE):
                best = (circle, inliers)
                break
        if best is None:
            break
        found.append(best[0])
        remaining = remaining[~best[1]]
    return np.array(found).reshape(-1, 3)


def _split_by_circles(labels: np.ndarray, n_labels: int, dist: np.ndarray, min_area_px: int
                      ) -> tuple[np.ndarray, int]:
    """Step 5: relabel each piece whose outline holds two or more circles; its pixels go to
    the circle of least power distance ``|p - c|^2 - r^2`` (the radical line between two
    overlapping circles)."""
    min_r = max(MIN_CIRCLE_RADIUS_PX, np.sqrt(min_area_px / np.pi))
    for k, window in enumerate(ndimage.find_objects(labels), start=1):
        if window is None:
            continue
        piece = labels[window] == k
        area, inscribed = int(piece.sum()), float(dist[window][piece].max())
        if area < 2 * min_area_px or area < ONE_DISC_AREA_RATIO * np.pi * inscribed ** 2:
            continue  # too small to hold two apples, or about its inscribed disc: one apple
        # Radii from 0.4x to 1.5x the piece's largest inscribed one: the far apple behind a
        # near one is smaller, but the tips of an elongated blob are not apples. Padded by one
        # pixel so that a piece touching its box still has its whole outline.
        padded = np.pad(piece, 1)
        circles = find_circles(padded, max(min_r, 0.4 * inscribed), 1.5 * inscribed,
                               origin_xy=(window[1].start - 1, window[0].start - 1),
                               image_wh=labels.shape[::-1])
        if len(circles) < 2:
            continue
        ys, xs = np.nonzero(piece)
        power = ((xs[:, None] + 1 - circles[None, :, 0]) ** 2
                 + (ys[:, None] + 1 - circles[None, :, 1]) ** 2 - circles[None, :, 2] ** 2)
        owner = np.argmin(power, axis=1)
        # Each part must be about its circle's disc: the two round ends of a sliver or of an
        # elongated blob are circles too, but each leaves a part much larger than its disc.
        if (np.bincount(owner, minlength=len(circles))
                > MAX_PIECE_TO_DISC * np.pi * circles[:, 2] ** 2).any():
            continue
        labels[window][ys, xs] = n_labels + 1 + owner
        n_labels += len(circles)
    return labels, n_labels


def _circularity(mask: np.ndarray) -> float:
    """``4 pi area / perimeter^2`` clipped to [0, 1]: about 1 for a disc, low for slivers."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    perimeter = sum(cv2.arcLength(c, True) for c in contours)
    if perimeter <= 0:
        return 0.0
    return float(min(1.0, 4.0 * np.pi * mask.sum() / perimeter**2))


def split_instances(mask: np.ndarray, *, min_area_px: int = DEFAULT_MIN_AREA_PX,
                    open_radius_px: int = DEFAULT_OPEN_RADIUS_PX,
                    close_radius_px: int = DEFAULT_CLOSE_RADIUS_PX,
                    fill_holes: bool = True,
                    saddle_fraction: float = DEFAULT_SADDLE_FRACTION,
                    split_circles: bool = True) -> Instances:
    """Split a binary apple mask into one instance per apple.

    Parameters
    ----------
    mask : ndarray of shape (H, W), bool
        Apple pixels, e.g. from :func:`~fruitloc.segmentation.chromatic_mask`.
    min_area_px : int
        Blobs and split pieces with fewer pixels are dropped.
    open_radius_px, close_radius_px : int
        Radii of the disc structuring elements of the opening and closing (0 skips).
    fill_holes : bool
        Fill holes inside blobs (highlights, calyx) after the closing.
    saddle_fraction : float in (0, 1]
        Two seeds make two instances when the distance transform on the segment between them
        drops below ``saddle_fraction`` times the weaker seed's value; 1 splits at any dip,
        smaller values split only at clear necks.
    split_circles : bool
        Split blobs by the circles on their outline (step 5); False keeps step 3's split.

    Returns
    -------
    Instances
        Masks tile the cleaned mask (less dropped pieces); boxes from the masks; scores are
        circularities ``4 pi A / P^2`` in [0, 1]; all labels 0 (``"apple"``).

    >>> m = np.zeros((40, 80), bool)
    >>> yy, xx = np.mgrid[:40, :80]
    >>> m |= (yy - 20) ** 2 + (xx - 20) ** 2 <= 15 ** 2
    >>> m |= (yy - 20) ** 2 + (xx - 50) ** 2 <= 15 ** 2
    >>> len(split_instances(m, min_area_px=50))
    2
    """
    mask = _check_mask(mask)
    image_hw = (int(mask.shape[0]), int(mask.shape[1]))
    masks, boxes, scores = [], [], []
    for window, piece in _pieces(mask, min_area_px=min_area_px, open_radius_px=open_radius_px,
                                 close_radius_px=close_radius_px, fill_holes=fill_holes,
                                 saddle_fraction=saddle_fraction, split_circles=split_circles):
        rows, cols = window
        full = np.zeros(image_hw, bool)
        full[window] = piece
        masks.append(full)
        boxes.append((cols.start, rows.start, cols.stop, rows.stop))
        scores.append(_circularity(piece))
    if not masks:
        return Instances.empty(image_hw, APPLE_LABEL_NAMES)
    return Instances(np.asarray(boxes, np.float64), np.stack(masks), np.asarray(scores),
                     np.zeros(len(masks), np.int64), APPLE_LABEL_NAMES)


def _check_mask(mask: object) -> np.ndarray:
    mask = np.asarray(mask)
    expect(mask.ndim == 2, "a mask of shape (H, W)", f"shape {mask.shape}")
    expect(mask.dtype == bool, "a bool mask", f"dtype {mask.dtype}")
    return mask


def _check_params(min_area_px: int = DEFAULT_MIN_AREA_PX,
                  open_radius_px: int = DEFAULT_OPEN_RADIUS_PX,
                  close_radius_px: int = DEFAULT_CLOSE_RADIUS_PX,
                  saddle_fraction: float = DEFAULT_SADDLE_FRACTION, **_: object) -> None:
    expect(min_area_px >= 0, "min_area_px >= 0", min_area_px)
    expect(open_radius_px >= 0 and close_radius_px >= 0, "radii >= 0",
           (open_radius_px, close_radius_px))
    expect(0 < saddle_fraction <= 1, "saddle_fraction in (0, 1]", saddle_fraction)


def _pieces(mask: np.ndarray, *, min_area_px: int = DEFAULT_MIN_AREA_PX,
            open_radius_px: int = DEFAULT_OPEN_RADIUS_PX,
            close_radius_px: int = DEFAULT_CLOSE_RADIUS_PX, fill_holes: bool = True,
            saddle_fraction: float = DEFAULT_SADDLE_FRACTION, split_circles: bool = True
            ) -> list[tuple[tuple[slice, slice], np.ndarray]]:
    """Steps 1-6 of :func:`split_instances` (same parameters): ``(window, piece)`` of each
    instance, ``piece`` its bool mask inside the tight bounding slices ``window`` (rows,
    columns)."""
    _check_params(min_area_px, open_radius_px, close_radius_px, saddle_fraction)
    clean = clean_mask(mask, open_radius_px=open_radius_px, close_radius_px=close_radius_px,
                       fill_holes=fill_holes)
    n_blobs, blobs, stats, _ = cv2.connectedComponentsWithStats(clean.astype(np.uint8), 8)
    small = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] < min_area_px)
    clean &= ~np.isin(blobs, small[small > 0])
    if not clean.any():
        return []

    # Pad so blobs touching the image border keep a finite distance there.
    dist = cv2.distanceTransform(np.pad(clean, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    plateaus, plateau_seed, n_seeds = _seeds(dist, blobs, saddle_fraction)
    # Each pixel belongs to the seed whose maximum it drains to (a watershed by steepest
    # ascent of the distance transform), so touching fruit part at the neck between them.
    markers = _drain_to_seeds(dist, plateaus, plateau_seed, blobs, stats)

    # Any mask pixel left unlabelled goes to the nearest instance pixel, so the union of the
    # instances is the cleaned mask, edges included.
    owned = markers >= 1
    if not (owned == clean).all():
        _, (near_r, near_c) = ndimage.distance_transform_edt(~owned, return_indices=True)
        markers = np.where(owned, markers, markers[near_r, near_c])
    labels = np.where(clean, markers, 0)
    if split_circles:
        labels, n_seeds = _split_by_circles(labels, n_seeds, dist, min_area_px)

    pieces = []
    for k, window in enumerate(ndimage.find_objects(labels), start=1):
        if window is None:
            continue
        piece = labels[window] == k
        if np.count_nonzero(piece) >= max(min_area_px, 1):
            pieces.append((window, piece))
    return pieces


def split_instances_scaled(mask: np.ndarray, scale: float, *, edge_px: int = 2,
                           **split_params) -> Instances:
    """:func:`split_instances` run on ``mask`` shrunk by ``scale``, with full-resolution edges.

    Cleaning and splitting cost grows with the pixel count; at ``scale`` 0.5 they run on a
    quarter of the pixels. Pixel sizes in ``split_params`` are given at full resolution and
    scaled here. Each instance is then its shrunk mask enlarged back (nearest neighbour),
    eroded by ``edge_px`` for its interior, plus the full-resolution ``mask`` pixels within
    ``edge_px`` of it: the interior (holes filled, specks gone) comes from the coarse split, the
    outline from the full-resolution rule, so the stereo stage still sees exact edges.
    ``scale`` 1 is :func:`split_instances` itself.
    """
    expect(0 < scale <= 1, "scale in (0, 1]", scale)
    if scale == 1:
        return split_instances(mask, **split_params)
    mask = _check_mask(mask)
    _check_params(**split_params)  # at full resolution: scaling rounds a -1 to 0
    h, w = mask.shape
    params = dict(split_params)
    params["min_area_px"] = int(round(params.get("min_area_px", DEFAULT_MIN_AREA_PX) * scale**2))
    for key, default in (("open_radius_px", DEFAULT_OPEN_RADIUS_PX),
                         ("close_radius_px", DEFAULT_CLOSE_RADIUS_PX)):
        params[key] = int(round(params.get(key, default) * scale))
    small_wh = (max(1, round(w * scale)), max(1, round(h * scale)))
    small = cv2.resize(mask.view(np.uint8), small_wh, interpolation=cv2.INTER_AREA) > 0
    coarse = _pieces(small, **params)
    if not coarse:
        return Instances.empty((h, w), APPLE_LABEL_NAMES)
    grow = _disc(edge_px)
    masks = np.zeros((len(coarse), h, w), bool)
    boxes = np.zeros((len(coarse), 4))
    scores = np.zeros(len(coarse))
    for k, ((win_rows, win_cols), piece) in enumerate(coarse):
        scores[k] = _circularity(piece)
        # Work inside the instance's box (grown by the edge band), not the whole image.
        c0 = max(0, int(win_cols.start / scale) - 2 * edge_px - 2)
        r0 = max(0, int(win_rows.start / scale) - 2 * edge_px - 2)
        c1 = min(w, int(np.ceil(win_cols.stop / scale)) + 2 * edge_px + 2)
        r1 = min(h, int(np.ceil(win_rows.stop / scale)) + 2 * edge_px + 2)
        # each full-resolution pixel's coarse pixel, in the piece's window (outside: empty)
        rows = np.minimum((np.arange(r0, r1) * scale).astype(int), small.shape[0] - 1)
        cols = np.minimum((np.arange(c0, c1) * scale).astype(int), small.shape[1] - 1)
        rows, cols = rows - win_rows.start, cols - win_cols.start
        padded = np.pad(piece, 1)  # its border row and column stand for "outside the window"
        rows = np.clip(rows + 1, 0, padded.shape[0] - 1)
        cols = np.clip(cols + 1, 0, padded.shape[1] - 1)
        big = padded[np.ix_(rows, cols)].view(np.uint8)
        inner = cv2.erode(big, grow).view(bool)
        band = cv2.dilate(big, grow).view(bool)
        piece_full = inner | (band & mask[r0:r1, c0:c1])
        masks[k, r0:r1, c0:c1] = piece_full
        ys, xs = np.flatnonzero(piece_full.any(axis=1)), np.flatnonzero(piece_full.any(axis=0))
        if len(ys):
            boxes[k] = (c0 + xs[0], r0 + ys[0], c0 + xs[-1] + 1, r0 + ys[-1] + 1)
    keep = boxes[:, 2] > boxes[:, 0]
    if not keep.all():  # (indexing copies every mask)
        boxes, masks, scores = boxes[keep], masks[keep], scores[keep]
    return Instances(boxes, masks, scores, np.zeros(len(boxes), np.int64), APPLE_LABEL_NAMES)
