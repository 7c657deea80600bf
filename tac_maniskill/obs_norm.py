"""Deprecated location of :mod:`tac_maniskill.rl.obs_norm`, kept for one release.

Shipped SB3 policies name ``tac_maniskill.obs_norm.RunningObsNorm`` in their saved
``policy_kwargs``, so this path must keep resolving for ``PPO.load``.
"""

from tac_maniskill.rl.obs_norm import RunningObsNorm, obs_normalizers  # noqa: F401

__all__ = ["RunningObsNorm", "obs_normalizers"]
