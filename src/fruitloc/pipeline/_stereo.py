""":class:`StereoLocator`: the papers' binocular pipeline on one stereo pair::

    rectify -> segment both views -> template match + IoU association -> centres (sphere fits
    or feature points) -> Fruit records (positions in the physical left camera's optical frame)

>>> from fruitloc.camera import load_rig
>>> locator = StereoLocator(load_rig("rig.yaml"))                        # doctest: +SKIP
>>> result = locator.locate(cv2.imread("left.png"), cv2.imread("right.png"))  # doctest: +SKIP
>>> [f.position_m for f in result.fruits]                               # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import functools
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from fruitloc._names import DEFAULT_MIN_DEPTH_M, DEFAULT_POINTS, POSE_METHOD_NAMES
from fruitloc.camera import StereoRig
from fruitloc.errors import (FruitlocError, FruitlocWarning, ModelError,
                             checked_diameter_range, expect)
from fruitloc.segmentation import DEFAULT_SEGMENTER, Segmenter, check_image_bgr, stereo_segmenter
from fruitloc.stereo import (
    DEFAULT_MAX_COST,
    DEFAULT_MIN_IOU,
    DEFAULT_RELAXED_MAX_COST,
    DenseConfig,
    StereoMatches,
    localize_pairs,
    match_apples,
    warm_up,
)
from fruitloc.stereo import point_method as _point_method
from fruitloc.stereo._window import drop_duplicates, located_in_window
from fruitloc.stereo._points import SILHOUETTE_METHODS
from fruitloc.types import Fruit, Instances

_VIEW_POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fruitloc-right-view")


def _apples_of(instances: Instances) -> Instances:
    """The apples of a segmenter's output (a calyx class, where there is one, is dropped)."""
    return instances.of_label("apple") if "apple" in instances.label_names else instances


@functools.lru_cache(maxsize=8)
def shared_apple_segmenter(name: str, threads: int | None = None,
                           input_scale: float | None = None) -> Segmenter:
    """One segmenter per registry name, thread cap and input scale (:func:`stereo_segmenter`),
    shared by every locator (a model is loaded once)."""
    return stereo_segmenter(name, threads=threads, input_scale=input_scale)


@dataclass(frozen=True)
class StereoConfig:
    """Settings of :class:`StereoLocator` (the CLI's flags become one of these).

    segmenter : registry name (:data:`fruitloc.segmentation.SEGMENTERS`).
    input_scale : the segmenter's YOLO model runs each view resized by this fraction (None:
        :data:`fruitloc.segmentation.STEREO_INPUT_SCALE` for the shipped model, a model file's
        own input size); choose it so that an apple is 30-60 px at the network.
    points : feature-point method (``two`` paper 001, ``four`` papers 000/002).
    max_match_cost : refuse template matches above this TM_SQDIFF_NORMED cost.
    min_iou : refuse associating a matched box with a right detection below this IoU.
    masked_template : compare only the apple's own pixels when template matching (False: the
        whole box, as paper 000; leaves and background inside the box then raise the cost).
    two_way : match the right apples left over back into the left image (False: the paper's
        single left-to-right pass).
    second_chance : pair a match refused by its cost (up to ``DEFAULT_RELAXED_MAX_COST``) when
        its box overlaps an untaken right detection by IoU >= ``DEFAULT_RELAXED_MIN_IOU``
        (:func:`fruitloc.stereo.match_apples`' ``relaxed_*``; False: the paper's single gate).
    border_cut : where the image border cuts an apple in one view only, associate it by the
        IoU with the other view's box cut at the same place
        (:func:`fruitloc.stereo.border_cut_iou`; False: the paper's plain IoU).
    mask_overlap : pair left apples whose template match was refused with right detections
        left over, by the cost over the pixels both views' masks cover
        (:func:`fruitloc.stereo.overlap_cost`: an apple each view sees a different part of;
        False: they stay ``left_only``).
    parallel_views : segment the right view in a second process while the left one runs
        here (:mod:`fruitloc.pipeline._view_process`: the two views then take the time of one
        on two cores, each view's model on half the cores); a segmenter passed to
        :class:`StereoLocator` as an object runs on a second thread instead, which saves
        time only where it releases Python's lock (onnxruntime does; the colour rules mostly
        do not).
    window_fallback : silhouette methods only: left apples matched in the right image but not
        paired (``unmatched``, or ``left_only`` at a cost up to ``DEFAULT_RELAXED_MAX_COST``)
        are fitted to the right detections' outline inside the matched box
        (:func:`fruitloc.stereo._window.located_in_window`; False: they stay dropped, as in the
        papers).
    min_depth_m : nearest apple depth searched for, metres: the matching band ends at the
        disparity ``fx B / min_depth_m`` instead of the image's left edge (papers 000/001 search
        the whole row); None searches the whole row. 0.3 m is nearer than a picking arm works.
    pose : also each apple's pose, the unit vector from its centre to its calyx basin where
        the shipped calyx stage finds the basin in both views (:mod:`fruitloc.pipeline._pose`;
        ``Fruit.pose``, None elsewhere).
    pose_method : how (:class:`fruitloc.rgbd.PoseMethod` or its name): ``robust`` (default),
        the plane of the basin's rim on the fitted sphere; ``paper004``, its triangulated
        centroid.
    dense : the block matching of ``points="dense"``
        (:class:`fruitloc.stereo.DenseConfig`: SGBM at half resolution by default).
    diameter_range_m : your orchard's apple diameters ``(smallest, largest)``, metres: a
        located apple outside them is dropped (``StereoResult.off_size``): a leaf or branch
        the detector took for an apple, or a pair matched at the wrong depth, whose angular
        size then gives the wrong diameter. The smallest applies to the silhouette methods
        only (the feature points' width shrinks under occlusion). None (default) keeps every
        apple the fits accept (40-110 mm).
    """

    segmenter: str = DEFAULT_SEGMENTER
    input_scale: float | None = None
    points: str = DEFAULT_POINTS
    max_match_cost: float = DEFAULT_MAX_COST
    min_iou: float = DEFAULT_MIN_IOU
    masked_template: bool = True
    two_way: bool = True
    second_chance: bool = True
    border_cut: bool = True
    parallel_views: bool = True
    min_depth_m: float | None = DEFAULT_MIN_DEPTH_M
    window_fallback: bool = True
    mask_overlap: bool = True
    pose: bool = False
    pose_method: str = "robust"
    dense: DenseConfig = field(default_factory=DenseConfig)
    diameter_range_m: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        expect(getattr(self.pose_method, "value", self.pose_method) in POSE_METHOD_NAMES,
               f"a pose_method among {list(POSE_METHOD_NAMES)}", repr(self.pose_method))
        _point_method(self.points)  # unknown names fail here, listing the valid ones
        expect(0 <= self.max_match_cost <= 1, "max_match_cost in [0, 1]", self.max_match_cost)
        expect(0 <= self.min_iou <= 1, "min_iou in [0, 1]", self.min_iou)
        expect(self.min_depth_m is None or self.min_depth_m > 0, "min_depth_m > 0 or None",
               self.min_depth_m)
        object.__setattr__(self, "diameter_range_m",
                           checked_diameter_range(self.diameter_range_m))


@dataclass(frozen=True, eq=False)
class StereoResult:
    """Everything :meth:`StereoLocator.locate` found on one pair.

    ``fruits`` are the localized apples; ``matches`` holds the three kinds of dropped apples
    (paper 000 s2.5); ``timing_ms`` the wall time of each stage; the rectified images and both
    views' instances are kept for drawing (:func:`fruitloc.viz.annotate_stereo`).
    """

    fruits: list[Fruit]
    matches: StereoMatches
    left: Instances
    right: Instances
    left_rect: np.ndarray
    right_rect: np.ndarray
    timing_ms: dict[str, float] = field(default_factory=dict)
    failed: tuple[int, ...] = ()  # left indices paired but not localized (disparity <= 0, or
    #                               silhouettes that are not one apple)
    duplicates: tuple[int, ...] = ()  # left indices whose apple another pair already reported
    windowed: tuple[int, ...] = ()  # left_only / unmatched left indices located without a right
    #                                 detection (StereoConfig.window_fallback)
    off_size: tuple[int, ...] = ()  # left indices located outside StereoConfig.diameter_range_m

    @property
    def left_only(self) -> tuple[int, ...]:
        """Left apples dropped for a refused template match (not those ``windowed``)."""
        return tuple(i for i in self.matches.left_only if i not in self.windowed)

    @property
    def unmatched(self) -> tuple[int, ...]:
        """Left apples matched but not detected on the right (not those ``windowed``)."""
        return tuple(i for i in self.matches.unmatched if i not in self.windowed)

    @property
    def rejected(self) -> dict[str, int]:
        """Dropped apples by reason; a ``windowed`` apple is no longer counted as dropped."""
        return {"left_only": len(self.left_only), "right_only": self.matches.n_right_only,
                "unmatched": len(self.unmatched), "unlocalized": len(self.failed),
                "duplicates": len(self.duplicates), "off_size": len(self.off_size)}


class _Stopwatch:
    def __init__(self) -> None:
        self.ms: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str):
        start = time.perf_counter()
        yield
        self.ms[name] = self.ms.get(name, 0.0) + (time.perf_counter() - start) * 1e3


def locator_segmenter(config: StereoConfig) -> Segmenter:
    """The shared segmenter that a :class:`StereoLocator` of ``config`` runs on the left view:
    with ``parallel_views`` on half the cores (the right view's process has the other half)."""
    # (imported here: the child runs that module as __main__, which must not be imported
    # before it by this package's __init__)
    from fruitloc.pipeline._view_process import VIEW_THREADS

    return shared_apple_segmenter(config.segmenter,
                                  VIEW_THREADS if config.parallel_views else None,
                                  config.input_scale)


class StereoLocator:
    """Locate apples in stereo pairs from one calibrated rig.

    Parameters
    ----------
    rig : the calibrated :class:`~fruitloc.camera.StereoRig`.
    config : :class:`StereoConfig`.
    segmenter : optional callable ``(image_bgr) -> Instances`` used instead of
        ``config.segmenter`` (for a model already loaded, or a test double).
    """

    def __init__(self, rig: StereoRig, config: StereoConfig = StereoConfig(), *,
                 segmenter: Segmenter | Callable[[np.ndarray], Instances] | None = None) -> None:
        self.rig = rig
        self.config = config
        # (imported here: the child runs that module as __main__, which must not be imported
        # before it by this package's __init__)
        from fruitloc.pipeline._view_process import view_process

        self.segmenter = segmenter if segmenter is not None else locator_segmenter(config)
        # started now, so that its imports overlap with whatever the caller does next
        self._view_process = (view_process(config.segmenter, config.input_scale)
                              if segmenter is None and config.parallel_views else None)
        _ = self.rig.rectification  # compute remap tables once, not on the first pair
        warm_up()  # load the compiled stages, likewise (once per process)
        self._calyx_stage = None
        if config.pose:
            from fruitloc.segmentation import shipped_calyx_stage

            self._calyx_stage = shipped_calyx_stage(lambda image: Instances.empty(image.shape[:2]))
            expect(self._calyx_stage is not None, "the shipped calyx model for pose=True",
                   "none in this installation", ModelError)

    def wait_ready(self, timeout_s: float | None = None) -> bool:
        """Wait until the view process (``parallel_views``) has started, about 0.35 s after the
        locator was made; until then pairs are segmented here, the right view on a thread. A
        node that times its first pairs calls this once first. True when the process is
        running; False where there is none (a segmenter object, ``parallel_views`` off, not
        POSIX) or it failed to start."""
        return self._view_process is not None and self._view_process.wait_ready(timeout_s)

    def _max_disparity_px(self) -> float | None:
        """The disparity of the nearest depth searched for (None: no limit)."""
        if self.config.min_depth_m is None:
            return None
        rect = self.rig.rectification
        return float(rect.fx_px * rect.baseline_m / self.config.min_depth_m)

    def _apples(self, image: np.ndarray) -> Instances:
        return _apples_of(self.segmenter(image))

    def _both_views(self, left_rect: np.ndarray, right_rect: np.ndarray
                    ) -> tuple[Instances, Instances]:
        """Both views' apples, the right one segmented beside the left (``parallel_views``):
        in the view process once it has started, on a thread until then (so a single pair
        does not wait for it)."""
        process = self._view_process
        if process is not None and not process.alive:  # it died: start another one
            from fruitloc.pipeline._view_process import view_process

            process = self._view_process = view_process(self.config.segmenter,
                                                        self.config.input_scale)
        elsewhere = process is not None and process.ready
        right_job = (process.submit(right_rect) if elsewhere
                     else _VIEW_POOL.submit(self._apples, right_rect))
        left = self._apples(left_rect)
        try:
            return left, _apples_of(right_job.result())
        except RuntimeError as exc:
            if not elsewhere or isinstance(exc, FruitlocError):
                raise
            # the process failed, not the segmenter: this pair is still segmented here
            warnings.warn(f"{exc}; segmenting the right view in this process", RuntimeWarning,
                          stacklevel=3)
            return left, self._apples(right_rect)

    def stream(self, source, *, max_frames: int | None = None):
        """Localize the pairs of ``source`` as they come (a generator of ``(name,
        StereoResult)``): a folder of pairs, a side-by-side stereo video file, or a UVC
        side-by-side camera by index or ``/dev/videoN``
        (:func:`fruitloc.pipeline._sources.stereo_frames`). ``max_frames`` bounds a camera's
        endless stream; stop iterating to stop it otherwise.

        >>> for name, result in locator.stream("pairs/"):        # doctest: +SKIP
        ...     print(name, [f.position_m for f in result.fruits])
        """
        from fruitloc.pipeline._sources import stereo_frames

        expect(max_frames is None or (isinstance(max_frames, int) and max_frames >= 0),
               "max_frames as None or an integer >= 0", repr(max_frames))
        for k, (name, left, right) in enumerate(stereo_frames(source, self.rig.image_wh)):
            if max_frames is not None and k >= max_frames:
                return
            try:
                result = self.locate(left, right)
            except FruitlocError as exc:   # a pair of another size, ...: said, and on we go
                warnings.warn(f"skipped {name}: {exc}", FruitlocWarning, stacklevel=2)
                continue
            yield name, result

    def locate(self, left_bgr: np.ndarray, right_bgr: np.ndarray) -> StereoResult:
        """Localize every apple seen in both views of one (unrectified) pair.

        Returns positions in metres in the physical left camera's optical frame.
        Raises :class:`~fruitloc.errors.InputError` / ``CalibrationError`` for images that are
        not BGR uint8 or not the rig's size.
        """
        check_image_bgr(left_bgr)
        check_image_bgr(right_bgr)
        clock = _Stopwatch()
        start = time.perf_counter()
        with clock.stage("rectify"):
            left_rect, right_rect = self.rig.rectify(left_bgr, right_bgr)
        with clock.stage("segment"):
            if self.config.parallel_views:
                left, right = self._both_views(left_rect, right_rect)
            else:
                left, right = self._apples(left_rect), self._apples(right_rect)
        with clock.stage("match"):
            matches = match_apples(left_rect, right_rect, left.boxes_xyxy, right.boxes_xyxy,
                                   max_cost=self.config.max_match_cost, min_iou=self.config.min_iou,
                                   left_masks=left.masks if self.config.masked_template else None,
                                   right_masks=right.masks if self.config.masked_template else None,
                                   two_way=self.config.two_way,
                                   relaxed_max_cost=(DEFAULT_RELAXED_MAX_COST
                                                     if self.config.second_chance else 0.0),
                                   border_cut=self.config.border_cut,
                                   mask_overlap=self.config.mask_overlap,
                                   max_disparity_px=self._max_disparity_px())
        rect = self.rig.rectification
        fruits, failed = [], []
        with clock.stage("localize"):
            located = localize_pairs(matches.pairs, left.masks, right.masks, left.boxes_xyxy,
                                     right.boxes_xyxy, rect, method=self.config.points,
                                     left_image=left_rect, right_image=right_rect,
                                     dense=self.config.dense)
            for pair, loc in zip(matches.pairs, located):
                if not loc:
                    failed.append(pair.left)
                    continue
                fruits.append(loc.to_fruit(
                    len(fruits), score=min(left.scores[pair.left], right.scores[pair.right]),
                    box_left=left.boxes_xyxy[pair.left], box_right=right.boxes_xyxy[pair.right],
                    left_index=pair.left, right_index=pair.right))
            windowed = []
            if self.config.window_fallback and _point_method(self.config.points) in SILHOUETTE_METHODS:
                windowed = located_in_window(left, right, matches, rect, len(fruits),
                                             left_rect, right_rect, self.config.points)
            fruits, duplicates = drop_duplicates(fruits + windowed)
            fruits, off_size = self._sized(fruits)
        if self._calyx_stage is not None:
            from fruitloc.pipeline._pose import with_stereo_poses

            with clock.stage("pose"):
                fruits = with_stereo_poses(fruits, left, right, left_rect, right_rect, rect,
                                           self._calyx_stage, self.config.pose_method)
        clock.ms["total"] = (time.perf_counter() - start) * 1e3
        return StereoResult(fruits, matches, left, right, left_rect, right_rect,
                            {k: round(v, 3) for k, v in clock.ms.items()}, tuple(failed),
                            tuple(f.left_index for f in duplicates),
                            tuple(f.left_index for f in windowed),
                            tuple(f.left_index for f in off_size))

    def _sized(self, fruits: list[Fruit]) -> tuple[list[Fruit], list[Fruit]]:
        """(apples within ``config.diameter_range_m``, renumbered; those outside)."""
        if self.config.diameter_range_m is None:
            return fruits, []
        smallest, largest = self.config.diameter_range_m
        if _point_method(self.config.points) not in SILHOUETTE_METHODS:
            smallest = 0.0
        sized = [smallest <= f.diameter_m <= largest for f in fruits]
        keep = [f for f, ok in zip(fruits, sized) if ok]
        return ([dataclasses.replace(f, id=k) for k, f in enumerate(keep)],
                [f for f, ok in zip(fruits, sized) if not ok])
