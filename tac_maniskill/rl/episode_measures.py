"""The best value of each of a task's progress measures over an episode, per env of a vector env.

A dense reward made of differences (10·Δd, 10·Δθ, ...) sums, over an episode, to the change
from its first to its last state: a policy that brings the hand to the door handle and then
drifts away returns what one that never moved does. The best distance and angle an episode
reached show that progress. :class:`EpisodeBest` keeps them from the per-step ``infos`` of an
SB3 vector env (``tac_maniskill.tasks.Task.progress_measures`` names the measures and whether
lower or higher is better) and hands each finished episode's values back;
:class:`RecentEpisodes` keeps the last 100 finished training episodes' return, success and best
values, which ``train_ppo`` records beside each held-out evaluation (the training curve).
"""

from __future__ import annotations

from collections import deque
from typing import Mapping, Sequence

import numpy as np

__all__ = ["EpisodeBest", "RecentEpisodes", "STILL_MIN_STEPS", "STILL_TOL", "still_from"]


class EpisodeBest:
    """Per env, the running min / max of ``measures`` (``{info key: "min" | "max"}``) since its
    episode began."""

    def __init__(self, measures: Mapping[str, str], num_envs: int):
        bad = {k: v for k, v in measures.items() if v not in ("min", "max")}
        if bad:
            raise ValueError(f"progress measures {bad}: each is 'min' or 'max'")
        if num_envs < 1:
            raise ValueError(f"num_envs={num_envs}: must be >= 1")
        self.measures = dict(measures)
        self._best: list[dict[str, float]] = [{} for _ in range(num_envs)]

    def update(self, infos: Sequence[dict], dones: Sequence[bool]) -> list[dict[str, float]]:
        """Fold one vector-env step in (``infos`` and ``dones`` per env, as SB3 passes them to a
        callback). Returns the best values of the episodes that ended at this step, one dict
        per ended episode (``best_<name>``: value); an env's tracking then starts over."""
        if len(infos) != len(self._best) or len(dones) != len(self._best):
            raise ValueError(f"{len(infos)} infos and {len(dones)} dones for {len(self._best)} envs")
        ended = []
        for i, (info, done) in enumerate(zip(infos, dones)):
            best = self._best[i]
            for name, mode in self.measures.items():
                if name not in info:
                    continue
                value = float(np.asarray(info[name]).reshape(-1)[0])
                old = best.get(name)
                best[name] = value if old is None else (min(old, value) if mode == "min" else max(old, value))
            if done:
                if best:
                    ended.append({f"best_{k}": v for k, v in best.items()})
                self._best[i] = {}
        return ended


class RecentEpisodes:
    """The last ``maxlen`` finished training episodes (SB3's window for ``rollout/ep_rew_mean``):
    each one's undiscounted return and success (``add_episode``) and its best progress measures
    (``add_best``, :class:`EpisodeBest`'s dicts)."""

    def __init__(self, maxlen: int = 100):
        if maxlen < 1:
            raise ValueError(f"maxlen={maxlen}: must be >= 1")
        self.episodes: deque = deque(maxlen=maxlen)
        self.bests: deque = deque(maxlen=maxlen)

    def add_episode(self, ret: float, success: bool) -> None:
        self.episodes.append((float(ret), bool(success)))

    def add_best(self, best: Mapping[str, float]) -> None:
        self.bests.append(dict(best))

    def summary(self) -> dict:
        """``{"train_episodes", "train_return", "train_success", "train_best": {best_<name>: mean}}``
        over the kept episodes: their mean return (the reward's units), success fraction and
        mean best value of each measure (metres, radians); ``{}`` before the first episode."""
        if not self.episodes:
            return {}
        returns, successes = zip(*self.episodes)
        out = {"train_episodes": len(self.episodes), "train_return": round(float(np.mean(returns)), 3),
               "train_success": round(float(np.mean(successes)), 3)}
        names = sorted({k for b in self.bests for k in b})
        if names:
            out["train_best"] = {k: round(float(np.mean([b[k] for b in self.bests if k in b])), 4) for k in names}
        return out


#: per-step change below which a progress measure counts as still (metres or radians)
STILL_TOL = 1e-3
#: the shortest still stretch at an episode's end that :func:`still_from` reports, policy steps
STILL_MIN_STEPS = 10


def still_from(actions: Sequence, measures: Sequence[Mapping[str, float]], tol: float = STILL_TOL,
               min_steps: int = STILL_MIN_STEPS) -> int | None:
    """The first policy step of the stretch that ends the episode in which the policy chose the
    same action every step and no progress measure moved by ``tol`` or more from one step to the
    next: a memoryless policy at a fixed point, which it would hold for ever. ``actions`` and
    ``measures`` (the measures' values after each step) are per step; None when that stretch is
    shorter than ``min_steps``."""
    if len(actions) != len(measures):
        raise ValueError(f"{len(actions)} actions and {len(measures)} measure rows: one of each per step")
    if not actions:
        return None
    last = np.asarray(actions[-1])
    t = len(actions) - 1
    while t > 0:
        same = np.array_equal(np.asarray(actions[t - 1]), last)
        moved = any(abs(measures[t][k] - measures[t - 1][k]) >= tol for k in measures[t] if k in measures[t - 1])
        if not same or moved:
            break
        t -= 1
    return t if len(actions) - t >= min_steps else None
