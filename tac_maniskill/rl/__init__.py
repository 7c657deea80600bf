"""Training and evaluating task policies with stable-baselines3.

- :mod:`~tac_maniskill.rl.presets`: the paper's PPO settings (Table III) and update sizes;
"""
