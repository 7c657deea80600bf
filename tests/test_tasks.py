"""The three registered tasks: gymnasium API conformance, determinism, reward terms, success
and the door latch (CPU sim, one env per process)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch
from gymnasium.utils.env_checker import check_reset_return_type, data_equivalence
from gymnasium.utils.passive_env_checker import check_action_space, check_observation_space, env_reset_passive_checker, env_step_passive_checker
from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

import tac_maniskill  # noqa: F401  (registers the tasks)
from tac_maniskill.envs.button_press import PRESS_FRACTION
from tac_maniskill.envs.door_open import LATCH_RELEASE, SUCCESS_ANGLE

ENV_IDS = ["TAC-ButtonPress-v1", "TAC-BlockTumble-v1", "TAC-DoorOpen-v1"]


def make(env_id, **kwargs):
    kwargs.setdefault("obs_mode", "state")
    return gym.make(env_id, **kwargs)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_env_checker(env_id):
    """The checks of gymnasium's env checker that ManiSkill's own tasks pass through
    CPUGymWrapper (its full ``check_env`` also fails on PushCube-v1: ManiSkill keeps its own
    RNGs rather than ``env.np_random``)."""
    env = CPUGymWrapper(make(env_id, split="test", variation=0))
    check_observation_space(env.observation_space)
    check_action_space(env.action_space)
    check_reset_return_type(env)
    env_reset_passive_checker(env, seed=5)  # obs within the observation space, info a dict
    env.action_space.seed(5)
    for _ in range(5):
        obs, reward, terminated, truncated, info = env_step_passive_checker(env, env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
    action = env.action_space.sample()
    transitions = []
    for _ in range(2):  # seeded reset and step determinism
        obs, _ = env.reset(seed=9)
        transitions.append((obs, *env.step(action)[:4]))
    assert data_equivalence(transitions[0], transitions[1])
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_random_steps_finite_and_info_terms(env_id):
    env = make(env_id, reward_mode="dense")
    obs, info = env.reset(seed=3)
    u = env.unwrapped
    env.action_space.seed(3)
    for _ in range(200):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert torch.isfinite(obs).all()
        assert torch.isfinite(reward).all()
        terms = sum(info[f"reward_{k}"] for k in u.REWARD_TERMS)
        assert torch.allclose(reward, terms)
        if (terminated | truncated).any():
            obs, info = env.reset()
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_variation_and_rollout(env_id):
    def rollout(seed):
        env = make(env_id)
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [obs.clone()]
        for _ in range(15):
            obs, reward, *_ = env.step(torch.as_tensor(rng.uniform(-1, 1, size=7), dtype=torch.float32))
            out.append(obs.clone())
            out.append(reward.reshape(1, 1).clone())
        spec = env.unwrapped.episode_specs[0]
        env.close()
        return spec, out

    spec_a, a = rollout(11)
    spec_b, b = rollout(11)
    assert spec_a == spec_b
    for x, y in zip(a, b):
        assert torch.allclose(x, y, atol=1e-5)
    # a different seed gives another variation for at least one of a few seeds
    specs = {rollout(s)[0].spec_hash() for s in (1, 2, 3)}
    assert len(specs) > 1


def test_ee_contact_force_is_zero_after_reset_not_the_last_episodes():
    """The contact list is the last physics step's: right after a reset it still holds the
    previous episode's contacts, which must not reach the force controllers."""
    env = make("TAC-BlockTumble-v1", split="test", variation=0, control_mode="pd_ee_delta_pose")
    env.reset(seed=0)
    down = torch.tensor([0, 0, -1, 0, 0, 0, -1], dtype=torch.float32)
    for _ in range(10):  # press the closed fingers onto the table
        env.step(down)
    assert float(env.unwrapped.ee_contact_force().norm()) > 1.0
    env.reset(seed=0)
    assert float(env.unwrapped.ee_contact_force().norm()) == 0.0
    env.step(down)  # after a step the force is the simulator's again (finite, read anew)
    assert torch.isfinite(env.unwrapped.ee_contact_force()).all()
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_variation_and_split_errors(env_id):
    with pytest.raises(ValueError, match="split"):
        make(env_id, split="validation")
    with pytest.raises(ValueError, match=r"variation=15 .*\[0, 14\]"):
        make(env_id, split="test", variation=15)
    with pytest.raises(ValueError, match="variation"):
        make(env_id, split="test", variation="3")


def test_variation_pool_draws_only_its_indices_and_weights_repeats():
    env = make("TAC-BlockTumble-v1", variation_pool=(3, 7, 7, 7))
    drawn = []
    for seed in range(12):
        env.reset(seed=seed)
        drawn.append(int(env.unwrapped.variation_idx[0]))
        assert env.unwrapped.episode_specs[0] == env.unwrapped.specs[drawn[-1]]
    env.close()
    assert set(drawn) == {3, 7}
    assert drawn.count(7) > drawn.count(3)


def test_variation_pool_errors():
    with pytest.raises(ValueError, match=r"variation_pool=\(3, 100\) for the train split .*\[0, 99\]"):
        make("TAC-BlockTumble-v1", variation_pool=(3, 100))
    with pytest.raises(ValueError, match=r"variation_pool=\(\) .*non-empty"):
        make("TAC-BlockTumble-v1", variation_pool=())
    with pytest.raises(ValueError, match="give one"):
        make("TAC-BlockTumble-v1", variation=2, variation_pool=(3,))


def test_door_handle_family_error():
    with pytest.raises(ValueError, match="config_a"):
        make("TAC-DoorOpen-v1", handle_family="wooden")


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_moving_toward_target_is_rewarded(env_id):
    env = make(env_id, reward_mode="dense", split="test", variation=1)
    env.reset(seed=0)
    u = env.unwrapped
    target = {"TAC-ButtonPress-v1": "button_center", "TAC-BlockTumble-v1": "top_center_2", "TAC-DoorOpen-v1": "handle_middle"}[env_id]
    k = u.keypoint_names.index(target)
    err = u.semantic_keypoints()[0, k] - u.agent.tcp.pose.p[0]
    action = torch.zeros(7)
    action[:3] = 0.3 * err / err.norm()  # 3 cm toward the target, gripper as commanded below
    action[6] = -1.0
    _, _, _, _, info = env.step(action)
    assert info["reward_distance"].item() > 0.0
    action[:3] = -action[:3]
    _, _, _, _, info = env.step(action)
    assert info["reward_distance"].item() < 0.0
    env.close()


def test_button_pressed_past_threshold_succeeds():
    env = make("TAC-ButtonPress-v1", reward_mode="dense", split="test", variation=2)
    env.reset(seed=0)
    u = env.unwrapped
    travel = u.travel[0].item()
    # hold the cap pressed with a stiff drive target (as a finger would)
    joint = u.button_box.active_joints[0]
    joint.set_drive_properties(stiffness=1e4, damping=50.0)
    joint.set_drive_target(torch.tensor([0.95 * travel]))
    _, reward, terminated, _, info = env.step(torch.zeros(7))
    assert info["press_fraction"].item() >= PRESS_FRACTION
    assert info["success"].item() and terminated.item()
    assert info["reward_success"].item() == 100.0
    assert info["reward_press"].item() > 0.0
    # released, the spring brings it back up and success goes away
    joint.set_drive_properties(stiffness=300.0, damping=5.0)
    joint.set_drive_target(torch.tensor([0.0]))
    for _ in range(10):
        _, _, _, _, info = env.step(torch.zeros(7))
    assert info["press_fraction"].item() < 0.1 and not info["success"].item()
    env.close()


def test_button_spring_holds_against_gravity():
    env = make("TAC-ButtonPress-v1", split="test", variation=0)
    env.reset(seed=0)
    for _ in range(20):
        env.step(torch.zeros(7))
    assert abs(env.unwrapped.press_fraction().item()) < 0.02
    env.close()


def test_block_tumbled_pose_succeeds():
    env = make("TAC-BlockTumble-v1", reward_mode="dense", split="test", variation=0)
    env.reset(seed=0)
    u = env.unwrapped
    assert abs(u.tumble_angle().item() - np.pi / 2) < 1e-3
    pose = u.block.pose
    # rotate +90° about the block's own y axis: its -x face ends up facing +z
    half = torch.tensor([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0], dtype=torch.float32)
    from mani_skill.utils.geometry.rotation_conversions import quaternion_multiply

    q = quaternion_multiply(pose.q, half[None])
    p = pose.p.clone()
    p[:, 2] = u.block_size[0, 0] / 2 + 0.002  # resting on the former -x face
    u.block.set_pose(type(pose).create_from_pq(p, q))
    _, _, terminated, _, info = env.step(torch.zeros(7))
    assert info["tumble_angle"].item() < 0.05
    assert info["success"].item() and terminated.item()
    assert info["reward_orientation"].item() > 10.0  # θ fell by ~π/2 in one step
    env.close()


def _door_with_opening_torque():
    env = make("TAC-DoorOpen-v1", reward_mode="dense", split="test", variation=0)
    env.reset(seed=0)
    u = env.unwrapped
    hinge, spindle = u.door.active_joints
    hinge.set_drive_properties(stiffness=60.0, damping=1.0)  # an opening torque (~60 N·m toward 1 rad)
    hinge.set_drive_target(torch.tensor([1.0]))
    return env, u, spindle


def test_door_latch_holds_with_handle_at_rest():
    env, u, _ = _door_with_opening_torque()
    for _ in range(20):
        _, _, _, _, info = env.step(torch.zeros(7))
    assert u.door_angle().item() == pytest.approx(0.0, abs=1e-6)
    assert not info["success"].item()
    env.close()


def test_a_hard_pull_does_not_slip_the_latch():
    """A pull strong enough to move the door past ``LATCH_ENGAGE`` within one physics step (a
    grasping arm can) must not free a door whose handle was never turned: the latch is a state
    (engaged while the door is shut with the handle below release), not a test of the door's angle."""
    env, u, _ = _door_with_opening_torque()
    hinge, _ = u.door.active_joints
    hinge.set_drive_properties(stiffness=1e5, damping=10.0)  # ~1e5 N·m toward 1 rad: far more than a step can hold back
    for _ in range(10):
        _, _, _, _, info = env.step(torch.zeros(7))
    assert u.handle_angle().item() < 0.2
    assert u.door_angle().item() == pytest.approx(0.0, abs=1e-6)
    assert not info["success"].item()
    env.close()


def test_a_door_shut_again_with_the_handle_at_rest_is_latched_again():
    env, u, spindle = _door_with_opening_torque()
    hinge, _ = u.door.active_joints
    spindle.set_drive_properties(stiffness=50.0, damping=1.0)
    spindle.set_drive_target(torch.tensor([LATCH_RELEASE + 0.15]))
    for _ in range(15):
        env.step(torch.zeros(7))
    assert u.door_angle().item() > 0.03  # turned and open
    spindle.set_drive_target(torch.tensor([0.0]))  # the handle back at rest, the door pushed shut
    hinge.set_drive_target(torch.tensor([-0.5]))
    for _ in range(40):
        env.step(torch.zeros(7))
    assert u.handle_angle().item() < 0.2 and u.door_angle().item() == pytest.approx(0.0, abs=1e-6)
    hinge.set_drive_properties(stiffness=1e5, damping=10.0)  # now a hard pull: the bolt caught
    hinge.set_drive_target(torch.tensor([1.0]))
    for _ in range(10):
        env.step(torch.zeros(7))
    assert u.door_angle().item() == pytest.approx(0.0, abs=1e-6)
    env.close()


def test_door_opens_with_handle_past_70_degrees_and_stays_unlatched():
    env, u, spindle = _door_with_opening_torque()
    spindle.set_drive_properties(stiffness=50.0, damping=1.0)
    spindle.set_drive_target(torch.tensor([LATCH_RELEASE + 0.15]))
    for _ in range(15):
        _, _, _, _, info = env.step(torch.zeros(7))
    assert u.handle_angle().item() > LATCH_RELEASE
    opened = u.door_angle().item()
    assert opened > 0.03
    assert info["reward_door"].item() > 0.0
    # the handle springs back; the open door does not re-latch
    spindle.set_drive_properties(stiffness=0.5, damping=0.02)
    spindle.set_drive_target(torch.tensor([0.0]))
    for _ in range(60):
        _, _, terminated, _, info = env.step(torch.zeros(7))
    assert u.handle_angle().item() < 0.2
    assert u.door_angle().item() > SUCCESS_ANGLE
    assert info["success"].item()
    env.close()


def _handle_term_down_and_back(radius):
    """Sum of the handle term while the lever is driven down to 1 rad, then while its spring takes
    it back, the arm at rest (its TCP 9–20 cm from the lever's middle)."""
    env = make("TAC-DoorOpen-v1", reward_mode="dense", split="test", variation=0, handle_reward_radius=radius)
    env.reset(seed=0)
    u = env.unwrapped
    _, spindle = u.door.active_joints
    spindle.set_drive_properties(stiffness=50.0, damping=1.0)
    spindle.set_drive_target(torch.tensor([1.0]))
    down = sum(env.step(torch.zeros(7))[4]["reward_handle"].item() for _ in range(15))
    turned, reach = u.handle_angle().item(), u._measures()["tcp_to_handle"].item()
    spindle.set_drive_properties(stiffness=0.5, damping=0.02)
    spindle.set_drive_target(torch.tensor([0.0]))
    back = sum(env.step(torch.zeros(7))[4]["reward_handle"].item() for _ in range(60))
    env.close()
    return down, back, turned, reach


def test_handle_reward_radius_pays_turns_down_only_with_the_hand_on_the_lever():
    down, back, turned, reach = _handle_term_down_and_back(None)  # the paper's term: every turn counts
    assert turned == pytest.approx(1.0, abs=0.05) and reach > 0.08
    assert down == pytest.approx(10.0 * turned, rel=0.05) and back < -0.8 * down
    far = _handle_term_down_and_back(0.05)  # the hand is farther than 5 cm: the turn down earns nothing ...
    assert far[0] == 0.0
    assert far[1] == pytest.approx(back, rel=1e-3)  # ... and the spring-back costs as before
    near = _handle_term_down_and_back(1.0)  # within 1 m: as the paper's
    assert near[0] == pytest.approx(down, rel=1e-3) and near[1] == pytest.approx(back, rel=1e-3)


def test_policy_envs_pass_the_handle_reward_radius_to_the_door_only():
    from tac_maniskill.rl.envs import make_policy_env

    env = make_policy_env("TAC-DoorOpen-v1", "tac_manual", split="test", variation=0, handle_reward_radius=0.08)
    assert env.unwrapped.handle_reward_radius == 0.08
    env.close()
    with pytest.raises(ValueError, match="handle_reward_radius=0.08 is only for TAC-DoorOpen-v1, not TAC-BlockTumble-v1"):
        make_policy_env("TAC-BlockTumble-v1", "tac_manual", handle_reward_radius=0.08)


@pytest.mark.parametrize("radius", [0.0, -0.05, float("inf"), True, "0.08"])
def test_handle_reward_radius_refuses_what_is_not_a_distance(radius):
    with pytest.raises(ValueError, match="handle_reward_radius=.*allowed None or a distance in metres > 0"):
        make("TAC-DoorOpen-v1", handle_reward_radius=radius)


def test_handle_below_release_keeps_door_shut():
    env, u, spindle = _door_with_opening_torque()
    spindle.set_drive_properties(stiffness=50.0, damping=1.0)
    spindle.set_drive_target(torch.tensor([LATCH_RELEASE - 0.15]))
    for _ in range(20):
        env.step(torch.zeros(7))
    assert u.handle_angle().item() == pytest.approx(LATCH_RELEASE - 0.15, abs=0.05)
    assert u.door_angle().item() == pytest.approx(0.0, abs=1e-6)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_ground_truth_keypoints_and_axes(env_id):
    env = make(env_id, obs_mode="state_dict", split="test", variation=3)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    kp = u.semantic_keypoints()
    axes = u.object_axes()
    assert kp.shape == (1, len(u.keypoint_names), 3) and torch.isfinite(kp).all()
    assert torch.allclose(axes[0] @ axes[0].T, torch.eye(3), atol=1e-5)
    # not part of the policy's default observation
    assert not any("keypoint" in key or "axes" in key for key in obs["extra"])
    env.close()


@pytest.mark.parametrize("obs_mode", ["state_dict", "rgbd", "pointcloud"])
def test_observation_modes(obs_mode):
    env = make("TAC-DoorOpen-v1", obs_mode=obs_mode, split="test", variation=0)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(torch.zeros(7))
    if obs_mode == "state_dict":
        assert obs["extra"]["door_angle"].shape == (1, 1)
    elif obs_mode == "rgbd":
        cam = obs["sensor_data"]["base_camera"]
        assert cam["rgb"].shape == (1, 128, 128, 3) and cam["depth"].shape == (1, 128, 128, 1)
    else:
        assert obs["pointcloud"]["xyzw"].shape[-1] == 4
    env.close()


def test_segmentation_camera_sees_the_object():
    env = make("TAC-DoorOpen-v1", obs_mode="rgb+depth+segmentation", split="test", variation=0)
    obs, _ = env.reset(seed=0)
    seg = obs["sensor_data"]["base_camera"]["segmentation"][0, ..., 0]
    handle_id = env.unwrapped.door.links_map["handle"].per_scene_id[0]
    assert (seg == handle_id).sum() > 50  # the handle is in view
    env.close()


def test_an_env_made_after_another_was_closed_keeps_the_renderer_and_renders_the_same():
    from tac_maniskill.envs import base
    from tac_maniskill.keypoints.capture import render_camera

    images = []
    for _ in range(2):
        env = make("TAC-DoorOpen-v1", split="test", variation=1)
        env.reset(seed=3)
        device = env.unwrapped._render_device
        images.append(render_camera(env.unwrapped)["rgb"])
        env.close()
        del env
        # the renderer outlives every env: a later env does not compile its pipelines again
        assert isinstance(base._KEPT_RENDER_SYSTEMS.get(str(device)), sapien.render.RenderSystem)
    assert torch.equal(images[0], images[1])


def test_other_control_modes_and_bad_modes():
    env = make("TAC-ButtonPress-v1", control_mode="pd_joint_delta_pos")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()
    with pytest.raises(Exception, match="joint_velocity_magic"):
        make("TAC-ButtonPress-v1", control_mode="joint_velocity_magic")
    with pytest.raises(Exception, match="banana"):
        make("TAC-ButtonPress-v1", obs_mode="banana")


def test_record_episode_writes_video(tmp_path):
    from mani_skill.utils.wrappers import RecordEpisode

    env = make("TAC-BlockTumble-v1", render_mode="rgb_array", split="test", variation=0)
    env = RecordEpisode(env, output_dir=str(tmp_path), save_trajectory=False, max_steps_per_video=10)
    env.reset(seed=0)
    for _ in range(10):
        env.step(env.action_space.sample())
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000


def test_varied_button_spring_and_travel_and_chamfered_block_mass_come_from_the_spec():
    from tac_maniskill import assets as A
    from tac_maniskill.assets.specs import BlockSpec

    buttons = A.load_variations("button_press", "test", "varied")
    k = next(i for i, s in enumerate(buttons) if s.cap_shape == "domed" and s.spring_stiffness != 300.0 and s.travel != 0.012)
    env = make("TAC-ButtonPress-v1", variation_group="varied", split="test", variation=k)
    env.reset(seed=0)
    u = env.unwrapped
    assert u.button_box.active_joints[0]._objs[0].stiffness == pytest.approx(buttons[k].spring_stiffness, rel=1e-6)
    assert u.travel[0].item() == pytest.approx(buttons[k].travel)
    env.close()
    blocks = A.load_variations("block_tumble", "test", "varied")
    k = next(i for i, s in enumerate(blocks) if s.chamfer > 0)
    env = make("TAC-BlockTumble-v1", variation_group="varied", split="test", variation=k)
    env.reset(seed=0)
    body = env.unwrapped.block._bodies[0]
    assert body.mass == pytest.approx(BlockSpec.MASS, rel=1e-5)  # density from the chamfered volume
    assert [type(s).__name__ for s in body.collision_shapes] == ["PhysxCollisionShapeConvexMesh"]
    env.close()


def test_the_cpu_latch_is_the_batched_latch_to_the_last_bit():
    """The CPU fast path of the latch (SAPIEN's arrays) against the batched one it replaces there,
    stepped side by side through random arm motion and pushes on the door that the latch holds."""
    runs = []
    for cpu_path in (True, False):
        env = make("TAC-DoorOpen-v1", reward_mode="dense", split="test", variation=3)
        env.reset(seed=0)
        u = env.unwrapped
        if not cpu_path:
            u._hold_latch_cpu = u._hold_latch_batched
        held = {"n": 0}
        inner = u._hold_latch_cpu

        def counting(inner=inner, u=u, held=held):
            before = u.door._objs[0].qvel[0]
            inner()
            held["n"] += int(before != 0 and u.door._objs[0].qvel[0] == 0)

        u._hold_latch_cpu = counting
        hinge, _ = u.door.active_joints
        hinge.set_drive_properties(stiffness=60.0, damping=1.0)  # an opening torque the latch holds
        hinge.set_drive_target(torch.tensor([1.0]))
        rng = np.random.default_rng(0)
        trace = []
        for _ in range(40):
            obs, reward, *_ = env.step(torch.tensor(rng.uniform(-1, 1, 7), dtype=torch.float32))
            trace.append((obs.numpy().copy(), reward.numpy().copy(), u.door._objs[0].qpos.copy(), u.door._objs[0].qvel.copy()))
        runs.append((trace, held["n"]))
        env.close()
    (fast, n_fast), (batched, n_batched) = runs
    assert n_fast > 0 and n_fast == n_batched
    for a, b in zip(fast, batched):
        for x, y in zip(a, b):
            assert np.array_equal(x, y)
