"""How far the Shape Match piece turns in the closed pads while the hand holds still.

    python scripts/grip_creep.py                      # 6 seeds, 5 s on the table after the close
    python scripts/grip_creep.py --lift-cm 2          # the same, lifted 2 cm first
    python scripts/grip_creep.py --grip-force 10 --json out/grip_creep.json

The scripted expert brings the hand to its grasp and closes the gripper; then the hand is held
still (zero translation, the orientation held, the gripper closed) for ``--hold-s`` seconds,
optionally after lifting the piece ``--lift-cm`` first. Printed per seed: the piece's tilt from
level (``ShapeMatchExpert.held_tilt_deg``) at the end of every second of the hold, and how far the
tool frame rose meanwhile. ``--grip-force`` sets the pads' closing force (N; default the robot's
``GRIP_FORCE``).

A slow participant (a look, a mode switch, a wait for the assistance) holds a grasped piece like
this; docs/study.md ("Limits of the simulation") quotes this measurement.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

#: Lifting speed before the hold, as a fraction of the env's linear cap.
LIFT_SPEED = 0.6


def hold(seed: int, hold_s: float, lift_cm: float, grip_force: float | None) -> dict[str, Any]:
    """Grasp with the expert, hold still; the tilt at the end of every second and the rise."""
    import gymnasium as gym

    import hitld_gym  # noqa: F401  (registers the env ids)
    from hitld_gym.experts import make_expert

    env = gym.make("HITLD/ShapeMatch-v0", obs_mode="state")
    env.reset(seed=seed)
    base = env.unwrapped
    if grip_force is not None:
        base.robot.GRIP_FORCE = grip_force
    expert = make_expert(base)
    expert.reset()
    while not (
        expert.waypoint is not None and expert.waypoint.gripper > 0 and expert._reached_at is not None
    ):
        expert.step()
    hz = base.control_hz
    up = np.array([0.0, 0.0, LIFT_SPEED, 1.0], np.float32)  # straight up, the gripper closed
    lift_ticks = round(lift_cm / 100.0 / (LIFT_SPEED * base.max_linear_speed) * hz)
    for _ in range(lift_ticks):
        base.orientation.set_target(expert.orientation)
        env.step(up)
    z0 = float(base.robot.tool_pose()[0][2])
    tilt = []
    for tick in range(1, round(hold_s * hz) + 1):
        base.orientation.set_target(expert.orientation)
        env.step(np.array([0.0, 0.0, 0.0, 1.0], np.float32))
        if tick % hz == 0:
            tilt.append(round(float(expert.held_tilt_deg()), 1))
    rise_mm = round(1000.0 * (float(base.robot.tool_pose()[0][2]) - z0), 1)
    force = float(base.robot.GRIP_FORCE)
    env.close()
    return {"seed": seed, "grip_force_n": force, "lift_cm": lift_cm, "tilt_deg": tilt, "rise_mm": rise_mm}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=6, help="scenes 0..N-1 (default 6)")
    parser.add_argument("--hold-s", type=float, default=5.0, help="seconds held still (default 5)")
    parser.add_argument("--lift-cm", type=float, default=0.0, help="lift this far before holding")
    parser.add_argument("--grip-force", type=float, default=None, help="pad closing force (N)")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.hold_s <= 0 or args.lift_cm < 0:
        parser.error("--seeds must be >= 1, --hold-s > 0 and --lift-cm >= 0")
    if args.grip_force is not None and args.grip_force <= 0:
        parser.error("--grip-force must be positive")

    from hitld_gym.sim.quiet import silenced_output

    results = []
    for seed in range(args.seeds):
        with silenced_output():
            result = hold(seed, args.hold_s, args.lift_cm, args.grip_force)
        results.append(result)
        print(
            f"seed {seed}: grip {result['grip_force_n']:.0f} N, lifted {args.lift_cm:g} cm, "
            f"tilt each second {result['tilt_deg']} deg, tool rose {result['rise_mm']} mm",
            flush=True,
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
