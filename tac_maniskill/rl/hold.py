"""Each action held for ``hold_steps`` control steps, rewards summed: one env, or a batch of them
(:mod:`tac_maniskill.hold`, the loop TACWrapper uses too)."""

from tac_maniskill.hold import BatchedHoldAction, HoldAction, hold

__all__ = ["HoldAction", "BatchedHoldAction", "hold"]
