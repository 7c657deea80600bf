"""Simulation check of ``ee_delta_to_action`` against ManiSkill 3.0.1's ``pd_ee_delta_pose``.

Commands a few dozen control steps on PushCube-v1 (CPU) and checks that translations and
rotations expressed in the robot base frame move the TCP that way, with the rotation
pivoting about the TCP.
"""

import gymnasium as gym
import mani_skill.envs  # noqa: F401  (registers PushCube-v1)
import pytest
import torch

from tac_maniskill.controllers import (
    ee_delta_to_action,
    matrix_to_axis_angle,
    tcp_pose_in_base,
)

STEPS = 10


@pytest.fixture(scope="module")
def env():
    env = gym.make("PushCube-v1", obs_mode="state", control_mode="pd_ee_delta_pose")
    yield env
    env.close()


def _run(env, delta_x, delta_R):
    """Reset, apply a constant base-frame command for STEPS steps, return the TCP motion.

    Returns the TCP displacement (3,) in metres and its rotation (3,) as an axis-angle vector
    in the base frame (``R_end R_startᵀ``), both in the robot base frame.
    """
    env.reset(seed=0)
    agent = env.unwrapped.agent
    p0, R0 = tcp_pose_in_base(agent)
    action = ee_delta_to_action(delta_x.unsqueeze(0), delta_R.unsqueeze(0), 1.0)
    for _ in range(STEPS):
        env.step(action)
    p1, R1 = tcp_pose_in_base(agent)
    return (p1 - p0)[0], matrix_to_axis_angle(R1 @ R0.transpose(-1, -2))[0]


def test_positive_rotation_about_base_z_turns_the_tcp_right_handed(env):
    dp, rot = _run(env, torch.zeros(3), torch.tensor([0.0, 0.0, 0.05]))
    # ~0.4 of the 0.05 rad commanded each step is achieved.
    assert 0.1 < rot[2] < 0.5
    assert rot[:2].abs().max() < 0.1 * rot[2]
    assert dp.norm() < 0.005  # the rotation pivots about the TCP


def test_rotation_axis_is_expressed_in_the_base_frame(env):
    axis = torch.tensor([1.0, -1.0, 1.0]) / 3**0.5
    dp, rot = _run(env, torch.zeros(3), 0.05 * axis)
    assert torch.dot(rot, axis) / rot.norm() > 0.95
    assert rot.norm() > 0.1
    assert dp.norm() < 0.005


def test_positive_x_translation_moves_the_tcp_along_base_x(env):
    dp, rot = _run(env, torch.tensor([0.03, 0.0, 0.0]), torch.zeros(3))
    assert dp[0] > 0.06
    assert dp[1:].abs().max() < 0.1 * dp[0]
    assert rot.norm() < 0.05
