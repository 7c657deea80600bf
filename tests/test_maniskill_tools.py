"""ManiSkill's own tools on the task ids: recorded trajectories replay with ManiSkill's CLI in a
fresh process (no hand import of the package), and the arguments ManiSkill's scripts pass when
a flag is absent (``None``) mean the task's defaults."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import gymnasium as gym
import h5py
import numpy as np
import pytest
import torch

import tac_maniskill  # noqa: F401  (registers the tasks)

ENV_IDS = ("TAC-ButtonPress-v1", "TAC-BlockTumble-v1", "TAC-DoorOpen-v1")


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_spec_id_carries_the_package_prefix_and_remakes(env_id):
    for made_as in (env_id, f"tac_maniskill:{env_id}"):
        env = gym.make(made_as, split="test", variation=0)
        spec = env.unwrapped.spec
        assert spec.id == f"tac_maniskill:{env_id}"
        assert env.spec.id == spec.id  # the wrappers' view too
        env.close()
    # the id in a spec is one gym.make takes (it imports the package itself)
    env = gym.make(spec.id, split="test", variation=0)
    assert env.unwrapped.spec.id == spec.id
    env.close()


def _scripted_button_episode(env) -> int:
    """Line up over the button, then press it: returns the policy steps taken (success ends it)."""
    u = env.unwrapped
    k = u.keypoint_names.index("button_center")
    for t in range(120):
        centre, tcp = u.semantic_keypoints()[0, k], u.agent.tcp.pose.p[0]
        above = centre + torch.tensor([0.0, 0.0, 0.04])
        lined_up = torch.linalg.norm((tcp - above)[:2]) <= 0.006 or tcp[2] <= centre[2] + 0.01
        target = centre - torch.tensor([0.0, 0.0, 0.03]) if lined_up and t >= 3 else above
        action = torch.zeros(7)
        action[:3] = torch.clamp(10.0 * (target - tcp), -0.5, 0.5)
        action[6] = -1.0  # gripper closed
        _, _, _, _, info = env.step(action)
        if info["success"].item():
            return t + 1
    raise AssertionError("the scripted press did not succeed")


def _replay(traj: str, obs_mode: str, cwd) -> str:
    """ManiSkill's replay CLI in a fresh interpreter that imports nothing of ours by hand."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    cmd = [sys.executable, "-m", "mani_skill.trajectory.replay_trajectory", "--traj-path", traj, "-o", obs_mode, "--save-traj"]
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "1/1=100.00% demos saved" in proc.stdout, proc.stdout[-2000:]
    return traj.replace(".h5", f".{obs_mode}.pd_ee_delta_pose.physx_cpu.h5")


def _flat(group, prefix=""):
    out = {}
    for key, item in group.items():
        if isinstance(item, h5py.Group):
            out.update(_flat(item, f"{prefix}{key}/"))
        else:
            out[prefix + key] = item[()]
    return out


@pytest.mark.slow
def test_recorded_episode_replays_with_maniskills_cli_in_a_fresh_process(tmp_path):
    from mani_skill.utils.wrappers import RecordEpisode

    env = gym.make("TAC-ButtonPress-v1", obs_mode="state", split="test", variation=2)
    env = RecordEpisode(env, output_dir=str(tmp_path), trajectory_name="press", save_video=False)
    env.reset(seed=3)
    steps = _scripted_button_episode(env)
    env.close()
    traj = str(tmp_path / "press.h5")
    meta = json.loads((tmp_path / "press.json").read_text())
    assert meta["env_info"]["env_id"] == "tac_maniskill:TAC-ButtonPress-v1"

    with h5py.File(traj, "r") as f:
        original = _flat(f["traj_0/env_states"])
        success = f["traj_0/success"][()]
    assert len(success) == steps and success[-1]

    # a module-level "import tac_maniskill" in this test process must not be what makes it work
    check = subprocess.run([sys.executable, "-c", "import mani_skill.envs, sys; print('tac_maniskill' in sys.modules)"],
                           capture_output=True, text=True, timeout=600)
    assert check.stdout.strip().endswith("False")
    for obs_mode in ("state", "rgbd"):
        out = _replay(traj, obs_mode, tmp_path)
        with h5py.File(out, "r") as f:
            replayed = _flat(f["traj_0/env_states"])
            assert np.array_equal(f["traj_0/success"][()], success)
            obs = f["traj_0/obs"]
            if obs_mode == "rgbd":
                assert obs["sensor_data/base_camera/rgb"].shape == (steps + 1, 128, 128, 3)
                assert obs["sensor_data/base_camera/depth"].shape == (steps + 1, 128, 128, 1)
            else:
                assert obs.shape[0] == steps + 1
        assert replayed.keys() == original.keys()
        for key in original:
            np.testing.assert_array_equal(replayed[key], original[key], err_msg=f"{obs_mode}: env state {key}")


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_control_mode_none_is_the_task_default(env_id):
    from tac_maniskill.wrapper import TACWrapper

    env = gym.make(env_id, control_mode=None, split="test", variation=0)
    assert env.unwrapped.control_mode == "pd_ee_delta_pose"
    assert env.action_space.shape == (7,)
    wrapped = TACWrapper(env, controllers="manual", keypoints="ground_truth")  # refuses any other control mode
    wrapped.reset(seed=0)
    wrapped.step(wrapped.action_space.sample())
    wrapped.close()


def test_maniskill_demo_random_action_runs_the_default_control_mode():
    cmd = [sys.executable, "-m", "mani_skill.examples.demo_random_action", "-e", "tac_maniskill:TAC-ButtonPress-v1", "-s", "0"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Control mode pd_ee_delta_pose" in proc.stdout
    assert "truncated tensor([True])" in proc.stdout or "terminated tensor([True])" in proc.stdout


def test_door_handle_family_none_is_refused():
    with pytest.raises(ValueError, match=r"handle_family=None .*'simple'.*'complex'.*'config_a'.*'config_b'"):
        gym.make("TAC-DoorOpen-v1", handle_family=None)
