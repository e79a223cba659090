"""What the camera's resolution costs: render and perception time and points in the crop, per task.

    python benchmarks/camera_resolution.py                       # 256x192 (the tasks'), 160x120, 128x96
    python benchmarks/camera_resolution.py --resolutions 256x192 128x96 --json out/camera_res.json

For each task it also prints the pixel window the task's crop box projects onto (its eight corners
through the camera's intrinsics, clipped to the image) as a share of the frame: rendering only that
window (an off-centre projection) saves the pixels outside it, so where the window is the whole
frame only fewer pixels can make rendering cheaper.

Each row runs one episode from ``--seed`` with the scripted expert and the oracle turning the hand
(the loop of ``hitld eval --assist oracle``, so no policy time is mixed in) and times every tick's
camera read (``render``) and the rest of the point cloud (``perception``: unproject, table fit,
crop, farthest point sampling); ``points`` is the crop's size (median and largest over the episode)
and ``sampled`` the share of ticks whose crop held more than the policy's 2048 points, the ticks
that pay for farthest point sampling. Whether a lower resolution keeps closed-loop success is
``hitld eval TASK --assist hitld --policy pretrained --camera-resolution WxH`` (README, "Measured
performance").
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from hitld_gym.cliargs import resolution_arg
from hitld_gym.experts import make_expert
from hitld_gym.methods import make_assisted_env

TASKS = ("HITLD/Screwdriver-v0", "HITLD/UnstackCubes-v0", "HITLD/ShapeMatch-v0")


def crop_window_share(env: Any) -> float:
    """Share of the camera's frame covered by the projection of the task's crop box."""
    cam = env.camera
    lo, hi = env.task.crop_box
    corners = np.array([[*c, 1.0] for c in itertools.product(*zip(lo, hi, strict=True))])
    in_camera = (np.linalg.inv(cam.extrinsics) @ corners.T).T[:, :3]
    if np.any(in_camera[:, 2] <= 0):  # a corner behind the camera: the window is unbounded
        return 1.0
    uv = (cam.intrinsics.matrix @ in_camera.T).T
    uv = uv[:, :2] / uv[:, 2:]
    size = np.array([cam.config.width, cam.config.height], dtype=np.float64)
    lo_px, hi_px = np.clip(uv.min(axis=0), 0, size), np.clip(uv.max(axis=0), 0, size)
    return float(np.prod(hi_px - lo_px) / np.prod(size))


def measure(env_id: str, resolution: tuple[int, int], seed: int, max_ticks: int) -> dict[str, Any]:
    """One oracle episode at ``resolution``: per-tick render and perception ms and crop sizes."""
    env = make_assisted_env(env_id, "oracle", obs_mode="state", camera_resolution=resolution)
    try:
        env.reset(seed=seed)
        base = env.unwrapped
        expert = make_expert(base, owns_orientation=False)
        expert.reset()
        render, perception, points = [], [], []
        for _ in range(max_ticks):
            start = time.perf_counter()
            frame = base.camera.read()
            read = time.perf_counter()
            base.pipeline(frame.depth, frame.rgb, frame.intrinsics, frame.extrinsics)
            render.append(read - start)
            perception.append(time.perf_counter() - read)
            points.append(base.pipeline.counts["cropped"])
            _, _, terminated, truncated, info = env.step(expert.act().action)
            if terminated or truncated or info["is_success"]:
                break
        crop = np.asarray(points)
        return {
            "env_id": env_id,
            "resolution": list(resolution),
            "ticks": len(crop),
            "render_ms": 1000.0 * float(np.median(render)),
            "perception_ms": 1000.0 * float(np.median(perception)),
            "points_median": int(np.median(crop)),
            "points_max": int(crop.max()),
            "share_sampled": float(np.mean(crop > base.pipeline.num_points)),
            "crop_window_share": crop_window_share(base),
        }
    finally:
        env.close()


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument(
        "--resolutions", nargs="+", type=resolution_arg, default=[(256, 192), (160, 120), (128, 96)]
    )
    parser.add_argument(
        "--tasks", nargs="+", default=list(TASKS), help="env ids (default: the three paper tasks)"
    )
    parser.add_argument("--seed", type=int, default=1000, help="episode seed (default 1000)")
    parser.add_argument("--max-ticks", type=int, default=600, help="ticks per episode at most (default 600)")
    parser.add_argument("--json", type=Path, help="also write the rows as JSON to this file")
    args = parser.parse_args(argv)
    load_before = os.getloadavg()
    rows = [measure(t, r, args.seed, args.max_ticks) for t in args.tasks for r in args.resolutions]
    load_after = os.getloadavg()
    print(f"load average {load_before[0]:.2f} -> {load_after[0]:.2f}; seed {args.seed}")
    print(
        f"{'task':<24}{'pixels':>9}{'render ms':>11}{'percep. ms':>11}{'points':>13}{'FPS ticks':>11}{'window':>8}"
    )
    for r in rows:
        size = "x".join(map(str, r["resolution"]))
        pts = f"{r['points_median']} ({r['points_max']})"
        print(
            f"{r['env_id']:<24}{size:>9}{r['render_ms']:>11.2f}{r['perception_ms']:>11.2f}{pts:>13}"
            f"{r['share_sampled']:>10.0%}{r['crop_window_share']:>8.0%}"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        result = {
            "load_average_before": list(load_before),
            "load_average_after": list(load_after),
            "rows": rows,
        }
        args.json.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
