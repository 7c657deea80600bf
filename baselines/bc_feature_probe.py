"""Would a behaviour clone fit the plan better with other inputs or more data? An offline probe.

    python baselines/bc_feature_probe.py --demos runs/varied/bc/TAC-DoorOpen-v1_e100.demos.npz --out F.json

Fits the clone's network shape (an MLP, tanh, one softmax head per priority level) on a
``.demos.npz`` that ``pretrain_bc.py`` cached, with each input set of ``--features``, and reports
the held-out action accuracy (every level right) on the episodes ``pretrain_bc`` holds out
(``rl.ppo_with_demos.heldout_steps``):

- ``obs``: the policy's observation, as the clone sees it;
- ``obs+time``: and the policy step in the episode (/ 240);
- ``obs+prev<k>``: and the one-hot controller choices of the k previous steps (a start-of-episode
  flag where there are none): what a policy with a memory of its own actions could use.

``--fractions`` refits ``obs`` on that share of the training episodes (epochs scaled so every
fit takes as many gradient steps): the accuracy's trend with the number of demonstrations. No
simulator: a few minutes on one core.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import torch
import tyro
from torch import nn

from tac_maniskill.rl.ppo_with_demos import heldout_steps


@dataclass
class Args:
    """Held-out accuracy of a behaviour clone of cached demonstrations, by input set and by data size."""

    demos: Path
    """a .demos.npz of pretrain_bc.py (obs, actions, episode)"""
    features: tuple[str, ...] = ("obs", "obs+time", "obs+prev1", "obs+prev3")
    """input sets: obs, obs+time or obs+prev<k>"""
    fractions: tuple[float, ...] = (0.25, 0.5, 1.0)
    """shares of the training episodes to refit obs on"""
    hidden: int = 64
    """units per hidden layer (SB3's MlpPolicy: 64)"""
    epochs: int = 200
    batch_size: int = 256
    learning_rate: float = 1e-3
    holdout: float = 0.1
    seed: int = 0
    out: Optional[Path] = None


def previous_actions(actions: np.ndarray, episode: np.ndarray, n: int, lags: int) -> np.ndarray:
    """One-hot (T, lags * (L * n + 1)) of the controller choices 1..lags steps back within each
    episode; the last column of each lag flags a step with none (the episode's start)."""
    T, L = actions.shape
    out = np.zeros((T, lags, L * n + 1), np.float32)
    for lag in range(1, lags + 1):
        has = np.zeros(T, bool)
        has[lag:] = episode[lag:] == episode[:-lag]
        idx = np.flatnonzero(has)
        for level in range(L):
            out[idx, lag - 1, level * n + actions[idx - lag, level]] = 1.0
        out[~has, lag - 1, -1] = 1.0
    return out.reshape(T, -1)


def episode_time(episode: np.ndarray) -> np.ndarray:
    """The policy step of each sample within its episode (0 at the start)."""
    t = np.zeros(len(episode), np.float32)
    for i in range(1, len(episode)):
        t[i] = t[i - 1] + 1 if episode[i] == episode[i - 1] else 0
    return t


def features(name: str, obs: np.ndarray, actions: np.ndarray, episode: np.ndarray, n: int) -> np.ndarray:
    """The inputs ``name`` (module docstring) stands for, one row per demonstration step."""
    if name == "obs":
        return obs
    if name == "obs+time":
        return np.c_[obs, episode_time(episode)[:, None] / 240.0]
    lags = name.removeprefix("obs+prev")
    if lags != name and lags.isdigit() and int(lags) >= 1:
        return np.c_[obs, previous_actions(actions, episode, n, int(lags))]
    raise ValueError(f"--features {name!r}: allowed obs, obs+time or obs+prev<k> (k >= 1)")


def fit_accuracy(X: np.ndarray, actions: np.ndarray, train: np.ndarray, held: np.ndarray, n: int, args: Args,
                 epochs: int) -> float:
    """Held-out accuracy (every level right) of an MLP fitted on the ``train`` rows."""
    torch.manual_seed(args.seed)
    mu, sd = X[train].mean(0), X[train].std(0) + 1e-6
    x, a = torch.as_tensor((X - mu) / sd, dtype=torch.float32), torch.as_tensor(actions)
    L = actions.shape[1]
    net = nn.Sequential(nn.Linear(X.shape[1], args.hidden), nn.Tanh(), nn.Linear(args.hidden, args.hidden), nn.Tanh(),
                        nn.Linear(args.hidden, L * n))
    opt = torch.optim.Adam(net.parameters(), args.learning_rate)
    rng = np.random.default_rng(args.seed)
    for _ in range(epochs):
        for b in np.array_split(rng.permutation(train), max(1, len(train) // args.batch_size)):
            loss = nn.functional.cross_entropy(net(x[b]).view(-1, n), a[b].reshape(-1))
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        pred = net(x[held]).view(-1, L, n).argmax(-1)
    return float((pred == a[held]).all(-1).float().mean())


def main(args: Args) -> dict:
    if not args.demos.is_file():
        raise FileNotFoundError(f"--demos {args.demos}: no such file (a .demos.npz from baselines/pretrain_bc.py)")
    for f in args.fractions:
        if not 0.0 < f <= 1.0:
            raise ValueError(f"--fractions {f}: allowed 0 < fraction <= 1")
    d = np.load(args.demos)
    obs, actions, episode = d["obs"], d["actions"], d["episode"]
    if actions.ndim == 1:
        actions = actions[:, None]
    n = int(actions.max()) + 1
    for name in args.features:  # every name checked before any fit
        features(name, obs[:2], actions[:2], episode[:2], n)
    held = heldout_steps(episode, args.seed, args.holdout, json.loads(str(d["records"])) if "records" in d.files else None)
    if not held.any():
        raise ValueError(f"{args.demos}: no episode held out at --holdout {args.holdout}; the probe needs some")
    out: dict = {"demos": str(args.demos), "episodes": int(episode.max()) + 1, "steps": int(len(episode)), "heldout_steps": int(held.sum()),
                 "hidden": args.hidden, "epochs": args.epochs, "features": {}, "fractions": {}}
    train = np.flatnonzero(~held)
    for name in args.features:
        acc = fit_accuracy(features(name, obs, actions, episode, n), actions, train, np.flatnonzero(held), n, args, args.epochs)
        out["features"][name] = round(acc, 4)
        print(f"{name:12s} held-out accuracy {acc:.3f}", flush=True)
    train_eps = np.unique(episode[~held])
    order = np.random.default_rng(args.seed).permutation(train_eps)
    for frac in args.fractions:
        keep = order[: max(1, int(len(train_eps) * frac))]
        rows = np.flatnonzero(np.isin(episode, keep) & ~held)
        acc = fit_accuracy(obs, actions, rows, np.flatnonzero(held), n, args, int(round(args.epochs / frac)))
        out["fractions"][str(frac)] = {"train_episodes": int(len(keep)), "train_steps": int(len(rows)), "heldout_accuracy": round(acc, 4)}
        print(f"obs, {len(keep):4d} training episodes ({len(rows)} steps): held-out accuracy {acc:.3f}", flush=True)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main(tyro.cli(Args))
