"""The IK-retry arm controller: where ManiSkill's CPU IK fails and holds the arm, a smaller step moves it;
everywhere else the simulation is ManiSkill's, bit for bit."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import tac_maniskill  # noqa: F401
from tac_maniskill.envs.ee_pose_cache import CachedEEPoseController
from tac_maniskill.envs.ik_retry import IKRetryEEPoseController


def _arm(env):
    return env.unwrapped.agent.controller.controllers["arm"]


def _pair(env_id="TAC-BlockTumble-v1"):
    envs = [gym.make(env_id, obs_mode="state", control_mode="pd_ee_delta_pose", variation=0, ik_retry=r) for r in (False, True)]
    for e in envs:
        e.reset(seed=3)
    return envs


#: a state and command where ManiSkill's CPU IK fails though every joint is > 0.7 rad from its limits:
#: the frozen single-keypoint door policy reaching for config_a test door 10 (episode 1, ground-truth
#: point, greedy), 3.3 cm in front of the lever; 3 cm and 0.02 rad in one control step
STALL_QPOS = [0.59992, 1.02860, -0.45695, -0.84375, -1.13966, 1.42597, 1.03911, 0.04, 0.04]
STALL_ACTION = [0.29465, 0.01152, -0.05523, -0.02408, -0.00265, -0.02469, 1.0]


def test_a_step_the_ik_cannot_solve_holds_maniskills_arm_and_moves_the_retrying_one():
    plain, retry = _pair()
    assert type(_arm(plain)) is CachedEEPoseController and type(_arm(retry)) is IKRetryEEPoseController
    tcp0 = []
    for e in (plain, retry):
        state = e.unwrapped.get_state_dict()
        arm_state = state["articulations"]["panda"]  # root pose (7), root velocities (6), qpos (9), qvel (9)
        arm_state[:, 13:22], arm_state[:, 22:31] = torch.tensor([STALL_QPOS]), 0.0
        e.unwrapped.set_state_dict(state)
        e.unwrapped.agent.controller.reset()  # drive targets at the new joint positions
        tcp0.append(e.unwrapped.agent.tcp.pose.p[0].clone())
    assert torch.equal(tcp0[0], tcp0[1])
    action = np.array(STALL_ACTION, dtype=np.float32)
    for step in range(5):  # the same command, as a policy whose observation does not change sends it
        plain.step(action)
        retry.step(action)
        arm = _arm(plain)
        assert arm._target_qpos is arm._start_qpos, step  # ManiSkill's sign of a failed IK, which the retry relies on
        if step == 0:
            assert (_arm(retry).ik_failures, _arm(retry).ik_rescued) == (1, 1)
    assert _arm(retry).ik_rescued >= 1 and _arm(plain).__class__ is CachedEEPoseController
    moved = [float(torch.linalg.vector_norm(e.unwrapped.agent.tcp.pose.p[0] - t0)) for e, t0 in zip((plain, retry), tcp0)]
    assert moved[0] < 2e-3 and moved[1] > 0.01, moved  # held still / moved on
    # the scene rebuilt at a reset has a new agent, switched again
    retry.reset(seed=4, options={"reconfigure": True})
    assert type(_arm(retry)) is IKRetryEEPoseController and _arm(retry).ik_failures == 0
    plain.close()
    retry.close()


@pytest.mark.parametrize("env_id", ["TAC-ButtonPress-v1", "TAC-DoorOpen-v1"])
def test_steps_the_ik_solves_are_bit_for_bit_maniskills(env_id):
    plain, retry = _pair(env_id)
    rng = np.random.default_rng(0)
    for step in range(40):
        a = (rng.uniform(-1, 1, 7) * [0.3, 0.3, 0.3, 1, 1, 1, 1]).astype(np.float32)  # ≤ 3 cm: what the TAC wrapper sends
        op, _, _, _, _ = plain.step(a)
        orr, _, _, _, _ = retry.step(a)
        assert torch.equal(op, orr), step
    assert _arm(retry).ik_failures == 0
    plain.close()
    retry.close()


def test_ik_retry_must_be_a_bool():
    with pytest.raises(ValueError, match=r"ik_retry='yes': allowed True or False"):
        gym.make("TAC-ButtonPress-v1", ik_retry="yes")


def test_policy_envs_and_the_reinforce_trainer_pass_it_on():
    import train_keypoints_reinforce as T

    from tac_maniskill.reinforce.keypoint_net import KeypointNet
    from tac_maniskill.rl.envs import make_policy_env

    for retry, cls in ((True, IKRetryEEPoseController), (False, CachedEEPoseController)):  # off: ManiSkill's behaviour
        env = make_policy_env("TAC-DoorOpen-v1", "tac_keypoints_axes", split="test", variation=0, keypoints="ground_truth:handle_top",
                              ik_retry=retry)
        env.reset(seed=0)
        assert type(_arm(env)) is cls
        env.close()
    args = T.Args(env_id="TAC-BlockTumble-v1", ik_retry=True)
    assert T.run_path(args).parent.name.endswith("-ik_retry")  # a run folder holds one arm controller
    assert not T.run_path(T.Args(env_id="TAC-BlockTumble-v1")).parent.name.endswith("-ik_retry")
    assert T.pool_kwargs(args)["ik_retry"] is True
    assert T.keypoint_net_record(args, KeypointNet(num_keypoints=1), 3)["ik_retry"] is True  # evaluate_keypoints.py's default
