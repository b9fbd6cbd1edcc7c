"""A small in-memory dataset for the round-trip tests."""

from __future__ import annotations

import numpy as np
import pytest
from dataset_helpers import IMAGE_WH, write_png

from fruitloc.datasets import Annotation, Dataset, LabelledImage


@pytest.fixture
def sample_dataset(tmp_path) -> Dataset:
    """Two images: one with a polygon apple and a box calyx, one with no object."""
    img1 = write_png(tmp_path / "src" / "a.png")
    img2 = write_png(tmp_path / "src" / "b.png")
    poly = np.array([[10, 5], [30, 8], [25, 30], [12, 28]], np.float64)
    return Dataset((
        LabelledImage(img1, IMAGE_WH, (Annotation("apple", (10.0, 5.0, 30.0, 30.0), poly),
                                       Annotation("calyx", (40.0, 10.0, 50.0, 20.0)))),
        LabelledImage(img2, IMAGE_WH, ()),
    ), ("apple", "calyx"))
