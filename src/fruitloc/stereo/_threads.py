"""Compiled per-apple work split over two threads.

The kernels that take all of a pair's apples at once (:func:`fruitloc.stereo._fit_kernels.locate_pairs`,
:func:`~fruitloc.stereo._match_kernels.match_in_bands`) release the interpreter lock, so two
threads can each run one on half of the apples. (Two threads calling the kernels apple by
apple were slower than one, 5.8 -> 7.1 ms for 18 apples' fits: the Python between the calls
took turns on the lock.)
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

#: From this many apples up the work is split over two threads (where there are two cores).
THREADED_ITEMS = 4
_POOL: tuple[int, ThreadPoolExecutor] | None = None  # (the process it belongs to, the pool)


def _two_cores() -> bool:
    """Whether this process may run on two cores or more (its CPU affinity where the system
    has one, as in a container limited to some cores)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (cores or 1) >= 2


def _second_thread() -> ThreadPoolExecutor:
    """A one-thread pool for the other half, made again in a forked child (whose copy of the
    pool has no thread)."""
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid():
        _POOL = (os.getpid(), ThreadPoolExecutor(1, thread_name_prefix="fruitloc-stereo"))
    return _POOL[1]


def both(first: Callable[[], object], second: Callable[[], object]) -> tuple[object, object]:
    """``(first(), second())``, ``second`` on the second thread where there are two cores (for
    work that releases the interpreter lock, as OpenCV's does)."""
    if not _two_cores():
        return first(), second()
    other = _second_thread().submit(second)
    return first(), other.result()


def halves(work: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the items split in two of about equal total ``work``, each half in order: the
    largest first, each to the half with less so far."""
    load, parts = [0.0, 0.0], ([], [])
    for k in np.argsort(-np.asarray(work, np.float64), kind="stable"):
        half = int(load[1] < load[0])
        parts[half].append(k)
        load[half] += work[k]
    return tuple(np.sort(np.array(part, np.int64)) for part in parts)


def run_split(run: Callable[[np.ndarray], tuple], work: np.ndarray) -> tuple:
    """``run(rows)`` for every item: ``run`` takes an int64 array of item indices and returns a
    tuple of arrays with one row per index. From :data:`THREADED_ITEMS` items up (and with two
    cores) the items are split by :func:`halves` of their estimated ``work`` and the halves run
    on two threads; the outputs come back in item order."""
    n = len(work)
    if n < THREADED_ITEMS or not _two_cores():
        return run(np.arange(n))
    first, second = halves(work)
    other = _second_thread().submit(run, second)
    mine, theirs = run(first), other.result()
    rows = np.concatenate((first, second))
    merged = []
    for a, b in zip(mine, theirs):
        out = np.empty((n, *a.shape[1:]), a.dtype)
        out[rows] = np.concatenate((a, b))
        merged.append(out)
    return tuple(merged)
