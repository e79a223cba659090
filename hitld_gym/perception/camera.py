"""The one camera interface that the simulated and the real envs read.

A camera answers :meth:`DepthCamera.read` with a :class:`CameraFrame`: colour, metric depth, the
intrinsics of those images and, when the camera knows its own pose, the extrinsics. A simulated
camera knows its pose exactly; a real one leaves ``extrinsics`` None and the env supplies the
hand-eye calibration. Everything downstream (:class:`~hitld_gym.perception.PointCloudPipeline`)
consumes a frame the same way whichever camera made it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hitld_gym.perception.pointcloud import CameraIntrinsics

__all__ = ["CameraFrame", "DepthCamera"]


@dataclass(frozen=True)
class CameraFrame:
    """One frame of a depth camera.

    Attributes:
        rgb: (H, W, 3) uint8 colour image.
        depth: (H, W) float32 metric depth along the optical axis (m); 0 where invalid.
        intrinsics: pinhole intrinsics of both images (depth is aligned to colour).
        extrinsics: ``T_base_camera`` (4x4, OpenCV camera frame: x right, y down, z forward) when
            the camera knows its pose, else None (a real camera: the pose is a calibration).
    """

    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32]
    intrinsics: CameraIntrinsics
    extrinsics: NDArray[np.float64] | None = None


class DepthCamera(ABC):
    """A colour + depth camera. Cameras are context managers (``close()`` on exit)."""

    @abstractmethod
    def read(self) -> CameraFrame:
        """The latest frame."""

    @property
    def exact_depth(self) -> bool:
        """Whether the depth is exact, a renderer's (True), or a sensor's, with its noise, holes and
        flying pixels (False, every real camera): the point-cloud pipeline drops a sensor's sparse points
        (:func:`~hitld_gym.perception.remove_sparse_points`) and leaves an exact rendering as it is."""
        return False

    def close(self) -> None:  # noqa: B027 (optional: most cameras have something to release)
        """Release the device (idempotent)."""

    def __enter__(self) -> DepthCamera:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
