"""A second process that segments one view of each stereo pair (``StereoConfig.parallel_views``).

Python threads share one interpreter lock, and the colour segmenters spend most of their time
in small NumPy steps that hold it: on this machine's 2 cores, segmenting the right view on a
second thread beside the left one saved nothing (both views 34.4 ms one after the other, 37.9
ms on two threads), while two processes each ran at the speed of one (19.2 ms alone, 18.3 and
19.9 ms side by side). So the right view goes to a child process: it builds the segmenter from its
registry name, reads each image from shared memory and sends back the instances with each
mask cut to its box and bit-packed; a reader thread here turns each reply into the result of
the request's :class:`~concurrent.futures.Future`, so requests never get out of step with their
replies, whether or not anyone waits for them.

The child is ``python -m fruitloc.pipeline._view_process READ_FD WRITE_FD``: a fresh interpreter that
imports fruitloc only (no fork of this process and its threads, and the user's ``__main__`` is
not run again, as multiprocessing's spawn would). It exits when its request pipe closes, so
it cannot outlive this process.
"""

from __future__ import annotations

import atexit
import os
import pickle
import subprocess
import sys
import threading
from collections import deque
from concurrent.futures import Future
from multiprocessing import resource_tracker, shared_memory
from pathlib import Path

import numpy as np

from fruitloc import errors
from fruitloc.types import Instances

_PROTOCOL = pickle.HIGHEST_PROTOCOL


def _cores() -> int:
    """The cores this process may run on (a container's share, where the OS says so)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


#: Threads of each view's segmenter (its model, OpenCV, BLAS) while the two views run side by
#: side: half the cores each, one on a 2-core computer (docs/tuning.md, *Speed*).
VIEW_THREADS = max(1, _cores() // 2)


def _pack(instances: Instances) -> tuple:
    """Instances -> picklable parts, each mask cut to its box (its whole extent when it
    spills out of the box) and bit-packed."""
    masks = instances.masks
    crops = []
    for box, mask in zip(instances.boxes_xyxy, masks):
        r0, c0 = int(box[1]), int(box[0])
        r1, c1 = int(np.ceil(box[3])), int(np.ceil(box[2]))
        if np.count_nonzero(mask[r0:r1, c0:c1]) != np.count_nonzero(mask):
            rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
            r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        crop = mask[r0:r1, c0:c1]
        crops.append((int(r0), int(c0), crop.shape, np.packbits(crop, axis=None)))
    return (instances.boxes_xyxy, instances.scores, instances.labels, instances.label_names,
            masks.shape, crops)


def _unpack(parts: tuple) -> Instances:
    boxes, scores, labels, label_names, shape, crops = parts
    masks = np.zeros(shape, bool)
    for k, (r0, c0, (h, w), bits) in enumerate(crops):
        masks[k, r0:r0 + h, c0:c0 + w] = np.unpackbits(bits, count=h * w).reshape(h, w)
    return Instances(boxes, masks, scores, labels, label_names)


def _error(kind: str, message: str) -> Exception:
    """The child's exception, as the same fruitloc error class where it was one."""
    cls = getattr(errors, kind, None)
    if isinstance(cls, type) and issubclass(cls, errors.FruitlocError):
        return cls(message)
    return RuntimeError(f"segmenting in the view process failed: {kind}: {message}")


class ViewProcess:
    """A child process running the registered segmenter ``name`` at ``input_scale`` (apples
    only, as :func:`fruitloc.segmentation.stereo_segmenter` builds it); :meth:`submit` is
    thread-safe."""

    def __init__(self, name: str, input_scale: float | None = None) -> None:
        self.name = name
        req_read, req_write = os.pipe()
        res_read, res_write = os.pipe()
        package_root = str(Path(__file__).resolve().parents[2])   # the folder holding fruitloc/
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH")) if p)
        # The child's BLAS on VIEW_THREADS too: OpenBLAS's idle threads spin for a while after
        # a large product, and that spinning takes the parent's cores.
        env.update(dict.fromkeys(("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"),
                                 str(VIEW_THREADS)))
        try:
            self._child = subprocess.Popen(
                [sys.executable, "-m", "fruitloc.pipeline._view_process", str(req_read),
                 str(res_write)],
                pass_fds=(req_read, res_write), stdin=subprocess.DEVNULL, env=env)
        finally:
            os.close(req_read)
            os.close(res_write)
        self._requests = os.fdopen(req_write, "wb")
        self._replies = os.fdopen(res_read, "rb")
        self._lock = threading.Lock()
        self._pending: deque[tuple[Future, shared_memory.SharedMemory]] = deque()
        self._free: list[shared_memory.SharedMemory] = []
        self._failure: Exception | None = None
        self._ready = threading.Event()  # the child has built its segmenter
        self._send((name, input_scale))
        atexit.register(self.close)
        threading.Thread(target=self._read_replies, name=f"fruitloc-view-{name}",
                         daemon=True).start()

    @property
    def alive(self) -> bool:
        return self._failure is None and self._child.poll() is None

    @property
    def ready(self) -> bool:
        """The child has started (imports and segmenter built: about 0.35 s) and is alive."""
        return self._ready.is_set() and self.alive

    def wait_ready(self, timeout_s: float | None = None) -> bool:
        """Wait until :attr:`ready` (or the child failed); returns :attr:`ready`."""
        self._ready.wait(timeout_s)
        return self.ready

    def _send(self, message: object) -> None:
        pickle.dump(message, self._requests, _PROTOCOL)
        self._requests.flush()

    def submit(self, image: np.ndarray) -> Future:
        """Segment ``image`` in the child; the future's result is its :class:`Instances`."""
        image = np.ascontiguousarray(image)
        future: Future = Future()
        with self._lock:
            if self._failure is not None:
                future.set_exception(self._failure)
                return future
            fits = [m for m in self._free if m.size >= image.nbytes]
            memory = fits[0] if fits else shared_memory.SharedMemory(create=True,
                                                                     size=max(1, image.nbytes))
            if fits:
                self._free.remove(memory)
            np.ndarray(image.shape, image.dtype, buffer=memory.buf)[...] = image
            self._pending.append((future, memory))
            try:
                self._send((memory.name, image.shape, image.dtype.str))
            except (OSError, ValueError) as exc:  # the child is gone, or closed here
                self._pending.pop()
                self._free.append(memory)
                future.set_exception(RuntimeError(f"the view process is gone: {exc}"))
        return future

    def _read_replies(self) -> None:
        try:
            status, *body = pickle.load(self._replies)
            if status != "ready":
                raise _error(*body)
            self._ready.set()
            while True:
                status, *body = pickle.load(self._replies)
                with self._lock:
                    future, memory = self._pending.popleft()
                    self._free.append(memory)
                if status == "ok":
                    future.set_result(_unpack(body[0]))
                else:
                    future.set_exception(_error(*body))
        except (EOFError, OSError, pickle.UnpicklingError) as exc:
            failure: Exception = RuntimeError(
                f"the view process for segmenter {self.name!r} exited ({exc!r}; "
                f"exit code {self._child.poll()})")
        except Exception as exc:  # the child could not build the segmenter
            failure = exc
        with self._lock:
            self._failure = failure
            self._ready.set()  # (wait_ready returns; ready stays False)
            while self._pending:
                future, memory = self._pending.popleft()
                self._free.append(memory)
                future.set_exception(failure)

    def close(self) -> None:
        """Stop the child (it exits once its request pipe closes) and free the memory; at exit
        this runs by itself."""
        with self._lock:
            self._failure = self._failure or RuntimeError(f"the view process for {self.name!r} "
                                                          "was closed")
        try:
            self._requests.close()
        except OSError:
            pass
        if not self._ready.is_set():
            self._child.kill()  # still importing: nothing to finish
        try:
            self._child.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self._child.kill()
            self._child.wait()
        with self._lock:
            for memory in self._free + [m for _, m in self._pending]:
                memory.close()
                try:
                    memory.unlink()
                except FileNotFoundError:  # closed twice: the reader thread freed it since
                    pass
            self._free.clear()


_PROCESSES: dict[tuple[str, float | None], ViewProcess] = {}
_PROCESSES_LOCK = threading.Lock()


def view_process(name: str, input_scale: float | None = None) -> ViewProcess | None:
    """The running :class:`ViewProcess` for segmenter ``name`` at ``input_scale``, started on
    first use and shared by every caller; None where child processes cannot be used here (not
    POSIX)."""
    if os.name != "posix":
        return None
    with _PROCESSES_LOCK:
        process = _PROCESSES.get((name, input_scale))
        if process is None or not process.alive:
            process = _PROCESSES[name, input_scale] = ViewProcess(name, input_scale)
        return process


def _serve(read_fd: int, write_fd: int) -> None:
    """The child's loop: build the segmenter, then answer each request until the pipe closes."""
    requests, replies = os.fdopen(read_fd, "rb"), os.fdopen(write_fd, "wb")

    def reply(*message: object) -> None:
        pickle.dump(message, replies, _PROTOCOL)
        replies.flush()

    name, input_scale = pickle.load(requests)
    # Half the cores for OpenCV and onnxruntime: the other half is this process's parent's,
    # segmenting the left view.
    import cv2

    cv2.setNumThreads(VIEW_THREADS)
    try:
        from fruitloc.segmentation import stereo_segmenter

        segmenter = stereo_segmenter(name, threads=VIEW_THREADS, input_scale=input_scale)
    except Exception as exc:  # noqa: BLE001 - sent to the parent, which raises it
        reply("error", type(exc).__name__, str(exc))
        return
    reply("ready")
    attached: dict[str, shared_memory.SharedMemory] = {}
    while True:
        try:
            memory_name, shape, dtype = pickle.load(requests)
        except EOFError:
            break
        memory = attached.get(memory_name)
        if memory is None:
            memory = attached[memory_name] = shared_memory.SharedMemory(name=memory_name)
            # the parent owns it: without this the tracker would unlink it when we exit
            resource_tracker.unregister(memory._name, "shared_memory")  # noqa: SLF001
        image = np.ndarray(shape, np.dtype(dtype), buffer=memory.buf)
        try:
            reply("ok", _pack(segmenter(image)))
        except Exception as exc:  # noqa: BLE001 - sent to the parent, which raises it
            reply("error", type(exc).__name__, str(exc))
        del image
    for memory in attached.values():
        memory.close()


if __name__ == "__main__":
    _serve(int(sys.argv[1]), int(sys.argv[2]))
