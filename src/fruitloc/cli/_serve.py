"""``fruitloc serve``: a long-running locator service (gRPC; :mod:`fruitloc.service`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fruitloc import _names
from fruitloc.cli._common import (INPUT_SCALE_HELP, SEGMENTER_HELP, base_option,
                                  diameter_option, load_base, segmenter_name)

DEFAULT_QUEUE = 4            # fruitloc.service.DEFAULT_QUEUE (not imported: grpc is heavy)
DEFAULT_MAX_REQUEST_MB = 64  # fruitloc.service.DEFAULT_MAX_REQUEST_MB


def add_parser(sub) -> None:
    p = sub.add_parser("serve", help="a locator service: models loaded once, stereo pairs and "
                       "RGB-D frames answered over gRPC",
                       description="Load the models once and answer Locate (stereo pair) and "
                       "Pose (RGB-D frame) requests over gRPC (fruitloc/service/locator.proto; "
                       "Python client: fruitloc.client.LocatorClient) with the CLI's JSON. "
                       "Prints 'listening on ADDRESS' on stdout once ready; SIGTERM or Ctrl-C "
                       "lets the requests in flight finish, then exits.")
    p.add_argument("--rig", type=Path, help="stereo rig file: serve Locate")
    p.add_argument("--intrinsics", type=Path, help="RGB-D colour camera intrinsics "
                   "(YAML/JSON or ROS camera_info): serve Pose")
    p.add_argument("--segmenter", default=_names.DEFAULT_SEGMENTER, type=segmenter_name,
                   help=SEGMENTER_HELP)
    p.add_argument("--input-scale", type=float, metavar="S",
                   help=INPUT_SCALE_HELP + "; Locate and Pose alike")
    p.add_argument("--points", default=_names.DEFAULT_POINTS,
                   choices=sorted(_names.POINT_METHOD_NAMES), help="stereo centre method")
    p.add_argument("--pose", action="store_true", help="Locate also gives each apple's pose "
                   "where the calyx is found in both views")
    p.add_argument("--pose-method", default=_names.POSE_METHOD_NAMES[0],
                   choices=_names.POSE_METHOD_NAMES, help="pose method (Pose, and Locate with "
                   "--pose)")
    diameter_option(p)
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default "
                   "127.0.0.1: this machine only; 0.0.0.0 for every interface)")
    p.add_argument("--port", type=int, default=0, help="port (default 0: a free one, printed)")
    p.add_argument("--queue", type=int, default=DEFAULT_QUEUE, help="requests that may wait "
                   f"behind the running one; more are refused (default {DEFAULT_QUEUE})")
    p.add_argument("--max-request-mb", type=float, default=DEFAULT_MAX_REQUEST_MB,
                   help=f"largest request accepted (default {DEFAULT_MAX_REQUEST_MB})")
    base_option(p)


def run(args: argparse.Namespace) -> int:
    from fruitloc.errors import InputError

    if args.rig is None and args.intrinsics is None:
        raise InputError("expected --rig (stereo pairs) or --intrinsics (RGB-D frames), or "
                         "both, got neither")
    try:
        from fruitloc.service import LocatorServer, ServeConfig
    except ImportError as exc:
        raise InputError(f"expected the serve extra (pip install 'fruitloc[serve]': grpcio, "
                         f"protobuf), got {exc}") from None
    rig = intrinsics = None
    if args.rig is not None:
        from fruitloc.camera import load_rig

        rig = load_rig(args.rig)
    if args.intrinsics is not None:
        from fruitloc.rgbd import load_intrinsics

        intrinsics = load_intrinsics(args.intrinsics)
    config = ServeConfig(rig=rig, intrinsics=intrinsics, segmenter=args.segmenter,
                         input_scale=args.input_scale, points=args.points, pose=args.pose,
                         pose_method=args.pose_method, diameter_range_m=args.diameter_mm,
                         host=args.host, port=args.port, queue_size=args.queue,
                         max_request_mb=args.max_request_mb, base_from_camera=load_base(args))
    server = LocatorServer(config)
    print(f"fruitloc serve: loading {args.segmenter} ...", file=sys.stderr, flush=True)
    address = server.start()
    print(f"listening on {address}", flush=True)
    try:
        while not server.wait(0.5):
            pass
    except KeyboardInterrupt:   # Ctrl-C, and SIGTERM (fruitloc.cli.Terminated)
        print("fruitloc serve: stopping (letting the requests in flight finish)",
              file=sys.stderr, flush=True)
        server.stop()
    print("fruitloc serve: stopped", file=sys.stderr, flush=True)
    return 0
