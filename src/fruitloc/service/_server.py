"""The locator service behind ``fruitloc serve`` (gRPC, :file:`locator.proto`).

One process loads the models once (:class:`~fruitloc.pipeline.StereoLocator` for a rig,
:class:`~fruitloc.rgbd.PoseLocator` for RGB-D intrinsics, or both) and answers ``Locate`` and
``Pose`` with the CLI's JSON documents. The pipeline runs one request at a time (it uses both
cores already: the right view segments in a second process); up to ``queue_size`` more wait
their turn, and a request beyond that is refused at once with ``RESOURCE_EXHAUSTED`` rather
than left to stall. ``Health`` is answered by its own thread at any time. A request whose
client has gone (cancelled, timed out, disconnected) before its turn is dropped; bad input is
``INVALID_ARGUMENT`` with the CLI's one-line message, and the server goes on. One line per
request goes to stderr with its timings. :meth:`LocatorServer.stop` (``fruitloc serve`` on
SIGTERM or Ctrl-C) refuses new requests and lets those in flight finish.
"""

from __future__ import annotations

import sys
import threading
import time
from concurrent import futures
from dataclasses import dataclass

import grpc
import numpy as np

from fruitloc import __version__
from fruitloc.errors import FruitlocError, expect
from fruitloc.service import locator_pb2 as pb
from fruitloc.service import locator_pb2_grpc as pb_grpc
from fruitloc.service._images import colour_image, depth_image_m

#: Requests that may wait behind the one running (``fruitloc serve --queue``).
DEFAULT_QUEUE = 4
#: The largest request accepted (``--max-request-mb``): a raw 1280x960 pair is 7.4 MB, a raw
#: 4K pair 50 MB.
DEFAULT_MAX_REQUEST_MB = 64
#: Seconds the requests in flight get to finish on stop.
STOP_GRACE_S = 30.0


@dataclass(frozen=True)
class ServeConfig:
    """What ``fruitloc serve`` serves: ``rig`` (a StereoRig) and/or ``intrinsics`` (a
    CameraIntrinsics); ``segmenter`` (registry name), ``input_scale`` (its YOLO model's, for
    both kinds of request; None: each kind's default), ``points``, ``pose`` (stereo poses too),
    ``pose_method``, ``diameter_range_m`` (both kinds: the orchard's apple sizes);
    ``host``, ``port`` (0: a free one), ``queue_size``, ``max_request_mb``;
    ``base_from_camera`` (a :class:`~fruitloc.camera.RigidTransform`, or None): positions and
    poses in the robot's base frame too, as ``--base-from-camera`` gives them."""

    rig: object = None
    intrinsics: object = None
    segmenter: str = "yolo+refine"
    input_scale: float | None = None
    points: str = "sphere"
    pose: bool = False
    pose_method: str = "robust"
    diameter_range_m: tuple[float, float] | None = None
    host: str = "127.0.0.1"
    port: int = 0
    queue_size: int = DEFAULT_QUEUE
    max_request_mb: float = DEFAULT_MAX_REQUEST_MB
    base_from_camera: object = None

    def __post_init__(self) -> None:
        expect(self.rig is not None or self.intrinsics is not None,
               "a rig (--rig) or RGB-D intrinsics (--intrinsics), or both", "neither")
        expect(isinstance(self.port, int) and 0 <= self.port <= 65535, "a port in 0..65535",
               self.port)
        expect(isinstance(self.queue_size, int) and self.queue_size >= 0, "queue_size >= 0",
               self.queue_size)
        expect(0 < float(self.max_request_mb) <= 2047, "max_request_mb in (0, 2047]",
               self.max_request_mb)


def _log(line: str) -> None:
    print(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {line}", file=sys.stderr, flush=True)


class _Refused(Exception):
    def __init__(self, code: grpc.StatusCode, message: str) -> None:
        super().__init__(message)
        self.code = code


class LocatorService(pb_grpc.LocatorServicer):
    """The ``Locator`` service's handlers (see the module docstring)."""

    def __init__(self, config: ServeConfig) -> None:
        from fruitloc.pipeline import StereoConfig, StereoLocator
        from fruitloc.rgbd import PoseConfig, PoseLocator
        from fruitloc.segmentation import rgbd_segmenter

        self.config = config
        self._stereo = self._rgbd = None
        if config.rig is not None:
            self._stereo_config = StereoConfig(segmenter=config.segmenter,
                                               input_scale=config.input_scale,
                                               points=config.points,
                                               pose=config.pose, pose_method=config.pose_method,
                                               diameter_range_m=config.diameter_range_m)
            self._stereo = StereoLocator(config.rig, self._stereo_config)
        if config.intrinsics is not None:
            self._rgbd = PoseLocator(config.intrinsics,
                                     PoseConfig(method=config.pose_method,
                                                diameter_range_m=config.diameter_range_m),
                                     segmenter=rgbd_segmenter(config.segmenter,
                                                              input_scale=config.input_scale))
        self._work = threading.Lock()          # the pipeline: one request at a time
        self._count_lock = threading.Lock()
        self._in_flight = 0
        self._ready = False
        self._stopping = False

    # ------------------------------------------------------------------ life cycle
    def warm_up(self) -> None:
        """Run each pipeline once on blank images, so that the first request does not pay
        for loading the models and compiling the kernels."""
        if self._stereo is not None:
            w, h = self.config.rig.image_wh
            blank = np.zeros((h, w, 3), np.uint8)
            self._stereo.wait_ready()   # the second view's process, before the first pair
            self._stereo.locate(blank, blank)
        if self._rgbd is not None:
            w, h = self.config.intrinsics.size_wh
            self._rgbd.segmenter(np.zeros((h, w, 3), np.uint8))
        self._ready = True

    def begin_stop(self) -> None:
        self._stopping = True
        self._ready = False

    # ------------------------------------------------------------------ handlers
    def Health(self, request, context):  # noqa: N802 - gRPC's method name
        return pb.HealthReply(ready=self._ready, version=__version__,
                              stereo=self._stereo is not None, rgbd=self._rgbd is not None,
                              queued=self._in_flight, queue_size=self.config.queue_size)

    def Locate(self, request, context):  # noqa: N802
        def run():
            from fruitloc.schema import stereo_result_to_json, with_base_frame

            if self._stereo is None:
                raise _Refused(grpc.StatusCode.FAILED_PRECONDITION,
                               "expected a server started with --rig for Locate, got none")
            left = colour_image(request.left, "left")
            right = colour_image(request.right, "right")
            result = self._stereo.locate(left, right)
            return f"{left.shape[1]}x{left.shape[0]}", with_base_frame(stereo_result_to_json(
                result, segmenter=self._stereo_config.segmenter,
                points=self._stereo_config.points), self.config.base_from_camera)
        return self._serve("locate", run, context)

    def Pose(self, request, context):  # noqa: N802
        def run():
            from fruitloc.schema import pose_result_to_json, with_base_frame

            if self._rgbd is None:
                raise _Refused(grpc.StatusCode.FAILED_PRECONDITION,
                               "expected a server started with --intrinsics for Pose, got none")
            color = colour_image(request.color, "color")
            scale = request.depth_scale_m or self.config.intrinsics.depth_scale_m
            depth = depth_image_m(request.depth, scale)
            result = self._rgbd.locate(color, depth)
            return f"{color.shape[1]}x{color.shape[0]}", with_base_frame(pose_result_to_json(
                result, segmenter=self.config.segmenter, method=self.config.pose_method),
                self.config.base_from_camera)
        return self._serve("pose", run, context)

    def _serve(self, name: str, run, context) -> pb.Result:
        import json

        start = time.perf_counter()
        peer = context.peer()
        with self._count_lock:
            refused = ("shutting down" if self._stopping else
                       f"the queue full ({self._in_flight} requests waiting or running, "
                       f"--queue {self.config.queue_size}); retry later"
                       if self._in_flight > self.config.queue_size else None)
            if refused is None:
                self._in_flight += 1
        if refused is not None:
            code = (grpc.StatusCode.UNAVAILABLE if self._stopping
                    else grpc.StatusCode.RESOURCE_EXHAUSTED)
            _log(f"{name} {peer} refused: {refused}")
            context.abort(code, f"refused: {refused}")
        try:
            with self._work:
                waited = time.perf_counter()
                if not context.is_active():
                    _log(f"{name} {peer} dropped: the client left after "
                         f"{(waited - start) * 1e3:.1f} ms in the queue")
                    context.abort(grpc.StatusCode.CANCELLED, "the client left")
                try:
                    size, doc = run()
                except _Refused as exc:
                    code, message = exc.code, str(exc)
                except FruitlocError as exc:
                    code, message = grpc.StatusCode.INVALID_ARGUMENT, str(exc)
                except Exception as exc:  # noqa: BLE001 - a bug: said, and the server goes on
                    code, message = grpc.StatusCode.INTERNAL, f"{type(exc).__name__}: {exc}"
                else:
                    code = None
            done = time.perf_counter()
            if code is not None:
                _log(f"{name} {peer} {code.name}: {message} ({(done - start) * 1e3:.1f} ms)")
                context.abort(code, message)
            text = json.dumps(doc)
            _log(f"{name} {peer} {size} ok {len(doc.get('fruits', []))} apples "
                 f"{(done - start) * 1e3:.1f} ms (queue {(waited - start) * 1e3:.1f}, "
                 f"pipeline {doc.get('timing_ms', {}).get('total', float('nan')):.1f})")
            return pb.Result(json=text)
        finally:
            with self._count_lock:
                self._in_flight -= 1


class LocatorServer:
    """A running ``Locator`` service: :meth:`start` binds and warms up, ``address`` is what
    :class:`fruitloc.client.LocatorClient` takes, :meth:`stop` drains and shuts down."""

    def __init__(self, config: ServeConfig) -> None:
        from fruitloc.service._memory import keep_large_buffers

        keep_large_buffers()        # each request's image copies reuse mapped pages
        self.config = config
        self.service = LocatorService(config)
        limit = int(float(config.max_request_mb) * 2**20)
        # threads: the one running, the queue, and one more so Health never waits
        self._server = grpc.server(
            futures.ThreadPoolExecutor(max_workers=config.queue_size + 3,
                                       thread_name_prefix="fruitloc-serve"),
            options=[("grpc.max_receive_message_length", limit),
                     ("grpc.max_send_message_length", limit),
                     # gRPC shares a port with another listener by default: refuse instead
                     ("grpc.so_reuseport", 0)])
        pb_grpc.add_LocatorServicer_to_server(self.service, self._server)
        self.address = ""

    def start(self) -> str:
        """Bind, warm the pipelines up, start serving; returns the address (``host:port``)."""
        host = self.config.host
        bracket = f"[{host}]" if ":" in host else host
        try:
            port = self._server.add_insecure_port(f"{bracket}:{self.config.port}")
        except RuntimeError:            # grpc's "Failed to bind": no such host or address
            port = 0
        if port == 0:
            raise OSError(f"could not listen on {host}:{self.config.port} (in use, or not an "
                          "address of this machine?)")
        self.service.warm_up()
        self._server.start()
        self.address = f"{bracket}:{port}"
        return self.address

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the server stops (or ``timeout_s``); True once it has stopped."""
        return not self._server.wait_for_termination(timeout_s)   # grpc: True on timeout

    def stop(self, grace_s: float = STOP_GRACE_S) -> None:
        """Refuse new requests, let those in flight finish (at most ``grace_s``), stop."""
        self.service.begin_stop()
        self._server.stop(grace_s).wait()


__all__ = ["DEFAULT_MAX_REQUEST_MB", "DEFAULT_QUEUE", "LocatorServer", "LocatorService",
           "ServeConfig"]
