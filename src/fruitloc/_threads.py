"""Per-apple work of one pair on two threads.

The matching's OpenCV calls and the compiled fits (:mod:`fruitloc.stereo._kernels`) release
the interpreter lock, so a pair's apples split between two threads run side by side on two
cores; their Python parts still take turns.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")

#: Threads per pair: two where the process may use two cores or more (a third gained nothing
#: measurable on two cores, and the Python between the compiled calls takes turns anyway).
WORKERS = min(2, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
              else os.cpu_count() or 1)
_POOL = ThreadPoolExecutor(max_workers=max(1, WORKERS - 1), thread_name_prefix="fruitloc-apples")


def map_split(fn: Callable[[T], R], items: Sequence[T], min_items: int = 4) -> list[R]:
    """``[fn(x) for x in items]``, the items dealt alternately to :data:`WORKERS` threads (one
    share runs on this thread). Fewer than ``min_items`` run here: a thread's hand-over costs
    more than a few apples gain. An exception of ``fn`` is raised here, as the list would."""
    if WORKERS < 2 or len(items) < min_items:
        return [fn(x) for x in items]
    shares = [items[k::WORKERS] for k in range(WORKERS)]
    others = [_POOL.submit(lambda share=share: [fn(x) for x in share]) for share in shares[1:]]
    results = [[fn(x) for x in shares[0]]] + [job.result() for job in others]
    out: list[R] = [None] * len(items)  # type: ignore[list-item]
    for k, share in enumerate(results):
        out[k::WORKERS] = share
    return out
