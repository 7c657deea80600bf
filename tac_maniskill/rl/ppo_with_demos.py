"""PPO that keeps a behaviour-cloning term on fixed demonstrations (DAPG-style fine-tuning).

A policy cloned from the scripted plan (``baselines/pretrain_bc.py``) and fine-tuned by plain
PPO drifts: on the block, one of five clone-initialised runs fell from 1.0 to 0.0 greedy
held-out success by 50k steps; with the demonstrations kept all five stayed at 0.933 or above
(docs/experiments.md). DAPG (Rajeswaran et al., RSS 2018) keeps the demonstrations
in the objective with a weight that decays over the updates. Here each PPO update on a rollout
is followed by one epoch of maximum likelihood on the demonstrations' actions, its loss scaled
by ``coef * decay ** k`` at the k-th update (k counted from the run's env steps, so a resumed
run continues the schedule), with the PPO optimiser, learning rate and gradient clipping.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO


def demo_losses(policy, obs: torch.Tensor, actions: torch.Tensor, returns: torch.Tensor | None = None):
    """``(nll, value_mse)`` of an SB3 actor-critic on demonstrations: the mean negative
    log-likelihood of ``actions`` (summed over the levels of a MultiDiscrete action) and, with
    ``returns``, the mean squared error of the value head (else None)."""
    values, log_prob, _ = policy.evaluate_actions(obs, actions)
    nll = -log_prob.mean()
    v_mse = None if returns is None else torch.nn.functional.mse_loss(values.flatten(), returns)
    return nll, v_mse


def heldout_steps(episode: np.ndarray, seed: int, holdout: float, records: list | None = None) -> np.ndarray:
    """Which demonstration steps a clone holds out (bool, per step). The draw is per door: the
    scripted episodes on one train variation (of one handle family) go out together, so that
    held-out accuracy still measures doors the fit has not seen when the demonstrations take
    several passes over the train set. Doors are numbered by their first kept episode; door d
    is held out when ``default_rng(seed + 1).random(n)[d] < holdout``. Without ``records`` (or
    when no door repeats) door d is episode d: the draw depends on the episode's number only, and
    an episode stays out in every refit (none with a single episode). ``records``:
    ``pretrain_bc``'s per-episode records (kept: ``kept``, else ``success``); DAgger's episodes
    (``dagger``) are drawn on their own."""
    n_ep = int(episode.max()) + 1
    if n_ep <= 1:
        return np.zeros(len(episode), bool)
    door = np.arange(n_ep)
    if records is not None:
        kept = [r for r in records if r.get("kept", r["success"])]
        if len(kept) != n_ep:
            raise ValueError(f"{len(kept)} kept episodes in the records for {n_ep} in the demonstrations")
        index: dict = {}
        for e, r in enumerate(kept):
            key = ("dagger", e) if r.get("dagger") else (r.get("handle_family"), r["variation"])
            door[e] = index.setdefault(key, len(index))
    return (np.random.default_rng(seed + 1).random(n_ep) < holdout)[door][episode]


def load_demonstrations(path: Path, observation_space: gym.Space, action_space: gym.Space) -> tuple[np.ndarray, np.ndarray]:
    """``(obs, actions)`` of a ``.demos.npz`` written by ``baselines/pretrain_bc.py``, checked
    against the spaces of the run that will use them (ValueError naming the mismatch)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"demonstrations {path}: no such file (a .demos.npz from baselines/pretrain_bc.py)")
    with np.load(path, allow_pickle=False) as data:
        missing = {"obs", "actions"} - set(data.files)
        if missing:
            raise ValueError(f"demonstrations {path}: lacks {sorted(missing)} (has {sorted(data.files)})")
        obs, actions = data["obs"].astype(np.float32), data["actions"].astype(np.int64)
    if len(obs) == 0 or len(obs) != len(actions):
        raise ValueError(f"demonstrations {path}: {len(obs)} observations for {len(actions)} actions (need the same, > 0)")
    if obs.shape[1:] != observation_space.shape:
        raise ValueError(f"demonstrations {path}: observations of shape {obs.shape[1:]}, this run's are {observation_space.shape}")
    if isinstance(action_space, gym.spaces.MultiDiscrete):
        nvec = np.asarray(action_space.nvec)
        if actions.shape[1:] != nvec.shape or (actions < 0).any() or (actions >= nvec).any():
            raise ValueError(f"demonstrations {path}: actions of shape {actions.shape[1:]} in [{actions.min()}, {actions.max()}] "
                             f"do not fit this run's action space {action_space}")
    elif isinstance(action_space, gym.spaces.Discrete):  # a 1-level TAC policy
        if actions.shape[1:] not in ((), (1,)) or (actions < 0).any() or (actions >= action_space.n).any():
            raise ValueError(f"demonstrations {path}: actions of shape {actions.shape[1:]} in [{actions.min()}, {actions.max()}] "
                             f"do not fit this run's action space {action_space}")
        actions = actions.reshape(-1)
    else:
        raise ValueError(f"demonstrations {path}: only discrete (TAC) action spaces are supported, this run's is {action_space}")
    return obs, actions


def check_demo_schedule(coef: float, decay: float) -> None:
    """ValueError unless ``coef >= 0`` and ``0 < decay <= 1``."""
    if coef < 0 or not 0 < decay <= 1:
        raise ValueError(f"demo_coef={coef} must be >= 0 and demo_decay={decay} in (0, 1]")


def demo_weight(coef: float, decay: float, update: int) -> float:
    """The demonstrations' loss weight at PPO update ``update`` (0-based): ``coef * decay**update``."""
    return coef * decay ** update


class PPOWithDemos(PPO):
    """SB3 PPO plus a behaviour-cloning epoch on fixed demonstrations after every update.

    Call :meth:`attach_demonstrations` after construction or ``load`` (the demonstrations and
    their weights are not saved in the .zip; a plain ``PPO.load`` reads the policy)."""

    _demo_obs: torch.Tensor | None = None

    def attach_demonstrations(self, obs: np.ndarray, actions: np.ndarray, coef: float, decay: float = 1.0,
                              batch_size: int = 256) -> None:
        check_demo_schedule(coef, decay)
        if batch_size < 1:
            raise ValueError(f"batch_size={batch_size} must be >= 1")
        self._demo_obs = torch.as_tensor(obs, device=self.device)
        self._demo_actions = torch.as_tensor(actions, device=self.device)
        self.demo_coef, self.demo_decay, self.demo_batch_size = coef, decay, batch_size
        self._demo_rng = np.random.default_rng(self.seed)

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + ["_demo_obs", "_demo_actions", "_demo_rng"]

    def train(self) -> None:
        super().train()
        if self._demo_obs is None:
            return
        update = max(0, self.num_timesteps // self.n_steps // self.n_envs - 1)
        weight = demo_weight(self.demo_coef, self.demo_decay, update)
        self.logger.record("train/demo_weight", weight)
        if weight == 0.0:
            return
        self.policy.set_training_mode(True)
        n = len(self._demo_obs)
        nlls = []
        for b in np.array_split(self._demo_rng.permutation(n), max(1, n // self.demo_batch_size)):
            idx = torch.as_tensor(b, device=self.device)
            nll, _ = demo_losses(self.policy, self._demo_obs[idx], self._demo_actions[idx])
            self.policy.optimizer.zero_grad()
            (weight * nll).backward()
            torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
            nlls.append(nll.item())
        self.policy.set_training_mode(False)
        self.logger.record("train/demo_nll", float(np.mean(nlls)))
