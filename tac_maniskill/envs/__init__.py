"""The registered tasks (importing this module registers them with ManiSkill and gymnasium)."""

from tac_maniskill.envs.block_tumble import BlockTumbleEnv
from tac_maniskill.envs.button_press import ButtonPressEnv
from tac_maniskill.envs.door_open import DoorOpenEnv

__all__ = ["ButtonPressEnv", "BlockTumbleEnv", "DoorOpenEnv"]
