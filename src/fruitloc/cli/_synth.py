"""``fruitloc synth stereo | rgbd | sequence | handeye``: rendered stereo scenes, RGB-D frames,
stereo sequences (a camera moving along a tree) and hand-eye calibration views, with exact
truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from fruitloc import _names
from fruitloc.cli._common import size_wh


def add_parser(sub) -> None:
    synth = sub.add_parser("synth", help="render synthetic scenes with exact ground truth")
    synth_sub = synth.add_subparsers(dest="synth_kind", required=True)
    st = synth_sub.add_parser("stereo", help="stereo orchard scenes (left/right, rig, truth, masks)")
    st.add_argument("--out", type=Path, required=True, help="output folder (scene_0000, ...)")
    st.add_argument("--count", type=int, default=1, help="number of scenes (default 1)")
    st.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    st.add_argument("--size", type=size_wh, default=(1280, 960), metavar="WxH",
                    help="image size (default 1280x960)")
    st.add_argument("--variety", choices=_names.VARIETIES, help="every apple's skin "
                    "(default red)")
    st.add_argument("--lighting", choices=_names.LIGHTINGS, help="the light (default: day, "
                    "overcast or night at random)")
    st.add_argument("--camera-effects", action="store_true", help="white balance, "
                    "vignetting, motion blur and JPEG drawn per scene")
    rg = synth_sub.add_parser("rgbd", help="RGB-D frames (colour, aligned depth, intrinsics, "
                              "truth with calyx axes)")
    rg.add_argument("--out", type=Path, required=True, help="output folder (frame_0000, ...)")
    rg.add_argument("--count", type=int, default=1, help="number of frames (default 1)")
    rg.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    rg.add_argument("--size", type=size_wh, default=(640, 480), metavar="WxH",
                    help="image size (default 640x480)")
    rg.add_argument("--variety", choices=_names.VARIETIES, help="every apple's skin "
                    "(default red)")
    rg.add_argument("--lighting", choices=_names.LIGHTINGS, help="the light (default: day, "
                    "overcast or night at random)")
    rg.add_argument("--exact-depth", action="store_true", help="no depth error model "
                    "(default: a RealSense D435-like one)")
    sq = synth_sub.add_parser("sequence", help="a stereo camera moving along one tree "
                              "(frame folders, poses.yaml, truth_base.json)")
    sq.add_argument("--out", type=Path, required=True, help="output folder (frame_0000, ...)")
    sq.add_argument("--frames", type=int, default=10, help="number of frames (default 10)")
    sq.add_argument("--path-m", type=float, default=0.4, help="how far the camera moves along "
                    "the row, metres (default 0.4)")
    sq.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sq.add_argument("--size", type=size_wh, default=(1280, 960), metavar="WxH",
                    help="image size (default 1280x960)")
    sq.add_argument("--variety", choices=_names.VARIETIES, help="every apple's skin "
                    "(default red)")
    sq.add_argument("--lighting", choices=_names.LIGHTINGS, help="the light (default: day, "
                    "overcast or night at random)")
    he = synth_sub.add_parser("handeye", help="checkerboard views for hand-eye calibration "
                              "(images, the flange's poses, intrinsics, the true transform)")
    he.add_argument("--out", type=Path, required=True, help="output folder")
    he.add_argument("--mode", choices=("eye-in-hand", "eye-to-hand"), default="eye-in-hand",
                    help="camera on the flange, board fixed (default); or camera fixed, "
                    "board on the flange")
    he.add_argument("--count", type=int, default=12, help="number of views (default 12)")
    he.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    he.add_argument("--size", type=size_wh, default=(640, 480), metavar="WxH",
                    help="image size (default 640x480)")


def run(args: argparse.Namespace) -> int:
    from fruitloc.synth import D435, synth_handeye, synth_rgbd, synth_sequence, synth_stereo

    if args.synth_kind == "handeye":
        from fruitloc.synth._handeye import BOARD, SQUARE_M

        out = synth_handeye(args.out, args.count, args.seed, mode=args.mode, image_wh=args.size)
        print(f"wrote {args.count} views (view_NN.png), poses.yaml, intrinsics.yaml and "
              f"truth.yaml ({args.mode}, a {BOARD[0]}x{BOARD[1]} board of {SQUARE_M * 1e3:g} mm "
              f"squares) to {out}")
        return 0

    options = {k: v for k, v in (("variety", args.variety), ("lighting", args.lighting))
               if v is not None}
    if args.synth_kind == "sequence":
        paths = synth_sequence(args.out, args.frames, args.seed, path_m=args.path_m,
                               image_wh=args.size, **options)
        print(f"wrote {len(paths)} frames, poses.yaml and truth_base.json to {args.out}")
        return 0
    if args.synth_kind == "rgbd":
        paths = synth_rgbd(args.out, args.count, args.seed, image_wh=args.size,
                           depth_model=None if args.exact_depth else D435, **options)
        print(f"wrote {len(paths)} frames to {args.out}")
        return 0
    paths = synth_stereo(args.out, args.count, args.seed, image_wh=args.size,
                         camera_effects=args.camera_effects, **options)
    print(f"wrote {len(paths)} scenes to {args.out}")
    return 0
