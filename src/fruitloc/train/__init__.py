"""Training recipes: datasets for them (:mod:`fruitloc.train._data`, numpy/OpenCV only) and
the Ultralytics YOLO-seg recipe (:mod:`fruitloc.train._yolo`, needs the ``train`` extra and is
imported only when called, so ``import fruitloc.train`` never imports torch)."""

from fruitloc.train._data import (CLASS_NAMES, YoloSegDataConfig, build_yolo_seg_dataset,
                                  polygon_line, polygon_onto_box, simplified_polygon)
from fruitloc.train._yolo import import_ultralytics, prepare_offline

__all__ = ["CLASS_NAMES", "YoloSegDataConfig", "build_yolo_seg_dataset", "import_ultralytics",
           "polygon_line", "polygon_onto_box", "prepare_offline", "simplified_polygon"]
