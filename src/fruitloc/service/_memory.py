"""Large image buffers kept for reuse (glibc): a request carries two 3.7 MB images, and each
copy of them (the message, its serialisation, the received bytes) is a new allocation, which
above glibc's mmap threshold (128 kB at first) is mapped afresh and page-faulted on first
touch. Raising the thresholds keeps freed buffers in the heap, where the next request's copies
reuse pages already mapped (measured on docs/service.md); the process then holds on to up to
:data:`TRIM_THRESHOLD_BYTES` of freed memory."""

from __future__ import annotations

import ctypes
import ctypes.util

#: Allocations up to this size come from the heap (and are reused) instead of fresh mappings.
MMAP_THRESHOLD_BYTES = 256 << 20
#: Freed heap memory up to this much is kept rather than returned to the system.
TRIM_THRESHOLD_BYTES = 512 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3     # glibc's mallopt parameters


def keep_large_buffers() -> bool:
    """Raise glibc's mmap and trim thresholds for this process (see the module docstring);
    False where the C library is not glibc (nothing changed)."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        mallopt = libc.mallopt if libc is not None else None
    except (OSError, AttributeError):
        return False
    if mallopt is None:
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))


__all__ = ["MMAP_THRESHOLD_BYTES", "TRIM_THRESHOLD_BYTES", "keep_large_buffers"]
