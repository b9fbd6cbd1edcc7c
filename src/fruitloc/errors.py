"""Exceptions raised by fruitloc.

Every error a user can cause by bad input is a :class:`FruitlocError`; the CLI turns one into a
single line on stderr and exit code 2. Anything else is a bug.
"""

from __future__ import annotations


class FruitlocError(Exception):
    """Base class of every error fruitloc raises on purpose."""


class InputError(FruitlocError, ValueError):
    """An argument, image or file is not what was expected."""


class CalibrationError(FruitlocError, ValueError):
    """A camera or rig calibration is missing, malformed or inconsistent."""


class ModelError(FruitlocError, RuntimeError):
    """A segmentation model cannot be loaded or run."""


def expect(condition: bool, what: str, got: object, error: type[FruitlocError] = InputError) -> None:
    """Raise ``error("expected {what}, got {got}")`` unless ``condition`` holds.

    The one helper for checks at public boundaries, so every message reads the same way.
    """
    if not condition:
        raise error(f"expected {what}, got {got}")


def checked_diameter_range(diameter_range_m) -> tuple[float, float] | None:
    """``diameter_range_m`` (the stereo and RGB-D configurations' apple sizes) as a tuple of
    floats, or None; refused unless None or ``(smallest, largest)`` metres with
    0 < smallest < largest <= 0.5 (a list, as JSON gives it, is accepted)."""
    d = diameter_range_m
    expect(d is None or (isinstance(d, (tuple, list)) and len(d) == 2
                         and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                 for v in d) and 0 < d[0] < d[1] <= 0.5),
           "diameter_range_m as (smallest, largest) metres, 0 < smallest < largest <= 0.5, "
           "or None", repr(d))
    return None if d is None else (float(d[0]), float(d[1]))


class FruitlocWarning(UserWarning):
    """Input fruitloc accepts but the user should hear about (a greyscale image, a corrupt
    but decodable file). The CLI prints one as one line ``fruitloc: warning: ...`` and records
    it with the item in a batch's ``summary.json``."""
