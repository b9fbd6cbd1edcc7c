"""Compiled template matching of the stereo matcher (:mod:`fruitloc.stereo._match`), with numba.

The masked template search (:func:`match_in_bands`, with the cost of :func:`sqdiff_normed`) is
compiled for the reason the fits are (:mod:`fruitloc.stereo._fit_kernels`): OpenCV's masked
``matchTemplate`` costs about 0.2 ms a call whatever the template's size. The batch kernel
releases the interpreter lock, so that two threads can share a pair's apples
(:mod:`fruitloc.stereo._threads`)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, fastmath=True)
def sqdiff_normed(image, template, mask, x_lo, x_hi, y_lo, y_hi):
    """OpenCV's ``TM_SQDIFF_NORMED`` of a uint8 ``template`` (h, w, C) over ``image``
    (H, W, C) at the top-left positions ``[x_lo, x_hi] x [y_lo, y_hi]`` (inclusive), counting
    only the template pixels where the bool ``mask`` (h, w) is True:
    ``sum (T - I)^2 / sqrt(sum T^2 * sum I^2)``, shape ``(y_hi - y_lo + 1, x_hi - x_lo + 1)``;
    inf where either sum is 0. Direct sums, each row in float32 as OpenCV's: for a few dozen
    positions this is several times faster than OpenCV's transform-based path."""
    th, tw, c = template.shape
    row = tw * c
    t = np.empty((th, row), np.float32)
    m = np.empty((th, row), np.float32)
    t2 = 0.0
    for y in range(th):
        for x in range(tw):
            on = np.float32(1.0) if mask[y, x] else np.float32(0.0)
            for ch in range(c):
                t[y, x * c + ch] = np.float32(template[y, x, ch]) * on
                m[y, x * c + ch] = on
                t2 += float(t[y, x * c + ch]) ** 2
    costs = np.empty((y_hi - y_lo + 1, x_hi - x_lo + 1))
    for py in range(y_lo, y_hi + 1):
        for px in range(x_lo, x_hi + 1):
            s = 0.0
            i2 = 0.0
            for y in range(th):
                line = image[py + y, px:px + tw].reshape(row)
                row_s = np.float32(0.0)
                row_i2 = np.float32(0.0)
                for k in range(row):
                    value = np.float32(line[k]) * m[y, k]
                    d = t[y, k] - value
                    row_s += d * d
                    row_i2 += value * value
                s += row_s
                i2 += row_i2
            den = math.sqrt(t2 * i2)
            costs[py - y_lo, px - x_lo] = s / den if den > 0 else np.inf
    return costs


@njit(cache=True)
def search_band(box, w, h, slack_px, max_disparity_px, rightward):
    """``_match.search_band`` of the box ``(X1, Y1, X2, Y2)`` in a ``w`` x ``h`` image
    (``max_disparity_px`` NaN: none): ``(x0, x1, y0, y1)``."""
    # the band stops a pixel short of zero disparity: a match there is an apple at infinity
    if rightward:
        x0 = max(0, math.floor(box[0]) + 1)
        x1 = w if math.isnan(max_disparity_px) else min(w, math.ceil(box[2] + max_disparity_px))
    else:
        x0 = 0 if math.isnan(max_disparity_px) else max(0, math.floor(box[0] - max_disparity_px))
        x1 = min(w, math.ceil(box[2]) - 1)
    return x0, x1, max(0, math.floor(box[1]) - slack_px), min(h, math.ceil(box[3]) + slack_px)


@njit(cache=True)
def block_mask(mask, r0, r1, c0, c1, factor):
    """The bool mask of the pixels ``[r0, r1) x [c0, c1)`` of an image shrunk by ``factor``:
    each pixel True where at least half of the ``factor`` x ``factor`` block of ``mask`` it
    stands for is (the block the shrunk image's pixel is the mean of; beyond the image, False)."""
    h, w = mask.shape
    out = np.empty((r1 - r0, c1 - c0), np.bool_)
    for y in range(r0, r1):
        for x in range(c0, c1):
            count = 0
            for yy in range(y * factor, min(h, (y + 1) * factor)):
                for xx in range(x * factor, min(w, (x + 1) * factor)):
                    count += mask[yy, xx]
            out[y - r0, x - c0] = 2 * count >= factor * factor
    return out


@njit(cache=True, nogil=True)
def match_in_bands(template_image, image, half_image, masks, boxes, rows, max_disparity_px,
                   full_w, full_h, factor, slack_px, rightward, min_template_px, n_candidates,
                   window_px):
    """``_match.match_template_in_band``'s search on the pair shrunk by ``factor``, with the
    masks, for the templates ``rows``: template ``i`` is ``boxes[i]`` (full-resolution pixels)
    of ``template_image`` (the shrunk view it comes from) with the :func:`block_mask` of
    ``masks[i]``, searched in its epipolar band (:func:`search_band`, ``max_disparity_px[i]``
    NaN: none) of ``image`` (the other view shrunk; ``full_w`` x ``full_h`` before) by
    :func:`coarse_to_fine` (on
    ``half_image``, ``image`` halved) where both sides are ``2 * min_template_px`` or more, by
    :func:`best_in_band` where not or where that finds nothing. Releases the interpreter lock.

    Returns ``(shift (R, 2), cost (R,))``: the best top-left offset ``(dx, dy)`` in
    full-resolution pixels and its cost; NaN where the band holds no position (the cost also
    where none is finite)."""
    n = rows.shape[0]
    shift = np.full((n, 2), np.nan)
    cost = np.full(n, np.nan)
    h, w = image.shape[0], image.shape[1]
    small_slack = -(-slack_px // factor)
    sbox = np.empty(4)
    for r in range(n):
        i = rows[r]
        x0, x1, y0, y1 = search_band(boxes[i], full_w, full_h, slack_px, max_disparity_px[i],
                                     rightward)
        if (x1 - x0 < math.ceil(boxes[i, 2]) - math.floor(boxes[i, 0])
                or y1 - y0 < math.ceil(boxes[i, 3]) - math.floor(boxes[i, 1])):
            continue  # no full-resolution position in the band
        for k in range(4):
            sbox[k] = boxes[i, k] / factor
        sc0, sr0 = math.floor(sbox[0]), math.floor(sbox[1])
        sc1 = min(math.ceil(sbox[2]), template_image.shape[1])
        sr1 = min(math.ceil(sbox[3]), template_image.shape[0])
        template = template_image[sr0:sr1, sc0:sc1]
        mask = block_mask(masks[i], sr0, sr1, sc0, sc1, factor)
        x0, x1, y0, y1 = search_band(sbox, w, h, small_slack, max_disparity_px[i] / factor,
                                     rightward)
        th, tw = template.shape[0], template.shape[1]
        if x1 - tw < x0 or y1 - th < y0:
            continue
        found = np.nan
        if min(th, tw) >= 2 * min_template_px:
            bx, by, found = coarse_to_fine(image, half_image, template, mask, x0, x1 - tw, y0,
                                           y1 - th, n_candidates, window_px)
        if math.isnan(found):
            bx, by, found = best_in_band(image, template, mask, x0, x1 - tw, y0, y1 - th)
        shift[r, 0], shift[r, 1] = (bx - sc0) * factor, (by - sr0) * factor
        if math.isfinite(found):
            cost[r] = found
    return shift, cost


@njit(cache=True)
def best_in_band(image, template, mask, x_lo, x_hi, y_lo, y_hi):
    """The minimum of :func:`sqdiff_normed` over the positions ``[x_lo, x_hi] x [y_lo, y_hi]``:
    ``(x, y, cost)``, the first of equal minima in row order (as OpenCV's minMaxLoc); cost
    inf where no position has one."""
    costs = sqdiff_normed(image, template, mask, x_lo, x_hi, y_lo, y_hi)
    k = np.argmin(costs)
    by, bx = k // costs.shape[1], k % costs.shape[1]
    return x_lo + bx, y_lo + by, costs[by, bx]


@njit(cache=True)
def halve_template(template, mask):
    """A uint8 template (h, w, C) and its bool mask halved to (h // 2, w // 2): each 2x2 block's
    mean rounded as OpenCV's area resize rounds it, ``(sum + 2) >> 2``, and the mask's
    majority (at least two of the four, which is OpenCV's area mean of 0/255 >= 128)."""
    h, w, c = template.shape[0] // 2, template.shape[1] // 2, template.shape[2]
    half = np.empty((h, w, c), np.uint8)
    half_mask = np.empty((h, w), np.bool_)
    for y in range(h):
        for x in range(w):
            for ch in range(c):
                total = (np.int32(template[2 * y, 2 * x, ch]) + template[2 * y, 2 * x + 1, ch]
                         + template[2 * y + 1, 2 * x, ch] + template[2 * y + 1, 2 * x + 1, ch])
                half[y, x, ch] = (total + 2) >> 2
            half_mask[y, x] = (np.int32(mask[2 * y, 2 * x]) + mask[2 * y, 2 * x + 1]
                               + mask[2 * y + 1, 2 * x] + mask[2 * y + 1, 2 * x + 1]) >= 2
    return half, half_mask


@njit(cache=True)
def coarse_to_fine(image, half_image, template, mask, x_lo, x_hi, y_lo, y_hi, n_candidates,
                   window_px):
    """:func:`best_in_band` searched on ``half_image`` (``image`` halved) with the template
    halved (:func:`halve_template`) first: the ``n_candidates`` best columns there, each at
    least 3 half pixels from the ones before, are each searched in ``image`` within
    ``window_px`` either side (all rows). Returns ``(x, y, cost)``; cost NaN where the halved
    band holds no position or no finite cost (then search the whole band instead)."""
    hx_lo, hx_hi, hy_lo, hy_hi = -(-x_lo // 2), x_hi // 2, -(-y_lo // 2), y_hi // 2
    if hx_hi < hx_lo or hy_hi < hy_lo:
        return x_lo, y_lo, np.nan
    half_template, half_mask = halve_template(template, mask)
    half_costs = sqdiff_normed(half_image, half_template, half_mask, hx_lo, hx_hi, hy_lo, hy_hi)
    n = half_costs.shape[1]
    column_best = np.empty(n)
    for j in range(n):
        column_best[j] = half_costs[:, j].min()
    taken = np.zeros(n, np.bool_)  # candidates and their neighbours within 2 half pixels
    best_x, best_y, best = x_lo, y_lo, np.inf
    for _ in range(n_candidates):
        k = -1
        for j in range(n):
            if not taken[j] and math.isfinite(column_best[j]) and (
                    k < 0 or column_best[j] < column_best[k]):
                k = j
        if k < 0:
            break
        taken[max(0, k - 2):k + 3] = True
        centre = 2 * (hx_lo + k)
        x, y, cost = best_in_band(image, template, mask, max(x_lo, centre - window_px),
                                  min(x_hi, centre + window_px), y_lo, y_hi)
        if cost < best:
            best_x, best_y, best = x, y, cost
    if not math.isfinite(best):
        return x_lo, y_lo, np.nan
    return best_x, best_y, best
