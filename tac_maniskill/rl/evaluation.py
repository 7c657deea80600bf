"""Held-out evaluation of an SB3 policy: episodes on test variations, envs kept between evaluations."""

from __future__ import annotations

from typing import Any, Callable, Mapping

import gymnasium as gym
import numpy as np

from tac_maniskill.rl.envs import make_policy_env
from tac_maniskill.rl.episode_measures import EpisodeBest, still_from
from tac_maniskill.tasks import task


def run_policy_episode(env: gym.Env, model, seed: int, deterministic: bool = True, on_step: Callable[[], None] | None = None,
                       progress_measures: Mapping[str, str] | None = None, trace: list | None = None) -> dict:
    """One episode of an SB3 ``model`` in a :func:`make_policy_env` env: ``{"return", "success",
    "steps"}`` (policy steps; success if the task succeeded at any step), and with
    ``progress_measures`` (a task's ``Task.progress_measures``) ``"best"``: the best value of each
    over the episode (:class:`~tac_maniskill.rl.episode_measures.EpisodeBest`). ``on_step`` is
    called after the reset and after every step (e.g. to record a video frame). A failed episode
    that ended with the policy at a fixed point (the same action, the progress measures still, for
    at least :data:`~tac_maniskill.rl.episode_measures.STILL_MIN_STEPS` steps) also has
    ``"still_from"``: the policy step (counted from 0) that stretch began (:func:`~tac_maniskill.rl.episode_measures.still_from`).
    ``trace``: a list that gets one record per policy step (its number from 0, the action, the TAC
    controllers it ran, the reward and the progress measures after it)."""
    obs, _ = env.reset(seed=seed)
    if on_step is not None:
        on_step()
    best = EpisodeBest(progress_measures, 1) if progress_measures else None
    done, steps, ret, success, ended = False, 0, 0.0, False, []
    actions, measures = [], []
    while not done:
        action, _ = model.predict(obs, deterministic=deterministic)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        ret += float(reward)
        success = success or bool(np.asarray(info.get("success", False)).item())
        done = bool(terminated or truncated)
        measured = {k: float(np.asarray(info[k]).reshape(-1)[0]) for k in progress_measures or {} if k in info}
        if best is not None:
            ended = best.update([info], [done])
            actions.append(np.asarray(action).copy())
            measures.append(measured)
        if trace is not None:
            trace.append({"step": steps - 1, "action": np.asarray(action).reshape(-1).tolist(), "reward": round(float(reward), 4)}
                         | ({"controllers": list(info["tac_controllers"])} if "tac_controllers" in info else {})
                         | {k: round(v, 5) for k, v in measured.items()})
        if on_step is not None:
            on_step()
    out = {"return": ret, "success": success, "steps": steps}
    if best is not None:
        out["best"] = {k.removeprefix("best_"): round(v, 4) for k, v in (ended[0] if ended else {}).items()}
        t = None if success else still_from(actions, measures)
        if t is not None:
            out["still_from"] = t
    return out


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
                    envs: EvalEnvs | None = None, split: str = "test", traces: list | None = None, ik_retry: bool = False) -> dict:
    """Success on held-out test variations: ``{"success_rate", "results": [{variation, episode, success, steps, return,
    best}]}`` (``best``: the episode's best progress measures; a failure at a fixed point also
    ``still_from``, :func:`run_policy_episode`).
    ``envs``: keep the envs there for the next call (default: build each and close it after its episode).
    ``split="train"``: the same on training variations (e.g. to see which of them a policy fails).
    ``traces``: a list that gets ``{variation, episode, success, steps: [...]}`` per episode, the
    per-step records of :func:`run_policy_episode`. ``ik_retry``: the tasks' (:func:`make_policy_env`)."""
    import imageio
    from tqdm import tqdm

    results = []
    frames: list = []
    items = [(v, e) for v in variations for e in range(episodes_per_variation)]
    for k, (v, e) in enumerate(tqdm(items, desc=f"eval {env_id} {method}", disable=not progress)):
        record = video_path is not None and k == 0
        kwargs = dict(env_id=env_id, method=method, split=split, variation=v, keypoints=keypoints, priority_levels=priority_levels,
                      render_mode="rgb_array" if record else None, handle_family=handle_family, ik_retry=ik_retry)
        env = envs.get(**kwargs) if envs is not None and not record else make_policy_env(**kwargs)
        steps: list | None = [] if traces is not None else None
        r = run_policy_episode(env, model, seed + 1000 * e + v, deterministic,
                               on_step=(lambda env=env: frames.append(np.asarray(env.render()))) if record else None,
                               progress_measures=task(env_id).progress_measures, trace=steps)
        if traces is not None:
            traces.append({"variation": int(v), "episode": e, "success": r["success"], "steps": steps})
        if envs is None or record:
            env.close()
        results.append({"variation": int(v), "episode": e, "success": r["success"], "steps": r["steps"], "return": round(r["return"], 3),
                        "best": r["best"]} | ({"still_from": r["still_from"]} if "still_from" in r else {}))
    if video_path is not None and frames:
        imageio.mimsave(video_path, [f[0] if f.ndim == 4 else f for f in frames], fps=10)
    return {"success_rate": float(np.mean([r["success"] for r in results])), "results": results}
