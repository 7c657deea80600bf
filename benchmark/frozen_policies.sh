#!/usr/bin/env bash
# Fine-tunes of the frozen single-keypoint policies of the REINFORCE runs toward their
# ground-truth bounds (results/reinforce/frozen_block_policy, results/reinforce/frozen_door_policy):
#
#   bash benchmark/frozen_policies.sh block   # the fine-tuned block policy, 40k more PPO steps with the
#                                             #   deep-and-tall training blocks drawn ~half the time
#   bash benchmark/frozen_policies.sh block_lr3e-4   # the same with a 3x larger step (learning rate 3e-4)
#   bash benchmark/frozen_policies.sh block_demos   # the fine-tuned block policy, 40k more PPO steps with a
#                                             #   behaviour-cloning term on the single-keypoint plan's
#                                             #   episodes on the tall training blocks (PPO with demos)
#   bash benchmark/frozen_policies.sh block_clone_mixed   # one behaviour clone of the single-keypoint plan's
#                                             #   episodes on the tall training blocks and the fine-tuned
#                                             #   policy's own greedy episodes (3 each) on the others
#   bash benchmark/frozen_policies.sh block_mixed_ppo   # the shipped mixed clone, 40k PPO steps with the
#                                             #   deeper-than-tall blocks under 14 cm (the policy's part) drawn 5 times as often
#   bash benchmark/frozen_policies.sh door    # the two-level robust door clone, 50k PPO steps on
#                                             #   config_a and config_b (one env process each)
#   bash benchmark/frozen_policies.sh door_clone_mixed   # one behaviour clone of the two-level robust plan's
#                                             #   600 jittered episodes and the shipped clone's own sampled
#                                             #   episodes on the config_a and config_b training doors
#
# Every case is --resume, so a re-run continues from the last checkpoint. Then the 45-episode bound
# (3 episodes per held-out variation) of each final policy, with the ground-truth keypoint:
#
#   python baselines/evaluate.py --env-id TAC-BlockTumble-v1 --checkpoint runs/frozen_block/TAC-BlockTumble-v1/single_top_center_2_finetune_deep/seed0/final.zip \
#       --keypoints ground_truth:top_center_2 --out F.json
#   python baselines/evaluate.py --env-id TAC-DoorOpen-v1 --handle-family config_a --no-deterministic --keypoints ground_truth:handle_top \
#       --checkpoint runs/frozen_door/TAC-DoorOpen-v1/single_jitter_ab_robust2L_finetune/seed0/final.zip --out F.json
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
case=${1:-block}
"$PY" baselines/run_archive.py restore   # a fresh clone continues the committed resume points

# the fine-tunes' shared PPO settings: 4 x n_steps samples an update in minibatches of 80, a small
# step, no entropy bonus, raw observations (the starting policies were trained without scaling)
common=(--method tac_keypoints_axes --priority-levels 2 --ent-coef 0 --rollout-envs 4 --minibatch-size 80 --obs-norm none --seed 0 --resume)

case $case in
  block|block_lr3e-4)
    lr=1e-4; name=single_top_center_2_finetune_deep
    [ "$case" = block ] || { lr=3e-4; name=${name}_lr3e-4; }
    # the training blocks at least 13 cm deep and 13 cm tall (16 of the 100; size[0] and size[2] >= 0.13
    # in assets/variations/block_tumble.json), where the policy tips the block onto its hand and
    # holds it there, given 4 extra draws each: 80 of every 164 resets
    deep="6 10 12 16 22 24 31 36 40 43 45 51 53 62 65 95"
    pool="$(seq -s ' ' 0 99) $deep $deep $deep $deep"
    "$PY" baselines/train_ppo.py --env-id TAC-BlockTumble-v1 "${common[@]}" --keypoints ground_truth:top_center_2 \
        --init-from assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single_finetuned.zip --train-variations $pool \
        --learning-rate $lr --exp-name $name --run-dir runs/frozen_block --total-steps 40000 --num-envs 1 --eval-every 10000 ;;
  block_demos)
    # the training blocks at least 13.5 cm tall (36 of the 100; size[2] >= 0.135), where the single-keypoint
    # plan (SingleKeypointBlockScript: push the near top edge) tumbles 35 of 36; three passes over them
    tall="6 10 11 12 14 16 22 24 27 31 34 36 39 40 41 43 45 48 51 53 54 59 62 63 65 66 67 68 69 73 75 85 88 89 93 95"
    "$PY" baselines/pretrain_bc.py --env-id TAC-BlockTumble-v1 --single-keypoint --variation-ids $tall --episodes 108 \
        --out runs/bc/TAC-BlockTumble-v1_single_tall.zip
    pool="$(seq -s ' ' 0 99) $tall $tall"   # the tall blocks drawn 3 times as often: 108 of every 172 resets
    "$PY" baselines/train_ppo.py --env-id TAC-BlockTumble-v1 "${common[@]}" --keypoints ground_truth:top_center_2 \
        --init-from assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single_finetuned.zip --train-variations $pool \
        --demos runs/bc/TAC-BlockTumble-v1_single_tall.demos.npz --learning-rate 1e-4 --exp-name single_top_center_2_finetune_tall_demos \
        --run-dir runs/frozen_block --total-steps 40000 --num-envs 1 --eval-every 10000 ;;
  block_clone_mixed)
    # the plan on the 29 training blocks at least 14 cm tall (size[2] >= 0.14), three passes; the policy on the
    # other 71, three passes (the shipped TAC-BlockTumble-v1_tac_keypoints_axes_single_mixed.zip; split at 13.5 cm,
    # the 36 blocks of block_demos, it made runs/bc/TAC-BlockTumble-v1_single_tall_mixed3.zip)
    tall="6 10 12 14 16 24 31 34 36 39 41 43 48 51 53 54 59 62 65 66 67 68 69 75 85 88 89 93 95"
    "$PY" baselines/pretrain_bc.py --env-id TAC-BlockTumble-v1 --single-keypoint --variation-ids $tall --episodes 87 \
        --policy-episodes assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single_finetuned.zip --policy-passes 3 \
        --eval-variations 0 --out runs/bc/TAC-BlockTumble-v1_single_tall14_mixed3.zip ;;
  block_mixed_ppo)
    # the 21 training blocks under 14 cm tall and at least 1.08 times as deep as tall, which the plan lets slide
    low_deep="1 5 13 15 17 18 22 23 30 42 44 45 47 50 60 71 72 76 77 80 98"
    pool="$(seq -s ' ' 0 99) $low_deep $low_deep $low_deep $low_deep"
    "$PY" baselines/train_ppo.py --env-id TAC-BlockTumble-v1 "${common[@]}" --keypoints ground_truth:top_center_2 \
        --init-from assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single_mixed.zip --train-variations $pool \
        --learning-rate 1e-4 --exp-name single_mixed_finetune_low_deep --run-dir runs/frozen_block --total-steps 40000 --num-envs 1 \
        --eval-every 10000 ;;
  door)
    "$PY" baselines/train_ppo.py --env-id TAC-DoorOpen-v1 "${common[@]}" --keypoints jittered:handle_top --eval-keypoints ground_truth:handle_top \
        --learning-rate 1e-4 --handle-families config_a config_b --init-from assets/policies/TAC-DoorOpen-v1_tac_keypoints_axes_single_jitter_abc_robust2L.zip \
        --exp-name single_jitter_ab_robust2L_finetune --run-dir runs/frozen_door --total-steps 50000 --num-envs 2 --eval-every 25000 --checkpoint-every 5000 ;;
  door_clone_mixed)
    # the shipped clone's demonstrations (the plan misses 0.33 of the config_a and 0.29 of the config_b training
    # doors) and, on those two families' training doors, one pass of the shipped clone itself, sampling as in REINFORCE
    "$PY" baselines/pretrain_bc.py --env-id TAC-DoorOpen-v1 --single-keypoint --robust-plan --two-level-plan --keypoints jittered:handle_top \
        --eval-keypoints ground_truth:handle_top --handle-families simple config_a config_b --episodes 600 \
        --policy-episodes assets/policies/TAC-DoorOpen-v1_tac_keypoints_axes_single_jitter_abc_robust2L.zip --policy-families config_a config_b \
        --policy-sampled --eval-variations 0 --out runs/bc/TAC-DoorOpen-v1_single_jitter_abc600_robust2L_mixed.zip ;;
  *)
    echo "unknown case $case: allowed block, block_lr3e-4, block_demos, block_clone_mixed, block_mixed_ppo, door, door_clone_mixed" >&2; exit 2 ;;
esac
