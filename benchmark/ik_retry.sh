#!/usr/bin/env bash
# The frozen single-keypoint policies and ψθ re-evaluated with the tasks' ik_retry (a step the arm's
# CPU IK cannot solve is sent at 1/2, then 1/4 of its size instead of holding the arm still):
# results/reinforce/ik_retry/, the "with --ik-retry" column of docs/experiments.md (*What stops the
# arm there*). 45 held-out episodes each (3 per test variation, the seeds of the earlier files);
# nothing is retrained. About 2-3 min an evaluation on one core.
#
#   bash benchmark/ik_retry.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
O=results/reinforce/ik_retry
DOOR=assets/policies/TAC-DoorOpen-v1_tac_keypoints_axes_single_jitter_abc_robust2L.zip
BLOCK=assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single_mixed.zip
PSI=$O/keypoint_nets  # ψθ of the 3 config_a REINFORCE runs at iteration 100 (their eval_checkpoints/it0100.pt, kept here)

gt_door() {  # family, --deterministic or --no-deterministic, name
  "$PY" baselines/evaluate.py --env-id TAC-DoorOpen-v1 --checkpoint $DOOR --method tac_keypoints_axes --keypoints ground_truth:handle_top \
      --priority-levels 2 --handle-family "$1" --episodes-per-variation 3 "$2" --ik-retry --out "$O/door_$1_gt_$3_45eps.json"
}
gt_door config_a --no-deterministic sampled
gt_door config_a --deterministic greedy
gt_door config_b --no-deterministic sampled
for f in config_a config_b; do
  "$PY" baselines/evaluate_keypoints.py --env-id TAC-DoorOpen-v1 --handle-family $f --source descriptor --sampled-actions True --policy $DOOR \
      --episodes-per-variation 3 --ik-retry True --out "$O/door_${f}_descriptor_sampled_45eps.json"
done
for s in 0 1 2; do
  "$PY" baselines/evaluate_keypoints.py --env-id TAC-DoorOpen-v1 --handle-family config_a --source learned \
      --keypoint-net "$PSI/config_a_seed${s}_it0100.pt" --episodes-per-variation 3 --ik-retry True \
      --out "$O/door_config_a_learned_seed${s}_it100_45eps.json"
done
"$PY" baselines/evaluate_keypoints.py --env-id TAC-DoorOpen-v1 --handle-family config_b --source learned \
    --keypoint-net assets/reinforce/TAC-DoorOpen-v1-config_b.pt --episodes-per-variation 3 --ik-retry True \
    --out "$O/door_config_b_learned_shipped_45eps.json"
for mode in --deterministic --no-deterministic; do
  name=$([ "$mode" = --deterministic ] && echo greedy || echo sampled)
  "$PY" baselines/evaluate.py --env-id TAC-BlockTumble-v1 --checkpoint $BLOCK --keypoints ground_truth:top_center_2 --priority-levels 2 \
      --episodes-per-variation 3 "$mode" --ik-retry --out "$O/block_gt_${name}_45eps.json"
done
"$PY" baselines/evaluate_keypoints.py --env-id TAC-BlockTumble-v1 --source learned --keypoint-net assets/reinforce/TAC-BlockTumble-v1.pt \
    --episodes-per-variation 3 --ik-retry True --out "$O/block_learned_shipped_45eps.json"
