"""Planar scene augmentation: one demonstration shown at many yaws and places on the table.

A single demonstration shows the objects at one pose, so a policy trained on it has never seen the
hand orientation change with the objects' yaw; on a task whose tolerance is a few degrees (Shape
Match's cross-shaped hole) it then repeats the demonstration's orientation wherever the box stands.
Moving the whole scene rigidly in the table plane (a yaw about a vertical axis through the scene's
centre, then a horizontal shift) and moving the hand position and the orientation label with it
gives demonstrations of the same motion in other layouts: the label of a scene turned by ``yaw`` is
the demonstrated orientation turned by ``yaw`` about the vertical axis, ``R' = Rz(yaw) R``.

Every tensor is in the base frame and unnormalised: points and the hand position in metres, the
orientation as 6-D vectors (the first two columns of R, so each column turns like a vector).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class PlanarAugment:
    """Random rigid motions of the scene: yaw in [-max_yaw, max_yaw] (rad) about the vertical axis
    through ``centre`` (x, y; m), then a shift with each of x, y in [-max_shift, max_shift] (m)."""

    max_yaw: float
    max_shift: float
    centre: tuple[float, float]

    def __post_init__(self) -> None:
        if not 0.0 <= self.max_yaw <= np.pi / 2 or self.max_shift < 0.0:
            raise ValueError(
                f"PlanarAugment needs 0 <= max_yaw <= pi/2 and max_shift >= 0, got {self.max_yaw}, "
                f"{self.max_shift}"
            )

    @property
    def active(self) -> bool:
        """Whether any motion is drawn (otherwise `apply` is the identity)."""
        return self.max_yaw > 0.0 or self.max_shift > 0.0

    def sample(self, batch: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """Draw ``batch`` motions: yaws (B,) in rad and shifts (B, 2) in m."""
        yaw = (torch.rand(batch, generator=generator) * 2 - 1) * self.max_yaw
        shift = (torch.rand(batch, 2, generator=generator) * 2 - 1) * self.max_shift
        return yaw, shift

    def apply(
        self,
        yaw: torch.Tensor,
        shift: torch.Tensor,
        points: torch.Tensor,
        state: torch.Tensor,
        rot6d: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Move a batch: points (B, N, C) whose first 3 channels are xyz, hand positions (B, 3) and
        6-D orientations (B, H, 6); returns the three moved (colour channels are kept)."""
        return (
            self.move_positions(yaw, shift, points),
            self.move_positions(yaw, shift, state[:, None])[:, 0],
            self.turn_rot6d(yaw, rot6d),
        )

    def move_positions(self, yaw: torch.Tensor, shift: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        """Positions (B, N, C), first 3 channels xyz: motion b turns and shifts row b's N points."""
        centre = torch.tensor(self.centre, dtype=xyz.dtype, device=xyz.device)
        yaw, shift = yaw.to(xyz.device, xyz.dtype), shift.to(xyz.device, xyz.dtype)
        xy = _turn(xyz[..., :2] - centre, yaw[:, None]) + centre + shift[:, None]
        return torch.cat([xy, xyz[..., 2:]], dim=-1)

    @staticmethod
    def turn_rot6d(yaw: torch.Tensor, rot6d: torch.Tensor) -> torch.Tensor:
        """6-D orientations (B, H, 6) turned about the vertical by yaw b (each column is a vector)."""
        columns = rot6d.reshape(*rot6d.shape[:-1], 2, 3)
        yaw = yaw.to(rot6d.device, rot6d.dtype)[:, None, None]
        turned = torch.cat([_turn(columns[..., :2], yaw), columns[..., 2:]], dim=-1)
        return turned.reshape(rot6d.shape)

    def envelope(
        self, rot6d: np.ndarray, state: np.ndarray, xyz: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Data that spans what the augmentation can produce from (T, 6) orientations, (T, 3) hand
        positions and (..., 3) points, for fitting the normaliser: each moved by the extreme and
        intermediate yaws and the four corner shifts (points through their bounding box's corners)."""
        lo, hi = xyz.reshape(-1, 3).min(axis=0), xyz.reshape(-1, 3).max(axis=0)
        corners = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
        yaws = np.linspace(-self.max_yaw, self.max_yaw, 9)
        shifts = np.array([[sx, sy] for sx in (-1, 1) for sy in (-1, 1)]) * self.max_shift
        grid_yaw = torch.from_numpy(np.repeat(yaws, len(shifts)))
        grid_shift = torch.from_numpy(np.tile(shifts, (len(yaws), 1)))

        def every_motion(data: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.broadcast_to(data, (len(grid_yaw), *data.shape)).copy())

        moved_state = self.move_positions(grid_yaw, grid_shift, every_motion(np.asarray(state, np.float64)))
        moved_corners = self.move_positions(grid_yaw, grid_shift, every_motion(corners))
        moved_rot6d = self.turn_rot6d(grid_yaw, every_motion(np.asarray(rot6d, np.float64)))
        return (
            np.concatenate([rot6d, moved_rot6d.reshape(-1, 6).numpy()]),
            np.concatenate([state, moved_state.reshape(-1, 3).numpy()]),
            np.concatenate([corners, moved_corners.reshape(-1, 3).numpy()]),
        )


def _turn(xy: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Turn 2-D vectors (..., 2) counter-clockwise by ``yaw`` (rad; broadcast against xy[..., 0])."""
    cos, sin = torch.cos(yaw), torch.sin(yaw)
    x, y = xy[..., 0], xy[..., 1]
    return torch.stack([cos * x - sin * y, sin * x + cos * y], dim=-1)
