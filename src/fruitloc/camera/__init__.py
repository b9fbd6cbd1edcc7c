"""Cameras: the stereo rig (load, save, rectify), its calibration from checkerboards, and the
robot's frames (``base_from_camera``)."""

from fruitloc.camera._calibrate import CalibrationReport, calibrate_stereo
from fruitloc.camera._rig import (Rectification, StereoRig, check_baseline, check_intrinsics,
                                  load_rig)
from fruitloc.camera._transform import DEFAULT_BASE_FRAME, RigidTransform

__all__ = ["CalibrationReport", "DEFAULT_BASE_FRAME", "Rectification", "RigidTransform",
           "StereoRig", "calibrate_stereo", "check_baseline", "check_intrinsics", "load_rig"]
