"""Numbers of the Kinova Gen3 lite that code outside the URDF needs.

The URDF (``assets/gen3_lite.urdf``) is the single source of the kinematics; this module
names its joints and links, the named poses and the speed limits of the real arm, so the
simulator and the real-arm driver agree on them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Gen3LiteSpec:
    """Static description of the arm (units: m, rad, rad/s)."""

    arm_joints: tuple[str, ...] = ("joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6")
    finger_joints: tuple[str, ...] = ("left_finger_joint", "right_finger_joint")
    #: How many of ``arm_joints``, from the base, place the wrist (shoulder and elbow); the others
    #: turn the hand about it.
    wrist_placing_joints: int = 3
    tool_link: str = "tool_frame"
    #: Distance between the pads, fully open (m). Each pad travels half of it.
    gripper_max_opening: float = 0.09
    #: Kinova's spec-sheet Cartesian translation limit (m/s) and the ROS twist limit for rotation (rad/s).
    max_linear_speed: float = 0.25
    max_angular_speed: float = 0.85
    #: Fraction of the Cartesian caps the controller plans to; the rest absorbs the Jacobian's
    #: change within a control period, so the motion measured at every physics step stays under the caps.
    command_margin: float = 0.95
    #: Fraction of each joint's URDF velocity limit the controller commands at most (dynamic
    #: coupling between the joints can add a few per cent to a commanded joint speed).
    joint_speed_margin: float = 0.9
    #: Deceleration (rad/s^2) a joint brakes at when it nears a limit: the controller holds each
    #: joint to the speed from which it can still stop there (well within what the URDF's
    #: joint efforts can do, so the braking happens as planned).
    joint_braking_decel: float = 10.0
    #: Static margin (rad) the joints keep from their URDF limits, on top of their braking distance.
    joint_margin: float = 0.02
    #: Default cap (rad/s) on the angular velocity an assistance method asks of the orientation
    #: channel: below ``max_angular_speed`` so the controller's feedback has headroom.
    assist_angular_speed: float = 0.7
    #: Conservative defaults of the real arm's env (m/s, rad/s): a person stands next to it.
    real_linear_speed: float = 0.10
    real_angular_speed: float = 0.5
    named_poses: dict[str, tuple[float, ...]] = field(
        default_factory=lambda: {
            "home": (0.0, -0.28, 1.309, 0.0, -1.047, 0.0),
            "retract": (-0.0522, 0.3664, 2.53, -1.536, -0.6981, -1.5184),
            "vertical": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        }
    )

    @property
    def urdf_path(self) -> Path:
        """Path of the packaged URDF (a real file: PyBullet needs a filename)."""
        return Path(str(resources.files("hitld_gym.robots") / "assets" / "gen3_lite.urdf"))

    def pose(self, name: str) -> np.ndarray:
        """Joint angles (rad) of a named pose; raises KeyError listing the known names."""
        try:
            return np.asarray(self.named_poses[name], dtype=np.float64)
        except KeyError:
            raise KeyError(f"unknown pose {name!r}; known: {sorted(self.named_poses)}") from None


GEN3_LITE = Gen3LiteSpec()
