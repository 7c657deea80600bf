"""A batched ManiSkill env (GPU simulation: many envs in one process) as a stable-baselines3 VecEnv.

On a CPU machine each env runs in its own process (:func:`tac_maniskill.rl.envs.env_factory` + SB3's
``SubprocVecEnv``); with ``sim_backend="physx_cuda"`` one ManiSkill env simulates ``num_envs``
scenes at once and returns batched torch tensors. ``BatchedVecEnv`` turns such an env (bare,
wrapped in ``TACWrapper``, or in :class:`~tac_maniskill.hold.HoldAction` for ``ee_space``) into what SB3's PPO
expects: numpy observations / rewards / dones, and automatic resets of the envs whose episode
ended (a partial ``reset(options={"env_idx": ...})``), with each finished episode's last
observation in ``info["terminal_observation"]`` and ``info["success"]`` every step. Episode
returns and lengths are SB3's ``VecMonitor``'s job, as ``Monitor``'s in the per-process path.

:func:`tac_maniskill.rl.envs.make_batched_vec_env` builds it (inside a ``VecMonitor``) for a task and method. It also runs on the CPU
simulator with ``num_envs=1`` (ManiSkill's CPU backend simulates one scene per process), which
is how the tests exercise it here.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

__all__ = ["BatchedVecEnv"]


def _numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


class BatchedVecEnv(VecEnv):
    """SB3 VecEnv over one batched env (see the module docstring). Actions are numpy arrays of
    ``(num_envs, *single_action_space.shape)``; observations come back as float32 numpy arrays
    of ``(num_envs, *single_observation_space.shape)``. Each env's info holds ``success`` and, per
    name in ``info_keys`` that the batched info has, that env's value as a float (e.g. a task's
    progress measures, which the training callback logs per episode)."""

    def __init__(self, env: gym.Env, info_keys: tuple[str, ...] = ()):
        num_envs = int(env.get_wrapper_attr("num_envs"))
        obs_space = env.get_wrapper_attr("single_observation_space")
        if not isinstance(obs_space, gym.spaces.Box):
            raise ValueError(f"BatchedVecEnv needs flat (Box) observations, e.g. obs_mode='state'; got {obs_space}")
        super().__init__(num_envs, obs_space, env.get_wrapper_attr("single_action_space"))
        self.env = env
        self.info_keys = tuple(info_keys)
        self._seed: int | None = None
        self._actions: np.ndarray | None = None

    # ------------------------------------------------------------------ VecEnv API
    def seed(self, seed: int | None = None):
        self._seed = seed  # used by the next reset()
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def reset(self):
        obs, _ = self.env.reset(seed=self._seed)
        self._seed = None
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._obs(obs)

    def step_async(self, actions) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        action = self._actions
        if isinstance(self.action_space, gym.spaces.Box):
            action = torch.as_tensor(action, dtype=torch.float32, device=self.env.get_wrapper_attr("device"))
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._actions = None
        obs_np = self._obs(obs)
        reward_np = _numpy(reward).astype(np.float32).reshape(self.num_envs)
        term = _numpy(terminated).astype(bool).reshape(self.num_envs)
        trunc = _numpy(truncated).astype(bool).reshape(self.num_envs)
        done = term | trunc
        success = _numpy(info["success"]).astype(bool).reshape(self.num_envs) if "success" in info else np.zeros(self.num_envs, bool)
        infos: list[dict] = [{"success": bool(success[i])} for i in range(self.num_envs)]
        for key in self.info_keys:
            if key in info:
                for env_info, value in zip(infos, _numpy(info[key]).reshape(self.num_envs).tolist()):
                    env_info[key] = float(value)
        if done.any():
            rows = np.flatnonzero(done)
            for i in rows:
                infos[i]["terminal_observation"] = obs_np[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            new_obs, _ = self.env.reset(options={"env_idx": torch.as_tensor(rows, device=self.env.get_wrapper_attr("device"))})
            obs_np[rows] = self._obs(new_obs)[rows]
        return obs_np, reward_np, done, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        value = self.env.get_wrapper_attr(attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = self.env.get_wrapper_attr(method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        env, found = self.env, False
        while isinstance(env, gym.Wrapper):
            found = found or isinstance(env, wrapper_class)
            env = env.env
        return [found for _ in self._get_indices(indices)]

    def get_images(self):
        frame = _numpy(self.env.render())
        return [frame[i] for i in range(self.num_envs)] if frame.ndim == 4 else [frame]

    # ------------------------------------------------------------------ helpers
    def _obs(self, obs: Any) -> np.ndarray:
        return _numpy(obs).astype(np.float32).reshape(self.num_envs, *self.observation_space.shape)
