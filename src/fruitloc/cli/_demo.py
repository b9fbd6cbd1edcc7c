"""``fruitloc demo``: render a scene, locate its apples, compare with the truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from fruitloc.cli._common import stereo_config, stereo_options


def add_parser(sub) -> None:
    demo = sub.add_parser("demo", help="render a scene, locate its apples, compare with the truth")
    demo.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder")
    demo.add_argument("--seed", type=int, default=3, help="scene seed (default 3)")
    stereo_options(demo)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from fruitloc._io import write_image, write_json
    from fruitloc.cli._locate import annotated
    from fruitloc.metrics._localization import LOCALIZABLE_MIN_VISIBLE, match_to_truth
    from fruitloc.pipeline import StereoLocator
    from fruitloc.schema import stereo_result_to_json
    from fruitloc.synth import load_scene, synth_stereo

    config = stereo_config(args)
    scene_dir = synth_stereo(args.out / "scenes", 1, args.seed, progress=False)[0]
    scene = load_scene(scene_dir)
    result = StereoLocator(scene.rig, config).locate(scene.left, scene.right)
    apples = scene.truth["apples"]
    truth_m = np.array([a["center_m"] for a in apples]).reshape(-1, 3)
    reported_m = np.array([f.position_m for f in result.fruits]).reshape(-1, 3)
    matched = {i: (j, d) for i, j, d in match_to_truth(reported_m, truth_m)}

    print(f"scene {scene_dir} ({scene.truth['lighting']}, "
          f"{'rectified' if scene.truth['rig_rectified'] else 'rotated + distorted'} rig, "
          f"{len(apples)} apples); segmenter {config.segmenter}, points {config.points}")
    print(f"{'id':>3} {'x_m':>8} {'y_m':>8} {'z_m':>7} {'diam_mm':>8} {'truth':>5} "
          f"{'occlusion':>9} {'err_mm':>7} {'dz_mm':>7}")
    errors = []
    for f in result.fruits:
        x, y, z = f.position_m
        if f.id in matched:
            j, dist = matched[f.id]
            errors.append(dist * 1e3)
            dz = (z - truth_m[j, 2]) * 1e3
            tail = f"{j:>5} {apples[j]['occlusion_class']:>9} {dist * 1e3:7.1f} {dz:7.1f}"
        else:
            tail = f"{'-':>5} {'-':>9} {'no truth within 30 mm':>15}"
        print(f"{f.id:>3} {x:8.3f} {y:8.3f} {z:7.3f} {f.diameter_m * 1e3:8.1f} {tail}")
    r = result.rejected
    print(f"dropped: {r['left_only']} left only, {r['right_only']} right only, "
          f"{r['unmatched']} matched but not detected on the right, {r['unlocalized']} pairs "
          "whose silhouettes are not one apple")
    found = {j for j, _ in matched.values()}
    localizable = [j for j, a in enumerate(apples)
                   if min(a["visible_fraction"].values()) >= LOCALIZABLE_MIN_VISIBLE]
    print(f"found {len(found & set(localizable))} of {len(localizable)} localizable apples "
          "(at least half visible in both views)")
    if errors:
        print(f"3D centre error: median {np.median(errors):.1f} mm, max {max(errors):.1f} mm "
              f"over {len(errors)} apples matched to truth")
    print("time per stage (ms): " + ", ".join(f"{k} {v:.1f}" for k, v in result.timing_ms.items()))
    write_json(args.out / "result.json",
               stereo_result_to_json(result, segmenter=config.segmenter, points=config.points))
    write_image(args.out / "annotated.png", annotated(result))
    print(f"wrote {args.out / 'annotated.png'} and {args.out / 'result.json'}")
    return 0
