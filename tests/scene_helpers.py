"""A small rendered scene folder shared by the CLI batch and bad-input tests."""

from __future__ import annotations

from pathlib import Path

from fruitloc.synth import synth_stereo

SIZE = (320, 240)


def small_scene(out: Path, *, rectified: bool) -> Path:
    """One 320x240 scene folder (three unoccluded apples 0.5-0.7 m away, overcast) in ``out``."""
    return synth_stereo(out, 1, 11, image_wh=SIZE, progress=False, n_apples=3,
                        rectified=rectified, occluders=False, lighting="overcast",
                        distance_range_m=(0.5, 0.7))[0]
