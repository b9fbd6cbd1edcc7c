"""AppleTracker: ids that persist as the camera moves, fusion that shrinks the error, picked
apples, neighbours kept apart, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.camera import RigidTransform
from fruitloc.errors import InputError
from fruitloc.tracking import GATE_FLOOR_M, AppleTracker

SIGMA_M = 0.003


def _camera(x_m: float) -> np.ndarray:
    """base_from_camera of a camera at x (metres along the row), 1 m up, looking along the
    base's x axis (optical z -> base x)."""
    return RigidTransform.from_dict({"translation": [x_m - 1.0, 0.0, 1.0],
                                     "rotation": [-0.5, 0.5, -0.5, 0.5]}).matrix


def _frames(apples_base, n_frames, rng, step_m=0.05, drop=0.0):
    """Per frame: the camera pose and noisy observations (camera frame) of the apples it sees
    (within 0.4 m of its x), shuffled; ``drop`` of them missed."""
    out = []
    for k in range(n_frames):
        cam = _camera(k * step_m)
        inv = np.linalg.inv(cam)
        obs, ids = [], []
        for i, a in enumerate(apples_base):
            if abs(a[0] - k * step_m) > 0.4 or rng.random() < drop:
                continue
            p = inv[:3, :3] @ a + inv[:3, 3] + rng.normal(0, SIGMA_M, 3)
            obs.append({"position_m": p.tolist(),
                        "position_cov_m2": (np.eye(3) * SIGMA_M ** 2).tolist()})
            ids.append(i)
        order = rng.permutation(len(obs))
        out.append((cam, [obs[o] for o in order], [ids[o] for o in order]))
    return out


def test_ids_persist_and_fusion_shrinks_the_error():
    rng = np.random.default_rng(0)
    apples = np.column_stack([np.linspace(0, 1.0, 12), rng.uniform(-0.1, 0.1, 12),
                              rng.uniform(0.8, 1.6, 12)])
    tracker = AppleTracker()
    owner: dict[int, set] = {}
    for cam, obs, ids in _frames(apples, 25, rng, drop=0.2):
        for track, i in zip(tracker.update(cam, obs), ids):
            owner.setdefault(i, set()).add(track.id)
    assert all(len(v) == 1 for v in owner.values()), owner         # no switch, no split
    assert len(tracker.tracks) == len(owner) == 12
    errors = [np.linalg.norm(t.position_m - apples[next(i for i, v in owner.items()
                                                         if t.id in v)]) for t in tracker.tracks]
    views = [t.n_views for t in tracker.tracks]
    assert min(views) >= 3
    # one view: ~sqrt(3) sigma = 5 mm; n views: 1/sqrt(n) of it
    assert np.median(errors) < 2.0 * SIGMA_M * np.sqrt(3) / np.sqrt(np.median(views))
    assert all(np.trace(t.cov_m2) < 3 * SIGMA_M ** 2 for t in tracker.tracks)


def test_neighbours_stay_apart_and_picked_apples_take_no_more():
    rng = np.random.default_rng(1)
    apples = np.array([[0.0, 0.0, 1.0], [0.045, 0.0, 1.0]])           # 45 mm apart
    tracker = AppleTracker()
    for cam, obs, _ in _frames(apples, 4, rng, step_m=0.0):
        tracker.update(cam, obs)
    assert len(tracker.tracks) == 2 and all(t.n_views == 4 for t in tracker.tracks)
    picked = tracker.tracks[0]
    tracker.mark_picked(picked.id)
    cam, obs, _ = _frames(apples, 1, rng, step_m=0.0)[0]
    seen = tracker.update(cam, obs)
    assert picked.n_views == 4 and len(tracker.tracks) == 2            # nothing new started
    assert sum(s is None for s in seen) == 1
    with pytest.raises(InputError, match="track id"):
        tracker.mark_picked(99)


def test_an_observation_without_covariance_or_position_and_a_bad_pose():
    tracker = AppleTracker()
    seen = tracker.update(np.eye(4), [{"position_m": [0, 0, 1.0]},
                                      {"position_m": [np.nan, 0, 1.0]}])
    assert seen[0].id == 0 and seen[1] is None
    assert np.allclose(tracker.tracks[0].cov_m2, np.eye(3) * 1e-4)
    with pytest.raises(InputError, match="4x4"):
        tracker.update(np.eye(3), [])


def test_the_gate_floor_keeps_an_overconfident_track():
    # a track fused surer than its errors are independent: a 4 mm later sighting, of 0.1 mm
    # covariances, is the same apple with the floor and a new one without it
    tiny = (np.eye(3) * 1e-8).tolist()
    first = [{"position_m": [0.0, 0.0, 1.0], "position_cov_m2": tiny}]
    later = [{"position_m": [0.004, 0.0, 1.0], "position_cov_m2": tiny}]
    for floor_m, same in ((GATE_FLOOR_M, True), (0.0, False)):
        tracker = AppleTracker(gate_floor_m=floor_m)
        tracker.update(np.eye(4), first)
        assert (tracker.update(np.eye(4), later)[0].id == 0) is same
