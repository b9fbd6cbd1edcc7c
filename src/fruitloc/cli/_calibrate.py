"""``fruitloc calibrate``: a stereo rig file from checkerboard (or ChArUco) pairs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fruitloc.cli._common import board_size


def add_parser(sub) -> None:
    cal = sub.add_parser("calibrate", help="stereo calibration from checkerboard pairs -> rig file")
    cal.add_argument("--left", required=True, help="left images, a glob such as 'calib/left*.jpg'")
    cal.add_argument("--right", required=True, help="right images, a glob (paired in sorted order)")
    cal.add_argument("--board", type=board_size, default=(9, 6), metavar="COLSxROWS",
                     help="inner corners of the checkerboard (default 9x6)")
    cal.add_argument("--square-m", type=float, required=True, help="square side in metres")
    cal.add_argument("--charuco", action="store_true",
                     help="a ChArUco board: --board then counts its squares (COLSxROWS), and "
                          "partial views still calibrate")
    cal.add_argument("--marker-m", type=float, help="with --charuco: the markers' side, metres")
    cal.add_argument("--dictionary", default="DICT_4X4_50",
                     help="with --charuco: the ArUco dictionary (OpenCV's name, default "
                          "DICT_4X4_50)")
    cal.add_argument("--out", type=Path, required=True, help="rig file to write (.yaml or .xml)")
    cal.add_argument("--report", type=Path, metavar="DIR",
                     help="write report.json (per-pair errors, dropped outliers, rectified "
                          "vertical offset), pair_errors.png and each rectified pair with "
                          "guide lines (rectified_NN.jpg) into DIR")
    cal.add_argument("--camera-info", type=Path, metavar="DIR",
                     help="also write the rig as ROS camera_info files DIR/left.yaml and "
                          "DIR/right.yaml (--rig DIR reads them back)")
    cal.add_argument("--force", action="store_true",
                     help="write the rig even when a sanity check fails (baseline, square "
                          "size, RMS error, number of pairs); the failures are printed")


def run(args: argparse.Namespace) -> int:
    import glob

    from fruitloc.camera import calibrate_stereo
    from fruitloc.camera._calibrate import CharucoBoard, write_calibration_report
    from fruitloc.errors import InputError

    lefts, rights = sorted(glob.glob(args.left)), sorted(glob.glob(args.right))
    charuco = None
    if args.charuco:
        if args.marker_m is None:
            raise InputError("expected --marker-m (the markers' side in metres) with --charuco")
        charuco = CharucoBoard(args.board, args.square_m, args.marker_m, args.dictionary)
    for folder, flag in ((args.report, "--report"), (args.camera_info, "--camera-info")):
        if folder is not None and folder.exists() and not folder.is_dir():
            raise InputError(f"expected {flag} to be a folder, got a file at {folder}")
    rig, report = calibrate_stereo(lefts, rights, board_inner=args.board, square_m=args.square_m,
                                   force=args.force, charuco=charuco)
    rig.save(args.out)
    for pair, why in report.unreadable:
        print(f"skipped (unreadable): {pair}: {why}", file=sys.stderr)
    for pair in report.skipped:
        print(f"skipped (board not found in both views): {pair}", file=sys.stderr)
    for pair, (el, er) in zip(report.dropped, report.dropped_errors_px):
        print(f"dropped as an outlier ({el:.2f} / {er:.2f} px), calibrated again without it: "
              f"{pair}", file=sys.stderr)
    for problem in report.problems:
        print(f"warning (--force): {problem}", file=sys.stderr)
    rect = rig.rectification
    print(f"calibrated from {len(report.used)} pairs: RMS reprojection {report.rms_px:.3f} px, "
          f"rectified vertical offset {report.vertical_offset_px:.3f} px (median), baseline "
          f"{rect.baseline_m * 1e3:.1f} mm, rectified f {rect.fx_px:.1f} px; wrote {args.out}")
    if args.camera_info:
        from fruitloc.camera._camera_info import write_camera_info

        paths = write_camera_info(rig, args.camera_info)
        print(f"wrote ROS camera_info {paths[0]} and {paths[1]}")
    if args.report:
        written = write_calibration_report(args.report, rig, report, lefts, rights)
        print(f"wrote the report ({len(written)} files) into {args.report}")
    return 0
