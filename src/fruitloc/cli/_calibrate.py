"""``fruitloc calibrate``: a stereo rig file from checkerboard pairs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fruitloc.cli._common import size_wh


def add_parser(sub) -> None:
    cal = sub.add_parser("calibrate", help="stereo calibration from checkerboard pairs -> rig file")
    cal.add_argument("--left", required=True, help="left images, a glob such as 'calib/left*.jpg'")
    cal.add_argument("--right", required=True, help="right images, a glob (paired in sorted order)")
    cal.add_argument("--board", type=size_wh, default=(9, 6), metavar="COLSxROWS",
                     help="inner corners of the checkerboard (default 9x6)")
    cal.add_argument("--square-m", type=float, required=True, help="square side in metres")
    cal.add_argument("--out", type=Path, required=True, help="rig file to write (.yaml or .xml)")


def run(args: argparse.Namespace) -> int:
    import glob

    from fruitloc.camera import calibrate_stereo

    lefts, rights = sorted(glob.glob(args.left)), sorted(glob.glob(args.right))
    rig, report = calibrate_stereo(lefts, rights, board_inner=args.board, square_m=args.square_m)
    rig.save(args.out)
    for pair in report.skipped:
        print(f"skipped (board not found in both views): {pair}", file=sys.stderr)
    rect = rig.rectification
    print(f"calibrated from {len(report.used)} pairs: RMS reprojection {report.rms_px:.3f} px, "
          f"baseline {rect.baseline_m * 1e3:.1f} mm, rectified f {rect.fx_px:.1f} px; wrote {args.out}")
    return 0
