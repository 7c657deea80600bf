"""A ground-truth keypoint moved, once per episode, to a random point of the door's lever.

A policy that learned its controllers with one exact semantic point (``handle_top``) depends on
that point: given a point elsewhere on the lever — where a learned or inferred keypoint lands —
it fails. :class:`JitteredHandleKeypoint` trains it to cope: at every reset it draws an offset
in the handle frame and keeps it for the episode, so the target is a fixed point of the handle
that turns with it (tracked every control step like the ground truth). The offset spans the
outer part of the graspable lever and its robot-facing upper quarter, in fractions of the
handle's own sizes, so one range fits every handle family:

* along the lever (handle y): from ``along[0]`` to ``along[1]`` × the handle's length (the
  ``handle_root`` → ``handle_end`` distance), measured from the keypoint;
* down (handle −z): up to ``down`` × the keypoint's height above ``handle_middle`` (half the
  lever's section at the tip of a bar);
* toward the robot (handle −x): up to ``toward_robot`` × that same half section.

Name it as ``jittered:handle_top`` wherever a keypoint provider is named.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

__all__ = ["JitteredHandleKeypoint", "JITTER_PREFIX"]

JITTER_PREFIX = "jittered:"


class JitteredHandleKeypoint:
    """Provider ``(env, obs) -> (num_envs, 1, 3)``: the door's semantic point ``name`` plus a
    per-episode offset in the handle frame (module docstring). Ranges are fractions. An episode's
    draw is seeded by ``seed`` and the episode's own seed (ManiSkill's ``_episode_seed``), so a
    reset with the same seed gives the same offset, in any env and process."""

    refresh = "control_step"

    def __init__(self, name: str = "handle_top", along: tuple[float, float] = (-0.15, 0.15), down: float = 0.5,
                 toward_robot: float = 0.5, seed: int | None = 0):
        lo, hi = along
        if not -1.0 <= lo <= hi <= 1.0:
            raise ValueError(f"along={along!r}: need -1 <= low <= high <= 1 (fractions of the handle length)")
        for field, value in (("down", down), ("toward_robot", toward_robot)):
            if not 0.0 <= value <= 2.0:
                raise ValueError(f"{field}={value!r}: allowed 0..2 (fractions of the half section)")
        self.name, self.along, self.down, self.toward_robot = name, (float(lo), float(hi)), float(down), float(toward_robot)
        self.seed = int(seed or 0)
        self.fractions: torch.Tensor | None = None  #: (num_envs, 3) the episode's draws in [0, 1)

    def _index(self, env: Any, name: str) -> int:
        names = list(env.keypoint_names)
        if name not in names:
            raise ValueError(f"unknown keypoint name {name!r}; this env has {names}")
        return names.index(name)

    def offsets_local(self, env: Any) -> torch.Tensor:
        """(num_envs, 3) the offsets in the handle frame (m) the current draws give."""
        kp = env.semantic_keypoints()
        R = env.object_axes()  # columns: handle x, y, z in the world
        local = lambda k: torch.einsum("bij,bi->bj", R, kp[:, k])  # noqa: E731  (world point → handle-frame coordinates, up to the origin)
        top, mid = local(self._index(env, self.name)), local(self._index(env, "handle_middle"))
        length = (local(self._index(env, "handle_end")) - local(self._index(env, "handle_root")))[:, 1].abs()
        half_section = (top - mid)[:, 2].abs()
        u, v, w = self.fractions.to(kp.device).unbind(-1)
        lo, hi = self.along
        return torch.stack([-w * self.toward_robot * half_section, (lo + (hi - lo) * u) * length, -v * self.down * half_section], dim=-1)

    def __call__(self, env: Any, obs: Any = None) -> torch.Tensor:
        n = env.num_envs
        fresh = torch.as_tensor(env.elapsed_steps).reshape(-1).to("cpu") == 0
        if self.fractions is None or self.fractions.shape[0] != n:
            self.fractions, fresh = torch.zeros(n, 3), torch.ones(n, dtype=torch.bool)
        if fresh.any():
            seeds = np.asarray(env._episode_seed).reshape(-1)
            for i in torch.nonzero(fresh).reshape(-1).tolist():
                rng = np.random.default_rng([self.seed, int(seeds[i % len(seeds)])])
                self.fractions[i] = torch.as_tensor(rng.random(3), dtype=torch.float32)
        point = env.semantic_keypoints()[:, self._index(env, self.name)]
        R = env.object_axes()
        return (point + torch.einsum("bij,bj->bi", R, self.offsets_local(env)))[:, None]

    def object_axes(self, env: Any, obs: Any = None) -> torch.Tensor:
        return env.object_axes()

    def names(self, env: Any) -> list[str]:
        return [f"{JITTER_PREFIX}{self.name}"]

    def __repr__(self) -> str:
        return f"JitteredHandleKeypoint({self.name!r}, along={self.along}, down={self.down}, toward_robot={self.toward_robot})"
