"""Environments and settings for training and evaluating task policies with stable-baselines3.

One place builds the env a policy sees, for every method, so training, evaluation and the demo
agree:

- ``ee_space``: the task's continuous ``pd_ee_delta_pose`` actions, each held for
  ``hold_steps`` control steps (the same decision rate as the TAC methods);
- ``tac_manual``: TACWrapper over the manual controller set, ground-truth keypoints;
- ``tac_keypoints``: the manual axes with keypoint targets from the given keypoint provider;
- ``tac_keypoints_axes``: the automatically generated Keypoints+Axes set, keypoint provider.

Episodes last ``EPISODE_POLICY_STEPS`` policy steps (the paper: 120, door 240); at 10 Hz over
20 Hz control that is ``hold_steps`` times as many control steps.
"""

from __future__ import annotations

import re
from typing import Any, Callable, NamedTuple

import gymnasium as gym
import numpy as np

from tac_maniskill.rl.presets import PAPER_PPO, PAPER_ROLLOUT_ENVS, PPOSettings, ppo_update_sizes, rollout_n_steps  # noqa: F401
from tac_maniskill.tasks import ENV_IDS, REGISTRY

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


def method_label(method: str, keypoints: str = DEFAULT_KEYPOINTS, env_id: str | None = None, priority_levels: int | None = None,
                 normalize: bool = False, init: bool = False, minibatch_size: int | None = None, demos: bool = False,
                 tag: str | None = None) -> str:
    """The name a run is filed and reported under: the method, with ``-<provider>`` appended
    when a keypoint method uses another provider than the default (e.g.
    ``tac_keypoints_axes-ground_truth``), ``-L<n>`` when a TAC method composes another number
    of priority levels than the task's default (:data:`PRIORITY_LEVELS`), ``-mb<n>`` when PPO
    took minibatches of n samples instead of the paper's split (``train_ppo --minibatch-size``), ``-norm`` when
    PPO normalised observations and rewards (``train_ppo --normalize``), ``-init`` when PPO
    started from another model's weights (``train_ppo --init-from``, e.g. a behaviour clone) and
    ``-demos`` when each PPO update was followed by behaviour cloning on demonstrations
    (``train_ppo --demos``, :mod:`tac_maniskill.demo_ppo`); ``+<tag>`` last, a free name for what
    the rest leaves out (``train_ppo --tag``: e.g. the plan a clone was made from)."""
    check_method(method)
    label = method
    if method in KEYPOINT_METHODS and keypoints != DEFAULT_KEYPOINTS:
        label += f"-{keypoints}"
    if method != "ee_space" and priority_levels is not None and env_id is not None and priority_levels != PRIORITY_LEVELS[env_id]:
        label += f"-L{priority_levels}"
    if minibatch_size is not None:
        label += f"-mb{minibatch_size}"
    if normalize:
        label += "-norm"
    if init:
        label += "-init"
    if demos:
        label += "-demos"
    if tag is not None:
        label += f"+{check_tag(tag)}"
    return label


def check_tag(tag: str) -> str:
    """A run tag (``train_ppo --tag``): letters, digits and underscores, at most 40."""
    if not re.fullmatch(r"[A-Za-z0-9_]{1,40}", tag):
        raise ValueError(f"--tag {tag!r}: allowed 1-40 letters, digits or underscores (it names the run's folder)")
    return tag


class MethodLabel(NamedTuple):
    method: str
    keypoints: str
    priority_levels: int | None  #: None: the task's default
    normalize: bool
    init: bool
    minibatch_size: int | None = None  #: None: the paper's split (PPOSettings.n_minibatches)
    demos: bool = False
    tag: str | None = None  #: train_ppo --tag


def parse_method_label(label: str) -> MethodLabel:
    """Inverse of :func:`method_label`; ValueError for an unknown label."""
    label, plus, tag = label.partition("+")
    if plus:
        check_tag(tag)
    method, *parts = label.split("-")
    check_method(method)
    flags = {}
    for flag in ("demos", "init", "norm"):  # the reverse of the order method_label appends them in
        flags[flag] = bool(parts) and parts[-1] == flag
        if flags[flag]:
            parts.pop()
    minibatch = None
    if parts and parts[-1][:2] == "mb" and parts[-1][2:].isdigit():
        minibatch = int(parts.pop()[2:])
    levels = None
    if parts and parts[-1][:1] == "L" and parts[-1][1:].isdigit():
        levels = int(parts.pop()[1:])
        if method == "ee_space":
            raise ValueError(f"{label!r}: ee_space has no priority levels")
    keypoints = "-".join(parts)
    if keypoints and method not in KEYPOINT_METHODS:
        raise ValueError(f"{label!r}: only {list(KEYPOINT_METHODS)} take a keypoint provider suffix")
    return MethodLabel(method, keypoints or (DEFAULT_KEYPOINTS if method in KEYPOINT_METHODS else "ground_truth"), levels,
                       flags["norm"], flags["init"], minibatch, flags["demos"], tag if plus else None)


def check_env_id(env_id: str) -> None:
    if env_id not in ENV_IDS:
        raise ValueError(f"unknown env id {env_id!r}; allowed {list(ENV_IDS)}")


def check_method(method: str) -> None:
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; allowed {list(METHODS)}")


def check_keypoints(keypoints: str, what: str = "keypoints") -> None:
    """A keypoint provider spec a policy env takes (``what`` names the argument in the error)."""
    if not (keypoints in ("descriptor", "ground_truth") or keypoints.startswith("ground_truth:")):
        raise ValueError(f"{what}={keypoints!r}: allowed 'descriptor', 'ground_truth' or 'ground_truth:<name>[,<name>...]'")


class HoldAction(gym.Wrapper):
    """Repeat each (continuous) action for ``hold_steps`` env steps, summing rewards."""

    def __init__(self, env: gym.Env, hold_steps: int):
        super().__init__(env)
        if hold_steps < 1:
            raise ValueError(f"hold_steps={hold_steps} must be >= 1")
        self.hold_steps = hold_steps

    def step(self, action):
        total = 0.0
        for _ in range(self.hold_steps):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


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


def _task_kwargs(env_id: str, method: str, split: str, variation: int | None, hold_steps: int, render_mode: str | None,
                 handle_family: str | None, reward_mode: str) -> dict[str, Any]:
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
    return kwargs


def _tac_env(env: gym.Env, env_id: str, method: str, keypoints: Any, priority_levels: int | None, hold_steps: int):
    """A TAC method's TACWrapper over ``env`` (tac_manual: ground-truth keypoints)."""
    from tac_maniskill.wrapper import TACWrapper

    provider = "ground_truth" if method == "tac_manual" else keypoints
    levels = PRIORITY_LEVELS[env_id] if priority_levels is None else priority_levels
    return TACWrapper(env, controllers=METHOD_CONTROLLERS[method], keypoints=provider, priority_levels=levels, hold_steps=hold_steps)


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
) -> gym.Env:
    """A single (CPU, numpy, unbatched) env as SB3 expects it, for one method
    (``priority_levels`` None: the task's :data:`PRIORITY_LEVELS`; ``action_log``: an ``.npz``
    path that receives the simulator-level actions when the env is closed, :class:`ActionLog`)."""
    kwargs = _task_kwargs(env_id, method, split, variation, hold_steps, render_mode, handle_family, reward_mode)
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
):
    """``num_envs`` envs simulated in one batched ManiSkill env (GPU simulation) as an SB3
    VecEnv (``tac_maniskill.vec_env.BatchedVecEnv``), for one method: the batched counterpart of
    ``num_envs`` :func:`make_policy_env` processes, in SB3's ``VecMonitor`` (episode returns,
    lengths and ``success``, as ``env_factory``'s ``Monitor``). Each parallel scene draws its own training
    variation once, when the env is built (a partial reset cannot rebuild scenes, so there is
    no reconfiguration); every reset draws a new pose. ``physx_cpu`` allows ``num_envs=1``
    only (ManiSkill's CPU simulator runs one scene per process)."""
    from stable_baselines3.common.vec_env import VecMonitor

    from tac_maniskill.vec_env import BatchedHoldAction, BatchedVecEnv

    if sim_backend not in SIM_BACKENDS:
        raise ValueError(f"sim_backend={sim_backend!r}; allowed {list(SIM_BACKENDS)}")
    if num_envs < 1 or (sim_backend == "physx_cpu" and num_envs != 1):
        raise ValueError(f"num_envs={num_envs}: allowed >= 1 with physx_cuda, 1 with physx_cpu (use make_policy_env processes on a CPU)")
    kwargs = _task_kwargs(env_id, method, split, None, hold_steps, None, None, reward_mode)
    env = gym.make(env_id, num_envs=num_envs, sim_backend=sim_backend, reconfiguration_freq=0, **kwargs)
    env = BatchedHoldAction(env, hold_steps) if method == "ee_space" else _tac_env(env, env_id, method, keypoints, priority_levels, hold_steps)
    return VecMonitor(BatchedVecEnv(env), info_keywords=("success",))


def env_factory(**kwargs) -> Callable[[], gym.Env]:
    """A picklable thunk for SB3's vector envs."""

    def thunk():
        import torch
        from stable_baselines3.common.monitor import Monitor

        import tac_maniskill  # noqa: F401  (registers the tasks in a subprocess)

        torch.set_num_threads(1)  # one sim per process: intra-op threads only oversubscribe the cores

        return Monitor(make_policy_env(**kwargs), info_keywords=("success",))

    return thunk


class CorruptRunFile(ValueError):
    """A run directory's JSON file that cannot be read; the message names it and what to do."""


def _read_json_file(path, what: str) -> dict:
    import json
    from pathlib import Path

    try:
        data = json.loads(Path(path).read_text())
    except (ValueError, OSError) as e:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise CorruptRunFile(f"{path} ({what}) is corrupt: {e}") from None
    if not isinstance(data, dict):
        raise CorruptRunFile(f"{path} ({what}) is corrupt: a JSON {type(data).__name__}, not an object")
    return data


def read_run_state(out) -> dict:
    """A run directory's ``state.json``; a corrupt one is a :class:`CorruptRunFile` that names it and
    says what to do (``--force``, or, beside a ``train_ppo`` checkpoint, delete it and ``--resume``)."""
    from pathlib import Path

    out = Path(out)
    try:
        return _read_json_file(out / "state.json", "the run's progress")
    except CorruptRunFile as e:
        ckpt = out / "checkpoints" / "latest.zip"
        resume = (f", or, to continue from the last checkpoint {ckpt} (intact), delete {out / 'state.json'} and pass --resume "
                  f"(the step count comes from the checkpoint, the evaluation history from eval.json)") if ckpt.exists() else ""
        raise CorruptRunFile(f"{e}; pass --force to delete the run and start over{resume}") from None


def rebuild_run_state(out) -> dict:
    """The state of a ``train_ppo`` run whose ``state.json`` is gone (deleted after it was found
    corrupt), from what else the run wrote: ``config.json``, the evaluation history
    ``eval.json`` and ``final.json`` (a finished run). The step count is the checkpoint's
    (``train_ppo`` records it with the next checkpoint)."""
    import json
    from pathlib import Path

    out = Path(out)
    config = _read_json_file(out / "config.json", "the run's arguments") if (out / "config.json").exists() else {}
    evals = []
    if (out / "eval.json").exists():
        try:
            evals = json.loads((out / "eval.json").read_text())
        except ValueError as e:
            raise CorruptRunFile(f"{out / 'eval.json'} (the evaluation history) is corrupt: {e}; "
                                 "delete it to resume without the history, or pass --force to start over") from None
    final = _read_json_file(out / "final.json", "the finished run's summary") if (out / "final.json").exists() else None
    return {"config": config, "timesteps": int(final.get("env_steps", 0)) if final else 0, "evals": evals, "finished": final is not None}


def prepare_run_dir(out, resume: bool, force: bool):
    """Make a run directory ready: refuse one that already holds a run (finished or not, by its
    ``state.json``) unless ``resume`` (continue it) or ``force`` (delete and start over); a
    corrupt ``state.json`` is refused unless ``force`` (:func:`read_run_state`)."""
    import shutil
    from pathlib import Path

    out = Path(out)
    state_path = out / "state.json"
    if state_path.exists() and not force:
        status = "finished" if read_run_state(out).get("finished") else "unfinished"
        if not resume:
            raise FileExistsError(f"{out} already holds a {status} run; pass --resume to continue it or --force to start over")
    if force and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_json(path, data) -> None:
    """Write JSON atomically (a temporary file, then a rename): a kill never leaves half a file."""
    import json
    from pathlib import Path

    path = Path(path)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)


def run_policy_episode(env: gym.Env, model, seed: int, deterministic: bool = True, on_step: Callable[[], None] | None = None) -> dict:
    """One episode of an SB3 ``model`` in a :func:`make_policy_env` env: ``{"return", "success",
    "steps"}`` (policy steps; success if the task succeeded at any step). ``on_step`` is called
    after the reset and after every step (e.g. to record a video frame)."""
    obs, _ = env.reset(seed=seed)
    if on_step is not None:
        on_step()
    done, steps, ret, success = False, 0, 0.0, False
    while not done:
        action, _ = model.predict(obs, deterministic=deterministic)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        ret += float(reward)
        success = success or bool(np.asarray(info.get("success", False)).item())
        done = bool(terminated or truncated)
        if on_step is not None:
            on_step()
    return {"return": ret, "success": success, "steps": steps}


class EvalEnvs:
    """Held-out evaluation envs kept alive between evaluations, one per (variation, settings):
    building a task env (scene, objects, keypoint provider) costs about as much as the episode
    it then runs, so a training run that evaluates every few thousand steps builds each once.
    An episode is seeded by its reset, so a kept env replays the episode a new one would."""

    def __init__(self):
        self._envs: dict[tuple, gym.Env] = {}

    def get(self, **kwargs) -> gym.Env:
        key = tuple(sorted((k, str(v)) for k, v in kwargs.items()))
        env = self._envs.get(key)
        if env is None:
            env = self._envs[key] = make_policy_env(**kwargs)
        return env

    def __len__(self) -> int:
        return len(self._envs)

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()


def evaluate_policy(model, env_id: str, method: str, variations, episodes_per_variation: int = 1, seed: int = 0,
                    deterministic: bool = True, keypoints: Any = "ground_truth", handle_family: str | None = None,
                    video_path=None, progress: bool = False, priority_levels: int | None = None,
                    envs: EvalEnvs | None = None) -> dict:
    """Success on held-out test variations: ``{"success_rate", "results": [{variation, episode, success, steps, return}]}``.
    ``envs``: keep the envs there for the next call (default: build each and close it after its episode)."""
    import imageio
    from tqdm import tqdm

    results = []
    frames: list = []
    items = [(v, e) for v in variations for e in range(episodes_per_variation)]
    for k, (v, e) in enumerate(tqdm(items, desc=f"eval {env_id} {method}", disable=not progress)):
        record = video_path is not None and k == 0
        kwargs = dict(env_id=env_id, method=method, split="test", variation=v, keypoints=keypoints, priority_levels=priority_levels,
                      render_mode="rgb_array" if record else None, handle_family=handle_family)
        env = envs.get(**kwargs) if envs is not None and not record else make_policy_env(**kwargs)
        r = run_policy_episode(env, model, seed + 1000 * e + v, deterministic,
                               on_step=(lambda env=env: frames.append(np.asarray(env.render()))) if record else None)
        if envs is None or record:
            env.close()
        results.append({"variation": int(v), "episode": e, "success": r["success"], "steps": r["steps"], "return": round(r["return"], 3)})
    if video_path is not None and frames:
        imageio.mimsave(video_path, [f[0] if f.ndim == 4 else f for f in frames], fps=10)
    return {"success_rate": float(np.mean([r["success"] for r in results])), "results": results}
