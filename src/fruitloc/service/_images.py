"""Images in the service's messages (:file:`locator.proto`'s ``Image``): arrays to messages
(the client) and back (the server), with the CLI's checks and one-line errors.

Shared memory (``SharedImage``, a client on the server's machine): the client copies each
image into a POSIX shared-memory segment of its own (:class:`SharedBuffers`, one per field,
reused from request to request) and sends only its name and shape; the server copies the
pixels out (:func:`raw_array`), so the client may reuse the segment as soon as the reply
comes. The server keeps the segments it has attached (at most :data:`MAX_ATTACHED`), so that
a client's next request maps no new pages."""

from __future__ import annotations

import numpy as np

from fruitloc.errors import InputError, expect
from fruitloc.service import locator_pb2 as pb

#: The dtypes a raw image may have (colour: uint8; depth: uint16 units or float32 metres).
RAW_DTYPES = ("uint8", "uint16", "float32")
#: Shared-memory segments of the service are named so (a server attaches no other).
SHARED_PREFIX = "fruitloc_"
#: Segments a server keeps attached (the oldest is closed beyond that).
MAX_ATTACHED = 16


class SharedBuffers:
    """A client's shared-memory segments, one per request field, grown when an image does not
    fit and removed by :meth:`close` (or at exit)."""

    def __init__(self) -> None:
        self._segments: dict = {}

    def put(self, field: str, array: np.ndarray):
        from multiprocessing import shared_memory

        seg = self._segments.get(field)
        if seg is None or seg.size < array.nbytes:
            if seg is not None:
                seg.close()
                seg.unlink()
            import secrets

            seg = shared_memory.SharedMemory(create=True, size=max(1, array.nbytes),
                                             name=f"{SHARED_PREFIX}{secrets.token_hex(8)}")
            self._segments[field] = seg
        np.ndarray(array.shape, array.dtype, buffer=seg.buf)[...] = array
        return seg.name

    def close(self) -> None:
        for seg in self._segments.values():
            seg.close()
            try:
                seg.unlink()
            except FileNotFoundError:
                pass
        self._segments.clear()


def fill_image(msg: pb.Image, image, encoding: str = "raw", shared: SharedBuffers | None = None,
               field: str = "") -> pb.Image:
    """Set the ``Image`` message ``msg`` (a field of a request) from an array (``encoding``
    ``raw``: its pixels as they are; ``shared``: in the segment ``shared`` keeps for ``field``;
    ``png`` / ``jpeg``: encoded by OpenCV) or from ``bytes``
    (a file's content, sent as it is); returns ``msg``. Fields are set in place: building a
    message from a sub-message argument copies it slowly (8 ms for 3.7 MB, measured)."""
    if isinstance(image, (bytes, bytearray, memoryview)):
        msg.encoded = bytes(image)
        return msg
    array = np.asarray(image)
    expect(array.ndim in (2, 3) and array.dtype.name in RAW_DTYPES,
           f"an image array (H, W) or (H, W, C) of {', '.join(RAW_DTYPES)}",
           f"shape {array.shape} dtype {array.dtype}")
    if encoding in ("raw", "shared"):
        if array.dtype.byteorder == ">":                      # the wire is little-endian
            array = array.astype(array.dtype.newbyteorder("<"))
        array = np.ascontiguousarray(array)
        part = msg.raw if encoding == "raw" else msg.shared
        part.height, part.width = array.shape[:2]
        part.channels = 1 if array.ndim == 2 else array.shape[2]
        part.dtype = array.dtype.name
        if encoding == "raw":
            part.data = array.tobytes()
        else:
            expect(shared is not None, "shared buffers for encoding shared", "none")
            part.name = shared.put(field, array)
        return msg
    import cv2

    expect(encoding in ("png", "jpeg"), "encoding raw, shared, png or jpeg", repr(encoding))
    ok, buf = cv2.imencode(".png" if encoding == "png" else ".jpg", array)
    expect(bool(ok), f"an image OpenCV can encode as {encoding}",
           f"shape {array.shape} dtype {array.dtype}")
    msg.encoded = buf.tobytes()
    return msg


_attached: dict = {}


def _shared_bytes(sh: pb.SharedImage, need: int, what: str) -> memoryview:
    """The first ``need`` bytes of the client's segment (attached once, kept)."""
    from multiprocessing import resource_tracker, shared_memory

    if not sh.name.startswith(SHARED_PREFIX) or "/" in sh.name:
        raise InputError(f"expected the {what} image's shared memory named {SHARED_PREFIX}..., "
                         f"got {sh.name!r}")
    seg = _attached.get(sh.name)
    if seg is None:
        try:
            seg = shared_memory.SharedMemory(name=sh.name)
        except FileNotFoundError:
            raise InputError(f"expected the {what} image's shared memory {sh.name} on this "
                             "machine, got none (is the client on another machine? send raw "
                             "images instead)") from None
        # the client owns it: without this the tracker would unlink it when the server exits
        resource_tracker.unregister(seg._name, "shared_memory")  # noqa: SLF001
        if len(_attached) >= MAX_ATTACHED:
            _attached.pop(next(iter(_attached))).close()
        _attached[sh.name] = seg
    if seg.size < need:
        raise InputError(f"expected the {what} image's shared memory to hold {need} bytes, got "
                         f"{seg.size}")
    return seg.buf[:need]


def raw_array(raw, what: str) -> np.ndarray:
    """The array of a ``RawImage`` (a read-only view of the message's bytes) or of a
    ``SharedImage`` (a copy of the segment's pixels)."""
    if raw.dtype not in RAW_DTYPES:
        raise InputError(f"expected the {what} image's dtype among {', '.join(RAW_DTYPES)}, "
                         f"got {raw.dtype!r}")
    from fruitloc._readers import check_image_size

    check_image_size(raw.width, raw.height, where=f"the {what} image")
    dtype = np.dtype(raw.dtype).newbyteorder("<")
    shape = (raw.height, raw.width) + ((raw.channels,) if raw.channels != 1 else ())
    need = int(np.prod(shape)) * dtype.itemsize
    if isinstance(raw, pb.SharedImage):
        if raw.channels < 1:
            raise InputError(f"expected the {what} image's channels >= 1, got {raw.channels}")
        return np.frombuffer(_shared_bytes(raw, need, what), dtype).reshape(shape).copy()
    if raw.channels < 1 or len(raw.data) != need:
        raise InputError(f"expected the {what} image's data to hold {raw.height}x{raw.width}x"
                         f"{raw.channels} {raw.dtype} ({need} bytes), got {len(raw.data)} bytes")
    return np.frombuffer(raw.data, dtype).reshape(shape)


def colour_image(msg: pb.Image, what: str) -> np.ndarray:
    """A BGR uint8 (H, W, 3) image from a message, checked as ``fruitloc locate`` checks a
    file (:func:`fruitloc._readers.decode_image` for encoded bytes)."""
    kind = msg.WhichOneof("content")
    if kind is None:
        raise InputError(f"expected the {what} image, got none")
    if kind == "encoded":
        from fruitloc._readers import decode_image

        return decode_image(msg.encoded, f"the {what} image")
    part = msg.shared if kind == "shared" else msg.raw
    array = raw_array(part, what)
    if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] != 3:
        raise InputError(f"expected the {what} image as BGR uint8 (channels 3), got "
                         f"{part.channels} channels of {part.dtype}")
    return array


def depth_image_m(msg: pb.Image, depth_scale_m: float, what: str = "depth") -> np.ndarray:
    """Depth in metres (float32, NaN = no measurement) from a message: a 16-bit PNG or a
    float ``.npy`` file's bytes, or a raw uint16 (units of ``depth_scale_m``) or float32
    (metres) array; checked as ``fruitloc pose`` checks a depth file."""
    from fruitloc.rgbd._io import decode_depth_m, depth_from_array

    kind = msg.WhichOneof("content")
    if kind is None:
        raise InputError(f"expected the {what} image, got none")
    if kind == "encoded":
        return decode_depth_m(msg.encoded, depth_scale_m, f"the {what} image")
    part = msg.shared if kind == "shared" else msg.raw
    return depth_from_array(raw_array(part, what), depth_scale_m, f"the {what} image")


__all__ = ["MAX_ATTACHED", "RAW_DTYPES", "SHARED_PREFIX", "SharedBuffers", "colour_image",
           "depth_image_m", "fill_image", "raw_array"]
