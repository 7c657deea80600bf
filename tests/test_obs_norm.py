"""Observation normalisation inside the policy (tac_maniskill.rl.obs_norm) and train_ppo's --obs-norm running (the default)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces

from tac_maniskill.rl.obs_norm import RunningObsNorm, obs_normalizers


def test_running_statistics_match_the_whole_batch():
    norm = RunningObsNorm(spaces.Box(-np.inf, np.inf, (4,)))
    x = torch.ones(2, 4) * 3.0
    torch.testing.assert_close(norm(x), torch.full((2, 4), 3.0), atol=1e-6, rtol=0)  # identity before any update
    rng = np.random.default_rng(0)
    parts = [rng.normal([0.0, 5.0, -2.0, 0.01], [1.0, 10.0, 0.5, 0.02], size=(n, 4)) for n in (7, 300, 41)]
    for p in parts:
        norm.update(p)
    whole = np.concatenate(parts)
    np.testing.assert_allclose(norm.mean.numpy(), whole.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(norm.var.numpy(), whole.var(0), rtol=1e-4)
    assert float(norm.count) == len(whole)
    z = norm(torch.as_tensor(whole, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(z.mean(0), 0.0, atol=1e-4)
    np.testing.assert_allclose(z.std(0), 1.0, rtol=1e-3)
    far = norm(torch.tensor([[1e6, -1e6, 0.0, 0.0]]))
    assert far[0, 0] == 10.0 and far[0, 1] == -10.0  # clipped


def test_bad_input():
    with pytest.raises(ValueError, match="Box"):
        RunningObsNorm(spaces.Discrete(3))
    norm = RunningObsNorm(spaces.Box(-1, 1, (3,)))
    with pytest.raises(ValueError, match="5 features"):
        norm.update(np.zeros((2, 5)))


def test_normalized_training_saves_its_statistics_with_the_policy(tmp_path):
    import train_ppo
    from stable_baselines3 import PPO

    args = train_ppo.Args.for_task(env_id="TAC-ButtonPress-v1", method="tac_manual", total_steps=480, num_envs=1, run_dir=tmp_path,
                          checkpoint_every=240, eval_every=480, eval_variations=1, eval_sampled=False, rollout_envs=1)
    out = train_ppo.main(args)  # observation and reward normalisation are the defaults
    assert out.parent.name == "tac_manual"
    assert (out / "checkpoints" / train_ppo.REWARD_NORM_FILE).exists()
    model = PPO.load(out / "final.zip", device="cpu")
    norms = obs_normalizers(model.policy)
    assert norms, "the loaded policy normalises its observations itself"
    # statistics from the rollouts before the last update (3 of the 4 rollouts of 120 steps)
    assert float(norms[0].count) == 360
    assert (norms[0].var != 1.0).any() and (norms[0].mean != 0.0).any()
