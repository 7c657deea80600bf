"""The registered tasks (importing this module registers them with ManiSkill and gymnasium)."""

from tac_maniskill.envs.button_press import ButtonPressEnv

__all__ = ["ButtonPressEnv"]
from tac_maniskill.envs.block_tumble import BlockTumbleEnv  # noqa: E402
from tac_maniskill.envs.door_open import DoorOpenEnv  # noqa: E402
