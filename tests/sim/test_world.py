"""The picking world: the scene's bodies at their base-frame places, IK, collision queries."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.sim import BASE_FROM_CAMERA, HOME_Q_RAD, PickingWorld, scene_in_base
from fruitloc.sim._trials import grasp_rotation
from fruitloc.sim._world import frame_with_z
from fruitloc.synth import sample_stereo_scene


@pytest.fixture(scope="module")
def world():
    with PickingWorld() as w:
        yield w


@pytest.fixture(scope="module")
def scene():
    return sample_stereo_scene(3, image_wh=(320, 240), distance_range_m=(0.55, 0.8))


def test_scene_in_base_moves_every_object_by_base_from_camera(scene):
    base = scene_in_base(scene)
    R, t = BASE_FROM_CAMERA[:3, :3], BASE_FROM_CAMERA[:3, 3]
    for a, b in zip(scene.apples, base.apples):
        np.testing.assert_allclose(b.center_m, R @ a.center_m + t)
    # the camera looks along base +x: every apple is in front of it
    assert all(b.center_m[0] > t[0] for b in base.apples)
    for a, b in zip(scene.branches, base.branches):
        np.testing.assert_allclose(b.end_m, R @ a.end_m + t)


def test_scene_in_base_refuses_a_non_rigid_transform(scene):
    from fruitloc.errors import InputError

    with pytest.raises(InputError, match="rigid"):
        scene_in_base(scene, np.diag([2.0, 1.0, 1.0, 1.0]))


def test_world_has_the_scene_bodies_at_their_base_frame_places(world, scene):
    base = scene_in_base(scene)
    world.place(base)
    kinds = [o.kind for o in world.obstacles]
    assert kinds.count("apple") == len(base.apples)
    assert kinds.count("branch") == len(base.branches)
    assert kinds.count("leaf") == len(base.leaves)
    for i, a in enumerate(base.apples):
        pos, _ = world.body_pose(world.obstacle("apple", i))
        np.testing.assert_allclose(pos, a.center_m, atol=1e-6)
    for i, b in enumerate(base.branches):
        pos, R = world.body_pose(world.obstacle("branch", i))
        np.testing.assert_allclose(pos, (b.start_m + b.end_m) / 2, atol=1e-6)
        axis = (b.end_m - b.start_m) / np.linalg.norm(b.end_m - b.start_m)
        assert abs(R[:, 2] @ axis) == pytest.approx(1.0, abs=1e-6)
    for i, lf in enumerate(base.leaves):
        _, R = world.body_pose(world.obstacle("leaf", i))
        assert abs(R[:, 2] @ lf.normal) == pytest.approx(1.0, abs=1e-6)
    # placing again replaces the tree, it does not add to it
    world.place(base)
    assert len(world.obstacles) == len(kinds)


def test_home_is_clear_of_the_tree(world, scene):
    world.place(scene_in_base(scene))
    assert world.touching(HOME_Q_RAD, world.obstacles, margin_m=0.0) == []


def test_ik_to_a_reachable_point_lands_within_tolerance(world):
    target = np.array([0.55, 0.1, 0.45])
    axis = np.array([1.0, 0.2, 0.0]) / np.linalg.norm([1.0, 0.2, 0.0])
    R = grasp_rotation(axis, 0.0)
    q = world.solve_ik(target, R, (0.2, -0.5, -0.8, 0.0, 1.3, 0.0))
    assert q is not None
    tcp, R_reached = world.tcp_pose(q)
    assert np.linalg.norm(tcp - target) <= 0.002
    assert R_reached[:, 2] @ axis > np.cos(np.deg2rad(3))
    assert abs(R_reached[:, 1][2]) < 0.06   # closing direction horizontal


def test_ik_out_of_reach_is_none(world):
    R = grasp_rotation(np.array([1.0, 0.0, 0.0]), 0.0)
    assert world.solve_ik(np.array([1.6, 0.0, 0.45]), R, HOME_Q_RAD) is None


def test_frame_with_z_is_a_rotation_with_that_z():
    R = frame_with_z(np.array([0.0, 0.0, 2.0]), np.array([0.0, 0.0, 1.0]))  # degenerate hint
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R[:, 2], [0, 0, 1])
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_missing_pybullet_is_a_model_error_with_the_install_hint(monkeypatch):
    import sys

    from fruitloc.errors import ModelError
    from fruitloc.sim._world import pybullet_module

    monkeypatch.setitem(sys.modules, "pybullet", None)   # import raises ImportError
    with pytest.raises(ModelError, match=r"fruitloc\[sim\]"):
        pybullet_module()


def test_importing_fruitloc_sim_does_not_import_pybullet():
    import subprocess
    import sys

    code = "import sys, fruitloc.sim, fruitloc.cli; print('pybullet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_judge_grasp_tolerances(world):
    from fruitloc.sim._trials import judge_grasp

    q = (0.0, -0.5, -0.8, 0.0, 1.3, 0.0)
    tcp, R = world.tcp_pose(q)
    assert judge_grasp(world, q, tcp, 0.04)["outcome"] == "success"
    assert judge_grasp(world, q, tcp + 0.012 * R[:, 1] + 0.018 * R[:, 2], 0.04)["outcome"] == \
        "success"
    across = judge_grasp(world, q, tcp + 0.02 * R[:, 0], 0.04)
    assert across["failure"] == "outside_tolerance" and across["grasp_lateral_mm"] == 20.0
    assert judge_grasp(world, q, tcp - 0.025 * R[:, 2], 0.04)["failure"] == "outside_tolerance"
    assert judge_grasp(world, q, tcp, 0.07)["failure"] == "outside_tolerance"  # 140 mm apple
