"""A YOLO-seg training set from real box-labelled tiles (pseudo-masks) and synthetic views.

:func:`build_yolo_seg_dataset` writes an Ultralytics dataset folder::

    OUT/data.yaml                 path (absolute), train: images/train, val: images/val,
                                  names: {0: apple, 1: calyx}
    OUT/images/{train,val}/NAME   real tiles as symbolic links to the source (copied where
                                  links fail), synthetic views as JPEG
    OUT/labels/{train,val}/NAME.txt
                                  one line per instance: ``cls x1 y1 x2 y2 ...``, polygon
                                  vertices normalised to the image (0..1)
    OUT/build.json                the config it was built from (a build is reused only when
                                  this matches)

Sources:

- **real** (``real_root``, an applebbch81-style folder: ``train.txt``/``val.txt`` list
  ``images/NAME.jpg``, ``labels/NAME.txt`` hold YOLO boxes ``0 cx cy w h``): the ``train.txt``
  tiles go to ``train`` and the ``val.txt`` tiles to ``val`` (for monitoring only; the split is
  the source's, by photo, never re-split by tile). Each box becomes an ``apple`` polygon from
  its pseudo-mask (:func:`fruitloc.datasets._pseudo_masks.pseudo_masks`), its extent set to the
  labelled box (:func:`polygon_onto_box`). Real tiles have no calyx labels.
- **synthetic** (``synthetic_count`` scenes from :func:`fruitloc.synth.sample_stereo_scene`,
  seeds ``scene_seed(synthetic_seed, k)``): the left view only, rendered directly at
  ``tile_px`` x ``tile_px`` (the sampler scales the focal length with the width, so apples
  come out 30-90 px across, like applebbch81's boxes: 37-79 px from the 10th to the 90th
  percentile), with exact ``apple`` (visible mask) and ``calyx`` (visible basin) polygons. They
  go to ``train``; ``synthetic_val_count`` more (seeds after the training ones) go to ``val``.
- **synthetic crops** (``crop_px`` set, for the calyx stage
  :class:`fruitloc.segmentation._calyx.CalyxCropSegmenter`): instead of whole views, one
  ``crop_px`` square crop per apple with at least ``MIN_CROP_APPLE_PIXELS`` visible pixels
  (:func:`~fruitloc.segmentation._calyx.crop_affine` of its visible box, jittered by up to
  ``CROP_JITTER`` of the crop side in position and scale, as a detector's box would be), with
  the ``calyx`` polygons of every calyx in the crop. Real tiles cannot be used (their calyxes
  are unlabelled), so ``real_root`` must be None.
- **carved scenes** (``carved_fraction`` of the synthetic scenes, spread evenly): the colour
  image of :func:`fruitloc.synth.render_rgbd` (exact depth, not used) of
  :func:`fruitloc.synth.sample_rgbd_scene` at ``tile_px`` square instead, whose apples have a
  real calyx basin and a stalk cavity cut into them: basins seen obliquely and partly, and
  stalk cavities that are not calyxes, which the stereo renderer's shaded spheres never show.

Real tiles are read with :func:`fruitloc.datasets.read_yolo`. Polygons: the largest outer
outline of each mask on its pixel edges (:func:`fruitloc.datasets.mask_polygon`),
simplified by ``cv2.approxPolyDP`` with ``POLYGON_EPSILON_PX``. A visible part split in two by an occluder
keeps only its larger piece (a limit of the one-polygon-per-line format as used here).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from fruitloc._io import atomic_dir
from fruitloc.errors import InputError, expect

CLASS_NAMES = ("apple", "calyx")
APPLE_CLASS, CALYX_CLASS = 0, 1
# Light polygon simplification: vertices may move this far (pixels) off the outline. Half a
# pixel gave ellipses of 10 to 1,484 px back exactly when rasterised as pycocotools does (small
# discs: IoU >= 0.95, tests/datasets/test_mask_polygon.py); 1 px gave a 20 px ellipse back with
# IoU 0.8.
POLYGON_EPSILON_PX = 0.5
# Instances smaller than this many pixels are not labelled (a few-pixel sliver of an apple or
# a calyx seen edge-on is no training signal; the real boxes' 1st percentile is ~20 px across).
MIN_APPLE_PIXELS = 30
MIN_CALYX_PIXELS = 12
MIN_CROP_APPLE_PIXELS = 150
MIN_CROP_CALYX_PIXELS = 30
CROP_JITTER = 0.08
SYNTH_JPEG_QUALITY = 92
LIGHTINGS = ("day", "overcast", "night")
BUILD_FILE = "build.json"
# Raised whenever the labels written for the same config change, so an older build is rebuilt
# (2: real polygons stretched onto their labelled boxes; 3: polygons on the pixel edges, not
# through the edge pixels' centres, and simplified by half a pixel, not one).
LABELS_VERSION = 3


@dataclass(frozen=True)
class YoloSegDataConfig:
    """What goes into a YOLO-seg dataset.

    Attributes
    ----------
    real_root : folder of the real tiles (``train.txt``, ``val.txt``, ``images/``,
        ``labels/``), or None for synthetic only.
    more_real_roots : further folders of the same layout (applebbch76 beside applebbch81),
        each split as ``real_root`` is.
    real_train_limit, real_val_limit : use only the first N tiles of ``train.txt`` /
        ``val.txt`` (None: all), for quick runs.
    real_train_repeats : times each root's ``train.txt`` tiles appear in an epoch, one count
        per root in the order ``real_root``, ``*more_real_roots`` (empty: once each); a repeat
        is a second link to the tile, ``dup{r}_`` before its name, with the same labels.
    synthetic_count : synthetic training views; ``synthetic_val_count`` more for ``val``.
    synthetic_seed : batch seed of the synthetic scenes.
    lightings, varieties : synthetic view ``k`` is lit by ``lightings[k % L]`` and its apples
        are ``varieties[(k // L) % V]`` (:class:`fruitloc.synth.Lighting`,
        :class:`fruitloc.synth.Variety` names).
    camera_effects : synthetic views with white balance, vignetting, blur and JPEG drawn per
        view (:func:`fruitloc.synth.sample_stereo_scene`).
    tile_px : side of the synthetic views, pixels (the real tiles are 640).
    pseudo_mask_method : ``grabcut``, ``colour`` or ``ellipse``.
    crop_px : None for whole views; else one crop of this side per apple (calyx stage).
    crop_min_apple_px, crop_min_calyx_px : with ``crop_px``, an apple gets a crop from this
        many visible pixels in the view, and a calyx a label from this many pixels in the crop
        (defaults :data:`MIN_CROP_APPLE_PIXELS`, :data:`MIN_CROP_CALYX_PIXELS`).
    carved_fraction : share (0..1) of the synthetic scenes rendered with carved apples
        (:func:`is_carved`).
    """

    real_root: str | None = None
    more_real_roots: tuple[str, ...] = ()
    real_train_limit: int | None = None
    real_val_limit: int | None = None
    real_train_repeats: tuple[int, ...] = ()
    synthetic_count: int = 0
    synthetic_val_count: int = 0
    synthetic_seed: int = 0
    tile_px: int = 640
    pseudo_mask_method: str = "grabcut"
    sampling_options: dict = field(default_factory=dict)
    lightings: tuple[str, ...] = LIGHTINGS
    varieties: tuple[str, ...] = ("red",)
    camera_effects: bool = False
    crop_px: int | None = None
    crop_min_apple_px: int = MIN_CROP_APPLE_PIXELS
    crop_min_calyx_px: int = MIN_CROP_CALYX_PIXELS
    carved_fraction: float = 0.0

    def __post_init__(self) -> None:
        for name in ("synthetic_count", "synthetic_val_count", "synthetic_seed", "tile_px",
                     "crop_min_apple_px", "crop_min_calyx_px"):
            v = getattr(self, name)
            expect(isinstance(v, int) and not isinstance(v, bool) and v >= 0,
                   f"{name} as an integer >= 0", repr(v))
        for name in ("real_train_limit", "real_val_limit"):
            v = getattr(self, name)
            expect(v is None or (isinstance(v, int) and v >= 0), f"{name} as None or an "
                   "integer >= 0", repr(v))
        expect(self.tile_px >= 32, "tile_px >= 32", self.tile_px)
        expect(isinstance(self.carved_fraction, (int, float)) and not isinstance(
            self.carved_fraction, bool) and 0 <= self.carved_fraction <= 1,
            "carved_fraction as a number in [0, 1]", repr(self.carved_fraction))
        expect(self.crop_px is None or (isinstance(self.crop_px, int) and self.crop_px >= 32),
               "crop_px as None or an integer >= 32", repr(self.crop_px))
        expect(self.crop_px is None or self.real_root is None, "real_root None with crop_px "
               "(real tiles have no calyx labels)", self.real_root)
        expect(isinstance(self.more_real_roots, (tuple, list))
               and all(isinstance(r, str) for r in self.more_real_roots),
               "more_real_roots as a list of folder paths", repr(self.more_real_roots))
        expect(not self.more_real_roots or self.real_root is not None,
               "real_root set when more_real_roots is", repr(self.more_real_roots))
        object.__setattr__(self, "more_real_roots", tuple(self.more_real_roots))
        repeats = self.real_train_repeats
        n_roots = 0 if self.real_root is None else 1 + len(self.more_real_roots)
        expect(isinstance(repeats, (tuple, list)) and all(
            isinstance(r, int) and not isinstance(r, bool) and r >= 1 for r in repeats),
            "real_train_repeats as a list of integers >= 1", repr(repeats))
        expect(len(repeats) in (0, n_roots), f"real_train_repeats empty or one count per real "
               f"root ({n_roots})", repr(repeats))
        object.__setattr__(self, "real_train_repeats", tuple(repeats))
        from fruitloc.synth import Lighting, Variety

        for name, kind in (("lightings", Lighting), ("varieties", Variety)):
            values = getattr(self, name)
            expect(isinstance(values, (tuple, list)) and len(values) > 0,
                   f"{name} as a non-empty list", repr(values))
            object.__setattr__(self, name, tuple(kind.parse(v, name).value for v in values))


# ------------------------------------------------------------------------------ polygons

def simplified_polygon(mask: np.ndarray,
                       epsilon_px: float = POLYGON_EPSILON_PX) -> np.ndarray | None:
    """The outer contour of a bool (H, W) mask's largest blob
    (:func:`fruitloc.datasets.mask_polygon`) simplified by ``cv2.approxPolyDP(epsilon_px)``:
    float (K, 2) pixel vertices ``(u, v)``, or None when fewer than 3 remain."""
    from fruitloc.datasets import mask_polygon

    poly = mask_polygon(mask)
    if poly is None:
        return None
    poly = cv2.approxPolyDP(poly.astype(np.float32).reshape(-1, 1, 2), epsilon_px, True)
    poly = poly.reshape(-1, 2).astype(np.float64)
    return poly if len(poly) >= 3 else None


def polygon_onto_box(polygon: np.ndarray, box_xyxy) -> np.ndarray:
    """``polygon`` (K, 2) scaled and moved per axis so that its extent is ``box_xyxy`` exactly.

    Ultralytics derives each training box from its polygon's extent, and a pseudo-mask need
    not reach every side of the labelled box it was made from."""
    lo, hi = polygon.min(axis=0), polygon.max(axis=0)
    box = np.asarray(box_xyxy, np.float64)
    scale = (box[2:] - box[:2]) / np.maximum(hi - lo, 1e-9)
    return box[:2] + (polygon - lo) * scale


def polygon_line(cls: int, polygon: np.ndarray, size_wh: tuple[int, int]) -> str:
    """One YOLO-seg label line ``cls x1 y1 ...``, vertices ``(u, v)`` divided by the image size
    ``(W, H)`` and clipped to [0, 1]: pixel-edge coordinates, as in COCO (Ultralytics'
    COCO converter divides COCO's polygons by the image size and nothing else)."""
    w, h = size_wh
    xy = polygon / np.array([w, h], np.float64)
    xy = np.clip(xy, 0.0, 1.0)
    return f"{cls} " + " ".join(f"{v:.6f}" for v in xy.reshape(-1))


def _label_lines(masks: Iterable[np.ndarray], cls: int, min_pixels: int,
                 size_wh: tuple[int, int]) -> list[str]:
    lines = []
    for m in masks:
        if m.sum() < min_pixels:
            continue
        poly = simplified_polygon(m)
        if poly is not None:
            lines.append(polygon_line(cls, poly, size_wh))
    return lines


# ------------------------------------------------------------------------------ sources

def _real_split(root: Path, list_name: str, limit: int | None):
    """The labelled images of ``root/list_name`` (the datasets package's YOLO reader), the
    first ``limit`` of them; a file it could not read raises."""
    from fruitloc.datasets import read_yolo

    path = root / list_name
    expect(path.is_file(), f"a split list {list_name} in {root}", "no such file")
    dataset = read_yolo(path)
    if dataset.skipped:
        bad = dataset.skipped[0]
        raise InputError(f"expected every tile of {path} readable, got {len(dataset.skipped)} "
                         f"not, e.g. {bad.path}: {bad.error}")
    images = list(dataset.images)
    return images if limit is None else images[:limit]


def _link_or_copy(src: Path, dst: Path) -> None:
    try:
        os.symlink(src.resolve(), dst)
    except OSError:
        shutil.copy2(src, dst)


def _write_real(images: list, split: str, out: Path, method: str, progress: bool,
                repeats: list[int] | None = None) -> int:
    """Each tile's image link and pseudo-mask labels (``repeats[i]`` times for tile ``i``:
    ``real_`` and then ``dup1_``, ``dup2_``... names); the label lines written."""
    from fruitloc.datasets._pseudo_masks import pseudo_masks

    n_lines = 0
    repeats = repeats or [1] * len(images)
    for labelled, times in tqdm(zip(images, repeats), total=len(images), desc=f"real {split}",
                                unit="tile", disable=not progress):
        img_path = Path(labelled.image_path)
        image = cv2.imread(str(img_path), cv2.IMREAD_COLOR)
        if image is None:
            raise InputError(f"expected an image at {img_path}, got a missing or unreadable file")
        h, w = image.shape[:2]
        boxes = np.array([a.box_xyxy for a in labelled.annotations], np.float64).reshape(-1, 4)
        masks = pseudo_masks(image, boxes, method=method)
        lines = [polygon_line(APPLE_CLASS, polygon_onto_box(poly, box), (w, h))
                 for box, m in zip(boxes, masks)
                 if (poly := simplified_polygon(m)) is not None]
        text = "".join(f"{ln}\n" for ln in lines)
        for prefix in ["real"] + [f"dup{r}" for r in range(1, times)]:
            name = f"{prefix}_{img_path.stem}"
            _link_or_copy(img_path, out / "images" / split / f"{name}{img_path.suffix}")
            (out / "labels" / split / f"{name}.txt").write_text(text)
            n_lines += len(lines)
    return n_lines


def is_carved(k: int, carved_fraction: float) -> bool:
    """Whether synthetic scene ``k`` is rendered with carved apples: every scene where
    ``floor(k * carved_fraction)`` steps up, so the carved ones are spread evenly."""
    return int((k + 1) * carved_fraction) > int(k * carved_fraction)


def _render_left(seed: int, tile_px: int, lighting: str, carved: bool = False,
                 **sampling_options):
    """(number of apples, BGR view, apple label map, calyx label map) of one scene."""
    from fruitloc.synth import (render_rgbd, render_stereo, sample_rgbd_scene,
                                sample_stereo_scene)

    rng = np.random.default_rng([seed, 1])
    if carved:
        scene = sample_rgbd_scene(seed, image_wh=(tile_px, tile_px), lighting=lighting,
                                  **sampling_options)
        render = render_rgbd(scene, rng, depth_model=None)
        return len(scene.apples), render.color, render.apple_visible, render.calyx_visible
    scene = sample_stereo_scene(seed, image_wh=(tile_px, tile_px), lighting=lighting,
                                **sampling_options)
    render = render_stereo(scene, rng)
    return len(scene.apples), render.left, render.left_visible, render.left_calyx


def synthetic_view(seed: int, tile_px: int, lighting: str, carved: bool = False,
                   **sampling_options):
    """Render one synthetic scene; returns (left image BGR, apple masks list, calyx masks list)."""
    n, image, apples, calyxes = _render_left(seed, tile_px, lighting, carved, **sampling_options)
    ids = range(1, n + 1)
    return image, [apples == i for i in ids], [calyxes == i for i in ids]


def synthetic_crops(seed: int, tile_px: int, crop_px: int, lighting: str,
                    min_apple_px: int = MIN_CROP_APPLE_PIXELS, carved: bool = False,
                    **sampling_options):
    """Render one synthetic scene and cut a jittered crop around each apple with at least
    ``min_apple_px`` visible; returns a list of (crop BGR, calyx masks in the crop)."""
    from fruitloc.segmentation._calyx import CROP_SCALE, crop_affine, cut_crop
    from fruitloc.types import boxes_from_masks

    n, image, apples, calyxes = _render_left(seed, tile_px, lighting, carved, **sampling_options)
    rng = np.random.default_rng([seed, 2])
    visible = np.array([apples == i for i in range(1, n + 1)]).reshape(-1, tile_px, tile_px)
    crops = []
    for box, mask in zip(boxes_from_masks(visible), visible):
        if mask.sum() < min_apple_px:
            continue
        jitter = rng.uniform(-CROP_JITTER, CROP_JITTER, 3)
        affine = crop_affine(box, crop_px, CROP_SCALE * (1 + jitter[0]), tuple(jitter[1:]))
        calyx = cut_crop(calyxes, affine, crop_px, nearest=True, pad_value=0)
        crops.append((cut_crop(image, affine, crop_px),
                      [calyx == i for i in np.unique(calyx[calyx > 0])]))
    return crops


def _write_synthetic(indices: range, split: str, out: Path, config: YoloSegDataConfig,
                     progress: bool) -> int:
    from fruitloc.synth import scene_seed

    n_lines = 0
    for k in tqdm(indices, desc=f"synthetic {split}", unit="view", disable=not progress):
        s = scene_seed(config.synthetic_seed, k)
        lighting = config.lightings[k % len(config.lightings)]
        options = {**config.sampling_options, "camera_effects": config.camera_effects,
                   "variety": config.varieties[(k // len(config.lightings)) % len(config.varieties)],
                   "carved": is_carved(k, config.carved_fraction)}
        if config.crop_px is None:
            size = (config.tile_px, config.tile_px)
            image, apples, calyxes = synthetic_view(s, config.tile_px, lighting, **options)
            samples = [(f"synth_{k:05d}", image,
                        _label_lines(apples, APPLE_CLASS, MIN_APPLE_PIXELS, size)
                        + _label_lines(calyxes, CALYX_CLASS, MIN_CALYX_PIXELS, size))]
        else:
            size = (config.crop_px, config.crop_px)
            samples = [(f"synth_{k:05d}_{i:02d}", image,
                        _label_lines(calyxes, CALYX_CLASS, config.crop_min_calyx_px, size))
                       for i, (image, calyxes) in enumerate(synthetic_crops(
                           s, config.tile_px, config.crop_px, lighting,
                           config.crop_min_apple_px, **options))]
        for name, image, lines in samples:
            if not cv2.imwrite(str(out / "images" / split / f"{name}.jpg"), image,
                               [cv2.IMWRITE_JPEG_QUALITY, SYNTH_JPEG_QUALITY]):
                raise OSError(f"could not write {out / 'images' / split / name}.jpg")
            (out / "labels" / split / f"{name}.txt").write_text(
                "".join(f"{ln}\n" for ln in lines))
            n_lines += len(lines)
    return n_lines


# ------------------------------------------------------------------------------ builder

def data_yaml_text(root: Path) -> str:
    """The Ultralytics ``data.yaml`` of a dataset folder ``root`` (absolute path)."""
    names = "\n".join(f"  {i}: {n}" for i, n in enumerate(CLASS_NAMES))
    return (f"# fruitloc YOLO-seg dataset (fruitloc.train._data)\npath: {root.resolve()}\n"
            f"train: images/train\nval: images/val\nnames:\n{names}\n")


def build_yolo_seg_dataset(out_dir: str | os.PathLike, config: YoloSegDataConfig, *,
                           progress: bool = True) -> Path:
    """Write (or reuse) the YOLO-seg dataset of ``config`` in ``out_dir``; returns its
    ``data.yaml``.

    The folder is built in a temporary sibling and renamed into place, so an interrupted build
    leaves nothing half-written; an existing folder whose ``build.json`` records the same
    config and ``LABELS_VERSION`` is reused as it is, any other is replaced. A progress bar
    shows on a terminal only.

    Raises
    ------
    InputError
        When ``real_root`` lacks ``train.txt`` / ``val.txt`` or a listed tile is unreadable,
        or when the config gives no images at all.
    """
    expect(isinstance(config, YoloSegDataConfig), "a YoloSegDataConfig", type(config).__name__)
    out = Path(out_dir).absolute()
    record = {"config": asdict(config), "class_names": list(CLASS_NAMES),
              "labels_version": LABELS_VERSION}
    if (out / BUILD_FILE).is_file() and (out / "data.yaml").is_file():
        built = json.loads((out / BUILD_FILE).read_text())
        # A build from before an option existed had that option's default.
        defaults = json.loads(json.dumps(asdict(YoloSegDataConfig())))
        built["config"] = {**defaults, **built.get("config", {})}
        if {k: built.get(k) for k in record} == json.loads(json.dumps(record)):
            return out / "data.yaml"
    real_train: list = []
    train_repeats: list[int] = []
    real_val: list = []
    roots = [config.real_root, *config.more_real_roots] if config.real_root is not None else []
    for root, times in zip(map(Path, roots), config.real_train_repeats or [1] * len(roots)):
        expect(root.is_dir(), "real_root and more_real_roots as existing folders", str(root))
        tiles = _real_split(root, "train.txt", config.real_train_limit)
        real_train += tiles
        train_repeats += [times] * len(tiles)
        real_val += _real_split(root, "val.txt", config.real_val_limit)
    stems = [Path(t.image_path).stem for t in real_train + real_val]
    expect(len(set(stems)) == len(stems), "tile names unique across the real roots",
           f"{len(stems) - len(set(stems))} repeated")
    expect(len(real_train) + config.synthetic_count > 0, "some training images (real tiles "
           "or synthetic_count > 0)", "none")
    show = progress and sys.stderr.isatty()
    with atomic_dir(out) as tmp:
        for split in ("train", "val"):
            (tmp / "images" / split).mkdir(parents=True)
            (tmp / "labels" / split).mkdir(parents=True)
        counts = {
            "real_train_instances": _write_real(real_train, "train", tmp,
                                                config.pseudo_mask_method, show, train_repeats),
            "real_val_instances": _write_real(real_val, "val", tmp,
                                              config.pseudo_mask_method, show),
            "synthetic_train_instances": _write_synthetic(
                range(config.synthetic_count), "train", tmp, config, show),
            "synthetic_val_instances": _write_synthetic(
                range(config.synthetic_count, config.synthetic_count + config.synthetic_val_count),
                "val", tmp, config, show),
        }
        if not any((tmp / "images" / "val").iterdir()):
            # Ultralytics needs a val set; without one, validate on the training images.
            (tmp / "images" / "val").rmdir()
            (tmp / "labels" / "val").rmdir()
            (tmp / "images" / "val").symlink_to("train")
            (tmp / "labels" / "val").symlink_to("train")
        (tmp / "data.yaml").write_text(data_yaml_text(out))
        (tmp / BUILD_FILE).write_text(json.dumps({**record, "counts": counts}, indent=1) + "\n")
    return out / "data.yaml"
