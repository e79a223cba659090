"""Perception shared by sim and real cameras: depth -> points -> table removal -> crop -> (sensor depth) sparse
points out -> farthest point sampling.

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
    remove_sparse_points,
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
    "remove_sparse_points",
    "remove_support_plane",
]
