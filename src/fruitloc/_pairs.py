"""Folders of stereo pairs (``fruitloc locate --pairs``, ``--source DIR``): light on purpose
(pathlib only), as the CLI imports it before any command runs."""

from __future__ import annotations

from pathlib import Path

from fruitloc._names import IMAGE_SUFFIXES


def find_pairs(folder: Path) -> list[tuple[str, Path, Path, Path | None]]:
    """``(name, left, right, rig or None)`` for every pair in ``folder``, sorted by name.

    Two layouts: files ``NAME_left.EXT`` + ``NAME_right.EXT``, and sub-folders ``NAME/`` with
    ``left.EXT``, ``right.EXT`` and optionally ``rig.yaml`` (what ``fruitloc synth`` writes).
    A left image whose right one is missing is still listed (with right None-like path) so
    the batch reports it instead of silently skipping it.
    """
    pairs = []
    for path in sorted(folder.iterdir()):
        if path.is_dir():
            lefts = [p for p in sorted(path.glob("left.*")) if p.suffix.lower() in IMAGE_SUFFIXES]
            if lefts:
                right = next((p for p in sorted(path.glob("right.*"))
                              if p.suffix.lower() in IMAGE_SUFFIXES), path / "right.png")
                rig = path / "rig.yaml"
                pairs.append((path.name, lefts[0], right, rig if rig.is_file() else None))
        elif path.suffix.lower() in IMAGE_SUFFIXES and path.stem.endswith("_left"):
            name = path.stem[: -len("_left")]
            right = next((p for p in sorted(folder.glob(f"{name}_right.*"))
                          if p.suffix.lower() in IMAGE_SUFFIXES), folder / f"{name}_right{path.suffix}")
            pairs.append((name, path, right, None))
    return pairs


__all__ = ["find_pairs"]
