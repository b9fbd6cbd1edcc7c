"""Images in the service's messages (:file:`locator.proto`'s ``Image``): arrays to messages
(the client) and back (the server), with the CLI's checks and one-line errors."""

from __future__ import annotations

import numpy as np

from fruitloc.errors import InputError, expect
from fruitloc.service import locator_pb2 as pb

#: The dtypes a raw image may have (colour: uint8; depth: uint16 units or float32 metres).
RAW_DTYPES = ("uint8", "uint16", "float32")


def fill_image(msg: pb.Image, image, encoding: str = "raw") -> pb.Image:
    """Set the ``Image`` message ``msg`` (a field of a request) from an array (``encoding``
    ``raw``: its pixels as they are; ``png`` / ``jpeg``: encoded by OpenCV) or from ``bytes``
    (a file's content, sent as it is); returns ``msg``. Fields are set in place: building a
    message from a sub-message argument copies it slowly (8 ms for 3.7 MB, measured)."""
    if isinstance(image, (bytes, bytearray, memoryview)):
        msg.encoded = bytes(image)
        return msg
    array = np.asarray(image)
    expect(array.ndim in (2, 3) and array.dtype.name in RAW_DTYPES,
           f"an image array (H, W) or (H, W, C) of {', '.join(RAW_DTYPES)}",
           f"shape {array.shape} dtype {array.dtype}")
    if encoding == "raw":
        if array.dtype.byteorder == ">":                      # the wire is little-endian
            array = array.astype(array.dtype.newbyteorder("<"))
        raw = msg.raw
        raw.height, raw.width = array.shape[:2]
        raw.channels = 1 if array.ndim == 2 else array.shape[2]
        raw.dtype = array.dtype.name
        raw.data = np.ascontiguousarray(array).tobytes()
        return msg
    import cv2

    expect(encoding in ("png", "jpeg"), "encoding raw, png or jpeg", repr(encoding))
    ok, buf = cv2.imencode(".png" if encoding == "png" else ".jpg", array)
    expect(bool(ok), f"an image OpenCV can encode as {encoding}",
           f"shape {array.shape} dtype {array.dtype}")
    msg.encoded = buf.tobytes()
    return msg


def raw_array(raw: pb.RawImage, what: str) -> np.ndarray:
    """The array of a ``RawImage`` (a view of the message's bytes: read-only)."""
    if raw.dtype not in RAW_DTYPES:
        raise InputError(f"expected the {what} image's dtype among {', '.join(RAW_DTYPES)}, "
                         f"got {raw.dtype!r}")
    from fruitloc._readers import check_image_size

    check_image_size(raw.width, raw.height, where=f"the {what} image")
    dtype = np.dtype(raw.dtype).newbyteorder("<")
    shape = (raw.height, raw.width) + ((raw.channels,) if raw.channels != 1 else ())
    need = int(np.prod(shape)) * dtype.itemsize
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
    array = raw_array(msg.raw, what)
    if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] != 3:
        raise InputError(f"expected the {what} image as BGR uint8 (channels 3), got "
                         f"{msg.raw.channels} channels of {msg.raw.dtype}")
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
    return depth_from_array(raw_array(msg.raw, what), depth_scale_m, f"the {what} image")


__all__ = ["RAW_DTYPES", "colour_image", "depth_image_m", "fill_image", "raw_array"]
