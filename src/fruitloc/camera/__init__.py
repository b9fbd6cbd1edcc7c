"""Cameras: the stereo rig (load, save, rectify)."""

from fruitloc.camera._rig import Rectification, StereoRig, load_rig

__all__ = ["Rectification", "StereoRig", "load_rig"]
