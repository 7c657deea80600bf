"""What a saved policy was trained for, and whether it fits the env it is to run in.

A checkpoint's run metadata (``env_id``, ``method``, ``seed``, ``keypoints``, ...) is the run's
``config.json`` beside it or one folder up (a ``train_ppo`` run's ``checkpoints/`` or
``final.zip``), or the ``<zip>.json`` sidecar of a shipped policy
(:func:`find_checkpoint_metadata`). :func:`check_policy_spaces` compares a loaded SB3 model's
observation and action spaces with those of a task's policy env, naming the tasks and methods the
checkpoint fits when it fits another; :func:`load_policy_weights` copies a saved policy's weights
into a new model (``--init-from``).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

from tac_maniskill.rl.envs import make_policy_env
from tac_maniskill.tasks import ENV_IDS, task

__all__ = ["metadata_files", "find_checkpoint_metadata", "checkpoint_metadata", "fitting_runs", "check_policy_spaces", "load_policy_weights"]


def metadata_files(checkpoint: Path) -> tuple[Path, ...]:
    """Where a checkpoint's run metadata is looked for, in order."""
    return checkpoint.with_suffix(".json"), checkpoint.parent / "config.json", checkpoint.parent.parent / "config.json"


def find_checkpoint_metadata(checkpoint: Path) -> dict | None:
    """The run config recorded with a checkpoint (env_id, method, seed, ...); None if there is none."""
    for candidate in metadata_files(checkpoint):
        if candidate.exists():
            try:
                meta = json.loads(candidate.read_text())
            except json.JSONDecodeError as e:
                raise ValueError(f"{candidate} (the metadata of checkpoint {checkpoint}) is not valid JSON: {e}") from None
            if isinstance(meta, dict) and "env_id" in meta and "method" in meta:
                return meta
    return None


def checkpoint_metadata(checkpoint: Path) -> dict:
    """The run config recorded with a checkpoint (env_id, method, seed, ...); FileNotFoundError if none."""
    meta = find_checkpoint_metadata(checkpoint)
    if meta is None:
        raise FileNotFoundError(f"no run metadata (config.json or {checkpoint.with_suffix('.json').name}) found for {checkpoint}")
    return meta


@functools.lru_cache(maxsize=None)
def _spaces(env_id: str, method: str, keypoints: str, priority_levels: int | None):
    """(observation space, action space) of a method's policy env on a task."""
    env = make_policy_env(env_id, method, split="test", variation=0, keypoints=keypoints, priority_levels=priority_levels)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def _levels(action_space, n: int) -> int | None:
    """The priority levels of a TAC action space over ``n`` controllers (None: not one)."""
    from gymnasium import spaces

    if isinstance(action_space, spaces.Discrete):
        return 1 if int(action_space.n) == n else None
    if isinstance(action_space, spaces.MultiDiscrete) and action_space.nvec.ndim == 1 and len(action_space.nvec) >= 2:
        return len(action_space.nvec) if list(action_space.nvec) == [n] + [n + 1] * (len(action_space.nvec) - 1) else None
    return None


def fitting_runs(observation_space, action_space) -> list[str]:
    """The tasks and methods whose policy env has these spaces ("<env id> <method>", with the
    priority levels of a TAC method). tac_manual and tac_keypoints share their spaces."""
    from gymnasium import spaces

    found = []
    for env_id in ENV_IDS:
        for method in ("ee_space", "tac_manual", "tac_keypoints_axes"):
            obs, act = _spaces(env_id, method, "ground_truth", None)
            if obs.shape != observation_space.shape:
                continue
            if method == "ee_space":
                if isinstance(action_space, spaces.Box) and action_space.shape == act.shape:
                    found.append(f"{env_id} ee_space")
                continue
            levels = _levels(action_space, int(act.n if isinstance(act, spaces.Discrete) else act.nvec[0]))
            if levels is not None:
                names = "tac_manual or tac_keypoints" if method == "tac_manual" else method
                found.append(f"{env_id} {names} with priority_levels={levels}")
    return found


def check_policy_spaces(model, checkpoint: Path, env_id: str, method: str, keypoints: str, priority_levels: int | None) -> None:
    """ValueError unless the SB3 ``model`` observes and acts in the spaces of the policy env it
    is to be evaluated in; the message names the tasks and methods the checkpoint fits."""
    obs, act = _spaces(env_id, method, keypoints, priority_levels)
    if model.observation_space.shape == obs.shape and model.action_space == act:
        return
    levels = "" if method == "ee_space" else f" (priority_levels={priority_levels or task(env_id).priority_levels})"
    fits = fitting_runs(model.observation_space, model.action_space)
    hint = f"it fits {' and '.join(fits)}" if fits else "it fits none of the tasks' methods"
    raise ValueError(
        f"checkpoint {checkpoint} does not fit {env_id} with method {method!r}{levels}: the policy observes "
        f"{model.observation_space.shape} and acts in {model.action_space}, the env gives {obs.shape} and takes {act}; {hint}"
    )


def load_policy_weights(model, path: Path, flag: str = "--init-from") -> None:
    """Copy the policy (and value) weights of the SB3 model at ``path`` into ``model``; a
    ValueError naming ``flag`` and the mismatch when its spaces or network shapes differ."""
    from stable_baselines3 import PPO

    src = PPO.load(path, device="cpu")
    for name in ("action_space", "observation_space"):
        mine, theirs = getattr(model, name), getattr(src, name)
        if mine != theirs:
            raise ValueError(f"{flag} {path}: its {name} {theirs} is not this run's {mine}")
    try:
        model.policy.load_state_dict(src.policy.state_dict())
    except RuntimeError as e:
        raise ValueError(f"{flag} {path}: its network does not match this run's ({e})") from None
