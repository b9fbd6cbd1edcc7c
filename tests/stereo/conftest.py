"""Synthetic rectified pairs with known disparities, for the stereo tests."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest


@dataclass
class SynthPair:
    left: np.ndarray            # (H, W, 3) uint8
    right: np.ndarray
    left_masks: np.ndarray      # (N, H, W) bool
    right_masks: np.ndarray
    left_boxes: np.ndarray      # (N, 4) tight boxes, pixel edges
    right_boxes: np.ndarray
    disparities: np.ndarray     # (N,) integer px, uL - uR


def _texture(rng: np.random.Generator, h: int, w: int, blur: float) -> np.ndarray:
    noise = rng.normal(0, 1, (h, w, 3)).astype(np.float32)
    noise = cv2.GaussianBlur(noise, (0, 0), blur)
    return noise / (noise.std() + 1e-9)


def make_pair(apples, image_wh=(320, 240), seed=0, background_disparity=4,
              noise_sigma=2.0, hidden_right=()) -> SynthPair:
    """Textured red discs ``(u, v, radius, disparity)`` (integers) on textured foliage.

    The right image is the left scene with every disc moved ``disparity`` px left and the
    background ``background_disparity`` px left; each disc keeps its own texture. Discs whose
    index is in ``hidden_right`` are not drawn in the right image (hidden there); their right
    mask is empty and their right box is dropped.
    """
    rng = np.random.default_rng(seed)
    w, h = image_wh
    pad = background_disparity
    bg = 100 + 45 * _texture(rng, h, w + pad, 3.0)
    bg[..., 2] *= 0.6                         # foliage: less red than green
    left = bg[:, pad:].copy()
    right = bg[:, :w].copy()                  # right sees the scene shifted left by pad
    lm, rm = [], []
    yy, xx = np.mgrid[0:h, 0:w]
    for k, (u, v, r, d) in enumerate(apples):
        tex = _texture(rng, 2 * r + 1, 2 * r + 1, 2.0)
        colour = np.array([40.0, 50.0, 190.0]) + 25 * tex     # BGR, red apple
        for img, masks, uc in ((left, lm, u), (right, rm, u - d)):
            m = (xx - uc) ** 2 + (yy - v) ** 2 <= r * r
            if masks is rm and k in hidden_right:
                masks.append(np.zeros_like(m))
                continue
            ys, xs = np.nonzero(m)
            img[ys, xs] = colour[ys - v + r, xs - uc + r]
            masks.append(m)
    out = []
    for img in (left, right):
        img = img + rng.normal(0, noise_sigma, img.shape)
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    lm, rm = np.array(lm, bool).reshape(-1, h, w), np.array(rm, bool).reshape(-1, h, w)
    from fruitloc.types import boxes_from_masks
    seen = rm.reshape(len(rm), -1).any(axis=1)
    return SynthPair(out[0], out[1], lm, rm, boxes_from_masks(lm), boxes_from_masks(rm[seen]),
                     np.array([a[3] for a in apples], np.int64))


@pytest.fixture
def synth_pair():
    return make_pair
