"""Deprecated location of the training and evaluation helpers, kept for one release: they are in
:mod:`tac_maniskill.rl` (``envs``, ``hold``, ``evaluation``, ``presets``, ``runs``)
and the per-task values in :mod:`tac_maniskill.tasks`.
"""

from tac_maniskill.rl.envs import (  # noqa: F401
    DEFAULT_KEYPOINTS,
    EPISODE_POLICY_STEPS,
    HOLD_STEPS,
    KEYPOINT_METHODS,
    METHOD_CONTROLLERS,
    METHODS,
    PRIORITY_LEVELS,
    SIM_BACKENDS,
    TRAIN_RECONFIGURE_EVERY,
    ActionLog,
    check_env_id,
    check_keypoints,
    check_method,
    env_factory,
    make_batched_vec_env,
    make_policy_env,
)
from tac_maniskill.rl.evaluation import EvalEnvs, evaluate_policy, run_policy_episode  # noqa: F401
from tac_maniskill.rl.hold import HoldAction  # noqa: F401
from tac_maniskill.rl.presets import PAPER_PPO, PAPER_ROLLOUT_ENVS, PPOSettings, ppo_update_sizes, rollout_n_steps  # noqa: F401
from tac_maniskill.rl.runs import CorruptRunFile, prepare_run_dir, read_run_state, rebuild_run_state, write_json  # noqa: F401
from tac_maniskill.tasks import ENV_IDS  # noqa: F401
