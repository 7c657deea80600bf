"""The cached arm controller simulates exactly what ManiSkill's own does."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from mani_skill.agents.controllers.pd_ee_pose import PDEEPoseController

import tac_maniskill  # noqa: F401
from tac_maniskill.envs.ee_pose_cache import CachedEEPoseController, uncache_ee_pose_at_base


def _arm(env):
    return env.unwrapped.agent.controller.controllers["arm"]


@pytest.mark.parametrize("env_id", ["TAC-BlockTumble-v1", "TAC-DoorOpen-v1"])
def test_cached_controller_steps_bit_for_bit_like_maniskills(env_id):
    cached = gym.make(env_id, obs_mode="state", control_mode="pd_ee_delta_pose", variation=0)
    plain = gym.make(env_id, obs_mode="state", control_mode="pd_ee_delta_pose", variation=0)
    cached.reset(seed=3)
    plain.reset(seed=3)
    assert type(_arm(cached)) is CachedEEPoseController
    assert uncache_ee_pose_at_base(plain.unwrapped.agent) and type(_arm(plain)) is PDEEPoseController  # ManiSkill's own, as it ships
    rng = np.random.default_rng(0)
    for step in range(80):
        a = rng.uniform(-1, 1, 7).astype(np.float32)
        oc, _, _, _, _ = cached.step(a)
        op, _, _, _, _ = plain.step(a)
        qc, qp = cached.unwrapped.agent.robot.get_qpos(), plain.unwrapped.agent.robot.get_qpos()
        assert torch.equal(qc, qp), (step, (qc - qp).abs().max())
        assert torch.equal(oc, op), step
    # a reset that rebuilds the scene builds a new agent, and the tasks switch its arm again
    cached.reset(seed=4, options={"reconfigure": True})
    assert type(_arm(cached)) is CachedEEPoseController
    cached.close()
    plain.close()


def test_the_cached_pose_is_a_copy_callers_may_edit():
    env = gym.make("TAC-BlockTumble-v1", obs_mode="state", control_mode="pd_ee_delta_pose", variation=0)
    env.reset(seed=0)
    arm = _arm(env)
    first = arm.ee_pose_at_base
    first.raw_pose[:] = 0.0
    again = arm.ee_pose_at_base
    assert torch.equal(again.raw_pose, (arm.root_link.pose.inv() * arm.ee_pose).raw_pose)
    env.close()


def test_bench_env_reports_the_cache_speedup(tmp_path):
    import bench_env

    out = bench_env.main(bench_env.Args(out=tmp_path / "b.json", rounds=1, steps_per_round=3))
    for env_id in ("TAC-ButtonPress-v1", "TAC-BlockTumble-v1", "TAC-DoorOpen-v1"):
        r = out[env_id]
        assert r["maniskill_controller_steps_per_s"] > 0 and r["cache_speedup"] == pytest.approx(r["steps_per_s"] / r["maniskill_controller_steps_per_s"], rel=0.01)  # of rounded rates
    assert "cache_speedup" not in out["PushCube-v1"]
    door = out["TAC-DoorOpen-v1"]
    assert door["batched_latch_steps_per_s"] > 0 and door["latch_speedup"] == pytest.approx(door["steps_per_s"] / door["batched_latch_steps_per_s"], rel=0.01)
    assert "latch_speedup" not in out["TAC-BlockTumble-v1"] and "TAC-DoorOpen-v1:batched_latch" not in out
    for env_id in ("TAC-ButtonPress-v1", "TAC-BlockTumble-v1", "TAC-DoorOpen-v1"):
        r = out[env_id]
        assert r["uncached_links_steps_per_s"] > 0 and r["link_cache_speedup"] == pytest.approx(r["steps_per_s"] / r["uncached_links_steps_per_s"], rel=0.01)
