#!/usr/bin/env bash
# The REINFORCE keypoint runs behind results/reinforce/frozen_policies: ψθ learning the one
# keypoint of a frozen single-keypoint policy, 3 seeds per case, the paper's schedule
# (learning rate ×0.3 at iterations 200 and 1000, 1200 iterations), softmax over the object's
# cells. One lane per case (episodes in the trainer's own process, so a lane takes one core
# beside the PPO grid's two; WORKERS=2 on an otherwise idle machine):
#
#   bash benchmark/reinforce_keypoints.sh block            # the block, its shipped fine-tuned policy
#   bash benchmark/reinforce_keypoints.sh block_mixed      # the block, the clone of the plan (tall blocks) and that
#                                                          #   policy (the rest), runs under runs/reinforce_frozen_block_mixed
#   bash benchmark/reinforce_keypoints.sh door_config_a    # new handle families, the three-family
#   bash benchmark/reinforce_keypoints.sh door_config_b    #   jitter clone of the two-level robust plan, sampled actions
#   bash benchmark/reinforce_keypoints.sh door_config_a_ik_retry   # config_a with the tasks' ik_retry while training
#
# Every run is --resume: re-running after an interruption continues the unfinished run from its
# last iteration and skips finished ones. Then:
#
#   python baselines/report_reinforce.py --run-dir runs/reinforce_frozen --out results/reinforce/frozen_policies
#   python baselines/report_reinforce.py --run-dir runs/reinforce_frozen_block_mixed --out results/reinforce/frozen_block_mixed
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
WORKERS=${WORKERS:-0}
case=${1:-block}

# a fresh clone has no runs/: put back the unfinished runs' committed resume points (and mark
# the finished ones) first; before stopping, `run_archive.py save` and commit results/unfinished
"$PY" baselines/run_archive.py restore

run_dir=runs/reinforce_frozen
case $case in
  block)
    task=(--env-id TAC-BlockTumble-v1 --policy assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single_finetuned.zip) ;;
  block_mixed)
    task=(--env-id TAC-BlockTumble-v1 --policy assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single_mixed.zip)
    run_dir=runs/reinforce_frozen_block_mixed ;;
  door_config_a|door_config_b)
    task=(--env-id TAC-DoorOpen-v1 --handle-family "${case#door_}" --sampled-actions
          --policy assets/policies/TAC-DoorOpen-v1_tac_keypoints_axes_single_jitter_abc_robust2L.zip) ;;
  door_config_a_ik_retry)  # the same with the tasks' ik_retry in training (runs ...-ik_retry/seed<k>)
    task=(--env-id TAC-DoorOpen-v1 --handle-family config_a --sampled-actions --ik-retry
          --policy assets/policies/TAC-DoorOpen-v1_tac_keypoints_axes_single_jitter_abc_robust2L.zip) ;;
  *)
    echo "unknown case $case: allowed block, block_mixed, door_config_a, door_config_b, door_config_a_ik_retry" >&2; exit 2 ;;
esac

# the seeds move forward together, 50 iterations at a time (--stop-at; the door 10), so that a
# curve over 3 seeds exists whenever the lane is stopped
chunk=50; case $case in block*) ;; *) chunk=10 ;; esac
for stop in $(seq "$chunk" "$chunk" 1200); do
  for seed in 0 1 2; do
    rc=0  # a run another process is training (status 75) is left to it
    "$PY" baselines/train_keypoints_reinforce.py "${task[@]}" \
        --object-cells --iterations 1200 --stop-at "$stop" --eval-every 25 --workers "$WORKERS" \
        --run-dir "$run_dir" --seed "$seed" --resume || rc=$?
    [ "$rc" -eq 0 ] || [ "$rc" -eq 75 ] || exit "$rc"
  done
done
