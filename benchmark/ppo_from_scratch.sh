#!/usr/bin/env bash
# The from-scratch PPO grid behind results/ppo (train_ppo's defaults: the paper's update, reward
# and observation scaling; one env process per run). Two lanes, one per core:
#
#   bash benchmark/ppo_from_scratch.sh a &   bash benchmark/ppo_from_scratch.sh b &
#
# Every run is train_ppo --resume: re-running a lane after an interruption continues its
# unfinished run from the last checkpoint and skips finished ones. Then:
#
#   python baselines/evaluate_random.py --out results/ppo/random
#   python baselines/report.py --run-dir runs runs/from_bc --out results/ppo
#
# Order: seed by seed (TAC (Manual) and TAC (Keypoints+Axes) 5 seeds, EE-space and TAC
# (Keypoints) 3), so that every task and method has a first seed early; within a seed the two
# TAC methods the paper's claim rests on first, then EE-space and TAC (Keypoints), each group
# cheapest task first (button 100k, block 500k, door 1M policy steps).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
lane=${1:?usage: ppo_from_scratch.sh a|b}

# a fresh clone has no runs/: put back the unfinished runs' committed resume points (and mark
# the finished ones) first; before stopping, `run_archive.py save` and commit results/unfinished
"$PY" baselines/run_archive.py restore

run() {  # env_id method seed; a run another process is training (status 75) is left to it
  local rc=0
  "$PY" baselines/train_ppo.py --env-id "$1" --method "$2" --seed "$3" --num-envs 1 --checkpoint-every 10000 --resume || rc=$?
  [ "$rc" -eq 0 ] || [ "$rc" -eq 75 ] || exit "$rc"
}

grid() {
  for seed in 0 1 2 3 4; do
    for methods in "tac_manual tac_keypoints_axes" "ee_space tac_keypoints"; do
      for env in TAC-ButtonPress-v1 TAC-BlockTumble-v1 TAC-DoorOpen-v1; do
        for method in $methods; do
          case $method in ee_space|tac_keypoints) [ "$seed" -le 2 ] || continue ;; esac
          echo "$env $method $seed"
        done
      done
    done
  done
}

k=0
grid | while read -r env method seed; do
  if { [ "$lane" = a ] && [ $((k % 2)) -eq 0 ]; } || { [ "$lane" = b ] && [ $((k % 2)) -eq 1 ]; }; then
    run "$env" "$method" "$seed"
  fi
  k=$((k + 1))
done
