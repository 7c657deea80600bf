"""The policy's discrete action over a controller set: its spaces, its parsing, and its plans.

With one priority level the action space is ``Discrete(N)``, N the set size. With L levels it
is ``MultiDiscrete([N, N+1, …, N+1])``: level 0 (highest priority) picks one of the N
controllers, each lower level one of them or N = "none" (the top level has no "none", so that
every element of the space is a valid action). With several parallel envs the spaces are
batched (``(num_envs,)`` or ``(num_envs, L)``). :class:`ControllerChoice` turns an action into
the (num_envs, L) index array and the cached :class:`~tac_maniskill.controllers.plan.ControllerPlan`
of those indices.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from tac_maniskill.controllers.plan import ControllerPlan
from tac_maniskill.controllers.specs import NONE_NAME, ControllerSet

__all__ = ["ControllerChoice", "PLAN_CACHE_SIZE"]

PLAN_CACHE_SIZE = 512
"""Plans kept for reuse (least recently used out): a policy's choices repeat."""


class ControllerChoice:
    """Actions of ``num_envs`` envs choosing ``priority_levels`` controllers of ``controllers``.

    Attributes:
        single_action_space: one env's action space (module docstring).
        action_space: the batched one (``single_action_space`` when ``num_envs`` is 1).
    """

    def __init__(self, controllers: ControllerSet, num_envs: int, priority_levels: int, device):
        self.controllers = controllers
        self.num_envs = num_envs
        self.priority_levels = priority_levels
        self.device = device
        n = len(controllers)
        self._names = controllers.names + [NONE_NAME]
        if priority_levels == 1:
            self.single_action_space = spaces.Discrete(n)
        else:
            self.single_action_space = spaces.MultiDiscrete([n] + [n + 1] * (priority_levels - 1))
        if num_envs == 1:
            self.action_space = self.single_action_space
        else:  # gymnasium's batch_space turns a MultiDiscrete into an integer Box
            if priority_levels == 1:
                self.action_space = spaces.MultiDiscrete([n] * num_envs)
            else:
                self.action_space = spaces.MultiDiscrete(np.tile(self.single_action_space.nvec, (num_envs, 1)))
        self._plans: OrderedDict[bytes, ControllerPlan] = OrderedDict()
        self._single_actions = [np.full((1, 1), c, dtype=np.int64) for c in range(n)]

    def parse(self, action: Any) -> np.ndarray:
        """The action as a (num_envs, L) int64 array of controller indices, validated: Python
        ints, numpy or torch integer arrays; anything else, a wrong shape, NaN or an index out
        of range raises ``ValueError`` saying what is allowed."""
        b, L, n = self.num_envs, self.priority_levels, len(self.controllers)
        if isinstance(action, (bool, np.bool_)):
            raise ValueError(f"action {action!r} is a bool; expected integer controller indices")
        if b == 1 and L == 1 and isinstance(action, (int, np.integer)):  # the common single-env case
            if not 0 <= action < n:
                raise ValueError(f"action index {action} at the top priority level is out of range: allowed 0..{n - 1} ({n} controllers)")
            return self._single_actions[int(action)]
        if isinstance(action, torch.Tensor):
            arr = action.detach().cpu().numpy()
        elif isinstance(action, (int, float, np.integer, np.floating, np.ndarray, list, tuple)):
            arr = np.asarray(action)
        else:
            raise ValueError(f"action {action!r} of type {type(action).__name__}: expected an int, or a numpy / torch integer array")
        if arr.dtype.kind == "f" and np.isnan(arr).any():
            raise ValueError(f"action {action!r} contains NaN; expected integer controller indices")
        if arr.dtype.kind not in "iu":
            raise ValueError(f"action {action!r} has dtype {arr.dtype}; expected integer controller indices (int32/int64)")
        if L == 1:
            allowed = [(b,), (b, 1)] + ([()] if b == 1 else [])
        else:
            allowed = [(b, L)] + ([(L,)] if b == 1 else [])
        if arr.shape not in allowed:
            raise ValueError(f"action {action!r} has shape {arr.shape}; allowed shapes {allowed} (num_envs={b}, priority_levels={L})")
        arr = arr.astype(np.int64).reshape(b, L)
        top, rest = arr[:, 0], arr[:, 1:]
        if (top < 0).any() or (top >= n).any():
            bad = top[(top < 0) | (top >= n)][0]
            raise ValueError(f"action index {bad} at the top priority level is out of range: allowed 0..{n - 1} ({n} controllers)")
        if rest.size and ((rest < 0).any() or (rest > n).any()):
            bad = rest[(rest < 0) | (rest > n)][0]
            raise ValueError(f"action index {bad} at a lower priority level is out of range: allowed 0..{n} ({n} = none)")
        return arr

    def plan(self, idx: np.ndarray) -> ControllerPlan:
        """The plan of a (num_envs, L) index array (cached)."""
        key = idx.tobytes()
        plan = self._plans.get(key)
        if plan is None:
            plan = ControllerPlan(self.controllers.controllers, idx, self.device)
            self._plans[key] = plan
            if len(self._plans) > PLAN_CACHE_SIZE:
                self._plans.popitem(last=False)
        else:
            self._plans.move_to_end(key)
        return plan

    def names(self, idx: np.ndarray) -> list[tuple[str, ...]]:
        """Names of the controllers in a (num_envs, L) index array, per env ("none" for an empty level)."""
        return [tuple(self._names[c] for c in row) for row in idx.tolist()]
