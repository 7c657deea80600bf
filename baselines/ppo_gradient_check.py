"""What one PPO update of train_ppo's default size can do with raw and with scaled rewards.

    python baselines/ppo_gradient_check.py --env-id TAC-BlockTumble-v1 --method tac_manual --out F.json

Collects one update's rollout (the paper's n_steps x 20 samples, 2400; door 4800) with the
freshly initialised policy (close to uniform over the controllers) on the train variations,
then measures on its minibatches (``tac_maniskill.rl.ppo_diagnostics.update_diagnostics``): the
gradient norms of the policy, value (× vf_coef) and entropy terms and the factor SB3's global
clip to ``max_grad_norm`` multiplies the step by — once with the raw rewards and once with the
rewards divided by the std of the discounted return (what ``train_ppo --reward-norm`` does with
a running estimate). Prints and writes both.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import torch
import tyro

import train_ppo
from tac_maniskill.cli import EnvId, Method, check_choices
from tac_maniskill.rl.envs import env_factory
from tac_maniskill.rl.ppo_diagnostics import update_diagnostics


@dataclass
class Args:
    """Gradient norms and clip scale of one default-size PPO update, raw and return-scaled rewards."""

    env_id: EnvId = "TAC-BlockTumble-v1"
    method: Method = "tac_manual"
    keypoints: str = "ground_truth"
    seed: int = 0
    minibatches: int = 10
    """minibatches the norms are averaged over"""
    out: Optional[Path] = None
    """also write the result to this JSON"""


def discounted_return_std(rewards: np.ndarray, episode_starts: np.ndarray, gamma: float) -> float:
    """Std of the running discounted return over a rollout (VecNormalize's reward statistic)."""
    ret, rets = 0.0, []
    for r, start in zip(rewards, episode_starts):
        ret = (0.0 if start else ret) * gamma + float(r)
        rets.append(ret)
    return float(np.std(rets))


def main(args: Args) -> dict:
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    check_choices(args)
    torch.set_num_threads(1)
    run = train_ppo.Args.for_task(args.env_id, method=args.method, keypoints=args.keypoints, seed=args.seed, num_envs=1, obs_norm="none")
    venv = DummyVecEnv([env_factory(env_id=args.env_id, method=args.method, split="train", keypoints=args.keypoints)])
    venv.seed(args.seed)
    model = train_ppo.make_model(run, venv)
    model._setup_learn(model.n_steps, None)

    class Nothing(BaseCallback):
        def _on_step(self):
            return True

    callback = Nothing()
    callback.init_callback(model)
    model.collect_rollouts(venv, callback, model.rollout_buffer, model.n_steps)
    buf = model.rollout_buffer
    raw = update_diagnostics(model, args.minibatches)
    scale = discounted_return_std(buf.rewards[:, 0], buf.episode_starts[:, 0], model.gamma)
    buf.rewards = buf.rewards / scale
    buf.compute_returns_and_advantage(last_values=torch.zeros(1), dones=np.zeros(1))  # the fresh critic's values are ~0
    scaled = update_diagnostics(model, args.minibatches)
    venv.close()
    res = {"env_id": args.env_id, "method": args.method, "samples": int(model.n_steps), "minibatch": int(model.batch_size),
           "discounted_return_std": round(scale, 3), "raw": {k: round(v, 4) for k, v in raw.items()},
           "scaled": {k: round(v, 4) for k, v in scaled.items()}}
    print(json.dumps(res, indent=2))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=2) + "\n")
    return res


if __name__ == "__main__":
    main(tyro.cli(Args))
