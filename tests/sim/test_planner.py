"""APF-A* in joint space around an obstacle, and the straight baseline through it."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.errors import InputError
from fruitloc.sim import (PickingWorld, PlannerConfig, apf_astar, path_contacts,
                          repulsive_potential, straight_path)
from fruitloc.sim._world import Obstacle

Q_START = np.array([0.8, -0.5, -0.8, 0.0, 1.3, 0.0])
Q_GOAL = np.array([-0.8, -0.5, -0.8, 0.0, 1.3, 0.0])


@pytest.fixture(scope="module")
def world_with_post():
    """The arm and one sphere where the straight joint1 sweep from Q_START to Q_GOAL passes
    the gripper (at joint1 = 0)."""
    with PickingWorld() as world:
        p = world._p
        tcp, _ = world.tcp_pose(Q_START * np.array([0, 1, 1, 1, 1, 1]))
        shape = p.createCollisionShape(p.GEOM_SPHERE, radius=0.05, physicsClientId=world.client)
        body = p.createMultiBody(0.0, shape, basePosition=tcp.tolist(),
                                 physicsClientId=world.client)
        yield world, [Obstacle(body, "branch", 0)]


def test_straight_baseline_collides_where_apf_astar_goes_around(world_with_post):
    world, obstacles = world_with_post
    straight = straight_path(world, Q_START, Q_GOAL, obstacles)
    assert path_contacts(world, straight.path_rad, obstacles), "the post should be in the way"
    plan = apf_astar(world, Q_START, Q_GOAL, obstacles)
    assert plan, plan.reason
    np.testing.assert_allclose(plan.path_rad[0], Q_START)
    np.testing.assert_allclose(plan.path_rad[-1], Q_GOAL)
    assert path_contacts(world, plan.path_rad, obstacles) == []
    assert plan.expansions > 0


def test_apf_astar_is_deterministic(world_with_post):
    world, obstacles = world_with_post
    a = apf_astar(world, Q_START, Q_GOAL, obstacles)
    b = apf_astar(world, Q_START, Q_GOAL, obstacles)
    np.testing.assert_array_equal(a.path_rad, b.path_rad)
    assert a.expansions == b.expansions


def test_apf_astar_in_free_space_is_a_direct_path(world_with_post):
    world, _ = world_with_post
    plan = apf_astar(world, Q_START, Q_GOAL, [])
    assert plan
    assert len(plan.path_rad) <= 3   # one merged run along joint1 (plus the goal edge)


def test_apf_astar_gives_up_with_a_reason(world_with_post):
    world, obstacles = world_with_post
    plan = apf_astar(world, Q_START, Q_GOAL, obstacles, PlannerConfig(max_expansions=2))
    assert not plan and "no path" in plan.reason
    blocked = apf_astar(world, Q_START * np.array([0, 1, 1, 1, 1, 1]), Q_GOAL, obstacles)
    assert not blocked and blocked.reason == "start in collision"


def test_repulsive_potential():
    assert repulsive_potential(0.03, 0.06) == pytest.approx(1.0)
    assert repulsive_potential(0.07, 0.06) == 0.0
    assert repulsive_potential(0.0, 0.06) == float("inf")
    assert repulsive_potential(0.01, 0.06) > repulsive_potential(0.02, 0.06)


def test_planner_config_refuses_bad_values():
    with pytest.raises(InputError, match="heuristic_weight"):
        PlannerConfig(heuristic_weight=0.5)
    with pytest.raises(InputError, match="margin_m"):
        PlannerConfig(margin_m=0.1, influence_m=0.05)
