"""The env a task policy sees, for every method, so training, evaluation and the demo agree.

- ``ee_space``: the task's continuous ``pd_ee_delta_pose`` actions, each held for
  ``hold_steps`` control steps (the same decision rate as the TAC methods);
- ``tac_manual``: TACWrapper over the manual controller set, ground-truth keypoints;
- ``tac_keypoints``: the manual axes with keypoint targets from the given keypoint provider;
- ``tac_keypoints_axes``: the automatically generated Keypoints+Axes set, keypoint provider.

Episodes last the task's ``episode_policy_steps`` (:mod:`tac_maniskill.tasks`; the paper: 120,
door 240); at 10 Hz over 20 Hz control that is ``hold_steps`` times as many control steps.
:func:`make_policy_env` builds one (CPU) env as SB3 expects it, :func:`env_factory` a picklable
thunk of it for SB3's vector envs, :func:`make_batched_vec_env` many scenes in one batched
(GPU) env.
"""

from __future__ import annotations

import contextlib
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from tac_maniskill.rl.hold import HoldAction
from tac_maniskill.tasks import ENV_IDS, REGISTRY, task

METHODS = ("ee_space", "tac_manual", "tac_keypoints", "tac_keypoints_axes")
#: per-task views of the registry (:mod:`tac_maniskill.tasks`)
EPISODE_POLICY_STEPS = {env_id: t.episode_policy_steps for env_id, t in REGISTRY.items()}
HOLD_STEPS = 2  #: control steps per policy step (policy 10 Hz, control 20 Hz)
#: Priority levels L a TAC policy composes per step (why these: :mod:`tac_maniskill.tasks`).
PRIORITY_LEVELS = {env_id: t.priority_levels for env_id, t in REGISTRY.items()}
#: Training envs draw a new variation every this many resets (a rebuild costs ~0.1–0.6 s, most
#: of it ManiSkill's gc.collect, which dominates when a good policy finishes episodes quickly);
#: every reset still draws a new pose. Evaluation fixes the variation.
TRAIN_RECONFIGURE_EVERY = 8
METHOD_CONTROLLERS = {"tac_manual": "manual", "tac_keypoints": "keypoints", "tac_keypoints_axes": "keypoints+axes"}
#: Methods whose keypoints come from a provider (the paper: descriptor keypoints); tac_manual
#: always targets the ground-truth semantic points and ee_space uses none.
KEYPOINT_METHODS = ("tac_keypoints", "tac_keypoints_axes")
DEFAULT_KEYPOINTS = "descriptor"


def check_env_id(env_id: str) -> None:
    if env_id not in ENV_IDS:
        raise ValueError(f"unknown env id {env_id!r}; allowed {list(ENV_IDS)}")


def check_method(method: str) -> None:
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; allowed {list(METHODS)}")


def check_keypoints(keypoints: str, what: str = "keypoints") -> None:
    """A keypoint provider spec a policy env takes (``what`` names the argument in the error)."""
    if not (keypoints in ("descriptor", "ground_truth") or keypoints.startswith(("ground_truth:", "jittered:"))):
        raise ValueError(f"{what}={keypoints!r}: allowed 'descriptor', 'ground_truth', 'ground_truth:<name>[,<name>...]' or 'jittered:<name>'")


def check_handle_families(env_id: str, families, flag: str = "--handle-families") -> None:
    """Door handle families a run goes round: door only, each a family, none named twice (a
    ValueError naming ``flag``, the bad value and what is allowed)."""
    if not families:
        return
    from tac_maniskill.assets.variations import TASK_GROUPS

    if env_id != "TAC-DoorOpen-v1":
        raise ValueError(f"{flag} is only for TAC-DoorOpen-v1, not {env_id}")
    allowed = list(TASK_GROUPS["door_open"])
    for family in families:
        if family not in allowed:
            raise ValueError(f"{flag} {family!r}: not a handle family; allowed {allowed}")
    if len(set(families)) != len(families):
        raise ValueError(f"{flag} {list(families)}: a family is named twice")


def check_variation_indices(env_id: str, split: str, groups, indices, flag: str) -> list[int]:
    """``indices`` as a list, each an index of ``env_id``'s ``split`` in every one of ``groups``
    (variation groups; empty: the task's default); a ValueError naming ``flag``, the bad index
    and the allowed range otherwise."""
    from tac_maniskill.assets.variations import load_variations

    t = task(env_id)
    for group in groups or (t.default_group,):
        n = len(load_variations(t.task, split, group))
        for i in indices:
            if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < n:
                raise ValueError(f"{flag} {i!r}: allowed indices of {env_id}'s {group} {split} split, ints in [0, {n - 1}]")
    return [int(i) for i in indices]


class ActionLog(gym.Wrapper):
    """Keeps the actions sent to the task env, episode by episode, and writes them to ``path``
    (``.npz``: ``actions`` (T, A) float32, ``episode_starts`` (E,) indices into ``actions``,
    ``reset_seeds`` (E,) int64, -1 for an unseeded reset) when closed: what the simulator was
    asked to do, for ``baselines/bench_training.py`` to replay on the bare task."""

    def __init__(self, env: gym.Env, path):
        super().__init__(env)
        self.path = path
        self.actions: list[np.ndarray] = []
        self.episode_starts: list[int] = []
        self.reset_seeds: list[int] = []

    def reset(self, *, seed=None, options=None):
        self.episode_starts.append(len(self.actions))
        self.reset_seeds.append(-1 if seed is None else int(seed))
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        a = action.detach().cpu().numpy() if hasattr(action, "detach") else np.asarray(action)
        self.actions.append(np.asarray(a, dtype=np.float32).reshape(-1))
        return self.env.step(action)

    def close(self):
        if self.actions:
            np.savez(self.path, actions=np.stack(self.actions), episode_starts=np.asarray(self.episode_starts, dtype=np.int64),
                     reset_seeds=np.asarray(self.reset_seeds, dtype=np.int64))
        return self.env.close()


def replay_action_log(env_id: str, method: str, path, handle_family: str | None = None) -> tuple[float, float, int]:
    """Step the bare task (a training policy env's task kwargs and reconfiguration schedule,
    state observations, no policy or wrapper) through an :class:`ActionLog` file's actions with
    its reset seeds: the simulator's own share of the run that recorded it. Returns wall and
    CPU seconds and the policy steps the actions make (an episode's last policy step may hold
    for fewer control steps: the episode ended within it)."""
    import time

    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    log = np.load(path)
    actions, seeds = log["actions"], log["reset_seeds"]
    starts = list(log["episode_starts"]) + [len(actions)]
    kwargs = _task_kwargs(env_id, method, "train", None, HOLD_STEPS, None, handle_family, "dense")
    env = CPUGymWrapper(gym.make(env_id, reconfiguration_freq=TRAIN_RECONFIGURE_EVERY, **kwargs))
    t, c = time.perf_counter(), time.process_time()
    for k, seed in enumerate(seeds):
        env.reset(seed=None if seed < 0 else int(seed))
        for a in actions[starts[k]:starts[k + 1]]:
            env.step(a)
    elapsed, cpu = time.perf_counter() - t, time.process_time() - c
    env.close()
    return elapsed, cpu, int(sum(-(-(b - a) // HOLD_STEPS) for a, b in zip(starts[:-1], starts[1:])))


def _task_kwargs(env_id: str, method: str, split: str, variation: int | None, hold_steps: int, render_mode: str | None,
                 handle_family: str | None, reward_mode: str, handle_reward_radius: float | None = None) -> dict[str, Any]:
    """gym.make kwargs of a task env as every method's policy env uses it."""
    check_env_id(env_id)
    check_method(method)
    kwargs: dict[str, Any] = dict(
        obs_mode="state",
        control_mode="pd_ee_delta_pose",
        split=split,
        variation=variation,
        reward_mode=reward_mode,
        max_episode_steps=EPISODE_POLICY_STEPS[env_id] * hold_steps,
        render_mode=render_mode,
    )
    if handle_family is not None:
        if env_id != "TAC-DoorOpen-v1":
            raise ValueError(f"handle_family is only for TAC-DoorOpen-v1, not {env_id}")
        kwargs["handle_family"] = handle_family
    if handle_reward_radius is not None:
        if env_id != "TAC-DoorOpen-v1":
            raise ValueError(f"handle_reward_radius={handle_reward_radius!r} is only for TAC-DoorOpen-v1, not {env_id}")
        kwargs["handle_reward_radius"] = handle_reward_radius
    return kwargs


def _tac_env(env: gym.Env, env_id: str, method: str, keypoints: Any, priority_levels: int | None, hold_steps: int):
    """A TAC method's TACWrapper over ``env`` (tac_manual: ground-truth keypoints)."""
    from tac_maniskill.wrapper import TACWrapper

    provider = "ground_truth" if method == "tac_manual" else keypoints
    levels = PRIORITY_LEVELS[env_id] if priority_levels is None else priority_levels
    return TACWrapper(env, controllers=METHOD_CONTROLLERS[method], keypoints=provider, priority_levels=levels, hold_steps=hold_steps)


@contextlib.contextmanager
def env_default_kwargs(env_id: str, **kwargs):
    """Make ``gym.make(env_id)`` default to ``kwargs`` (in this process, while the block runs):
    how the policy envs, which set only the door's ``handle_family``, get another variation
    group of the button or the block."""
    spec = gym.spec(env_id)
    saved = dict(spec.kwargs)
    spec.kwargs.update(kwargs)
    try:
        yield
    finally:
        spec.kwargs.clear()
        spec.kwargs.update(saved)


def make_policy_env(
    env_id: str,
    method: str,
    split: str = "train",
    variation: int | None = None,
    keypoints: Any = "ground_truth",
    hold_steps: int = HOLD_STEPS,
    priority_levels: int | None = None,
    render_mode: str | None = None,
    handle_family: str | None = None,
    reward_mode: str = "dense",
    action_log: str | None = None,
    variation_pool: tuple[int, ...] | None = None,
    ik_retry: bool = False,
    handle_reward_radius: float | None = None,
) -> gym.Env:
    """A single (CPU, numpy, unbatched) env as SB3 expects it, for one method
    (``priority_levels`` None: the task's :data:`PRIORITY_LEVELS`; ``action_log``: an ``.npz``
    path that receives the simulator-level actions when the env is closed, :class:`ActionLog`;
    ``variation_pool``: the split's indices a reset draws from, the task env's ``variation_pool``;
    ``ik_retry``: the task's, a step the arm's CPU IK cannot solve sent smaller, :mod:`tac_maniskill.envs.ik_retry`;
    ``handle_reward_radius``: the door's, m, :mod:`tac_maniskill.envs.door_open`)."""
    kwargs = _task_kwargs(env_id, method, split, variation, hold_steps, render_mode, handle_family, reward_mode, handle_reward_radius)
    if variation_pool:
        kwargs["variation_pool"] = tuple(variation_pool)
    if ik_retry:
        kwargs["ik_retry"] = True
    if variation is None:
        kwargs["reconfiguration_freq"] = TRAIN_RECONFIGURE_EVERY
    env = gym.make(env_id, **kwargs)
    if action_log is not None:
        env = ActionLog(env, action_log)
    if method == "ee_space":
        from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

        return HoldAction(CPUGymWrapper(env), hold_steps)
    from tac_maniskill.wrapper import SB3Env

    return SB3Env(_tac_env(env, env_id, method, keypoints, priority_levels, hold_steps))


SIM_BACKENDS = ("physx_cpu", "physx_cuda")


def make_batched_vec_env(
    env_id: str,
    method: str,
    num_envs: int,
    sim_backend: str = "physx_cuda",
    split: str = "train",
    keypoints: Any = "ground_truth",
    hold_steps: int = HOLD_STEPS,
    priority_levels: int | None = None,
    reward_mode: str = "dense",
    variation_pool: tuple[int, ...] | None = None,
    handle_reward_radius: float | None = None,
):
    """``num_envs`` envs simulated in one batched ManiSkill env (GPU simulation) as an SB3
    VecEnv (:class:`tac_maniskill.rl.vec_env.BatchedVecEnv`), for one method: the batched counterpart of
    ``num_envs`` :func:`make_policy_env` processes, in SB3's ``VecMonitor`` (episode returns,
    lengths and ``success``, as ``env_factory``'s ``Monitor``). Each parallel scene draws its own training
    variation once, when the env is built (a partial reset cannot rebuild scenes, so there is
    no reconfiguration; from ``variation_pool`` if given); every reset draws a new pose. ``physx_cpu`` allows ``num_envs=1``
    only (ManiSkill's CPU simulator runs one scene per process)."""
    from stable_baselines3.common.vec_env import VecMonitor

    from tac_maniskill.rl.vec_env import BatchedVecEnv

    if sim_backend not in SIM_BACKENDS:
        raise ValueError(f"sim_backend={sim_backend!r}; allowed {list(SIM_BACKENDS)}")
    if num_envs < 1 or (sim_backend == "physx_cpu" and num_envs != 1):
        raise ValueError(f"num_envs={num_envs}: allowed >= 1 with physx_cuda, 1 with physx_cpu (use make_policy_env processes on a CPU)")
    kwargs = _task_kwargs(env_id, method, split, None, hold_steps, None, None, reward_mode, handle_reward_radius)
    if variation_pool:
        kwargs["variation_pool"] = tuple(variation_pool)
    env = gym.make(env_id, num_envs=num_envs, sim_backend=sim_backend, reconfiguration_freq=0, **kwargs)
    env = HoldAction(env, hold_steps) if method == "ee_space" else _tac_env(env, env_id, method, keypoints, priority_levels, hold_steps)
    return VecMonitor(BatchedVecEnv(env, info_keys=tuple(task(env_id).progress_measures)), info_keywords=("success",))


def env_factory(**kwargs) -> Callable[[], gym.Env]:
    """A picklable thunk for SB3's vector envs."""

    def thunk():
        import torch
        from stable_baselines3.common.monitor import Monitor

        import tac_maniskill  # noqa: F401  (registers the tasks in a subprocess)

        torch.set_num_threads(1)  # one sim per process: intra-op threads only oversubscribe the cores

        return Monitor(make_policy_env(**kwargs), info_keywords=("success",))

    return thunk
