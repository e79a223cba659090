"""The simulated depth camera of a ``SimulatedArmBackend``: a rehearsal of the real env's camera.

It answers the same ``read()`` as a RealSense, but knows its exact pose, so the real env can run
without a calibration file when it rehearses on the simulator.
"""

from __future__ import annotations

from typing import Any

from hitld_gym.perception.camera import CameraFrame, DepthCamera
from hitld_gym.sim.camera import CameraConfig, SimCamera


class SimulatedDepthCamera(DepthCamera):
    """Renders the scene of a ``SimulatedArmBackend`` with ``SimCamera``.

    Args:
        backend: the simulated arm whose world is rendered (under its lock, so the physics
            thread never runs mid-render).
        config: pose and optics; defaults to the backend task's camera, else ``CameraConfig()``.
    """

    def __init__(self, backend: Any, config: CameraConfig | None = None) -> None:
        task = getattr(backend, "task", None)
        self.backend = backend
        self.config = config or (task.camera if task is not None else CameraConfig())
        with backend.lock:
            self.camera = SimCamera(backend.world.sim, self.config)

    def read(self) -> CameraFrame:
        with self.backend.lock:
            return self.camera.read()

    @property
    def exact_depth(self) -> bool:
        """True: a rendering, like the simulated env's (the same cloud from the same scene)."""
        return True
