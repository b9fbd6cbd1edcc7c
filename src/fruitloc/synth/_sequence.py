"""Rendered sequences with truth (``fruitloc synth sequence``): a stereo camera moving along a
tree, one scene folder per frame, the camera's pose per frame, the apples' centres in the base
frame.

The tree is one :func:`~fruitloc.synth.sample_stereo_scene` scene; its objects are fixed in
the **base** frame, the camera frame it was sampled in. Camera ``k`` sits at ``x_k`` on the
base's x axis (the camera's own x axis: it slides sideways along the row, as a robot's camera
does), from ``-path_m / 2`` to ``+path_m / 2`` in equal steps, unrotated. Frame ``k``
renders the scene with every object moved into that camera's frame (and the sun with it, so
that the light stays where it is); the flash, at night, moves with the camera.

Folder::

    OUT/frame_0000/ ...          scene folders (write_scene; truth in that camera's frame)
    OUT/poses.yaml               poses: [{translation, rotation (x y z w)}] base_from_camera
                                 per frame (the --base-from-camera form), frame_id "base"
    OUT/truth_base.json          {"apples": [{"id", "center_m", "radius_m"}]} in the base frame

Limits: leaves' and branches' texture is a function of the camera-frame position, so it
swims across frames (the apples' does not).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from fruitloc.errors import expect
from fruitloc.synth._folder import check_batch, scene_seed, write_scene
from fruitloc.synth._render import render_stereo
from fruitloc.synth._scene import StereoScene, check_image_wh, sample_stereo_scene

BASE_FRAME = "base"


def moved_scene(scene: StereoScene, camera_from_base: np.ndarray) -> StereoScene:
    """``scene`` (objects in the base frame) as the camera at ``camera_from_base`` (4x4) sees
    it: every position, axis and the sun direction in that camera's frame."""
    R, t = camera_from_base[:3, :3], camera_from_base[:3, 3]
    apples = tuple(dataclasses.replace(a, center_m=R @ a.center_m + t,
                                       left_from_apple=R @ a.left_from_apple)
                   for a in scene.apples)
    leaves = tuple(dataclasses.replace(lf, center_m=R @ lf.center_m + t, normal=R @ lf.normal,
                                       major_axis=R @ lf.major_axis) for lf in scene.leaves)
    branches = tuple(dataclasses.replace(b, start_m=R @ b.start_m + t, end_m=R @ b.end_m + t)
                     for b in scene.branches)
    return dataclasses.replace(scene, apples=apples, leaves=leaves, branches=branches,
                               sun_dir=R @ scene.sun_dir)


def synth_sequence(out_dir: str | os.PathLike, n_frames: int, seed: int, *,
                   path_m: float = 0.4, image_wh: tuple[int, int] = (1280, 960),
                   **sampling_options) -> list[Path]:
    """Render ``n_frames`` frames of one tree, the camera moving ``path_m`` metres along the
    row in equal steps (see the module docstring); returns the frame folders."""
    check_batch(n_frames, seed)
    expect(n_frames >= 1, "n_frames >= 1", n_frames)
    expect(0 <= float(path_m) <= 5, "path_m in [0, 5] metres", path_m)
    image_wh = check_image_wh(image_wh)
    s = scene_seed(seed, 0)
    scene = sample_stereo_scene(s, image_wh=image_wh, **sampling_options)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    xs = (np.linspace(-path_m / 2, path_m / 2, n_frames) if n_frames > 1 else np.zeros(1))
    poses, paths = [], []
    for k, x in enumerate(xs):
        base_from_camera = np.eye(4)
        base_from_camera[0, 3] = x
        camera_from_base = np.linalg.inv(base_from_camera)
        frame = moved_scene(scene, camera_from_base)
        render = render_stereo(frame, np.random.default_rng([s, 1, k]))
        render = dataclasses.replace(render, truth={**render.truth, "sequence": {
            "seed": int(seed), "index": k, "base_from_camera": base_from_camera.tolist()}})
        paths.append(write_scene(render, frame, out / f"frame_{k:04d}"))
        poses.append({"frame_id": BASE_FRAME, "translation": [float(x), 0.0, 0.0],
                      "rotation": [0.0, 0.0, 0.0, 1.0]})
    import yaml

    (out / "poses.yaml").write_text(yaml.safe_dump({"poses": poses}, sort_keys=False))
    truth = {"frame": BASE_FRAME, "apples": [
        {"id": i, "center_m": [float(v) for v in a.center_m], "radius_m": float(a.radius_m)}
        for i, a in enumerate(scene.apples)]}
    (out / "truth_base.json").write_text(json.dumps(truth, indent=1) + "\n")
    return paths


__all__ = ["BASE_FRAME", "moved_scene", "synth_sequence"]
