"""``fruitloc simulate picking``: picking trials in a physics simulation (:mod:`fruitloc.sim`).

Writes ``OUT/trials.jsonl`` (one JSON object a trial, in trial order), ``OUT/summary.json``
(schema below, also after an interruption) and ``OUT/summary.md`` (the table); with
``--annotate``, ``OUT/pictures/trial_NNN.jpg``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fruitloc import _names
from fruitloc.cli._common import bar, segmenter_points_options, size_wh

#: version of summary.json's and trials.jsonl's layout
SCHEMA_VERSION = 1


def _int_at_least(minimum: int):
    """An argparse type: an integer >= ``minimum``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return value
    return parse


_positive_int, _seed = _int_at_least(1), _int_at_least(0)


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="picking trials with a simulated arm (PyBullet)",
                       description="Simulations of the robot that uses fruitloc.")
    actions = p.add_subparsers(dest="action", required=True)
    q = actions.add_parser(
        "picking", help="picking trials: render, locate, plan (APF-A*), approach, grasp",
        description="Picking trials with PyBullet's xArm6 and gripper before a rendered tree "
        "(apples, branches and leaves are collision bodies). Each trial renders the stereo "
        "pair from the camera on the arm's base, locates with fruitloc (looking again from the "
        "camera slid 0.1 m where the target is not found: --looks), plans a joint-space "
        "path home -> pre-grasp, approaches along the apple's pose axis (or the camera ray) "
        "and closes the gripper. Success: the true centre within the grasp tolerance and no "
        "contact with a branch or another apple (leaves are soft: counted only). Failures: "
        "not_found, unreachable, collision, outside_tolerance. Writes OUT/trials.jsonl, "
        "OUT/summary.json, OUT/summary.md. Deterministic per --seed (the timings aside). "
        "Needs pip install 'fruitloc[sim]'.")
    q.add_argument("--trials", type=_positive_int, default=70, metavar="N",
                   help="number of trials (default 70, as paper 002)")
    q.add_argument("--seed", type=_seed, default=0, help="seed of the run (default 0)")
    q.add_argument("--mix", default="paper", choices=("paper", "uniform"),
                   help="occlusion classes of the trials: paper (10 slight, 20 moderate, 35 "
                   "severe, 5 complete of 70, scaled to N; default) or uniform")
    segmenter_points_options(q, f"centre method (default {_names.DEFAULT_POINTS}; four: the "
                             "papers' four extreme points)")
    q.add_argument("--no-pose", action="store_true", help="approach along the camera ray "
                   "always (default: along the apple's pose axis where fruitloc finds one)")
    q.add_argument("--planner", default="apf-astar", choices=("apf-astar", "straight"),
                   help="joint-space planner: apf-astar (paper 002; default) or straight, the "
                   "baseline straight joint-space line")
    q.add_argument("--looks", type=int, choices=range(1, 6), default=5, metavar="N",
                   help="looks at a target the robot has not found, the first included: each "
                   "later look slides the camera's mount 0.1 m left, right, up, then down "
                   "(1-5; default 5; 1: one look, paper 002's protocol)")
    q.add_argument("--image-size", type=size_wh, default=(640, 480), metavar="WxH",
                   help="rendered image size (default 640x480)")
    q.add_argument("--annotate", action="store_true", help="also OUT/pictures/trial_NNN.jpg: "
                   "the pair of the trial's last look, rectified, with fruitloc's apples and the "
                   "target's true outline (green: picked; magenta: not)")
    q.add_argument("--out", type=Path, required=True, help="output folder")


class _Recorder:
    """A locator that keeps its last result (for the trial's picture)."""

    def __init__(self, locator) -> None:
        self.locator, self.result = locator, None

    def locate(self, left, right):
        self.result = self.locator.locate(left, right)
        return self.result


def _picture(setup, result, row: dict, options):
    """The trial's last look annotated (:func:`~fruitloc.cli._locate.annotated`), with the
    target's true outline and centre and the trial's outcome."""
    from fruitloc.cli._locate import annotated
    from fruitloc.sim import target_in_look
    from fruitloc.viz import mark_target

    rect = setup.scene.rig.rectification
    look = row["looks"] - 1
    centre_rect_m = rect.left_from_rect.T @ target_in_look(setup, look, options.base_from_camera)
    caption = (f"target {setup.target_id}: {row['outcome']}"
               + (f" ({row['failure']})" if row["failure"] else "") + f", look {look + 1}")
    return mark_target(annotated(result), centre_rect_m,
                       setup.scene.apples[setup.target_id].radius_m, rect.K, caption,
                       row["outcome"] == "success")


def run(args: argparse.Namespace) -> int:
    import json

    from fruitloc import __version__
    from fruitloc._io import write_image, write_json, write_text
    from fruitloc.errors import expect
    from fruitloc.pipeline import StereoConfig, StereoLocator
    from fruitloc.sim import (PickingWorld, Planner, TrialOptions, prepare_trial, run_trial,
                              summarize, summary_markdown, trial_classes)

    expect(not args.out.exists() or args.out.is_dir(), "--out as a folder", str(args.out))
    config = StereoConfig(segmenter=args.segmenter, input_scale=args.input_scale,
                          points=args.points,
                          pose=not args.no_pose, parallel_views=False)
    options = TrialOptions(planner=Planner.parse(args.planner, "planner"), looks=args.looks)
    classes = trial_classes(args.trials, args.mix)
    settings = {"trials": args.trials, "seed": args.seed, "mix": args.mix,
                "segmenter": args.segmenter, "points": args.points, "pose": not args.no_pose,
                "planner": args.planner, "looks": args.looks,
                "image_wh": list(args.image_size)}
    rows: list[dict] = []
    interrupted = False
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        with PickingWorld() as world:
            for i, occlusion in enumerate(bar(classes, "trials", "trial")):
                setup = prepare_trial(args.seed, i, occlusion, image_wh=args.image_size)
                if setup is None:
                    rows.append({"index": i, "occlusion_class": occlusion, "outcome": "skipped",
                                 "failure": None, "detail": "no scene with such an apple"})
                    continue
                locator = _Recorder(StereoLocator(setup.scene.rig, config))
                rows.append(run_trial(world, locator, setup, options))
                if args.annotate:
                    write_image(args.out / "pictures" / f"trial_{i:03d}.jpg",
                                _picture(setup, locator.result, rows[-1], options))
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        done = [r for r in rows if r["outcome"] != "skipped"]
        summary = {"schema_version": SCHEMA_VERSION, "fruitloc_version": __version__,
                   "frame": "base", "settings": settings, "interrupted": interrupted,
                   "skipped": len(rows) - len(done), **summarize(done)}
        write_text(args.out / "trials.jsonl", "".join(json.dumps(r) + "\n" for r in rows))
        write_json(args.out / "summary.json", summary)
        title = (f"{args.trials} trials, mix {args.mix}, seed {args.seed}, segmenter "
                 f"{args.segmenter}, points {args.points}, planner {args.planner}, "
                 f"looks {args.looks}")
        write_text(args.out / "summary.md", "\n".join(summary_markdown(summary, title)) + "\n")
    rate = summary["success_rate"]
    print(f"{summary['successes']} of {summary['trials']} picks succeeded"
          f"{'' if rate is None else f' ({100 * rate:.0f} %)'}; wrote {args.out / 'trials.jsonl'}, "
          f"{args.out / 'summary.json'}", file=sys.stdout)
    return 0
