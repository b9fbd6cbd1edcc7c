"""``fruitloc handeye``: where the camera sits on the robot, from robot poses and checkerboard
images (:mod:`fruitloc.camera._handeye`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fruitloc.cli._common import size_wh


def add_parser(sub) -> None:
    p = sub.add_parser("handeye", help="hand-eye calibration: the camera's pose on the robot "
                       "from robot poses and board images -> a --base-from-camera file",
                       description="Eye-to-hand (camera fixed, board on the arm): writes "
                       "base_from_camera, the file --base-from-camera reads. Eye-in-hand "
                       "(camera on the arm, board fixed): writes flange_from_camera (compose it "
                       "with the arm's flange pose per image). Prints the residuals.")
    p.add_argument("--mode", required=True, choices=("eye-in-hand", "eye-to-hand"))
    p.add_argument("--robot-poses", type=Path, required=True, help="the flange's pose in the "
                   "base per image: YAML/JSON poses: [{translation, rotation (x y z w)}] or CSV "
                   "x,y,z,qx,qy,qz,qw; in the images' sorted order")
    p.add_argument("--images", required=True, help="board images, a glob such as "
                   "'handeye/*.png' (sorted)")
    cam = p.add_mutually_exclusive_group(required=True)
    cam.add_argument("--intrinsics", type=Path, help="the camera's intrinsics (YAML/JSON or "
                     "ROS camera_info)")
    cam.add_argument("--rig", type=Path, help="a stereo rig file: its left camera")
    p.add_argument("--board", type=size_wh, default=(9, 6), metavar="COLSxROWS",
                   help="inner corners of the checkerboard (default 9x6)")
    p.add_argument("--square-m", type=float, required=True, help="square side in metres")
    p.add_argument("--method", default="park", choices=("park", "tsai", "horaud", "andreff",
                                                        "daniilidis"),
                   help="OpenCV's hand-eye method (default park)")
    p.add_argument("--out", type=Path, required=True, help="transform file to write (.yaml)")


def run(args: argparse.Namespace) -> int:
    import glob

    import numpy as np

    from fruitloc._io import write_text
    from fruitloc._readers import read_image
    from fruitloc.camera import RigidTransform
    from fruitloc.camera._handeye import board_pose, hand_eye, read_robot_poses
    from fruitloc.errors import InputError

    if not 1e-3 <= args.square_m <= 1.0:
        raise InputError(f"expected --square-m in metres (0.001-1), got {args.square_m}")
    images = sorted(glob.glob(args.images))
    poses = read_robot_poses(args.robot_poses)
    if len(images) != len(poses):
        raise InputError(f"expected one robot pose per image, got {len(poses)} poses and "
                         f"{len(images)} images matching {args.images!r}")
    if args.rig is not None:
        from fruitloc.camera import load_rig

        rig = load_rig(args.rig)
        K, dist = rig.K1, rig.D1
    else:
        from fruitloc.rgbd import load_intrinsics

        intr = load_intrinsics(args.intrinsics)
        K, dist = intr.K, np.asarray(intr.distortion or (), float)
    flange, target = [], []
    for image, pose in zip(images, poses):
        found = board_pose(read_image(image, as_grey=True), K, dist, args.board, args.square_m)
        if found is None:
            print(f"skipped (board not found): {image}", file=sys.stderr)
            continue
        flange.append(pose)
        target.append(found)
    result = hand_eye(flange, target, mode=args.mode, method=args.method)
    frame = "base_link" if args.mode == "eye-to-hand" else "tool0"
    t = RigidTransform(result.transform[:3, :3], result.transform[:3, 3], frame)
    name = "base_from_camera" if args.mode == "eye-to-hand" else "flange_from_camera"
    import yaml

    doc = {**t.to_dict(), "child_frame_id": "camera_optical",
           "handeye": {"mode": args.mode, "method": args.method, "views": result.n_views,
                       "residual_mm": round(result.residual_mm, 3),
                       "residual_deg": round(result.residual_deg, 4)}}
    write_text(args.out, f"# {name} (fruitloc handeye)\n" + yaml.safe_dump(doc, sort_keys=False))
    print(f"{name} from {result.n_views} views ({args.method}): residuals "
          f"{result.residual_mm:.2f} mm, {result.residual_deg:.3f} deg; wrote {args.out}")
    return 0
