"""The RL subpackage's old import paths still resolve (one release), and saved policies load."""

import pickle
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "assets" / "policies").glob("*.zip"))


def test_old_module_paths_name_the_same_objects():
    import tac_maniskill.demo_ppo as demo_ppo
    import tac_maniskill.keypoints_provider as keypoints_provider
    import tac_maniskill.obs_norm as obs_norm
    import tac_maniskill.ppo_diagnostics as ppo_diagnostics
    import tac_maniskill.training as training
    import tac_maniskill.vec_env as vec_env
    from tac_maniskill.keypoints import provider
    from tac_maniskill.rl import envs, evaluation, hold, ppo_with_demos, presets, runs
    from tac_maniskill.rl import obs_norm as rl_obs_norm
    from tac_maniskill.rl import ppo_diagnostics as rl_ppo_diagnostics
    from tac_maniskill.rl import vec_env as rl_vec_env

    assert training.make_policy_env is envs.make_policy_env and training.env_factory is envs.env_factory
    assert training.HoldAction is hold.HoldAction and training.evaluate_policy is evaluation.evaluate_policy
    assert training.PAPER_PPO is presets.PAPER_PPO and training.rollout_n_steps is presets.rollout_n_steps
    assert training.prepare_run_dir is runs.prepare_run_dir and training.write_json is runs.write_json
    assert not hasattr(training, "method_label")  # runs are named by --exp-name and grouped by config, not by a parsed label
    assert obs_norm.RunningObsNorm is rl_obs_norm.RunningObsNorm
    assert ppo_diagnostics.UpdateDiagnostics is rl_ppo_diagnostics.UpdateDiagnostics
    assert demo_ppo.PPOWithDemos is ppo_with_demos.PPOWithDemos
    assert vec_env.BatchedVecEnv is rl_vec_env.BatchedVecEnv and vec_env.BatchedHoldAction is hold.BatchedHoldAction
    assert keypoints_provider.GroundTruthKeypoints is provider.GroundTruthKeypoints


def test_a_pickled_reference_to_the_old_obs_norm_path_resolves():
    """Checkpoints saved before the move name ``tac_maniskill.obs_norm.RunningObsNorm`` in their
    pickled policy_kwargs (a run's latest.zip that --resume loads)."""
    from tac_maniskill.rl.obs_norm import RunningObsNorm

    assert pickle.loads(b"ctac_maniskill.obs_norm\nRunningObsNorm\n.") is RunningObsNorm


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_policies_load(path):
    from stable_baselines3 import PPO

    from tac_maniskill.rl.checkpoints import checkpoint_metadata

    model = PPO.load(path, device="cpu")
    meta = checkpoint_metadata(path)
    from tac_maniskill.rl.envs import METHODS

    assert meta["method"] in METHODS
    assert path.name.startswith(f"{meta['env_id']}_{meta['method']}")
    assert model.observation_space.shape[0] > 0
