"""A fixed simulated depth camera on one PyBullet client.

It renders colour and metric depth and answers the package's one camera interface
(:class:`hitld_gym.perception.camera.DepthCamera`): ``read()`` gives a ``CameraFrame`` with the same
intrinsics / extrinsics a real camera has, so :class:`hitld_gym.perception.PointCloudPipeline` treats sim
and real frames alike.
Positions are in the robot base frame, which is PyBullet's world frame (robot base at the origin, table top
at z = 0).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitld_gym.perception.camera import CameraFrame, DepthCamera
from hitld_gym.perception.pointcloud import CameraIntrinsics

if TYPE_CHECKING:
    from pybullet_utils.bullet_client import BulletClient

__all__ = ["CameraConfig", "SimCamera"]

# OpenGL camera frame (x right, y up, looking down -z) -> OpenCV camera frame (x right, y down, z forward).
_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class CameraConfig:
    """Pose and optics of a fixed pinhole camera (metres, degrees, pixels).

    The defaults look at the table-top workspace in front of the arm from the front and above, like a
    camera on a tripod facing the robot: the arm base and the objects on the table are in view.
    """

    eye: tuple[float, float, float] = (1.1, 0.0, 0.75)
    target: tuple[float, float, float] = (0.45, 0.0, 0.05)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    #: Vertical field of view (PyBullet's convention).
    fov_deg: float = 55.0
    width: int = 256
    height: int = 192
    near: float = 0.05
    far: float = 3.0

    def __post_init__(self) -> None:
        for name in ("eye", "target", "up"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be 3 finite numbers, got {getattr(self, name)!r}")
        forward = np.subtract(self.target, self.eye, dtype=np.float64)
        if np.linalg.norm(forward) < 1e-9:
            raise ValueError("eye and target must differ")
        up = np.asarray(self.up, dtype=np.float64)
        if np.linalg.norm(np.cross(forward / np.linalg.norm(forward), up)) <= 1e-9 * np.linalg.norm(up):
            raise ValueError("up must be non-zero and not parallel to the viewing direction")
        if not 0.0 < self.fov_deg < 180.0:
            raise ValueError(f"fov_deg must be in (0, 180), got {self.fov_deg}")
        size_ok = all(int(s) == s and s >= 1 for s in (self.width, self.height))
        if not size_ok:
            raise ValueError(f"width and height must be positive integers, got {self.width} x {self.height}")
        if not (0.0 < self.near < self.far and math.isfinite(self.far)):
            raise ValueError(f"need 0 < near < far < inf, got near={self.near}, far={self.far}")

    def with_resolution(self, size: Sequence[int]) -> CameraConfig:
        """The same camera (pose, vertical field of view, clipping planes) rendering ``(width, height)``
        pixels; its intrinsics follow from the field of view, so every pixel still unprojects onto the
        surface it sees."""
        if isinstance(size, str) or len(size) != 2:
            raise ValueError(f"a resolution is (width, height), got {size!r}")
        return replace(self, width=size[0], height=size[1])


class SimCamera(DepthCamera):
    """A fixed camera rendering one PyBullet client with the Tiny (CPU) renderer.

    Pass the env's own :class:`~pybullet_utils.bullet_client.BulletClient`: the camera never touches
    PyBullet's global client, so many envs can share a process. View and projection matrices are built once.
    """

    def __init__(
        self,
        client: BulletClient,
        config: CameraConfig | None = None,
        cull_outside: tuple[ArrayLike, ArrayLike] | None = None,
    ) -> None:
        """``cull_outside = (box_min, box_max)``: leave out of each rendering the bodies that can neither be
        inside this box nor hide any part of it from the camera (see :meth:`culled_bodies`)."""
        self._client = client
        self.config = config if config is not None else CameraConfig()
        cfg = self.config
        self._view = client.computeViewMatrix(
            cameraEyePosition=list(cfg.eye),
            cameraTargetPosition=list(cfg.target),
            cameraUpVector=list(cfg.up),
        )
        self._proj = client.computeProjectionMatrixFOV(
            fov=cfg.fov_deg, aspect=cfg.width / cfg.height, nearVal=cfg.near, farVal=cfg.far
        )
        ideal = CameraIntrinsics.from_fov(cfg.width, cfg.height, cfg.fov_deg)
        # The Tiny renderer shades each pixel at its lower-left corner (integer coordinates of its bottom-up
        # raster), not at its centre: in this package's top-down, centre-at-(u + 0.5, v + 0.5) convention
        # that is the ideal principal point moved by (+0.5, -0.5) px. Measured: with the shift, rendered
        # box and floor points lie on the true surfaces to ~1e-6 m at any resolution; without it they are
        # off by half a pixel's footprint (3.5 mm at 256x192, 12 mm at 64x48).
        self._intrinsics = replace(ideal, cx=ideal.cx + 0.5, cy=ideal.cy - 0.5)
        self.cull_outside: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        if cull_outside is not None:
            lo, hi = (np.asarray(b, dtype=np.float64) for b in cull_outside)
            if lo.shape != (3,) or hi.shape != (3,) or np.any(lo > hi):
                raise ValueError(
                    f"cull_outside must be (box_min, box_max) with min <= max, got {cull_outside!r}"
                )
            self.cull_outside = (lo, hi)
        # PyBullet matrices are column-major; the view matrix maps world -> OpenGL camera.
        view = np.asarray(self._view, dtype=np.float64).reshape(4, 4, order="F")
        extrinsics = np.linalg.inv(view) @ _GL_FROM_CV
        extrinsics[3] = (0.0, 0.0, 0.0, 1.0)
        extrinsics.flags.writeable = False
        self._extrinsics = extrinsics

    def culled_bodies(self) -> list[int]:
        """The bodies :meth:`read` leaves out: those that lie wholly beyond one face of the ``cull_outside``
        box while the camera's eye is on the box's side of that face.

        Nothing beyond a face plane can be in the box, and a straight ray from the eye to a point in the box
        stays on the box's side of every face, so it never meets such a body: the pixels that see the box
        are rendered exactly as before. This leaves out the table (wholly below a box that starts above the
        table top), which covers most of the image and was about 90 % of the rendering time. Only bodies
        without joints and with one collision and one visual shape of the same kind qualify, as those
        built by :meth:`~hitld_gym.sim.world.BulletWorld.add_body` (the collision box bounds the visual).
        """
        if self.cull_outside is None:
            return []
        lo, hi = self.cull_outside
        eye = np.asarray(self.config.eye, dtype=np.float64)
        sim = self._client
        culled = []
        for i in range(sim.getNumBodies()):
            body = sim.getBodyUniqueId(i)
            if sim.getNumJoints(body) != 0:
                continue
            collision, visual = sim.getCollisionShapeData(body, -1), sim.getVisualShapeData(body)
            if len(collision) != 1 or len(visual) != 1 or collision[0][2] != visual[0][2]:
                continue
            a_lo, a_hi = (np.asarray(v) for v in sim.getAABB(body))
            beyond = ((a_hi < lo) & (eye >= lo)) | ((a_lo > hi) & (eye <= hi))
            if beyond.any():
                culled.append(body)
        return culled

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Pinhole intrinsics of the rendered images: those of the projection matrix
        (:meth:`CameraIntrinsics.from_fov`), with the principal point corrected for where the Tiny renderer
        samples each pixel (see ``__init__``), so unprojected points land on the rendered surfaces."""
        return self._intrinsics

    @property
    def extrinsics(self) -> NDArray[np.float64]:
        """``T_base_camera`` (4x4, read-only); OpenCV camera frame (x right, y down, z forward)."""
        return self._extrinsics

    @property
    def exact_depth(self) -> bool:
        """True: the renderer's depth has no sensor noise."""
        return True

    def read(self) -> CameraFrame:
        """Render one frame: ``rgb`` (H, W, 3) uint8 and metric ``depth`` (H, W) float32 m, with this
        camera's intrinsics and its exact pose as the extrinsics.

        Depth is along the optical axis; pixels that see no object or the far plane get depth 0, which
        :func:`~hitld_gym.perception.depth_to_points` drops. Shadows are off: they cost time and a policy
        should not learn them.
        """
        cfg = self.config
        h, w = cfg.height, cfg.width
        sim = self._client
        # Culled bodies are made transparent (which the Tiny renderer skips) for this one image.
        culled = [(body, sim.getVisualShapeData(body)[0][7]) for body in self.culled_bodies()]
        for body, rgba in culled:
            sim.changeVisualShape(body, -1, rgbaColor=[*rgba[:3], 0.0])
        try:
            _, _, rgba, buf, seg = sim.getCameraImage(
                w,
                h,
                viewMatrix=self._view,
                projectionMatrix=self._proj,
                shadow=0,
                renderer=sim.ER_TINY_RENDERER,
            )
        finally:
            for body, colour in culled:
                sim.changeVisualShape(body, -1, rgbaColor=list(colour))
        # With PyBullet's numpy support these are already arrays; without it, flat sequences.
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
        buf = np.asarray(buf, dtype=np.float32).reshape(h, w)
        background = np.asarray(seg, dtype=np.int32).reshape(h, w) == -1
        near, far = np.float32(cfg.near), np.float32(cfg.far)
        depth = far * near / (far - (far - near) * buf)
        depth[background | (buf >= 1.0)] = 0.0
        return CameraFrame(rgb, depth.astype(np.float32, copy=False), self._intrinsics, self._extrinsics)
