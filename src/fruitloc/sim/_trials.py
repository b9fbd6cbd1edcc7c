"""Picking trials: render a tree, locate its apples with fruitloc, plan and approach the
target, close the gripper, and judge the grasp against the truth.

One trial (:func:`prepare_trial`, then :func:`run_trial`):

1. Sample a scene from the trial's seed (apples 0.55-0.8 m from the camera, the band the arm
   serves) until one has an apple of the trial's occlusion class (paper 002's classes, the
   worse view); the target is one of those, drawn from the seed. Render the stereo pair.
2. Locate with fruitloc (:class:`~fruitloc.pipeline.StereoLocator`), move the apples into the
   base frame. The experimenter names the target, as in the paper's trials; the robot picks
   the located apple nearest the target's true centre within :data:`TARGET_GATE_M`, and
   knows nothing else of the truth. No located apple there: the robot looks again, up to
   ``TrialOptions.looks`` looks in all, the camera's mount slid by each of
   :data:`LOOK_OFFSETS_M` in turn (:func:`look_from`); still none: ``not_found``.
3. Approach axis: against the apple's pose (from the calyx side toward the centre) where
   fruitloc gives one that faces the robot (within :data:`MAX_POSE_TILT_RAD` of the view
   ray), else along the camera's ray; where that is blocked, tilted from it by 15 to 55
   degrees (:func:`candidate_axes`). The gripper's closing direction is horizontal, rolled
   about the axis by 0, 90, 45, 135 degrees, then the rest of the half turn in 22.5 degree
   steps: the first axis and roll whose grasp and approach are reachable and clear of
   branches and other apples are taken; none: ``unreachable``.
4. IK to the grasp (TCP at the located centre) and to the pre-grasp
   (:data:`PREGRASP_CLEARANCE_M` beyond the located surface, back along the axis); none
   within tolerance: ``unreachable``. Plan home -> pre-grasp with the planner (APF-A* or the
   straight baseline); no path: ``unreachable``. The approach is a straight TCP line,
   solved by IK at :data:`APPROACH_STEPS` points.
5. Execute: any contact of the arm or gripper with a branch or another apple (or with the
   target before the approach) along the path is a ``collision``. Leaves are soft: contacts
   counted, never a failure.
6. Close: the true centre must lie within :data:`LATERAL_TOLERANCE_M` of the TCP across the
   approach axis and :data:`AXIAL_TOLERANCE_M` along it, and the apple must fit the stroke
   (:data:`GRIPPER_STROKE_M`); otherwise ``outside_tolerance``.

The planner knows the tree's geometry exactly (as an occupancy map would give it): only the
target comes from fruitloc, so that the trials measure the localisation.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import numpy as np

from fruitloc.errors import expect
from fruitloc.sim._planner import PlannerConfig, apf_astar, path_contacts, straight_path
from fruitloc.sim._world import (BASE_FROM_CAMERA, HOME_Q_RAD, IK_SEEDS_RAD,
                                 REACHABLE_DISTANCE_RANGE_M, Obstacle, PickingWorld, frame_with_z,
                                 scene_in_base)
from fruitloc.synth import (OCCLUSION_CLASSES, StereoRender, StereoScene, moved_scene,
                            render_stereo)
from fruitloc.synth import sample_stereo_scene as _sample
from fruitloc.types import Choice

#: paper 002's 70 picking trials by occlusion class
PAPER_MIX = {"slight": 10, "moderate": 20, "severe": 35, "complete": 5}
TARGET_GATE_M = 0.05        # the located apple the robot is pointed at: within 50 mm of the target
MAX_POSE_TILT_RAD = np.deg2rad(60.0)
PREGRASP_CLEARANCE_M = 0.06   # the finger tips reach 0.03 m beyond the TCP: 3 cm to spare
APPROACH_STEPS = 5
# In a cluster the open gripper clears a neighbour 1-9 mm from the target at few orientations:
# this grid reached 4 of the 6 targets that every 45 degrees (tilts 25, 45 toward 8) left
# unreachable on the development trials, seeds 2 and 5 (docs/tuning.md).
ROLLS_RAD = tuple(np.deg2rad((0.0, 90.0, 45.0, 135.0, 22.5, 67.5, 112.5, 157.5)))
# Where the first axis is blocked (a neighbour in a cluster, a branch), the approach tilts
# from it, least first, toward N_TILT_AZIMUTHS directions around it.
TILTS_RAD = tuple(np.deg2rad((15.0, 25.0, 35.0, 45.0, 55.0)))
N_TILT_AZIMUTHS = 12
# The grasp: paper 002's two-finger gripper opens 0-120 mm and envelops the fruit. The xArm
# gripper's meshes (82 mm open) collide with everything but the target; the fit uses 120 mm.
GRIPPER_STROKE_M = 0.120
LATERAL_TOLERANCE_M = 0.015   # across the approach: the fingers centre a 60-90 mm apple
AXIAL_TOLERANCE_M = 0.020     # along it: the pads are 72 mm long
ARM_REACH_M = 1.0             # obstacles farther from the shoulder never meet the arm
SHOULDER_IN_BASE_M = np.array([0.0, 0.0, 0.267])
MAX_SCENE_ATTEMPTS = 60
# Second and later looks: the camera's mount slides 0.1 m left, right, up, down (base frame).
# Development trials (seeds 2, 5): the four recovered 23 of 24 first-look misses, 0.2 m none more.
LOOK_OFFSETS_M = ((0.0, 0.10, 0.0), (0.0, -0.10, 0.0), (0.0, 0.0, 0.10), (0.0, 0.0, -0.10))
MAX_LOOKS = 1 + len(LOOK_OFFSETS_M)
FAILURES = ("not_found", "unreachable", "collision", "outside_tolerance")


class Mix(Choice):
    """Occlusion classes of a run: ``PAPER`` paper 002's 10/20/35/5 of 70, ``UNIFORM`` equal."""

    PAPER = "paper"
    UNIFORM = "uniform"


class Planner(Choice):
    """``APF_ASTAR`` (paper 002) or ``STRAIGHT``, the straight joint-space baseline."""

    APF_ASTAR = "apf-astar"
    STRAIGHT = "straight"


def trial_classes(n_trials: int, mix: Mix | str) -> list[str]:
    """The occlusion class of each of ``n_trials`` trials: the mix's shares by largest
    remainder, interleaved (so a short run sees every class).

    >>> trial_classes(7, "paper")
    ['severe', 'moderate', 'severe', 'slight', 'severe', 'moderate', 'severe']
    """
    mix = Mix.parse(mix, "mix")
    expect(isinstance(n_trials, (int, np.integer)) and not isinstance(n_trials, bool)
           and n_trials >= 1, "n_trials as an integer >= 1", repr(n_trials))
    weights = (PAPER_MIX if mix is Mix.PAPER else dict.fromkeys(OCCLUSION_CLASSES, 1))
    total = sum(weights.values())
    exact = {c: n_trials * w / total for c, w in weights.items()}
    counts = {c: int(np.floor(v)) for c, v in exact.items()}
    for c in sorted(exact, key=lambda c: (counts[c] - exact[c], OCCLUSION_CLASSES.index(c))):
        if sum(counts.values()) == n_trials:
            break
        counts[c] += 1
    slots = [((j + 0.5) / counts[c], OCCLUSION_CLASSES.index(c), c)
             for c in OCCLUSION_CLASSES for j in range(counts[c])]
    return [c for _, _, c in sorted(slots)]


@dataclass(frozen=True, eq=False)
class TrialSetup:
    """A trial's tree, images and target (camera frame), before anything is located."""

    index: int
    occlusion: str
    scene_seed: int
    scene: StereoScene
    render: StereoRender
    target_id: int


def prepare_trial(seed: int, index: int, occlusion: str, *,
                  image_wh: tuple[int, int] = (640, 480)) -> TrialSetup | None:
    """Sample and render trial ``index`` of a run seeded ``seed`` (see the module docstring);
    None where no scene of :data:`MAX_SCENE_ATTEMPTS` has an apple of class ``occlusion``."""
    expect(occlusion in OCCLUSION_CLASSES, f"occlusion in {list(OCCLUSION_CLASSES)}",
           repr(occlusion))
    for attempt in range(MAX_SCENE_ATTEMPTS):
        s = int(np.random.SeedSequence([int(seed), int(index), attempt]).generate_state(1)[0])
        scene = _sample(s, image_wh=image_wh, distance_range_m=REACHABLE_DISTANCE_RANGE_M)
        render = render_stereo(scene, np.random.default_rng([s, 1]))
        ids = [a["id"] for a in render.truth["apples"] if a["occlusion_class"] == occlusion]
        if ids:
            target = ids[int(np.random.default_rng([s, 2]).integers(len(ids)))]
            return TrialSetup(index, occlusion, s, scene, render, int(target))
    return None


@dataclass(frozen=True)
class TrialOptions:
    """How trials are run: the planner and its settings, the camera's mount, and how many
    looks (1 to :data:`MAX_LOOKS`) the robot takes at a target it has not found."""

    planner: Planner = Planner.APF_ASTAR
    planner_config: PlannerConfig = PlannerConfig()
    base_from_camera: tuple = tuple(map(tuple, BASE_FROM_CAMERA))
    looks: int = MAX_LOOKS

    def __post_init__(self) -> None:
        expect(isinstance(self.looks, (int, np.integer)) and not isinstance(self.looks, bool)
               and 1 <= self.looks <= MAX_LOOKS, f"looks as an integer in [1, {MAX_LOOKS}]",
               repr(self.looks))


def look_pose(look: int, base_from_camera: np.ndarray = BASE_FROM_CAMERA) -> np.ndarray:
    """The left camera's pose (4x4, base frame) at look ``look`` (0: the first): the mount
    ``base_from_camera`` slid by ``LOOK_OFFSETS_M[look - 1]``."""
    expect(isinstance(look, (int, np.integer)) and 0 <= look < MAX_LOOKS,
           f"look in [0, {MAX_LOOKS - 1}]", repr(look))
    T = np.array(base_from_camera, dtype=float)
    if look > 0:
        T[:3, 3] += LOOK_OFFSETS_M[look - 1]
    return T


def look_from(setup: TrialSetup, look: int,
              base_from_camera: np.ndarray = BASE_FROM_CAMERA) -> tuple[np.ndarray, StereoRender]:
    """Look ``look`` (0: the first) at the trial's tree: the left camera's pose in the base
    frame (:func:`look_pose`) and the pair it renders (its own sensor noise, deterministic per
    trial and look)."""
    T = look_pose(look, base_from_camera)
    if look == 0:
        return T, setup.render
    return T, _render_look(setup, look, np.asarray(base_from_camera, float).tobytes())


@functools.lru_cache(maxsize=MAX_LOOKS - 1)
def _render_look(setup: TrialSetup, look: int, base_from_camera_bytes: bytes) -> StereoRender:
    """:func:`look_from`'s render, kept for the trial's other runs (one trial's later looks:
    the benchmark runs each trial with several configurations)."""
    T0 = np.frombuffer(base_from_camera_bytes).reshape(4, 4)
    scene = moved_scene(scene_in_base(setup.scene, T0), np.linalg.inv(look_pose(look, T0)))
    return render_stereo(scene, np.random.default_rng([setup.scene_seed, 1, look]))


def target_in_look(setup: TrialSetup, look: int,
                   base_from_camera: np.ndarray = BASE_FROM_CAMERA) -> np.ndarray:
    """The target's true centre (metres) in the left camera's optical frame at look ``look``."""
    T0, T = np.asarray(base_from_camera, dtype=float), look_pose(look, base_from_camera)
    centre_base = _transform(T0, setup.scene.apples[setup.target_id].center_m)
    return T[:3, :3].T @ (centre_base - T[:3, 3])


def _transform(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return T[:3, :3] @ p + T[:3, 3]


def approach_axis(center_base_m: np.ndarray, pose_base: np.ndarray | None,
                  camera_base_m: np.ndarray) -> tuple[np.ndarray, str]:
    """The direction the gripper travels to the apple (unit, base frame) and its source:
    ``"pose"`` (against the calyx axis) or ``"ray"`` (the camera's view ray)."""
    ray = center_base_m - camera_base_m
    ray = ray / np.linalg.norm(ray)
    if pose_base is not None and float(-pose_base @ ray) >= np.cos(MAX_POSE_TILT_RAD):
        return -pose_base / np.linalg.norm(pose_base), "pose"
    return ray, "ray"


def grasp_rotation(axis: np.ndarray, roll_rad: float) -> np.ndarray:
    """Flange rotation: z along ``axis``; y (the closing direction) horizontal at roll 0."""
    y0 = np.cross(np.array([0.0, 0.0, 1.0]), axis)
    y0 = y0 / np.linalg.norm(y0) if np.linalg.norm(y0) > 1e-6 else np.array([0.0, 1.0, 0.0])
    x0 = np.cross(y0, axis)
    return frame_with_z(axis, np.cos(roll_rad) * x0 + np.sin(roll_rad) * y0)


def _ik(world: PickingWorld, tcp_m: np.ndarray, rotation: np.ndarray, seeds) -> np.ndarray | None:
    for seed in seeds:
        q = world.solve_ik(tcp_m, rotation, seed)
        if q is not None:
            return q
    return None


def candidate_axes(axis: np.ndarray) -> list[np.ndarray]:
    """``axis`` first, then tilted from it by each of :data:`TILTS_RAD` toward
    :data:`N_TILT_AZIMUTHS` directions around it (unit vectors, base frame)."""
    R = frame_with_z(axis, np.array([0.0, 0.0, 1.0]))
    out = [axis / np.linalg.norm(axis)]
    for tilt in TILTS_RAD:
        for k in range(N_TILT_AZIMUTHS):
            phi = 2 * np.pi * k / N_TILT_AZIMUTHS
            local = np.array([np.sin(tilt) * np.cos(phi), np.sin(tilt) * np.sin(phi), np.cos(tilt)])
            out.append(R @ local)
    return out


def plan_grasp(world: PickingWorld, center_m: np.ndarray, radius_m: float, axis: np.ndarray,
               hard: list[Obstacle]) -> tuple[np.ndarray, np.ndarray, int] | str:
    """(pre-grasp configuration, approach path (K, 6) ending at the grasp, the index of the
    axis taken in :func:`candidate_axes`) for the first axis and roll that is reachable and
    whose approach is clear of ``hard``; else why not (a string)."""
    yaw = float(np.arctan2(center_m[1], center_m[0]))
    seeds = [(yaw, *s[1:]) for s in IK_SEEDS_RAD]
    reachable = False
    for k, a in enumerate(candidate_axes(axis)):
        for roll in ROLLS_RAD:
            R = grasp_rotation(a, roll)
            q_grasp = _ik(world, center_m, R, seeds)
            if q_grasp is None:
                continue
            path = [q_grasp]
            for s in np.linspace(0.0, 1.0, APPROACH_STEPS + 1)[1:]:
                q = world.solve_ik(center_m - s * (radius_m + PREGRASP_CLEARANCE_M) * a, R,
                                   path[-1])
                if q is None:
                    break
                path.append(q)
            else:
                reachable = True
                approach = np.array(path[::-1])
                if not path_contacts(world, approach, hard):
                    return approach[0], approach, k
    if reachable:
        return "every reachable approach strikes a branch or another apple"
    return "no IK solution for the grasp and approach"


def _near_arm(world: PickingWorld, obstacles: list[Obstacle]) -> list[Obstacle]:
    """The obstacles whose box comes within :data:`ARM_REACH_M` of the shoulder."""
    out = []
    for o in obstacles:
        lo, hi = world.aabb_m(o)
        if np.linalg.norm(np.clip(SHOULDER_IN_BASE_M, lo, hi) - SHOULDER_IN_BASE_M) < ARM_REACH_M:
            out.append(o)
    return out


def run_trial(world: PickingWorld, locator, setup: TrialSetup,
              options: TrialOptions = TrialOptions()) -> dict:
    """Run one prepared trial with ``locator`` (a :class:`~fruitloc.pipeline.StereoLocator`
    for ``setup.scene.rig``) in ``world``; returns its record (``trials.jsonl``'s line)."""
    T = np.array(options.base_from_camera, dtype=float)
    truth = setup.render.truth["apples"][setup.target_id]
    apple = setup.scene.apples[setup.target_id]
    row = {"index": setup.index, "scene_seed": setup.scene_seed, "target_id": setup.target_id,
           "occlusion_class": setup.occlusion,
           "visible_fraction": min(truth["visible_fraction"].values()),
           "outcome": "failure", "failure": None, "detail": "", "located_error_mm": None,
           "grasp_lateral_mm": None, "grasp_axial_mm": None, "approach": None, "axis_tilted": None,
           "planning_ms": None, "expansions": 0, "leaf_contacts": 0, "collided_with": []}
    world.place(scene_in_base(setup.scene, T))
    true_base = _transform(T, apple.center_m)
    row["locate_ms"], dist = 0.0, []
    for look in range(options.looks):
        T_look, render = look_from(setup, look, T)
        t0 = time.perf_counter()
        fruits = locator.locate(render.left, render.right).fruits
        row["locate_ms"] = round(row["locate_ms"] + (time.perf_counter() - t0) * 1e3, 1)
        row["looks"], row["n_located"] = look + 1, len(fruits)
        located = [_transform(T_look, f.position_m) for f in fruits]
        dist = [float(np.linalg.norm(p - true_base)) for p in located]
        if dist and min(dist) <= TARGET_GATE_M:
            break
    if not dist or min(dist) > TARGET_GATE_M:
        row.update(failure="not_found", detail=f"no located apple within {TARGET_GATE_M * 1e3:.0f} "
                   f"mm of the target in {options.looks} look(s)")
        return row
    k = int(np.argmin(dist))
    fruit, center = fruits[k], located[k]
    row["located_error_mm"] = round(dist[k] * 1e3, 2)
    pose = None if fruit.pose is None else T_look[:3, :3] @ np.asarray(fruit.pose, dtype=float)
    axis, row["approach"] = approach_axis(center, pose, T_look[:3, 3])
    target = world.obstacle("apple", setup.target_id)
    hard = _near_arm(world, world.hard_obstacles())
    others = [o for o in hard if o is not target]
    grasp = plan_grasp(world, center, float(fruit.diameter_m) / 2, axis, others)
    if isinstance(grasp, str):
        row.update(failure="unreachable", detail=grasp)
        return row
    q_pre, approach, row["axis_tilted"] = grasp[0], grasp[1], grasp[2] > 0
    t0 = time.perf_counter()
    if options.planner is Planner.APF_ASTAR:
        plan = apf_astar(world, np.array(HOME_Q_RAD), q_pre, hard, options.planner_config)
    else:
        plan = straight_path(world, np.array(HOME_Q_RAD), q_pre, hard)
    row["planning_ms"] = round((time.perf_counter() - t0) * 1e3, 1)
    row["expansions"] = plan.expansions
    if not plan:
        row.update(failure="unreachable", detail=f"planner: {plan.reason}")
        return row
    leaves = _near_arm(world, [o for o in world.obstacles if o.kind == "leaf"])
    # the approach is clear of every hard obstacle but the target already (plan_grasp)
    on_path = path_contacts(world, plan.path_rad, hard + leaves)
    hits = [o for o in on_path if o.kind != "leaf"]
    touched = {o.body for o in on_path + path_contacts(world, approach, leaves)
               if o.kind == "leaf"}
    row["leaf_contacts"] = len(touched)
    row["path_waypoints"] = len(plan.path_rad) + len(approach) - 1
    if hits:
        row["collided_with"] = sorted({f"{o.kind} {o.index}" for o in hits})
        row.update(failure="collision", detail=", ".join(row["collided_with"]))
        return row
    row.update(judge_grasp(world, approach[-1], true_base, apple.radius_m))
    return row


def judge_grasp(world: PickingWorld, q_grasp_rad: np.ndarray, true_center_m: np.ndarray,
                true_radius_m: float) -> dict:
    """The close, judged against the truth: the true centre across and along the approach
    from the TCP at ``q_grasp_rad`` within :data:`LATERAL_TOLERANCE_M` and
    :data:`AXIAL_TOLERANCE_M`, and the apple within the stroke; the trial record's fields."""
    tcp, R = world.tcp_pose(q_grasp_rad)
    e = true_center_m - tcp
    axial = float(e @ R[:, 2])
    lateral = float(np.linalg.norm(e - axial * R[:, 2]))
    out = {"grasp_lateral_mm": round(lateral * 1e3, 2), "grasp_axial_mm": round(axial * 1e3, 2)}
    fits = 2 * true_radius_m <= GRIPPER_STROKE_M
    if lateral <= LATERAL_TOLERANCE_M and abs(axial) <= AXIAL_TOLERANCE_M and fits:
        return {**out, "outcome": "success"}
    return {**out, "failure": "outside_tolerance",
            "detail": f"true centre {lateral * 1e3:.0f} mm across, {axial * 1e3:+.0f} mm along "
                      "the approach from the grasp point"}


def summarize(rows: list[dict]) -> dict:
    """Success per occlusion class, failure counts, planning time (ms: the planner's call
    home -> pre-grasp, IK excluded), approaches by source, targets found on a second or later
    look, leaf contacts per trial."""
    by_class = {}
    for c in OCCLUSION_CLASSES:
        rs = [r for r in rows if r["occlusion_class"] == c]
        ok = sum(r["outcome"] == "success" for r in rs)
        by_class[c] = {"trials": len(rs), "successes": ok,
                       "success_rate": round(ok / len(rs), 4) if rs else None,
                       "failures": {f: sum(r["failure"] == f for r in rs) for f in FAILURES}}
    planning = [r["planning_ms"] for r in rows if r.get("planning_ms") is not None]
    ok = sum(r["outcome"] == "success" for r in rows)
    return {"trials": len(rows), "successes": ok,
            "success_rate": round(ok / len(rows), 4) if rows else None,
            "by_class": by_class,
            "failures": {f: sum(r["failure"] == f for r in rows) for f in FAILURES},
            "planning_ms": {"median": float(np.median(planning)) if planning else None,
                            "mean": float(np.mean(planning)) if planning else None,
                            "max": float(np.max(planning)) if planning else None,
                            "n": len(planning)},
            "approach": {a: sum(r.get("approach") == a for r in rows) for a in ("pose", "ray")},
            "axis_tilted": sum(bool(r.get("axis_tilted")) for r in rows),
            "found_on_later_look": sum(r.get("looks", 1) > 1 and r["failure"] != "not_found"
                                       for r in rows),
            "leaf_contacts_per_trial": (round(float(np.mean([r["leaf_contacts"] for r in rows])), 2)
                                        if rows else None)}


def summary_markdown(summary: dict, title: str) -> list[str]:
    """The summary as a Markdown table (a line per occlusion class, then the total)."""
    lines = [f"**{title}**", "", "| occlusion | trials | success | rate | not found | unreachable "
             "| collision | outside tolerance |", "|---|---:|---:|---:|---:|---:|---:|---:|"]

    def line(name, d):
        rate = "-" if d["success_rate"] is None else f"{100 * d['success_rate']:.0f} %"
        f = d["failures"]
        return (f"| {name} | {d['trials']} | {d['successes']} | {rate} | {f['not_found']} | "
                f"{f['unreachable']} | {f['collision']} | {f['outside_tolerance']} |")
    lines += [line(c, summary["by_class"][c]) for c in OCCLUSION_CLASSES]
    lines.append(line("**all**", summary))
    pm = summary["planning_ms"]
    if pm["median"] is not None:
        lines += ["", f"Planning time per trial: median {pm['median']:.0f} ms, mean "
                  f"{pm['mean']:.0f} ms, max {pm['max']:.0f} ms ({pm['n']} plans). Approach "
                  f"axis from the pose in {summary['approach']['pose']}, the camera ray in "
                  f"{summary['approach']['ray']} of the located targets; tilted off a blocked "
                  f"axis in {summary['axis_tilted']}; found on a later look in "
                  f"{summary['found_on_later_look']}. Leaf contacts per trial: "
                  f"{summary['leaf_contacts_per_trial']}."]
    return lines


__all__ = ["FAILURES", "LOOK_OFFSETS_M", "MAX_LOOKS", "Mix", "PAPER_MIX", "Planner",
           "TrialOptions", "TrialSetup", "approach_axis", "candidate_axes", "grasp_rotation",
           "judge_grasp", "look_from", "look_pose", "plan_grasp", "prepare_trial", "run_trial", "summarize",
           "summary_markdown", "target_in_look", "trial_classes"]
