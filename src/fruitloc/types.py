"""The result types every stage shares: :class:`Instances` (segmentation) and :class:`Fruit`.

Conventions (DESIGN.md): boxes are float ``(x1, y1, x2, y2)`` in pixels with
``0 <= x1 < x2 <= W``; a box derived from a mask spans pixel edges, so a mask whose columns run
from ``c0`` to ``c1`` has ``x1 = c0`` and ``x2 = c1 + 1`` (the COCO convention). Positions are in
metres in the physical left camera's optical frame (x right, y down, z forward).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from fruitloc.errors import InputError, expect

APPLE_LABEL_NAMES: tuple[str, ...] = ("apple", "calyx")


class Choice(str, Enum):
    """A named option (a ``str`` enum). ``parse(value, what)`` turns a user's string into a
    member, or raises :class:`InputError` "expected {what} in [names], got ..."."""

    @classmethod
    def parse(cls, value: Choice | str, what: str = "a value") -> Choice:
        try:
            return cls(value)
        except ValueError:
            raise InputError(f"expected {what} in {[m.value for m in cls]}, got {value!r}") from None


def boxes_from_masks(masks: np.ndarray) -> np.ndarray:
    """Tight boxes of boolean masks.

    Parameters
    ----------
    masks : ndarray of shape (N, H, W), bool

    Returns
    -------
    ndarray of shape (N, 4), float64, ``(x1, y1, x2, y2)`` pixel edges; an empty mask gives
    a zero box.

    >>> m = np.zeros((1, 4, 5), bool); m[0, 1:3, 2:4] = True
    >>> boxes_from_masks(m).tolist()
    [[2.0, 1.0, 4.0, 3.0]]
    """
    boxes = np.zeros((len(masks), 4), np.float64)
    for i, mask in enumerate(masks):
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        if len(rows):
            boxes[i] = (cols[0], rows[0], cols[-1] + 1, rows[-1] + 1)
    return boxes


@dataclass(frozen=True, eq=False)
class Instances:
    """Instance segmentation of one image, the output of every segmenter.

    Attributes
    ----------
    boxes_xyxy : ndarray of shape (N, 4), float64, pixels
    masks : ndarray of shape (N, H, W), bool
    scores : ndarray of shape (N,), float64 in [0, 1]
    labels : ndarray of shape (N,), int64, indices into ``label_names``
    label_names : tuple of str
    """

    boxes_xyxy: np.ndarray
    masks: np.ndarray
    scores: np.ndarray
    labels: np.ndarray
    label_names: tuple[str, ...] = APPLE_LABEL_NAMES

    def __post_init__(self) -> None:
        masks = np.asarray(self.masks)
        expect(masks.ndim == 3, "masks of shape (N, H, W)", f"shape {masks.shape}")
        expect(masks.dtype == bool, "bool masks", f"dtype {masks.dtype}")
        n, h, w = masks.shape
        boxes = np.asarray(self.boxes_xyxy, np.float64).reshape(-1, 4) if n else np.zeros((0, 4))
        scores = np.asarray(self.scores, np.float64).reshape(-1)
        labels = np.asarray(self.labels, np.int64).reshape(-1)
        for name, arr in (("boxes_xyxy", boxes), ("scores", scores), ("labels", labels)):
            expect(len(arr) == n, f"{n} {name} (one per mask)", len(arr))
        if n:
            ok = (boxes[:, 0] >= 0) & (boxes[:, 1] >= 0) & (boxes[:, 2] <= w) & (boxes[:, 3] <= h)
            ok &= (boxes[:, 0] < boxes[:, 2]) & (boxes[:, 1] < boxes[:, 3])
            expect(bool(ok.all()), f"boxes with 0 <= x1 < x2 <= {w}, 0 <= y1 < y2 <= {h}",
                   boxes[~ok][:1].tolist())
            expect(bool(np.isfinite(scores).all()), "finite scores", scores)
            expect(bool(((labels >= 0) & (labels < len(self.label_names))).all()),
                   f"labels in [0, {len(self.label_names)})", labels)
        object.__setattr__(self, "masks", masks)
        object.__setattr__(self, "boxes_xyxy", boxes)
        object.__setattr__(self, "scores", scores)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "label_names", tuple(self.label_names))

    def __len__(self) -> int:
        return len(self.masks)

    @property
    def image_hw(self) -> tuple[int, int]:
        return int(self.masks.shape[1]), int(self.masks.shape[2])

    @classmethod
    def empty(cls, image_hw: tuple[int, int], label_names: tuple[str, ...] = APPLE_LABEL_NAMES
              ) -> Instances:
        h, w = image_hw
        return cls(np.zeros((0, 4)), np.zeros((0, h, w), bool), np.zeros(0), np.zeros(0, np.int64),
                   label_names)

    @classmethod
    def from_masks(cls, masks: np.ndarray, scores: np.ndarray | None = None,
                   labels: np.ndarray | None = None,
                   label_names: tuple[str, ...] = APPLE_LABEL_NAMES) -> Instances:
        """Instances with boxes taken from the masks; empty masks are dropped."""
        masks = np.asarray(masks, bool)
        if masks.ndim != 3:
            raise InputError(f"expected masks of shape (N, H, W), got shape {masks.shape}")
        n = len(masks)
        scores = np.ones(n) if scores is None else np.asarray(scores, np.float64)
        labels = np.zeros(n, np.int64) if labels is None else np.asarray(labels, np.int64)
        keep = masks.any(axis=(1, 2))
        return cls(boxes_from_masks(masks[keep]), masks[keep], scores[keep], labels[keep],
                   label_names)

    def select(self, index: np.ndarray | list[int] | slice) -> Instances:
        """The instances at ``index`` (indices, boolean mask or slice), as a new object."""
        return Instances(self.boxes_xyxy[index], self.masks[index], self.scores[index],
                         self.labels[index], self.label_names)

    def of_label(self, name: str) -> Instances:
        """Only the instances labelled ``name`` (e.g. ``"apple"``)."""
        expect(name in self.label_names, f"a label in {self.label_names}", repr(name))
        keep = self.labels == self.label_names.index(name)
        return self if keep.all() else self.select(keep)  # frozen: no copy of the masks needed


@dataclass(frozen=True, eq=False)
class Fruit:
    """One localized apple.

    ``position_m`` is in the physical left camera's optical frame; ``points_left`` and
    ``points_right`` are feature points ``(u, v)`` in the *rectified* images, paired row by row,
    and ``depths_m`` are their depths in the rectified frame. ``box_left``/``box_right`` are in the
    rectified images too. The spread figures follow papers 001 (SD, LP) and 000 (CoV, PA): they
    are the papers' figures, the spread of four outline points' depths, and say little about
    how far off ``position_m`` is; ``position_cov_m2`` (3x3, m^2, the same frame) and
    ``confidence`` (the probability of being within 5 mm) do
    (:mod:`fruitloc.stereo._uncertainty`).
    """

    id: int
    position_m: np.ndarray
    diameter_m: float
    score: float
    box_left: tuple[float, float, float, float]
    box_right: tuple[float, float, float, float]
    points_left: np.ndarray
    points_right: np.ndarray
    depths_m: np.ndarray
    sd_m: float
    lp: float
    cov: float
    pa: float
    match_cost: float
    method: str = ""
    left_index: int = -1  # index into the left view's Instances (-1: unknown)
    right_index: int = -1
    pose: np.ndarray | None = None  # unit vector centre -> calyx (StereoConfig.pose)
    position_cov_m2: np.ndarray | None = None
    confidence: float = float("nan")
