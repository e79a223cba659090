"""Perception shared by sim and real cameras: depth -> (flying pixels out) -> points -> table removal -> crop -> farthest point sampling.

See :mod:`hitld_gym.perception.pointcloud` for the conventions (frames, pixel centres, units).
"""

from hitld_gym.perception.pointcloud import (
    CameraIntrinsics,
    PointCloudPipeline,
    SupportPlane,
    crop_points,
    depth_to_points,
    farthest_point_sample,
    fit_support_plane,
    flying_pixels,
    level_support_plane,
    remove_support_plane,
)

__all__ = [
    "CameraIntrinsics",
    "PointCloudPipeline",
    "SupportPlane",
    "crop_points",
    "depth_to_points",
    "farthest_point_sample",
    "fit_support_plane",
    "flying_pixels",
    "level_support_plane",
    "remove_support_plane",
]
