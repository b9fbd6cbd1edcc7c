"""The Python client of ``fruitloc serve``: the CLI's JSON documents from a running server.

>>> from fruitloc.client import LocatorClient
>>> client = LocatorClient("127.0.0.1:50051")        # the address `fruitloc serve` printed
>>> client.health()                                  # doctest: +SKIP
True
>>> doc = client.locate(left_bgr, right_bgr)         # doctest: +SKIP
>>> [f["position_m"] for f in doc["fruits"]]         # doctest: +SKIP

Images go by default (``encoding="auto"``) through shared memory to a server on this machine
(a loopback address: the client writes the pixels into a segment of its own and sends only
its name; if the server cannot see it, as from another container, the client falls back to
raw for good), else as raw pixels (``"raw"``: no encoding cost; a 1280x960 pair is 7.4 MB,
which a wired robot network carries in milliseconds); ``"png"`` or ``"jpeg"`` encodes them
first (smaller, for a slow link), and ``bytes`` (a file's content) go as they are. Errors: bad input raises :class:`~fruitloc.errors.InputError` with the server's
one-line message (the CLI's); a full queue :class:`ServiceBusy` (retry later); anything else,
an unreachable server included, :class:`ServiceError`. Needs the ``serve`` extra.
"""

from __future__ import annotations

import json
import weakref

import grpc

from fruitloc.errors import FruitlocError, InputError
from fruitloc.service import locator_pb2 as pb
from fruitloc.service import locator_pb2_grpc as pb_grpc
from fruitloc.service._images import SharedBuffers, fill_image

#: How images may travel (see the module docstring).
ENCODINGS = ("auto", "shared", "raw", "png", "jpeg")
LOOPBACK_HOSTS = ("localhost", "::1", "127.0.0.1")
#: The largest reply accepted (a result document is a few kB; bound anyway).
MAX_REPLY_BYTES = 64 * 2**20


class ServiceError(FruitlocError, RuntimeError):
    """A call to the service failed; ``code`` is the gRPC status code's name (``UNAVAILABLE``,
    ``DEADLINE_EXCEEDED``, ``INTERNAL``, ...)."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code


class ServiceBusy(ServiceError):
    """The server's queue is full (``RESOURCE_EXHAUSTED``): retry later."""


class LocatorClient:
    """A connection to ``fruitloc serve`` at ``address`` (``host:port``, as the server prints
    it). ``timeout_s``: each call's deadline; ``encoding``: how images are sent (see the
    module docstring). Thread-safe: one client may serve several threads. ``keep_buffers``
    (default True) raises this process's glibc mmap and trim thresholds so that the request's
    large image buffers reuse memory already mapped
    (:func:`fruitloc.service._memory.keep_large_buffers`: about 13 ms less a raw 1280x960 pair);
    the process then keeps up to 512 MB of freed memory for reuse. False leaves the allocator
    as it is."""

    def __init__(self, address: str, *, timeout_s: float = 30.0, encoding: str = "auto",
                 keep_buffers: bool = True) -> None:
        if encoding not in ENCODINGS:
            raise InputError(f"expected encoding among {', '.join(ENCODINGS)}, got "
                             f"{encoding!r}")
        if encoding == "auto":
            host = address.rsplit(":", 1)[0].strip("[]")
            encoding = "shared" if host in LOOPBACK_HOSTS or host.startswith("127.") else "raw"
        if keep_buffers:
            from fruitloc.service._memory import keep_large_buffers

            keep_large_buffers()
        self.address, self.timeout_s, self.encoding = address, float(timeout_s), encoding
        self._shared = SharedBuffers()
        weakref.finalize(self, self._shared.close)
        self._channel = grpc.insecure_channel(address, options=[
            ("grpc.max_send_message_length", -1),
            ("grpc.max_receive_message_length", MAX_REPLY_BYTES)])
        self._stub = pb_grpc.LocatorStub(self._channel)

    def health(self, timeout_s: float = 2.0) -> bool:
        """True when the server answers and is ready to serve (models loaded); never raises."""
        try:
            return bool(self._stub.Health(pb.HealthRequest(), timeout=timeout_s).ready)
        except grpc.RpcError:
            return False

    def status(self, timeout_s: float = 2.0) -> dict:
        """The server's ``Health`` reply as a dict (ready, version, stereo, rgbd, queued,
        queue_size)."""
        reply = self._call(self._stub.Health, pb.HealthRequest(), timeout_s)
        return {k: getattr(reply, k) for k in ("ready", "version", "stereo", "rgbd", "queued",
                                                "queue_size")}

    def locate(self, left_bgr, right_bgr) -> dict:
        """``fruitloc locate``'s JSON document (a dict) for one stereo pair: BGR uint8 arrays
        of the rig's size, or encoded image files' bytes."""
        def request():
            r = pb.LocateRequest()
            fill_image(r.left, left_bgr, self.encoding, self._shared, "left")
            fill_image(r.right, right_bgr, self.encoding, self._shared, "right")
            return r
        return json.loads(self._with_fallback(self._stub.Locate, request).json)

    def pose(self, color_bgr, depth, depth_scale_m: float | None = None) -> dict:
        """``fruitloc pose``'s JSON document for one RGB-D frame: ``color_bgr`` as for
        :meth:`locate`; ``depth`` float32 metres or uint16 units of ``depth_scale_m`` (default:
        the server's intrinsics'), or a 16-bit PNG / float ``.npy`` file's bytes. Depth is never
        JPEG-encoded (it is lossy): with ``encoding="jpeg"`` it goes as PNG."""
        def request():
            r = pb.PoseRequest(depth_scale_m=depth_scale_m or 0.0)
            fill_image(r.color, color_bgr, self.encoding, self._shared, "color")
            fill_image(r.depth, depth, "png" if self.encoding == "jpeg" else self.encoding,
                       self._shared, "depth")
            return r
        return json.loads(self._with_fallback(self._stub.Pose, request).json)

    def _with_fallback(self, method, build):
        """Call with the request ``build()`` makes; a server that cannot see this client's
        shared memory (another machine or container) gets raw images from then on."""
        try:
            return self._call(method, build())
        except InputError as exc:
            if self.encoding != "shared" or "shared memory" not in str(exc):
                raise
            self.encoding = "raw"
            self._shared.close()
            return self._call(method, build())

    def _call(self, method, request, timeout_s: float | None = None):
        try:
            return method(request, timeout=self.timeout_s if timeout_s is None else timeout_s)
        except grpc.RpcError as exc:
            code, details = exc.code(), exc.details() or ""
            if code == grpc.StatusCode.INVALID_ARGUMENT:
                raise InputError(details) from None
            kind = ServiceBusy if (code == grpc.StatusCode.RESOURCE_EXHAUSTED
                                   and details.startswith("refused")) else ServiceError
            raise kind(code.name, details) from None

    def close(self) -> None:
        self._channel.close()
        self._shared.close()

    def __enter__(self) -> LocatorClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["LocatorClient", "ServiceBusy", "ServiceError"]
