"""RGB-D apple pose (paper 004): a colour image and an aligned depth image -> each apple's
centre, radius and calyx direction, in the colour camera's optical frame.

- reading frames: :func:`load_frame`, :func:`load_intrinsics`, :func:`read_depth_m`,
  :func:`discover_frames` (:mod:`._io`), the camera model :class:`CameraIntrinsics`;
- point clouds: :func:`backproject`, :func:`voxel_downsample`,
  :func:`remove_statistical_outliers` (:mod:`._cloud`);
- sphere fits: :func:`fit_sphere_lsq` (paper 004's linear system), :func:`fit_sphere_ransac`
  (:mod:`._sphere`);
- the pose: :func:`calyx_centre`, :func:`pose_vector`, :func:`angle_error_deg` (:mod:`._pose`);
- the pipeline: :class:`PoseLocator` (:mod:`._locate`).
"""

from fruitloc.rgbd._cloud import backproject, remove_statistical_outliers, voxel_downsample
from fruitloc.rgbd._intrinsics import DEFAULT_DEPTH_SCALE_M, CameraIntrinsics
from fruitloc.rgbd._io import (
    FrameFiles,
    RgbdFrame,
    discover_frames,
    load_frame,
    load_frame_files,
    load_intrinsics,
    read_color,
    read_depth_m,
)
from fruitloc.rgbd._locate import ApplePose, PoseConfig, PoseLocator, PoseMethod, PoseResult
from fruitloc.rgbd._pose import angle_error_deg, calyx_centre, pose_vector
from fruitloc.rgbd._sphere import SphereFit, fit_sphere_lsq, fit_sphere_on_cone, fit_sphere_ransac

__all__ = [
    "DEFAULT_DEPTH_SCALE_M", "ApplePose", "CameraIntrinsics", "FrameFiles", "PoseConfig",
    "PoseLocator", "PoseMethod", "PoseResult", "RgbdFrame", "SphereFit", "angle_error_deg",
    "backproject", "calyx_centre", "discover_frames", "fit_sphere_lsq", "fit_sphere_on_cone",
    "fit_sphere_ransac", "load_frame", "load_frame_files", "load_intrinsics", "pose_vector",
    "read_color", "read_depth_m", "remove_statistical_outliers", "voxel_downsample",
]
