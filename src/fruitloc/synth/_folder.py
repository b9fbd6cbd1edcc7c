"""Scene folders: writing a rendered scene, reading one back, and rendering batches."""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from fruitloc._io import atomic_dir
from fruitloc.camera import StereoRig, load_rig
from fruitloc.errors import InputError, expect
from fruitloc.synth._render import StereoRender, render_stereo
from fruitloc.synth._scene import StereoScene, check_image_wh, sample_stereo_scene
from fruitloc.synth._truth import SCHEMA_VERSION, VIEWS


def _write_png(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")


def write_scene(render, scene: StereoScene, out_dir: str | os.PathLike) -> Path:
    """Write one rendered scene into the folder ``out_dir`` (replaced if it exists), atomically:
    everything goes into a temporary sibling folder that is then renamed. Returns the folder."""
    expect(isinstance(render, StereoRender), "a StereoRender", type(render).__name__)
    expect(isinstance(scene, StereoScene), "a StereoScene", type(scene).__name__)
    out_dir = Path(out_dir)
    with atomic_dir(out_dir) as tmp:
        _write_png(tmp / "left.png", render.left)
        _write_png(tmp / "right.png", render.right)
        _write_png(tmp / "left_visible.png", render.left_visible)
        _write_png(tmp / "right_visible.png", render.right_visible)
        _write_png(tmp / "left_calyx.png", render.left_calyx)
        _write_png(tmp / "right_calyx.png", render.right_calyx)
        if render.left_depth_m is not None:
            _write_png(tmp / "left_depth.png", depth_png(render.left_depth_m))
        for view, masks in (("left", render.left_amodal), ("right", render.right_amodal)):
            (tmp / f"{view}_amodal").mkdir()
            for i, mask in enumerate(masks):
                if mask.any():
                    _write_png(tmp / f"{view}_amodal" / f"{i}.png", mask.astype(np.uint8) * 255)
        scene.rig.save(tmp / "rig.yaml")
        (tmp / "truth.json").write_text(json.dumps(render.truth, indent=1) + "\n")
    return out_dir


@dataclass(frozen=True, eq=False)
class LoadedScene:
    """A scene folder read back: images (BGR uint8), rig, truth dict, uint16 label maps and
    amodal masks (N, H, W) bool (all False for an apple that misses a view). The calyx label
    maps and the left depth (``left_depth.png``, :data:`DEPTH_PNG_UNIT_M`) are None for a
    folder written before they existed."""

    scene_dir: Path
    left: np.ndarray
    right: np.ndarray
    rig: StereoRig
    truth: dict
    left_visible: np.ndarray
    right_visible: np.ndarray
    left_amodal: np.ndarray
    right_amodal: np.ndarray
    left_calyx: np.ndarray | None = None
    right_calyx: np.ndarray | None = None
    left_depth_m: np.ndarray | None = None   # (H, W) float32 metres, NaN: no surface


#: ``left_depth.png``: uint16, this many metres per unit, 0 = no surface (up to 6.5 m).
DEPTH_PNG_UNIT_M = 1e-4


def depth_png(depth_m: np.ndarray) -> np.ndarray:
    """Depths (metres, NaN = none) as ``left_depth.png``'s uint16 (:data:`DEPTH_PNG_UNIT_M`);
    what the unit cannot hold becomes 0 (none)."""
    units = np.rint(np.nan_to_num(depth_m, nan=0.0) / DEPTH_PNG_UNIT_M)
    return np.where((units > 0) & (units < 65536), units, 0).astype(np.uint16)


def _read(path: Path, flags: int) -> np.ndarray:
    image = cv2.imread(str(path), flags)
    if image is None:
        raise InputError(f"expected an image at {path}, got a missing or unreadable file")
    return image


def load_scene(scene_dir: str | os.PathLike) -> LoadedScene:
    """Read a folder written by :func:`write_scene`."""
    scene_dir = Path(scene_dir)
    expect((scene_dir / "truth.json").is_file(), "a scene folder with truth.json",
           f"none in {scene_dir}")
    truth = json.loads((scene_dir / "truth.json").read_text())
    expect(truth.get("schema_version") == SCHEMA_VERSION,
           f"truth.json schema_version {SCHEMA_VERSION}", truth.get("schema_version"))
    w, h = truth["image_wh"]
    n = len(truth["apples"])
    amodal = {}
    for view in VIEWS:
        masks = np.zeros((n, h, w), bool)
        for i in range(n):
            path = scene_dir / f"{view}_amodal" / f"{i}.png"
            if path.is_file():
                masks[i] = _read(path, cv2.IMREAD_GRAYSCALE) > 127
        amodal[view] = masks
    calyx = {view: _read(scene_dir / f"{view}_calyx.png", cv2.IMREAD_UNCHANGED)
             if (scene_dir / f"{view}_calyx.png").is_file() else None for view in VIEWS}
    depth = None
    if (scene_dir / "left_depth.png").is_file():
        units = _read(scene_dir / "left_depth.png", cv2.IMREAD_UNCHANGED).astype(np.float32)
        depth = np.where(units > 0, units * DEPTH_PNG_UNIT_M, np.nan).astype(np.float32)
    return LoadedScene(
        scene_dir=scene_dir,
        left=_read(scene_dir / "left.png", cv2.IMREAD_COLOR),
        right=_read(scene_dir / "right.png", cv2.IMREAD_COLOR),
        rig=load_rig(scene_dir / "rig.yaml"), truth=truth,
        left_visible=_read(scene_dir / "left_visible.png", cv2.IMREAD_UNCHANGED),
        right_visible=_read(scene_dir / "right_visible.png", cv2.IMREAD_UNCHANGED),
        left_amodal=amodal["left"], right_amodal=amodal["right"],
        left_calyx=calyx["left"], right_calyx=calyx["right"], left_depth_m=depth)


def scene_seed(seed: int, index: int) -> int:
    """The seed of scene ``index`` of a batch seeded ``seed`` (independent of the batch size)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def check_batch(count: int, seed: int) -> None:
    """Raise unless ``count`` and ``seed`` of a rendered batch are integers >= 0."""
    expect(isinstance(count, (int, np.integer)) and not isinstance(count, bool) and count >= 0,
           "count as an integer >= 0", repr(count))
    expect(isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0,
           "seed as an integer >= 0", repr(seed))


def synth_stereo(out_dir: str | os.PathLike, count: int, seed: int, *,
                 image_wh: tuple[int, int] = (1280, 960), progress: bool = True,
                 **sampling_options) -> list[Path]:
    """Render ``count`` scenes into ``out_dir/scene_0000``, ``scene_0001``, ...

    Scene ``k`` is sampled from ``scene_seed(seed, k)`` and its sensor noise from
    ``[scene_seed(seed, k), 1]``, so it is the same whatever ``count`` is. A progress bar shows
    on stderr only when it is a terminal (and ``progress`` is True). ``sampling_options`` go to
    :func:`sample_stereo_scene` (``n_apples``, ``lighting``, ``rectified``,
    ``distance_range_m``, ``occluders``, ...). Returns the scene folders.
    """
    check_batch(count, seed)
    image_wh = check_image_wh(image_wh)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in tqdm(range(count), desc="synth stereo", unit="scene",
                  disable=not (progress and sys.stderr.isatty())):
        s = scene_seed(seed, k)
        scene = sample_stereo_scene(s, image_wh=image_wh, **sampling_options)
        render = render_stereo(scene, np.random.default_rng([s, 1]))
        render = dataclasses.replace(render, truth={**render.truth,
                                                    "batch": {"seed": int(seed), "index": k}})
        paths.append(write_scene(render, scene, out_dir / f"scene_{k:04d}"))
    return paths
