"""fruitloc: 3D apple localization for picking robots."""

from fruitloc.errors import CalibrationError, FruitlocError, InputError, ModelError
from fruitloc.types import Fruit, Instances

__version__ = "0.1.0"

__all__ = ["CalibrationError", "Fruit", "FruitlocError", "InputError", "Instances", "ModelError",
           "__version__"]
