"""TACWrapper: action spaces and parsing, hold semantics, observation, info, keypoint
providers, SB3 and ManiSkillVectorEnv compatibility."""

import re

import gymnasium as gym
import numpy as np
import pytest
import torch

import tac_maniskill
from tac_maniskill.controllers import ee_delta_to_action, tcp_pose_in_base
from tac_maniskill.keypoints.provider import GroundTruthKeypoints
from tac_maniskill.wrapper import DEFAULT_ACTION_CONFIG, SB3Env, TACWrapper


def _make(env_id="TAC-ButtonPress-v1", **kwargs):
    return gym.make(env_id, obs_mode="state", split="test", variation=0, **kwargs)


@pytest.fixture(scope="module")
def button():
    env = TACWrapper(_make(), "keypoints+axes")
    env.reset(seed=0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def door2():
    env = TACWrapper(_make("TAC-DoorOpen-v1"), "keypoints+axes", priority_levels=2)
    env.reset(seed=0)
    yield env
    env.close()


def test_package_exports_the_wrapper_lazily():
    assert tac_maniskill.TACWrapper is TACWrapper


def test_action_spaces(button, door2):
    assert button.action_space == gym.spaces.Discrete(14)
    assert door2.action_space == gym.spaces.MultiDiscrete([51, 52])
    assert door2.single_action_space == door2.action_space
    base_dim = button.unwrapped.single_observation_space.shape[0]
    assert button.single_observation_space.shape == (base_dim + 3 * 2 + 9,)
    assert button.observation_space.shape == (1, base_dim + 3 * 2 + 9)


@pytest.mark.parametrize(
    "action", [3, np.int64(3), np.array(3), np.array([3]), np.array([[3]], dtype=np.int32), torch.tensor(3), torch.tensor([3])]
)
def test_single_level_accepts_ints_numpy_and_torch(button, action):
    _, _, _, _, info = button.step(action)
    assert info["tac_controllers"] == [(button.controllers.names[3],)]
    assert info["tac_action"].tolist() == [[3]]


@pytest.mark.parametrize("action", [[3, 51], (0, 7), np.array([3, 51]), torch.tensor([[3, 51]]), np.array([[50, 0]], dtype=np.uint8)])
def test_two_levels_accept_lists_numpy_and_torch(door2, action):
    _, _, _, _, info = door2.step(action)
    idx = np.asarray(torch.as_tensor(action)).reshape(1, 2)
    names = door2.controllers.names + ["none"]
    assert info["tac_controllers"] == [tuple(names[int(i)] for i in idx[0])]
    assert door2.controller_names(np.array([[0, 51]])) == [("gripper(open)", "none")]


@pytest.mark.parametrize(
    "action, message",
    [
        (-1, "out of range: allowed 0..13"),
        (14, "out of range: allowed 0..13"),
        (np.array([14]), "out of range: allowed 0..13"),
        (2.5, "dtype float64; expected integer"),
        (np.array([1.0]), "dtype float64; expected integer"),
        (np.nan, "contains NaN"),
        (torch.tensor([float("nan")]), "contains NaN"),
        (True, "is a bool"),
        (np.array([1, 2]), re.escape("shape (2,); allowed shapes")),
        ("3", "expected an int"),
    ],
)
def test_bad_single_level_actions_raise(button, action, message):
    with pytest.raises(ValueError, match=message):
        button.step(action)


@pytest.mark.parametrize(
    "action, message",
    [
        ([51, 0], "top priority level is out of range: allowed 0..50"),
        ([0, 52], r"lower priority level is out of range: allowed 0..51 \(51 = none\)"),
        ([0, -3], "lower priority level is out of range"),
        (3, re.escape("shape (); allowed shapes [(1, 2), (2,)]")),
        ([[0, 1, 2]], "allowed shapes"),
    ],
)
def test_bad_two_level_actions_raise(door2, action, message):
    with pytest.raises(ValueError, match=message):
        door2.step(action)


def test_unknown_controller_name_lists_the_valid_ones():
    with pytest.raises(ValueError) as err:
        TACWrapper(_make(), ["pos(err)@kp0", "pos(sideways)@kp0"])
    msg = str(err.value)
    assert "pos(sideways)@kp0" in msg and "valid names" in msg and "force(-z_obj)" in msg and "pos(x_obj)@kp1" in msg


def test_custom_list_and_bad_arguments():
    env = TACWrapper(_make(), ["force(-z_obj)", "pos(err)@kp0"])
    assert env.action_space == gym.spaces.Discrete(2) and env.controllers.names == ["force(-z_obj)", "pos(err)@kp0"]
    env.close()
    with pytest.raises(ValueError, match="allowed"):
        TACWrapper(_make(), "all-of-them")
    with pytest.raises(ValueError, match="hold_steps"):
        TACWrapper(_make(), hold_steps=0)
    with pytest.raises(ValueError, match="pd_ee_delta_pose"):
        TACWrapper(_make(control_mode="pd_joint_delta_pos"))
    with pytest.raises(ValueError, match="ground-truth"):
        TACWrapper(_make(), "manual", keypoints=lambda env, obs: env.semantic_keypoints())


@pytest.mark.parametrize("hold", [1, 2, 3])
def test_each_policy_step_holds_for_hold_steps_control_steps(hold):
    env = TACWrapper(_make("TAC-DoorOpen-v1"), "keypoints+axes", hold_steps=hold)
    env.reset(seed=0)
    base = env.unwrapped
    idle = env.controllers.index("gripper(open)")  # no motion: the episode cannot end early
    for k in range(1, 4):
        _, _, terminated, truncated, _ = env.step(idle)
        assert not terminated.any() and not truncated.any()
        assert int(base.elapsed_steps[0]) == k * hold
    env.close()


def test_hold_ends_early_when_the_episode_truncates():
    env = TACWrapper(_make(max_episode_steps=3), "keypoints+axes", hold_steps=2)
    env.reset(seed=0)
    idle = env.controllers.index("pos(x_obj)@kp0")
    _, _, _, truncated, _ = env.step(idle)
    assert not truncated.any()
    _, _, _, truncated, _ = env.step(idle)
    assert truncated.all() and int(env.unwrapped.elapsed_steps[0]) == 3
    env.close()


def test_reward_is_the_sum_over_the_hold():
    env = TACWrapper(_make(), "keypoints+axes", hold_steps=3)
    env.reset(seed=0)
    rewards = []
    inner = env.env
    step = inner.step

    def spy(action):
        out = step(action)
        rewards.append(out[1].clone())
        return out

    inner.step = spy
    _, reward, _, _, _ = env.step(env.controllers.index("pos(z_obj)@kp0"))
    assert len(rewards) == 3
    torch.testing.assert_close(reward, sum(rewards))
    env.close()


def _step_reaching_kp0(env):
    """One policy step of ``pos(err)@kp0``, checking that every control step sent the position
    law's command from the live TCP (base frame) to keypoint 0; returns the commands sent."""
    sent, states = [], []
    inner = env.env
    step = inner.step

    def spy(action):
        p, _ = tcp_pose_in_base(env.unwrapped.agent)
        states.append(p.clone())
        sent.append(action.clone())
        return step(action)

    inner.step = spy
    env.step(env.controllers.index("pos(err)@kp0"))
    inner.step = step
    kp = env.targets.keypoints[:, 0]
    for p, a in zip(states, sent):
        expected = ee_delta_to_action(kp - p, torch.zeros(1, 3), env.controllers.default_gripper, DEFAULT_ACTION_CONFIG)
        torch.testing.assert_close(a, expected, atol=1e-5, rtol=1e-4)
    return sent


def test_closed_loop_action_is_the_controller_output_through_ee_delta_to_action():
    env = TACWrapper(_make(), "keypoints+axes", hold_steps=2)
    env.reset(seed=0)
    sent = _step_reaching_kp0(env)
    assert len(sent) == 2 and not torch.allclose(sent[0], sent[1])  # recomputed from the current TCP every control step
    env.close()


def test_commands_follow_the_live_robot_after_a_reset_rebuilds_the_scene():
    # Training envs draw a new variation by reconfiguring, which builds a new agent; commands
    # computed from the old agent's (frozen) TCP would send the arm astray from then on.
    env = TACWrapper(gym.make("TAC-BlockTumble-v1", obs_mode="state", split="train", reconfiguration_freq=1), "manual")
    env.reset(seed=0)
    first_agent = env.unwrapped.agent
    env.step(env.controllers.index("pos(err)@kp0"))
    env.reset(seed=1)
    assert env.unwrapped.agent is not first_agent  # the scene was rebuilt
    base = env.unwrapped  # the tasks' robot base is world-aligned: base frame = world minus its origin
    torch.testing.assert_close(env.targets.keypoints[:, 0], base.semantic_keypoints()[:, 0] - base.agent.robot.root.pose.p)
    assert len(_step_reaching_kp0(env)) == 2
    env.close()


def test_observation_appends_keypoints_relative_to_the_tcp_and_object_axes():
    env = TACWrapper(_make("TAC-BlockTumble-v1"), "keypoints+axes")
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    k = len(base.keypoint_names)
    assert obs.shape == (1, base.single_observation_space.shape[0] + 3 * k + 9)
    rel = obs[0, -9 - 3 * k : -9].reshape(k, 3)
    torch.testing.assert_close(rel, (base.semantic_keypoints() - base.agent.tcp.pose.p[:, None])[0], atol=1e-5, rtol=0)
    torch.testing.assert_close(obs[0, -9:].reshape(3, 3), base.object_axes()[0].T, atol=1e-6, rtol=0)
    env.close()


def test_keypoint_refresh_defaults_and_custom_providers():
    assert TACWrapper(_make(), "keypoints+axes").keypoint_refresh == "reset"
    door = TACWrapper(_make("TAC-DoorOpen-v1"), "keypoints+axes")
    assert door.keypoint_refresh == "policy_step"
    assert TACWrapper(_make("TAC-DoorOpen-v1"), keypoint_refresh="control_step").keypoint_refresh == "control_step"

    calls = []

    def shifted(env, obs):  # a plain callable: three points, called at reset only by default
        calls.append(1)
        return env.semantic_keypoints()[:, :3] + 0.01

    env = TACWrapper(_make("TAC-DoorOpen-v1"), "keypoints+axes", keypoints=shifted)
    assert env.keypoint_refresh == "reset" and env.num_keypoints == 3 and len(env.controllers) == 2 + 3 + 18 + 9 + 3 + 9
    env.reset(seed=0)
    n = len(calls)
    env.step(0)
    assert len(calls) == n
    torch.testing.assert_close(env.targets.keypoints, env.unwrapped.semantic_keypoints()[:, :3] + 0.01 + 0.615 * torch.tensor([1.0, 0, 0]))
    with pytest.raises(ValueError, match="needs 4"):
        TACWrapper(_make("TAC-DoorOpen-v1"), "keypoints", keypoints=shifted)
    with pytest.raises(ValueError, match="expected a torch tensor"):
        TACWrapper(_make(), keypoints=lambda env, obs: np.zeros((1, 2, 3)))
    door.close()
    env.close()


def test_door_targets_follow_the_handle_each_policy_step():
    env = TACWrapper(_make("TAC-DoorOpen-v1"), "keypoints+axes")
    env.reset(seed=0)
    base = env.unwrapped
    qpos = base.door.get_qpos().clone()
    qpos[:, 1] = 0.8  # turn the handle by hand
    base.door.set_qpos(qpos)
    env.step(env.controllers.index("gripper(open)"))
    gt = GroundTruthKeypoints()
    torch.testing.assert_close(env.targets.keypoints[:, 2], gt(base)[:, 2] + torch.tensor([0.615, 0, 0]), atol=1e-4, rtol=0)
    env.close()


def test_gripper_target_persists_until_changed():
    env = TACWrapper(_make("TAC-DoorOpen-v1"), "keypoints+axes", priority_levels=2)
    env.reset(seed=0)
    names = env.controllers
    width = lambda: float(env.unwrapped.agent.robot.get_qpos()[0, -2:].sum())  # noqa: E731
    assert width() > 0.07  # open at reset (the door set's default)
    opened = env.gripper
    env.step(names.indices(["gripper(close)", "none"]))
    assert opened.tolist() == [[1.0]] and env.gripper.tolist() == [[-1.0]]  # the plan's target replaces the old one
    for _ in range(3):
        env.step(names.indices(["rot(z_ee->-z_obj)", "none"]))
    assert width() < 0.01
    env.reset(seed=1)
    for _ in range(3):
        env.step(names.indices(["rot(z_ee->-z_obj)", "none"]))
    assert width() > 0.07
    env.close()


@pytest.mark.parametrize("levels", [1, 3])
def test_sb3_check_env_passes(levels):
    from stable_baselines3.common.env_checker import check_env

    tac = TACWrapper(_make("TAC-DoorOpen-v1"), "keypoints+axes", priority_levels=levels)
    env = SB3Env(tac)
    assert env.tac is tac and env.tac.provider is tac.target_source.provider  # no reach-through env.env
    check_env(env, warn=True)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
    assert isinstance(info["tac_controllers"], tuple) and len(info["tac_controllers"]) == levels
    env.close()


def test_maniskill_vector_env_wraps_one_env_and_auto_resets():
    from mani_skill.vector.wrappers.gymnasium import ManiSkillVectorEnv

    vec = ManiSkillVectorEnv(TACWrapper(_make(max_episode_steps=4), "keypoints+axes"), auto_reset=True)
    assert vec.single_action_space == gym.spaces.Discrete(14)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (1, vec.single_observation_space.shape[0])
    action = torch.tensor([4])
    _, _, _, truncated, info = vec.step(action)
    assert not truncated.any()
    obs, _, _, truncated, info = vec.step(action)
    assert truncated.all() and "final_info" in info and "final_observation" in info
    assert int(vec.unwrapped.elapsed_steps[0]) == 0  # reset by the vector env
    assert obs.shape == (1, vec.single_observation_space.shape[0])
    vec.close()


def test_dict_observations_get_the_target_arrays_under_extra():
    env = TACWrapper(gym.make("TAC-ButtonPress-v1", obs_mode="state_dict", split="test", variation=0), "keypoints+axes")
    obs, _ = env.reset(seed=0)
    assert obs["extra"]["tac_keypoints"].shape == (1, 2, 3) and obs["extra"]["tac_object_axes"].shape == (1, 3, 3)
    assert env.single_observation_space["extra"]["tac_keypoints"].shape == (2, 3)
    obs, *_ = env.step(0)
    assert set(obs["extra"]) >= {"tac_keypoints", "tac_object_axes", "tcp_pose"}
    env.close()


class _FakeBatchedTask(gym.Env):
    """A stand-in for a GPU-batched TAC task (physx_cpu runs one env per process): three envs
    whose TCP moves by the commanded translation; env 1 succeeds at its 3rd control step."""

    TASK = "button_press"
    control_mode = "pd_ee_delta_pose"
    keypoint_names = ["button_center", "button_rim"]

    def __init__(self, n=3):
        from types import SimpleNamespace

        from mani_skill.utils.structs import Pose

        self._Pose = Pose
        self.num_envs, self.device = n, torch.device("cpu")
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n, 4), np.float32)
        self.action_space = gym.spaces.Box(-1, 1, (n, 7), np.float32)
        root = Pose.create_from_pq(p=torch.tensor([[-0.615, 0.0, 0.0]]).repeat(n, 1))
        self.agent = SimpleNamespace(tcp=SimpleNamespace(pose=None), robot=SimpleNamespace(root=SimpleNamespace(pose=root)))
        self.actions = []
        self._init_raw_obs = None
        self.reset()

    def _set_tcp(self, p):
        self.tcp = p
        self.agent.tcp.pose = self._Pose.create_from_pq(p=p, q=torch.tensor([[0.0, 1.0, 0.0, 0.0]]).repeat(self.num_envs, 1))

    def _obs(self):
        return torch.cat([self.tcp, self.elapsed_steps[:, None].float()], dim=1)

    def reset(self, *, seed=None, options=None):
        self._set_tcp(torch.zeros(self.num_envs, 3) + torch.tensor([0.0, 0.0, 0.2]))
        self.elapsed_steps = torch.zeros(self.num_envs, dtype=torch.int32)
        return self._obs(), {}

    def semantic_keypoints(self):
        return torch.tensor([[0.05, 0.0, 0.1], [0.0, 0.05, 0.1]]).repeat(self.num_envs, 1, 1)

    def object_axes(self):
        return torch.eye(3).repeat(self.num_envs, 1, 1)

    def ee_contact_force(self):
        return torch.zeros(self.num_envs, 3)

    def step(self, action):
        self.actions.append(action.clone())
        self._set_tcp(self.tcp + 0.04 * action[:, :3])
        self.elapsed_steps += 1
        success = (torch.arange(self.num_envs) == 1) & (self.elapsed_steps >= 3)
        reward = torch.ones(self.num_envs)
        return self._obs(), reward, success, torch.zeros(self.num_envs, dtype=torch.bool), {"success": success}


def test_batched_envs_take_per_env_controllers_and_stop_finished_envs_inside_a_hold():
    fake = _FakeBatchedTask()
    env = TACWrapper(fake, "keypoints+axes", hold_steps=2)
    assert env.action_space == gym.spaces.MultiDiscrete([14, 14, 14])
    env.reset()
    s = env.controllers
    idx = s.indices(["pos(err)@kp0", "pos(err)@kp1", "force(-z_obj)"])
    obs, reward, terminated, truncated, info = env.step(np.array(idx))
    assert info["tac_controllers"] == [("pos(err)@kp0",), ("pos(err)@kp1",), ("force(-z_obj)",)]
    first = fake.actions[0]
    assert first[0, 0] > 0 and first[1, 1] > 0 and first[2, 2] < 0  # each env its own controller
    assert not terminated.any() and reward.tolist() == [2.0, 2.0, 2.0]
    obs, reward, terminated, truncated, info = env.step(torch.tensor(idx))
    # env 1 succeeded at its 3rd control step: its obs, reward and flags stop there
    assert terminated.tolist() == [False, True, False]
    assert reward.tolist() == [2.0, 1.0, 2.0]
    assert obs[:, 3].tolist() == [4.0, 3.0, 4.0]
    assert info["success"].tolist() == [False, True, False]
    with pytest.raises(ValueError, match=re.escape("allowed shapes [(3,), (3, 1)]")):
        env.step(0)
    env2 = TACWrapper(_FakeBatchedTask(), "keypoints+axes", priority_levels=2)
    assert env2.action_space == gym.spaces.MultiDiscrete([[14, 15]] * 3)
    env2.reset()
    env2.step(np.array([[0, 14], [1, 0], [2, 14]]))
    with pytest.raises(ValueError, match="allowed shapes"):
        env2.step(np.array([0, 14]))


def test_descriptor_provider_by_name_and_manual_set_refuses_it():
    from tac_maniskill.keypoints import DescriptorKeypoints

    env = TACWrapper(_make(), "keypoints+axes", keypoints="descriptor")
    assert isinstance(env.provider, DescriptorKeypoints) and env.provider.family == "button"
    env.reset(seed=0)
    base_frame = env.unwrapped.semantic_keypoints() + 0.615 * torch.tensor([1.0, 0, 0])  # targets are in the robot base frame
    err = (env.targets.keypoints - base_frame).norm(dim=-1)
    assert err.max() < 0.05, err  # found from the image, close to the semantic points
    env.close()
    with pytest.raises(ValueError, match="targets the ground-truth semantic points"):
        TACWrapper(_make(), "manual", keypoints="descriptor")
    with pytest.raises(ValueError, match=r"unknown keypoint provider 'sift'.*'ground_truth', 'descriptor'"):
        TACWrapper(_make(), keypoints="sift")


def test_reset_only_keypoints_follow_the_object_when_tracking():
    from mani_skill.utils.structs.pose import Pose

    def once(env, obs):  # a plain callable: read at reset only
        return env.semantic_keypoints()

    env = TACWrapper(_make("TAC-BlockTumble-v1"), "keypoints+axes", keypoints=once, priority_levels=2)
    assert env.keypoint_refresh == "reset" and env.track_refresh == "policy_step"
    env.reset(seed=0)
    u = env.unwrapped
    to_base = 0.615 * torch.tensor([1.0, 0, 0])
    # tip the block by 60 degrees about its y axis and lift it: the targets must come along
    p0, q0 = u.block.pose.p.clone(), u.block.pose.q.clone()
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    tilt = torch.tensor([[c, 0.0, s, 0.0]])
    from mani_skill.utils.geometry.rotation_conversions import quaternion_multiply

    u.block.set_pose(Pose.create_from_pq(p=p0 + torch.tensor([0.05, 0.0, 0.05]), q=quaternion_multiply(q0, tilt)))
    env.step(env.controllers.indices(["force(x_obj)@kp7", "none"]))
    torch.testing.assert_close(env.targets.keypoints, u.semantic_keypoints() + to_base, atol=5e-3, rtol=0)
    torch.testing.assert_close(env.targets.object_axes, u.object_axes(), atol=1e-3, rtol=0)  # columns, as the env's
    env.close()
    # tracking off: the targets stay where they were found
    still = TACWrapper(_make("TAC-BlockTumble-v1"), "keypoints+axes", keypoints=once, priority_levels=2, track_object=False)
    still.reset(seed=0)
    before = still.targets.keypoints.clone()
    still.unwrapped.block.set_pose(Pose.create_from_pq(p=p0 + torch.tensor([0.05, 0.0, 0.05]), q=q0))
    still.step(still.controllers.indices(["force(x_obj)@kp7", "none"]))
    torch.testing.assert_close(still.targets.keypoints, before)
    still.close()


def test_a_reset_whose_image_hides_the_keypoints_is_drawn_again():
    from tac_maniskill.keypoints.provider import KeypointNotFoundError

    hidden = set()  # call numbers (0: the wrapper's construction) at which the "camera" sees no cap
    calls = []

    def camera(env, obs):
        calls.append(1)
        if len(calls) - 1 in hidden:
            raise KeypointNotFoundError("env 0: no object pixels with valid depth in the image")
        return env.semantic_keypoints()

    env = TACWrapper(gym.make("TAC-ButtonPress-v1", obs_mode="state", split="train"), "keypoints+axes", keypoints=camera)
    _, info = env.reset(seed=3)
    assert info["tac_reset_redraws"] == 0 and env.reset_redraws == 0
    seeded_box = env.unwrapped.button_box.pose.p.clone()
    hidden.update({len(calls), len(calls) + 1})  # the next two images hide the cap
    _, info = env.reset(seed=3)
    assert info["tac_reset_redraws"] == 2 and env.reset_redraws == 2
    box = env.unwrapped.button_box.pose.p
    assert not torch.allclose(box, seeded_box), "a redraw must be a new episode, not the hidden one again"
    torch.testing.assert_close(env.targets.keypoints, env.unwrapped.semantic_keypoints() + 0.615 * torch.tensor([1.0, 0, 0]))
    env.step(0)  # the episode is usable
    env.close()

    strict = TACWrapper(_make(), "keypoints+axes", keypoints=camera, keypoint_redraws=1)
    hidden.update({len(calls), len(calls) + 1})
    with pytest.raises(KeypointNotFoundError, match="no object pixels"):
        strict.reset(seed=0)
    strict.close()
    with pytest.raises(ValueError, match=r"keypoint_redraws must be an int >= 0, got -1"):
        TACWrapper(_make(), "keypoints+axes", keypoint_redraws=-1)
