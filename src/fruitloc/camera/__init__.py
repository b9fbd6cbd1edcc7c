"""Cameras: the stereo rig (load, save, rectify) and its calibration from checkerboards."""

from fruitloc.camera._calibrate import CalibrationReport, calibrate_stereo
from fruitloc.camera._rig import (Rectification, StereoRig, check_baseline, check_intrinsics,
                                  load_rig)

__all__ = ["CalibrationReport", "Rectification", "StereoRig", "calibrate_stereo",
           "check_baseline", "check_intrinsics", "load_rig"]
