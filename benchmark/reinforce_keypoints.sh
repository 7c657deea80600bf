#!/usr/bin/env bash
# The REINFORCE keypoint runs behind results/reinforce/frozen_policies: ψθ learning the one
# keypoint of a frozen single-keypoint policy, 3 seeds per task, the paper's schedule
# (learning rate ×0.3 at iterations 200 and 1000, 1200 iterations), softmax over the object's
# cells. One lane (episodes in the trainer's own process, so the lane takes one core beside
# the PPO grid's two; --workers 2 on an otherwise idle machine):
#
#   bash benchmark/reinforce_keypoints.sh
#
# Every run is --resume: re-running after an interruption continues the unfinished run from its
# last iteration and skips finished ones. Then:
#
#   python baselines/report_reinforce.py --run-dir runs/reinforce_frozen --out results/reinforce/frozen_policies
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
WORKERS=${WORKERS:-0}

# the seeds move forward together, 50 iterations at a time (--stop-at), so that a curve over
# 3 seeds exists whenever the lane is stopped
for stop in $(seq 50 50 1200); do
  for seed in 0 1 2; do
    "$PY" baselines/train_keypoints_reinforce.py --env-id TAC-BlockTumble-v1 \
        --policy assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single_finetuned.zip \
        --object-cells --iterations 1200 --stop-at "$stop" --eval-every 25 --workers "$WORKERS" \
        --run-dir runs/reinforce_frozen --seed "$seed" --resume
  done
done
