"""fruitloc: 3D apple localization for picking robots.

The main entry points are re-exported here lazily (PEP 562), so ``import fruitloc`` and
``fruitloc --version`` load neither NumPy, OpenCV nor numba:

>>> from fruitloc import StereoConfig, StereoLocator, load_rig, make_segmenter  # doctest: +SKIP
"""

from fruitloc.errors import CalibrationError, FruitlocError, InputError, ModelError

__version__ = "0.1.0"

#: public name -> the module that defines it
_LAZY = {
    "Fruit": "fruitloc.types",
    "Instances": "fruitloc.types",
    "StereoConfig": "fruitloc.pipeline",
    "StereoLocator": "fruitloc.pipeline",
    "load_rig": "fruitloc.camera",
    "make_segmenter": "fruitloc.segmentation",
}

__all__ = ["CalibrationError", "Fruit", "FruitlocError", "InputError", "Instances", "ModelError",
           "StereoConfig", "StereoLocator", "__version__", "load_rig", "make_segmenter"]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fruitloc' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
