"""Apples tracked across frames: persistent ids in the robot's base frame, each apple's
observations fused by their covariances, and apples marked picked.

A robot moving along the row sees each apple many times. :class:`AppleTracker` takes one frame
at a time: the camera's pose in the base frame for that frame (``base_from_camera``, from the
arm's kinematics or odometry) and the frame's located apples (``Fruit`` records or a
``locate`` document's ``fruits``, with their ``position_cov_m2``). Each observation goes into
the base frame (``p = R p_cam + t``, ``C = R C_cam R^T``) and is paired with the tracks by the
Hungarian method on the Mahalanobis distance ``d^2 = (p - x)^T (C + P + f^2 I)^-1 (p - x)``
(``f`` :data:`GATE_FLOOR_M`), gated at
:data:`GATE_CHI2` and at :data:`GATE_M` (two apples cannot be closer than their radii); a
paired track is fused with the observation (the information form: ``P' = (P^-1 + C^-1)^-1``,
``x' = P' (P^-1 x + C^-1 p)``: apples on a tree do not move), an unpaired observation starts
a track. A picked track (:meth:`AppleTracker.mark_picked`) takes no more observations, and
an observation it gates is dropped rather than started as a new apple (a picked apple's
stalk or a neighbour's leaf seen where it was).

>>> tracker = AppleTracker()
>>> seen = tracker.update(np.eye(4), [{"position_m": [0.0, 0.0, 1.0],
...                                    "position_cov_m2": (np.eye(3) * 1e-6).tolist()}])
>>> [t.id for t in seen], tracker.update(np.eye(4), [{"position_m": [0.0, 0.0, 1.001]}])[0].id
([0], 0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

from fruitloc.errors import InputError

#: Pairing gate on the Mahalanobis distance: chi-square's 99.99 % point, 3 degrees of freedom
#: (chosen on bench/tracking.py against 99.9 %: docs/tuning.md).
GATE_CHI2 = float(chi2.ppf(0.9999, 3))
#: Pairing gate on the distance: apples are at least 40 mm across, so two centres are at least
#: that far apart; half of it leaves room for the observations' errors.
GATE_M = 0.02
#: Added to the pairing's covariance in every direction (metres, as a standard deviation): an
#: apple's errors in successive frames are not independent (the same occluder biases its
#: outline), so a fused track is surer of itself than it should be (docs/tuning.md).
GATE_FLOOR_M = 0.003
#: Covariance of an observation that has none (1 cm in each direction).
DEFAULT_COV_M2 = np.eye(3) * 1e-4


@dataclass
class Track:
    """One apple: ``id``; ``position_m`` and ``cov_m2`` in the base frame (fused);
    ``n_views`` observations; ``first_frame``, ``last_frame``; ``picked``; ``diameter_m`` and
    ``score`` of its latest observation; ``pose`` its latest (base frame), or None."""

    id: int
    position_m: np.ndarray
    cov_m2: np.ndarray
    n_views: int = 1
    first_frame: int = 0
    last_frame: int = 0
    picked: bool = False
    diameter_m: float = math.nan
    score: float = math.nan
    pose: np.ndarray | None = field(default=None, repr=False)

    def to_json(self) -> dict:
        from fruitloc.schema import _nums, _significant

        return {"id": self.id, "position_base_m": _nums(self.position_m),
                "position_base_cov_m2": _significant(self.cov_m2), "n_views": self.n_views,
                "first_frame": self.first_frame, "last_frame": self.last_frame,
                "picked": self.picked, "diameter_m": _nums(self.diameter_m),
                "score": _nums(self.score, 4),
                "pose_base": None if self.pose is None else _nums(self.pose)}


def _matrix(base_from_camera) -> np.ndarray:
    m = getattr(base_from_camera, "matrix", base_from_camera)
    m = np.asarray(m, dtype=np.float64)
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise InputError(f"expected base_from_camera as a 4x4 matrix or a RigidTransform, got "
                         f"shape {m.shape}")
    return m


def _observation(fruit) -> tuple[np.ndarray, np.ndarray, float, float, np.ndarray | None]:
    get = fruit.get if isinstance(fruit, dict) else lambda k, d=None: getattr(fruit, k, d)
    p = np.asarray(get("position_m"), dtype=np.float64).reshape(3)
    cov = get("position_cov_m2")
    c = np.asarray(cov, dtype=np.float64) if cov is not None else DEFAULT_COV_M2
    if c.shape != (3, 3) or not np.isfinite(c).all():
        c = DEFAULT_COV_M2
    pose = get("pose")
    d, s = get("diameter_m", math.nan), get("score", math.nan)
    return (p, c, float(d) if d is not None else math.nan, float(s) if s is not None else math.nan,
            None if pose is None else np.asarray(pose, dtype=np.float64))


class AppleTracker:
    """Persistent apple ids across frames (see the module docstring). ``gate_chi2`` and
    ``gate_m`` bound a pairing; ``gate_floor_m`` widens its covariance (:data:`GATE_FLOOR_M`)."""

    def __init__(self, gate_chi2: float = GATE_CHI2, gate_m: float = GATE_M,
                 gate_floor_m: float = GATE_FLOOR_M) -> None:
        self.gate_chi2, self.gate_m = float(gate_chi2), float(gate_m)
        self.gate_floor_m = float(gate_floor_m)
        self.tracks: list[Track] = []
        self.frame = -1

    def mark_picked(self, track_id: int) -> None:
        """The apple ``track_id`` has been picked: it takes no more observations."""
        for t in self.tracks:
            if t.id == track_id:
                t.picked = True
                return
        raise InputError(f"expected a track id among {[t.id for t in self.tracks]}, got "
                         f"{track_id}")

    def update(self, base_from_camera, fruits) -> list[Track]:
        """Add one frame: ``base_from_camera`` (4x4 or a RigidTransform) and its apples;
        returns, for each apple in order, its track (None for an observation dropped at a
        picked apple)."""
        self.frame += 1
        m = _matrix(base_from_camera)
        R, t = m[:3, :3], m[:3, 3]
        obs = []
        for fruit in fruits:
            p, c, d, s, pose = _observation(fruit)
            if np.isfinite(p).all():
                obs.append((R @ p + t, R @ c @ R.T, d, s, None if pose is None else R @ pose))
            else:
                obs.append(None)
        valid = [k for k, o in enumerate(obs) if o is not None]
        out: list[Track | None] = [None] * len(obs)
        assigned = self._pair([obs[k] for k in valid])
        for row, k in enumerate(valid):
            p, c, d, s, pose = obs[k]
            j = assigned.get(row)
            if j is None:
                track = Track(len(self.tracks), p, c, 1, self.frame, self.frame, False, d, s, pose)
                self.tracks.append(track)
                out[k] = track
                continue
            track = self.tracks[j]
            if track.picked:
                continue
            info = np.linalg.inv(track.cov_m2) + np.linalg.inv(c)
            cov = np.linalg.inv(info)
            track.position_m = cov @ (np.linalg.solve(track.cov_m2, track.position_m)
                                      + np.linalg.solve(c, p))
            track.cov_m2 = 0.5 * (cov + cov.T)
            track.n_views += 1
            track.last_frame = self.frame
            track.diameter_m, track.score = d, s
            if pose is not None:
                track.pose = pose
            out[k] = track
        return out

    def _pair(self, obs: list) -> dict[int, int]:
        """{observation row: track index} of the gated Hungarian pairing."""
        if not obs or not self.tracks:
            return {}
        x = np.array([t.position_m for t in self.tracks])              # (T, 3)
        P = np.array([t.cov_m2 for t in self.tracks])                  # (T, 3, 3)
        p = np.array([o[0] for o in obs])                              # (N, 3)
        C = np.array([o[1] for o in obs])                              # (N, 3, 3)
        diff = p[:, None, :] - x[None, :, :]                           # (N, T, 3)
        S = C[:, None] + P[None, :] + self.gate_floor_m ** 2 * np.eye(3)   # (N, T, 3, 3)
        d2 = np.einsum("nti,nti->nt", diff, np.linalg.solve(S, diff[..., None])[..., 0])
        far = (d2 > self.gate_chi2) | (np.linalg.norm(diff, axis=2) > self.gate_m)
        cost = np.where(far, 1e9, d2)
        rows, cols = linear_sum_assignment(cost)
        return {int(r): int(c) for r, c in zip(rows, cols) if not far[r, c]}


__all__ = ["AppleTracker", "DEFAULT_COV_M2", "GATE_CHI2", "GATE_FLOOR_M", "GATE_M", "Track"]
