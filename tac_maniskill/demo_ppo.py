"""Deprecated location of :mod:`tac_maniskill.rl.ppo_with_demos`, kept for one release."""

from tac_maniskill.rl.ppo_with_demos import (  # noqa: F401
    PPOWithDemos,
    check_demo_schedule,
    demo_losses,
    demo_weight,
    load_demonstrations,
)
