#!/usr/bin/env bash
# Reproduces the bundled policies (hitld_gym/pretrained/TASK): one scripted demonstration
# (seed 0) per task, default training; ShapeMatch adds planar scene augmentation (its hole admits
# only a few degrees of yaw error, which one demonstration cannot teach). Usage: scripts/train_pretrained.sh [TASK ...]
set -euo pipefail
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(screwdriver shapematch unstackcubes)
mkdir -p runs/demos
for task in "${tasks[@]}"; do
  [ -d "runs/demos/$task-1" ] || hitld record "$task" --episodes 1 --seed 0 --out "runs/demos/$task-1"
  rm -rf "hitld_gym/pretrained/$task"
  extra=()
  [ "$task" = shapematch ] && extra=(--yaw-aug 12 --shift-aug 0.03)
  OMP_NUM_THREADS=1 hitld train "runs/demos/$task-1" --out "hitld_gym/pretrained/$task" "${extra[@]}"
done
