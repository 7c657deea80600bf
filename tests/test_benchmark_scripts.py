"""The benchmark/*.sh scripts tie published numbers to commands: every command they would run
parses with its script's own command line, and the files it names exist."""

from __future__ import annotations

import shlex
import subprocess
from pathlib import Path

import pytest
import tyro

import pretrain_bc
import train_keypoints_reinforce
import train_ppo

ROOT = Path(__file__).resolve().parents[1]


def commands(script: str, *args: str) -> list[list[str]]:
    """The command lines ``benchmark/<script>`` would run, printed instead (PY=echo)."""
    out = subprocess.run(["bash", str(ROOT / "benchmark" / script), *args], env={"PY": "echo", "PATH": "/usr/bin:/bin"},
                         capture_output=True, text=True, check=True).stdout
    lines = [shlex.split(line) for line in out.splitlines() if line.strip()]
    assert lines[0] == ["baselines/run_archive.py", "restore"]  # a fresh clone resumes the committed runs first
    return lines[1:]


@pytest.mark.parametrize("lane", ["a", "b"])
def test_the_ppo_grid_lanes_split_the_grid_and_parse(lane):
    runs = commands("ppo_from_scratch.sh", lane)
    assert runs and all(c[0] == "baselines/train_ppo.py" for c in runs)
    parsed = [train_ppo.cli(c[1:]) for c in runs]
    assert all(a.resume and a.num_envs == 1 for a in parsed)
    other = {(a.env_id, a.method, a.seed) for a in map(train_ppo.cli, (c[1:] for c in commands("ppo_from_scratch.sh", "b" if lane == "a" else "a")))}
    mine = {(a.env_id, a.method, a.seed) for a in parsed}
    assert not mine & other
    every = mine | other
    assert len(every) == 3 * (2 * 5 + 2 * 3)  # 3 tasks; TAC (Manual), Keypoints+Axes 5 seeds, EE-space, Keypoints 3


def test_the_door_handle_radius_lanes_split_the_door_grid_and_name_their_runs():
    lanes = [[train_ppo.cli(c[1:]) for c in commands("ppo_door_handle_radius.sh", lane)] for lane in ("a", "b")]
    runs = [(a.method, a.seed) for lane in lanes for a in lane]
    assert len(runs) == len(set(runs)) == 2 * 5 + 2 * 3  # TAC (Manual), Keypoints+Axes 5 seeds, EE-space, Keypoints 3
    every = [a for lane in lanes for a in lane]
    assert all(a.env_id == "TAC-DoorOpen-v1" and a.resume and a.num_envs == 1 and a.handle_reward_radius == 0.08 for a in every)
    assert all(a.exp_name == f"{a.method}_handle_r0.08" for a in every)
    # the radius is the only change against the from-scratch grid's door runs
    grid = {(a.method, a.seed): a for a in map(train_ppo.cli, (c[1:] for lane in "ab" for c in commands("ppo_from_scratch.sh", lane)))
            if a.env_id == "TAC-DoorOpen-v1"}
    assert set(grid) == set(runs)
    for a in every:
        assert {k: v for k, v in vars(a).items() if getattr(grid[a.method, a.seed], k) != v} == {"handle_reward_radius": 0.08, "exp_name": a.exp_name}


@pytest.mark.parametrize("case", ["block", "block_mixed", "door_config_a", "door_config_b", "door_config_a_ik_retry"])
def test_the_reinforce_lanes_parse_and_name_shipped_policies(case):
    runs = commands("reinforce_keypoints.sh", case)
    assert runs and all(c[0] == "baselines/train_keypoints_reinforce.py" for c in runs)
    stops = [int(c[c.index("--stop-at") + 1]) for c in runs]
    assert stops == sorted(stops) and stops[-1] == 1200  # the seeds move forward together to the end
    parsed = [tyro.cli(train_keypoints_reinforce.Args, args=c[1:]) for c in runs[:3] + runs[-3:]]  # the rest differ in --stop-at only
    assert {a.seed for a in parsed} == {0, 1, 2} and all(a.resume and a.object_cells and a.iterations == 1200 for a in parsed)
    assert all((ROOT / a.policy).is_file() for a in parsed)
    if case.startswith("door"):
        assert {a.handle_family for a in parsed} == {case.removeprefix("door_").removesuffix("_ik_retry")} and all(a.sampled_actions for a in parsed)
    assert all(a.ik_retry == case.endswith("_ik_retry") for a in parsed)
    # each frozen policy's runs have a folder of their own (the run's name does not say the policy)
    assert {str(a.run_dir) for a in parsed} == {"runs/reinforce_frozen_block_mixed" if case == "block_mixed" else "runs/reinforce_frozen"}
    if case == "block_mixed":
        assert {a.policy.name for a in parsed} == {"TAC-BlockTumble-v1_tac_keypoints_axes_single_mixed.zip"}


def test_an_unknown_reinforce_case_is_refused():
    res = subprocess.run(["bash", str(ROOT / "benchmark" / "reinforce_keypoints.sh"), "door_config_c"], env={"PY": "echo", "PATH": "/usr/bin:/bin"},
                         capture_output=True, text=True)
    assert res.returncode == 2 and "door_config_c" in res.stderr and "door_config_a" in res.stderr


@pytest.mark.parametrize("case", ["block", "block_lr3e-4", "door"])
def test_the_frozen_policy_fine_tunes_parse_and_start_from_shipped_policies(case):
    (run,) = commands("frozen_policies.sh", case)
    assert run[0] == "baselines/train_ppo.py"
    args = train_ppo.cli(run[1:])
    assert args.resume and args.init_from is not None and (ROOT / args.init_from).is_file()
    if case.startswith("block"):
        assert args.learning_rate == (1e-4 if case == "block" else 3e-4)
        from tac_maniskill.assets.variations import load_variations

        deep = [i for i, s in enumerate(load_variations("block_tumble", "train")) if s.size[0] >= 0.13 and s.size[2] >= 0.13]
        assert sorted(set(args.train_variations)) == list(range(100))  # every training block stays in the draw
        assert all(args.train_variations.count(i) == (5 if i in deep else 1) for i in range(100))
    else:
        assert args.handle_families == ("config_a", "config_b") and args.num_envs == 2


def test_the_block_demonstrations_fine_tune_clones_the_plan_on_the_tall_blocks():
    clone, run = commands("frozen_policies.sh", "block_demos")
    assert clone[0] == "baselines/pretrain_bc.py" and run[0] == "baselines/train_ppo.py"
    bc, args = pretrain_bc.cli(clone[1:]), train_ppo.cli(run[1:])
    from tac_maniskill.assets.variations import load_variations

    tall = [i for i, s in enumerate(load_variations("block_tumble", "train")) if s.size[2] >= 0.135]
    assert bc.env_id == args.env_id == "TAC-BlockTumble-v1" and bc.single_keypoint
    assert list(bc.variation_ids) == tall and bc.episodes == 3 * len(tall)
    assert args.demos == bc.out.with_suffix(".demos.npz")  # the demonstrations the clone's collection caches
    assert args.resume and (ROOT / args.init_from).is_file() and args.keypoints == "ground_truth:top_center_2"
    assert sorted(set(args.train_variations)) == list(range(100))
    assert all(args.train_variations.count(i) == (3 if i in tall else 1) for i in range(100))


def test_the_mixed_block_clone_joins_the_plan_on_tall_blocks_and_the_policy_elsewhere():
    (clone,) = commands("frozen_policies.sh", "block_clone_mixed")
    assert clone[0] == "baselines/pretrain_bc.py"
    bc = pretrain_bc.cli(clone[1:])
    from tac_maniskill.assets.variations import load_variations

    tall = [i for i, s in enumerate(load_variations("block_tumble", "train")) if s.size[2] >= 0.14]
    assert bc.single_keypoint and list(bc.variation_ids) == tall and bc.episodes == 3 * len(tall)
    assert (ROOT / bc.policy_episodes).is_file() and bc.policy_passes == 3


def test_the_mixed_door_clone_adds_the_shipped_clones_sampled_episodes_on_the_new_families():
    (clone,) = commands("frozen_policies.sh", "door_clone_mixed")
    bc = pretrain_bc.cli(clone[1:])
    assert bc.single_keypoint and bc.robust_plan and bc.two_level_plan and bc.episodes == 600 and bc.keypoints == "jittered:handle_top"
    assert bc.handle_families == ("simple", "config_a", "config_b") and bc.policy_families == ("config_a", "config_b")
    assert bc.policy_sampled and bc.policy_episodes.name == "TAC-DoorOpen-v1_tac_keypoints_axes_single_jitter_abc_robust2L.zip"
    assert (ROOT / bc.policy_episodes).is_file() and not bc.variation_ids
    doors, _ = pretrain_bc.policy_episode_doors(bc)
    assert len(doors) == 200  # every config_a and config_b training door once


def test_the_mixed_clone_fine_tune_oversamples_the_blocks_the_plan_lets_slide():
    (run,) = commands("frozen_policies.sh", "block_mixed_ppo")
    args = train_ppo.cli(run[1:])
    from tac_maniskill.assets.variations import load_variations

    low_deep = [i for i, s in enumerate(load_variations("block_tumble", "train")) if s.size[2] < 0.14 and s.size[0] / s.size[2] >= 1.08]
    assert args.resume and args.init_from.name == "TAC-BlockTumble-v1_tac_keypoints_axes_single_mixed.zip" and (ROOT / args.init_from).is_file()
    assert all(args.train_variations.count(i) == (5 if i in low_deep else 1) for i in range(100))


def test_the_ik_retry_evaluations_parse_switch_it_on_and_name_committed_files():
    import evaluate
    import evaluate_keypoints

    out = subprocess.run(["bash", str(ROOT / "benchmark" / "ik_retry.sh")], env={"PY": "echo", "PATH": "/usr/bin:/bin"},
                         capture_output=True, text=True, check=True).stdout
    runs = [shlex.split(line) for line in out.splitlines() if line.strip()]
    assert len(runs) == 3 + 2 + 3 + 1 + 2 + 1
    for c in runs:
        module = {"baselines/evaluate.py": evaluate, "baselines/evaluate_keypoints.py": evaluate_keypoints}[c[0]]
        args = tyro.cli(module.Args, args=c[1:])
        assert args.ik_retry is True and args.episodes_per_variation == 3
        assert str(args.out).startswith("results/reinforce/ik_retry/")
        for path in (getattr(args, "checkpoint", None), getattr(args, "policy", None), getattr(args, "keypoint_net", None)):
            assert path is None or (ROOT / path).exists(), path
