"""Deprecated location of :mod:`tac_maniskill.rl.ppo_diagnostics`, kept for one release."""

from tac_maniskill.rl.ppo_diagnostics import UpdateDiagnostics, update_diagnostics  # noqa: F401

__all__ = ["update_diagnostics", "UpdateDiagnostics"]
