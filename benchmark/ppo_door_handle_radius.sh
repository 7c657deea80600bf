#!/usr/bin/env bash
# The door's from-scratch PPO grid with the handle term gated on the hand (train_ppo
# --handle-reward-radius 0.08: a turn of the lever down pays only while the TCP is within 8 cm of
# the lever's middle; docs/experiments.md, "Door Keypoints+Axes: the lever turned without the
# hand"). Everything else is ppo_from_scratch.sh's door: train_ppo's defaults, 1M policy steps,
# one env process per run, TAC (Manual) and TAC (Keypoints+Axes) 5 seeds, EE-space and TAC
# (Keypoints) 3. Each run is named <method>_handle_r0.08. Two lanes, one per core:
#
#   bash benchmark/ppo_door_handle_radius.sh a &   bash benchmark/ppo_door_handle_radius.sh b &
#
# Every run is train_ppo --resume (an interrupted lane continues where it stopped); then
# `python baselines/report.py --run-dir runs runs/from_bc --out results/ppo`.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
lane=${1:?usage: ppo_door_handle_radius.sh a|b}
RADIUS=0.08

"$PY" baselines/run_archive.py restore

run() {  # method seed; a run another process is training (status 75) is left to it
  local rc=0
  "$PY" baselines/train_ppo.py --env-id TAC-DoorOpen-v1 --method "$1" --seed "$2" --num-envs 1 --checkpoint-every 10000 --resume \
    --handle-reward-radius "$RADIUS" --exp-name "$1_handle_r$RADIUS" || rc=$?
  [ "$rc" -eq 0 ] || [ "$rc" -eq 75 ] || exit "$rc"
}

grid() {  # seed by seed, the two TAC methods of the paper's claim first
  for seed in 0 1 2 3 4; do
    for method in tac_keypoints_axes tac_manual ee_space tac_keypoints; do
      case $method in ee_space|tac_keypoints) [ "$seed" -le 2 ] || continue ;; esac
      echo "$method $seed"
    done
  done
}

k=0
grid | while read -r method seed; do
  if { [ "$lane" = a ] && [ $((k % 2)) -eq 0 ]; } || { [ "$lane" = b ] && [ $((k % 2)) -eq 1 ]; }; then
    run "$method" "$seed"
  fi
  k=$((k + 1))
done
