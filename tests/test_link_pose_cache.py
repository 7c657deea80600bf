"""The TCP and root link poses read once per physics state give what the simulator gives."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from mani_skill.utils.structs import Link

import tac_maniskill  # noqa: F401
from tac_maniskill.envs.link_pose_cache import StateCachedPoseLink, uncache_link_poses
from tac_maniskill.rl.envs import make_policy_env
from tac_maniskill.tasks import ENV_IDS


def _links(env):
    agent = env.unwrapped.agent
    return agent.tcp, agent.robot.root


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_cached_link_poses_step_a_tac_policy_env_bit_for_bit(env_id):
    """A TAC policy env (wrapper, controllers, keypoints) with the cache against one without, side
    by side through random controller choices and resets, one of them rebuilding the scene."""
    cached, plain = (make_policy_env(env_id, "tac_keypoints_axes", split="train", variation=None, keypoints="ground_truth")
                     for _ in range(2))

    def reset(seed, options=None):
        out = [env.reset(seed=seed, options=options) for env in (cached, plain)]
        uncache_link_poses(_links(plain))  # a reset that rebuilds the scene builds (and caches) a new agent
        assert all(type(link) is StateCachedPoseLink for link in _links(cached)) and all(type(link) is Link for link in _links(plain))
        return out

    (oc, _), (op, _) = reset(0)
    assert np.array_equal(oc, op)
    cached.action_space.seed(0)
    for step in range(45):
        if step in (15, 30):
            (oc, _), (op, _) = reset(step, {"reconfigure": True} if step == 30 else None)
            assert np.array_equal(oc, op), step
        a = cached.action_space.sample()
        oc, rc, tc, uc, ic = cached.step(a)
        op, rp, tp, up, ip = plain.step(a)
        assert np.array_equal(oc, op) and rc == rp and (tc, uc) == (tp, up), step
        assert ic["tac_controllers"] == ip["tac_controllers"]
        if tc or uc:
            (oc, _), (op, _) = reset(1000 + step)
    cached.close()
    plain.close()


def test_a_read_is_a_copy_and_a_state_change_is_seen():
    env = gym.make("TAC-BlockTumble-v1", obs_mode="state", control_mode="pd_ee_delta_pose", variation=0)
    env.reset(seed=0)
    tcp = env.unwrapped.agent.tcp
    first = tcp.pose
    first.raw_pose[:] = 0.0  # a caller editing its copy
    again = tcp.pose
    assert again.raw_pose.abs().sum() > 0 and torch.equal(again.raw_pose, Link.pose.fget(tcp).raw_pose)
    env.step(torch.tensor([0.5, 0, 0, 0, 0, 0, 0.0]))  # the arm moves: a new physics state
    moved = tcp.pose
    assert not torch.equal(moved.raw_pose, again.raw_pose) and torch.equal(moved.raw_pose, Link.pose.fget(tcp).raw_pose)
    env.reset(seed=1)  # a reset moves the arm back: the read after it is the reset's
    assert torch.equal(tcp.pose.raw_pose, Link.pose.fget(tcp).raw_pose)
    env.close()
