"""Picking trials in a physics simulation (``fruitloc simulate picking``, issue 21).

The xArm6 with its gripper (shipped with PyBullet's ``pybullet_data``) before a synthetic tree
whose apples, branches and leaves are its collision bodies (:mod:`._world`); joint-space
planning with APF-A* (paper 002) and a straight baseline (:mod:`._planner`); a trial renders
the stereo pair, locates with fruitloc, plans, approaches and judges the grasp against the
truth (:mod:`._trials`). PyBullet is imported only when a world is built: ``pip install
'fruitloc[sim]'``. See ``docs/simulation.md``.
"""

from fruitloc.sim._planner import (Plan, PlannerConfig, apf_astar, path_contacts,
                                   repulsive_potential, straight_path)
from fruitloc.sim._trials import (FAILURES, LOOK_OFFSETS_M, MAX_LOOKS, PAPER_MIX, Mix, Planner,
                                  TrialOptions, TrialSetup, look_from, look_pose, prepare_trial,
                                  run_trial, summarize, summary_markdown, target_in_look,
                                  trial_classes)
from fruitloc.sim._world import (BASE_FROM_CAMERA, HOME_Q_RAD, TCP_OFFSET_M, PickingWorld,
                                 scene_in_base)

__all__ = ["BASE_FROM_CAMERA", "FAILURES", "HOME_Q_RAD", "LOOK_OFFSETS_M", "MAX_LOOKS",
           "PAPER_MIX", "Mix", "PickingWorld", "Plan", "Planner", "PlannerConfig", "TCP_OFFSET_M",
           "TrialOptions", "TrialSetup", "apf_astar", "look_from", "look_pose", "path_contacts",
           "prepare_trial", "repulsive_potential", "run_trial",
           "scene_in_base", "straight_path", "summarize", "summary_markdown", "target_in_look",
           "trial_classes"]
