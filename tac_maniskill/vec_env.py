"""Deprecated location of :mod:`tac_maniskill.rl.vec_env` (and :class:`~tac_maniskill.rl.hold.BatchedHoldAction`), kept for one release."""

from tac_maniskill.rl.hold import BatchedHoldAction  # noqa: F401
from tac_maniskill.rl.vec_env import BatchedVecEnv  # noqa: F401

__all__ = ["BatchedHoldAction", "BatchedVecEnv"]
