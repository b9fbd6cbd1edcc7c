"""Joint-space path planning for the picking arm: APF-A* (paper 002, section 2.9) and a plain
straight-line baseline.

Paper 002 names the planner ("path planning within the joint space ... using the APF-A*
algorithm") and says nothing more. The choices here:

- **Lattice**: A* over a grid of joint configurations ``q_start + step_rad * k`` (k integer,
  6-D), with the 12 neighbours that move one joint by one step, inside the joint limits.
- **Cost of a step**: its length times ``1 + k_rep * U(q')``, where ``U`` is Khatib's
  repulsive potential of the arm's clearance ``d`` to the hard obstacles (branches and
  apples), normalised: ``U = (influence_m / d - 1)^2`` for ``d < influence_m``, else 0. A node
  nearer than ``margin_m`` to an obstacle is not entered (half the start's or goal's own
  clearance where that is smaller), and a step is checked at its midpoint too.
- **Heuristic**: the joint distance to the goal in the lattice's own metric (the sum of the
  joints' absolute differences: exact in free space, never more than the cost), the
  attractive potential, weighted by ``heuristic_weight`` >= 1 (weighted A*: fewer
  expansions, a path at most that factor dearer than the lattice's best).
- **Goal**: a lattice node within one step of the goal (max norm) whose straight edge to the
  goal is collision-free.
- **Edges**: a path is executed as straight joint-space segments; :func:`path_contacts`
  checks them every ``resolution_rad`` (largest joint change).

Leaves are soft (they bend out of the way): they are not obstacles here; the trials count the
arm's contacts with them.
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass

import numpy as np

from fruitloc.errors import expect
from fruitloc.sim._world import Obstacle, PickingWorld

DEFAULT_STEP_RAD = 0.1
DEFAULT_INFLUENCE_M = 0.06      # the repulsion reaches this far from an obstacle
DEFAULT_MARGIN_M = 0.01         # nodes keep this clearance
DEFAULT_K_REP = 1.0
# weight 3 and 20000 expansions (from 1.5 and 4000) found 6 of the 6 paths the search gave up
# on in development trials (seeds 4-7), and broke none it found (docs/tuning.md)
DEFAULT_HEURISTIC_WEIGHT = 3.0
DEFAULT_MAX_EXPANSIONS = 20000  # beyond it the goal counts unreachable
DEFAULT_RESOLUTION_RAD = 0.02   # edge checks: about 14 mm of TCP travel at full reach


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of :func:`apf_astar` (see the module docstring)."""

    step_rad: float = DEFAULT_STEP_RAD
    influence_m: float = DEFAULT_INFLUENCE_M
    margin_m: float = DEFAULT_MARGIN_M
    k_rep: float = DEFAULT_K_REP
    heuristic_weight: float = DEFAULT_HEURISTIC_WEIGHT
    max_expansions: int = DEFAULT_MAX_EXPANSIONS

    def __post_init__(self) -> None:
        expect(0 < self.step_rad <= 0.5, "step_rad in (0, 0.5]", self.step_rad)
        expect(0 <= self.margin_m < self.influence_m, "0 <= margin_m < influence_m",
               (self.margin_m, self.influence_m))
        expect(self.k_rep >= 0, "k_rep >= 0", self.k_rep)
        expect(self.heuristic_weight >= 1, "heuristic_weight >= 1", self.heuristic_weight)
        expect(self.max_expansions >= 1, "max_expansions >= 1", self.max_expansions)


@dataclass(frozen=True)
class Plan:
    """A planner's answer: ``path_rad`` (K, 6) from start to goal, empty when none was found
    (``reason`` says why); ``expansions`` the A* nodes expanded (0 for the baseline)."""

    path_rad: np.ndarray
    expansions: int = 0
    reason: str = ""

    def __bool__(self) -> bool:
        return len(self.path_rad) > 0


def repulsive_potential(clearance_m: float, influence_m: float) -> float:
    """Khatib's repulsive potential, normalised: ``(influence_m / d - 1)^2`` inside the
    influence, 0 outside, infinite at contact.

    >>> repulsive_potential(0.03, 0.06), repulsive_potential(0.1, 0.06)
    (1.0, 0.0)
    """
    if clearance_m >= influence_m:
        return 0.0
    if clearance_m <= 0:
        return float("inf")
    return (influence_m / clearance_m - 1.0) ** 2


def segment_configs(q0: np.ndarray, q1: np.ndarray, resolution_rad: float) -> np.ndarray:
    """Configurations along the straight joint segment q0 -> q1, ends included, no joint
    moving more than ``resolution_rad`` between consecutive ones."""
    n = max(1, int(np.ceil(np.max(np.abs(q1 - q0)) / resolution_rad)))
    return q0 + (q1 - q0) * np.linspace(0.0, 1.0, n + 1)[:, None]


def path_contacts(world: PickingWorld, path_rad: np.ndarray, obstacles: list[Obstacle],
                  resolution_rad: float = DEFAULT_RESOLUTION_RAD) -> list[Obstacle]:
    """The obstacles the arm touches anywhere along ``path_rad`` (straight segments)."""
    hit: dict[int, Obstacle] = {}
    for q0, q1 in zip(path_rad[:-1], path_rad[1:]):
        for q in segment_configs(q0, q1, resolution_rad):
            for o in world.touching(q, [o for o in obstacles if o.body not in hit]):
                hit[o.body] = o
    return list(hit.values())


def straight_path(world: PickingWorld, q_start, q_goal, obstacles: list[Obstacle]) -> Plan:
    """The baseline: the straight joint-space segment, whatever lies in its way (the trial's
    execution check finds the collisions)."""
    return Plan(np.array([q_start, q_goal], dtype=float))


def apf_astar(world: PickingWorld, q_start, q_goal, obstacles: list[Obstacle],
              config: PlannerConfig = PlannerConfig()) -> Plan:
    """APF-A* from ``q_start`` to ``q_goal`` (radians, 6 joints) around ``obstacles``.

    Returns a :class:`Plan`; falsy with ``reason`` ``"start in collision"``, ``"goal in
    collision"`` or ``"no path within N expansions"``.
    """
    q_start = np.asarray(q_start, dtype=float)
    q_goal = np.asarray(q_goal, dtype=float)
    step, cfg = config.step_rad, config

    def clearance(q: np.ndarray) -> float:
        return world.clearance_m(q, obstacles, cfg.influence_m)

    d_start, d_goal = clearance(q_start), clearance(q_goal)
    if d_start <= 0:
        return Plan(np.empty((0, 6)), reason="start in collision")
    if d_goal <= 0:
        return Plan(np.empty((0, 6)), reason="goal in collision")
    # a start or goal nearer than the margin (a pre-grasp in a cluster of apples and branches)
    # is left through nodes with half its clearance
    margin_m = min(cfg.margin_m, d_start / 2, d_goal / 2)
    moves = [np.eye(6, dtype=int)[j] * s for j in range(6) for s in (1, -1)]
    counter = itertools.count()   # ties broken by insertion order: deterministic
    start = (0,) * 6
    g = {start: 0.0}
    parent: dict[tuple, tuple | None] = {start: None}
    heap = [(cfg.heuristic_weight * float(np.sum(np.abs(q_goal - q_start))), next(counter), start)]
    closed: set[tuple] = set()
    node_clearance: dict[tuple, float] = {}
    expansions = 0
    while heap and expansions < cfg.max_expansions:
        _, _, key = heapq.heappop(heap)
        if key in closed:
            continue
        closed.add(key)
        expansions += 1
        q = q_start + step * np.array(key)
        if np.max(np.abs(q - q_goal)) <= step + 1e-9 and not path_contacts(
                world, np.array([q, q_goal]), obstacles):
            return Plan(_walk_back(parent, key, q_start, step, q_goal), expansions)
        for move in moves:
            nkey = tuple(int(a + b) for a, b in zip(key, move))
            if nkey in closed:
                continue
            qn = q_start + step * np.array(nkey)
            if np.any(qn < world.lower_rad) or np.any(qn > world.upper_rad):
                continue
            d = node_clearance.get(nkey)
            if d is None:   # a node is reached from up to 12 neighbours: its clearance once
                d = node_clearance[nkey] = clearance(qn)
            if d < margin_m or clearance((q + qn) / 2) < margin_m:
                continue
            cost = g[key] + step * (1.0 + cfg.k_rep * repulsive_potential(d, cfg.influence_m))
            if cost < g.get(nkey, np.inf):
                g[nkey] = cost
                parent[nkey] = key
                f = cost + cfg.heuristic_weight * float(np.sum(np.abs(q_goal - qn)))
                heapq.heappush(heap, (f, next(counter), nkey))
    return Plan(np.empty((0, 6)), expansions, reason=f"no path within {expansions} expansions")


def _walk_back(parent: dict, key: tuple, q_start: np.ndarray, step: float,
               q_goal: np.ndarray) -> np.ndarray:
    keys = []
    while key is not None:
        keys.append(key)
        key = parent[key]
    path = [q_start + step * np.array(k) for k in reversed(keys)]
    return np.array(_merge_collinear(path + [q_goal]))


def _merge_collinear(path: list[np.ndarray]) -> list[np.ndarray]:
    """Drop the lattice nodes inside runs of the same move (fewer, longer segments; the
    same path)."""
    out = [path[0]]
    for i in range(1, len(path) - 1):
        a, b = path[i] - out[-1], path[i + 1] - path[i]
        na, nb = np.linalg.norm(a), np.linalg.norm(b)
        if na > 0 and nb > 0 and np.allclose(a / na, b / nb, atol=1e-9):
            continue
        out.append(path[i])
    out.append(path[-1])
    return out


__all__ = ["PlannerConfig", "Plan", "apf_astar", "path_contacts", "repulsive_potential",
           "segment_configs", "straight_path"]
