"""The batched-env path of training (GPU simulation): HoldAction over a batch and BatchedVecEnv (in
SB3's VecMonitor, as training uses it) on a toy batched env with several envs (auto-resets,
terminal observations, episode returns), and
make_batched_vec_env on ManiSkill's CPU simulator (one env: what this machine can run)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import tac_maniskill  # noqa: F401
from tac_maniskill.rl.envs import EPISODE_POLICY_STEPS, make_batched_vec_env, make_policy_env
from tac_maniskill.rl.hold import HoldAction
from tac_maniskill.rl.vec_env import BatchedVecEnv


class CountingEnv(gym.Env):
    """num_envs envs in one: obs = [steps so far in the episode, env index], reward = the
    action, env i's episode ends (terminated) after lengths[i] control steps."""

    def __init__(self, lengths=(3, 5, 8)):
        self.lengths = torch.tensor(lengths)
        self.num_envs = len(lengths)
        self.device = torch.device("cpu")
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.t = torch.zeros(self.num_envs, dtype=torch.long)
        self.resets: list[list[int]] = []

    def _obs(self):
        return torch.stack([self.t.float(), torch.arange(self.num_envs, dtype=torch.float32)], 1)

    def reset(self, *, seed=None, options=None):
        idx = None if not options else options.get("env_idx")
        rows = torch.arange(self.num_envs) if idx is None else torch.as_tensor(idx)
        self.t[rows] = 0
        self.resets.append(rows.tolist())
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        term = self.t >= self.lengths
        return (self._obs(), torch.as_tensor(action, dtype=torch.float32).reshape(-1), term, torch.zeros_like(term),
                {"success": term.clone(), "progress": self.t.float() / self.lengths})


def test_hold_sums_rewards_and_freezes_finished_envs():
    env = HoldAction(CountingEnv((3, 5, 8)), hold_steps=2)
    env.reset()
    env.step(torch.ones(3, 1))  # t = 2
    obs, reward, term, trunc, info = env.step(torch.ones(3, 1))  # env 0 ends at t = 3, during the hold
    assert reward.tolist() == [1.0, 2.0, 2.0]
    assert obs[:, 0].tolist() == [3.0, 4.0, 4.0] and term.tolist() == [True, False, False]
    assert info["success"].tolist() == [True, False, False]
    with pytest.raises(ValueError, match="hold_steps"):
        HoldAction(CountingEnv(), hold_steps=0)


def test_vec_env_resets_finished_envs_and_reports_their_episodes():
    from stable_baselines3.common.vec_env import VecMonitor

    base = CountingEnv((3, 5, 8))
    venv = VecMonitor(BatchedVecEnv(HoldAction(base, hold_steps=1)), info_keywords=("success",))
    venv.seed(7)
    obs = venv.reset()
    assert obs.shape == (3, 2) and obs.dtype == np.float32
    episodes = {}
    for step in range(1, 11):
        venv.step_async(np.full((3, 1), 0.5, dtype=np.float32))
        obs, rew, done, infos = venv.step_wait()
        assert rew.tolist() == [0.5, 0.5, 0.5]
        for i in np.flatnonzero(done):
            assert infos[i]["terminal_observation"][0] == base.lengths[i]  # the last obs of the finished episode
            assert obs[i, 0] == 0  # ... and the next episode's first
            assert infos[i]["success"] and not infos[i]["TimeLimit.truncated"]
            episodes.setdefault(int(i), []).append((step, {k: infos[i]["episode"][k] for k in ("r", "l")}))
        assert all("episode" not in infos[i] for i in np.flatnonzero(~done))
    assert episodes[0] == [(3, {"r": 1.5, "l": 3}), (6, {"r": 1.5, "l": 3}), (9, {"r": 1.5, "l": 3})]
    assert episodes[1] == [(5, {"r": 2.5, "l": 5}), (10, {"r": 2.5, "l": 5})]
    assert episodes[2] == [(8, {"r": 4.0, "l": 8})]
    assert [0] in base.resets and [1] in base.resets and [0, 1, 2] == base.resets[0]  # partial resets only of finished envs
    assert "progress" not in infos[0]  # not asked for

    keyed = BatchedVecEnv(HoldAction(CountingEnv((2, 4)), hold_steps=1), info_keys=("progress", "absent"))
    keyed.reset()
    keyed.step_async(np.zeros((2, 1), dtype=np.float32))
    _, _, _, infos = keyed.step_wait()
    assert [i["progress"] for i in infos] == [0.5, 0.25] and all("absent" not in i for i in infos)
    with pytest.raises(ValueError, match="Box"):
        env = CountingEnv()
        env.single_observation_space = gym.spaces.Dict({"a": env.single_observation_space})
        BatchedVecEnv(env)


@pytest.mark.parametrize("method", ["tac_manual", "ee_space"])
def test_batched_policy_env_on_the_cpu_simulator(method):
    """The same spaces as the per-process env of the method, and SB3's PPO trains on it."""
    from stable_baselines3 import PPO

    venv = make_batched_vec_env("TAC-ButtonPress-v1", method, num_envs=1, sim_backend="physx_cpu")
    single = make_policy_env("TAC-ButtonPress-v1", method)
    try:
        assert venv.observation_space == single.observation_space and venv.action_space == single.action_space
        venv.seed(0)
        obs = venv.reset()
        assert obs.shape == (1, *single.observation_space.shape) and np.isfinite(obs).all()
        model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")
        model.learn(32)
        assert model.num_timesteps == 32
        # run an episode out to its time limit: the env resets itself and says so
        venv.reset()
        venv.action_space.seed(0)
        for step in range(1, EPISODE_POLICY_STEPS["TAC-ButtonPress-v1"] + 1):
            venv.step_async(np.stack([venv.action_space.sample()]))
            obs, rew, done, infos = venv.step_wait()
            if done[0]:
                break
        assert done[0] and infos[0]["episode"]["l"] == step and np.isfinite(infos[0]["episode"]["r"])
        assert infos[0]["TimeLimit.truncated"] == (step == EPISODE_POLICY_STEPS["TAC-ButtonPress-v1"])
        assert not np.array_equal(infos[0]["terminal_observation"], obs[0])  # the reset's first obs, not the last one
    finally:
        venv.close()
        single.close()


def test_batched_policy_env_rejects_bad_settings():
    with pytest.raises(ValueError, match="num_envs=2"):
        make_batched_vec_env("TAC-ButtonPress-v1", "tac_manual", num_envs=2, sim_backend="physx_cpu")
    with pytest.raises(ValueError, match="sim_backend"):
        make_batched_vec_env("TAC-ButtonPress-v1", "tac_manual", num_envs=4, sim_backend="gpu")
    with pytest.raises(ValueError, match="unknown method"):
        make_batched_vec_env("TAC-ButtonPress-v1", "joint_space", num_envs=1, sim_backend="physx_cpu")
