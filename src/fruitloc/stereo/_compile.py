"""How the compiled stereo kernels (:mod:`._fit_kernels`, :mod:`._match_kernels`) are built.

They are compiled with numba on first use and cached next to their source (or in numba's
user cache when that is not writable), so only the first run on a machine pays the compile
time (about 20 s); :func:`fruitloc.stereo.warm_up` loads them when a process starts, one process
at a time (:func:`compile_lock`: several compiling into one cache at the same moment can leave
it inconsistent: seen once here, a kernel then failed with "'descr' is NULL"; deleting
``__pycache__/_*_kernels.*`` mends it).
"""

from __future__ import annotations

import contextlib
import hashlib
import tempfile
from pathlib import Path


@contextlib.contextmanager
def compile_lock():
    """An exclusive lock, across the processes of this machine, on this installation's compiled
    kernels: a lock file in the temporary folder, named after the kernels' source folder
    (``fcntl.flock``). No lock where there is no ``fcntl`` (Windows) or the file cannot be
    opened (another user's)."""
    try:
        import fcntl
    except ImportError:
        fcntl = None
    source = str(Path(__file__).resolve().parent)
    path = Path(tempfile.gettempdir()) / (
        f"fruitloc-kernels-{hashlib.sha1(source.encode()).hexdigest()[:12]}.lock")
    try:
        handle = open(path, "a") if fcntl is not None else None
    except OSError:
        handle = None
    if handle is None:
        yield
        return
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)

