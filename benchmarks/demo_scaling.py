"""How closed-loop success grows with the number of demonstrations (1, 3, 10, ...).

Trains the default policy on the first N episodes of a recorded dataset for each N, then runs
the closed-loop evaluation (scripted expert's translation + gripper, orientation from the
policy) on unseen seeds.

    python benchmarks/demo_scaling.py shapematch --dataset runs/demos/shapematch-10 --demos 1 3 10 \\
        --episodes 20 --json out/scaling_shapematch.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from hitld_gym.data.datasets import demonstration_arrays, load_demonstrations
from hitld_gym.evaluation import evaluate, resolve_task
from hitld_gym.models import PolicyConfig, TrainConfig, train_policy


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("task")
    parser.add_argument("--dataset", required=True, help="a dataset with at least max(--demos) episodes")
    parser.add_argument("--demos", type=int, nargs="+", default=[1, 3, 10])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--policy-every", type=int, default=4)
    parser.add_argument("--out-dir", type=Path, default=Path("runs/scaling"))
    parser.add_argument("--json", type=Path)
    parser.add_argument("--yaw-aug", type=float, default=0.0, help="as `hitld train --yaw-aug` (degrees)")
    parser.add_argument("--shift-aug", type=float, default=0.0, help="as `hitld train --shift-aug` (m)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    env_id = resolve_task(args.task)
    data = demonstration_arrays(load_demonstrations(args.dataset))
    available = int(data["episode"].max()) + 1
    if max(args.demos) > available:
        parser.error(f"the dataset has {available} episodes; --demos asks for {max(args.demos)}")
    results = []
    for n in args.demos:
        keep = data["episode"] < n
        policy, history = train_policy(
            data["point_cloud"][keep],
            data["agent_pos"][keep],
            data["orientation"][keep],
            PolicyConfig(),
            TrainConfig(yaw_augment_deg=args.yaw_aug, shift_augment=args.shift_aug),
            out_dir=args.out_dir / f"{args.task}-{n}",
            episode=data["episode"][keep],
        )
        outcome = evaluate(env_id, "expert", "diffusion", args.episodes, args.seed, policy, args.policy_every)
        outcome.pop("per_episode")
        row = {"demos": n, "frames": int(keep.sum()), "train_s": history.seconds, **outcome}
        results.append(row)
        print(json.dumps(row))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"env_id": env_id, "results": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
