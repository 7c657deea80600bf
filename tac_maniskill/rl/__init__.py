"""Training and evaluating task policies with stable-baselines3.

- :mod:`~tac_maniskill.rl.envs`: the env a policy sees, per method (SB3 env, vector-env thunk,
  batched GPU env);
- :mod:`~tac_maniskill.rl.hold`: actions held for several control steps;
- :mod:`~tac_maniskill.rl.vec_env`: a batched ManiSkill env as an SB3 VecEnv;
- :mod:`~tac_maniskill.rl.evaluation`: held-out evaluation;
- :mod:`~tac_maniskill.rl.presets`: the paper's PPO settings (Table III) and update sizes;
- :mod:`~tac_maniskill.rl.runs`: run folders (``<run dir>/<env id>/<exp name>/seed<k>``) and their JSON files;
- :mod:`~tac_maniskill.rl.checkpoints`: the run metadata recorded with a checkpoint;
- :mod:`~tac_maniskill.rl.obs_norm`: observation normalisation inside the policy;
- :mod:`~tac_maniskill.rl.ppo_diagnostics`: gradient diagnostics of a PPO update;
- :mod:`~tac_maniskill.rl.ppo_with_demos`: PPO that keeps a behaviour-cloning term on demonstrations.

The package imports none of them itself (import what you use).
"""
