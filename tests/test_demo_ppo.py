"""PPO with a behaviour-cloning term on demonstrations (tac_maniskill.rl.ppo_with_demos)."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from tac_maniskill.rl.ppo_with_demos import PPOWithDemos, demo_losses, demo_weight, load_demonstrations

import train_ppo

NVEC = (3, 4)
DEMO_ACTION = (2, 1)


class RewardIgnoresDemoEnv(gym.Env):
    """4-d observations, MultiDiscrete actions; the reward favours action (0, 0), not the
    demonstrations' action, so only the cloning term pulls the policy toward it."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    action_space = gym.spaces.MultiDiscrete(NVEC)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.uniform(-1, 1, 4).astype(np.float32), {}

    def step(self, action):
        self.t += 1
        reward = float(action[0] == 0 and action[1] == 0)
        return self.np_random.uniform(-1, 1, 4).astype(np.float32), reward, False, self.t >= 20, {}


def demo_set(n=200, seed=0):
    obs = np.random.default_rng(seed).uniform(-1, 1, (n, 4)).astype(np.float32)
    return obs, np.tile(np.array(DEMO_ACTION, np.int64), (n, 1))


def greedy_demo_accuracy(model, obs) -> float:
    pred = model.predict(obs, deterministic=True)[0]
    return float((pred == np.array(DEMO_ACTION)).all(axis=1).mean())


def test_demo_weight_decays_per_update():
    assert demo_weight(2.0, 1.0, 50) == 2.0
    assert demo_weight(1.0, 0.5, 0) == 1.0
    assert demo_weight(1.0, 0.5, 3) == pytest.approx(0.125)


def test_load_demonstrations_checks_the_spaces(tmp_path):
    obs, act = demo_set(10)
    path = tmp_path / "d.demos.npz"
    np.savez(path, obs=obs, actions=act, returns=np.zeros(10, np.float32), episode=np.zeros(10, np.int64))
    space = RewardIgnoresDemoEnv.observation_space
    o, a = load_demonstrations(path, space, RewardIgnoresDemoEnv.action_space)
    assert o.shape == (10, 4) and a.shape == (10, 2) and a.dtype == np.int64
    with pytest.raises(ValueError, match=r"observations of shape \(4,\), this run's are \(5,\)"):
        load_demonstrations(path, gym.spaces.Box(-1, 1, (5,)), RewardIgnoresDemoEnv.action_space)
    with pytest.raises(ValueError, match="do not fit this run's action space"):
        load_demonstrations(path, space, gym.spaces.MultiDiscrete([2, 4]))  # action 2 is out of range
    with pytest.raises(ValueError, match=r"actions of shape \(2,\)"):
        load_demonstrations(path, space, gym.spaces.Discrete(3))  # two levels are not one
    np.savez(tmp_path / "one_level.npz", obs=obs, actions=act[:, :1])
    assert load_demonstrations(tmp_path / "one_level.npz", space, gym.spaces.Discrete(3))[1].shape == (10,)
    with pytest.raises(ValueError, match="only discrete"):
        load_demonstrations(path, space, gym.spaces.Box(-1, 1, (2,)))
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_demonstrations(tmp_path / "none.npz", space, RewardIgnoresDemoEnv.action_space)
    np.savez(tmp_path / "bad.npz", obs=obs)
    with pytest.raises(ValueError, match=r"lacks \['actions'\]"):
        load_demonstrations(tmp_path / "bad.npz", space, RewardIgnoresDemoEnv.action_space)


def _model(cls, seed=0):
    return cls("MlpPolicy", DummyVecEnv([RewardIgnoresDemoEnv]), n_steps=40, batch_size=20, n_epochs=2, seed=seed,
               learning_rate=1e-3, device="cpu")


def test_cloning_term_holds_the_policy_on_the_demonstrations(tmp_path):
    obs, act = demo_set()
    plain, with_demos = _model(PPO), _model(PPOWithDemos)
    with_demos.attach_demonstrations(obs, act, coef=1.0, batch_size=25)  # 8 cloning steps per update
    nll0 = demo_losses(with_demos.policy, torch.as_tensor(obs), torch.as_tensor(act))[0].item()
    plain.learn(1200)
    with_demos.learn(1200)
    nll = demo_losses(with_demos.policy, torch.as_tensor(obs), torch.as_tensor(act))[0].item()
    assert nll < 0.5 * nll0
    assert greedy_demo_accuracy(with_demos, obs) == 1.0
    assert greedy_demo_accuracy(plain, obs) < 0.5  # the reward alone does not lead there
    # the .zip holds the policy, not the demonstrations; plain PPO.load reads it
    with_demos.save(tmp_path / "m.zip")
    loaded = PPOWithDemos.load(tmp_path / "m.zip", device="cpu")
    assert loaded._demo_obs is None
    assert greedy_demo_accuracy(PPO.load(tmp_path / "m.zip", device="cpu"), obs) == 1.0


def test_zero_weight_is_plain_ppo():
    obs, act = demo_set()
    plain, with_demos = _model(PPO, seed=3), _model(PPOWithDemos, seed=3)
    with_demos.attach_demonstrations(obs, act, coef=0.0)
    for model in (plain, with_demos):  # the same global sampling streams for both
        torch.manual_seed(0)
        np.random.seed(0)
        model.learn(400)
    for a, b in zip(plain.policy.parameters(), with_demos.policy.parameters()):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match="decay=0"):
        with_demos.attach_demonstrations(obs, act, coef=1.0, decay=0.0)


def test_train_ppo_files_demo_runs_apart_checks_and_resumes_them(tmp_path, monkeypatch):
    from tac_maniskill.rl.envs import make_policy_env

    env = make_policy_env("TAC-ButtonPress-v1", "tac_manual", split="train")
    n = 30
    obs = np.stack([env.observation_space.sample() for _ in range(n)]).astype(np.float32)
    actions = np.stack([env.action_space.sample() for _ in range(n)]).astype(np.int64)
    env.close()
    path = tmp_path / "button.demos.npz"
    np.savez(path, obs=obs, actions=actions, returns=np.zeros(n, np.float32), episode=np.zeros(n, np.int64))
    base = dict(env_id="TAC-ButtonPress-v1", method="tac_manual", total_steps=240, num_envs=1, run_dir=tmp_path,
                checkpoint_every=120, eval_every=240, eval_variations=1, eval_sampled=False, rollout_envs=1, obs_norm="none",
                exp_name="tac_manual_demos")
    with pytest.raises(ValueError, match="--obs-norm running: the demonstrations' observations are raw"):
        train_ppo.main(train_ppo.Args.for_task(**{**base, "obs_norm": "running"}, demos=path))
    with pytest.raises(ValueError, match="ee_space has continuous actions"):
        train_ppo.main(train_ppo.Args.for_task(**{**base, "method": "ee_space"}, demos=path))
    with pytest.raises(FileNotFoundError, match="--demos .*none.npz: no such file"):
        train_ppo.main(train_ppo.Args.for_task(**base, demos=tmp_path / "none.npz"))
    with pytest.raises(ValueError, match="demo_decay=1.5"):
        train_ppo.main(train_ppo.Args.for_task(**base, demos=path, demo_decay=1.5))
    out = train_ppo.main(train_ppo.Args.for_task(**base, demos=path, demo_coef=0.5))
    assert out.parent.name == "tac_manual_demos"  # filed apart from plain PPO runs by its name
    final = json.loads((out / "final.json").read_text())
    assert final["demos"] == str(path) and final["demo_coef"] == 0.5 and final["demo_decay"] == 1.0 and final["env_steps"] == 240
    # continued to a larger budget with --resume: the checkpoint is reloaded as PPOWithDemos
    state = json.loads((out / "state.json").read_text())
    (out / "state.json").write_text(json.dumps({**state, "finished": False}))
    attached, attach = [], PPOWithDemos.attach_demonstrations

    def spy(self, *a, **kw):
        attached.append(self.num_timesteps)
        return attach(self, *a, **kw)

    monkeypatch.setattr(PPOWithDemos, "attach_demonstrations", spy)
    train_ppo.main(train_ppo.Args.for_task(**{**base, "total_steps": 360}, demos=path, demo_coef=0.5, resume=True))
    assert attached == [240] and json.loads((out / "final.json").read_text())["env_steps"] == 360
    wrong = tmp_path / "wrong.demos.npz"
    np.savez(wrong, obs=obs[:, :-1], actions=actions)
    with pytest.raises(ValueError, match="observations of shape"):
        train_ppo.main(train_ppo.Args.for_task(**{**base, "run_dir": tmp_path / "w"}, demos=wrong))
    assert not (tmp_path / "w" / "TAC-ButtonPress-v1" / "tac_manual_demos" / "seed0" / "state.json").exists()
