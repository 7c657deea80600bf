"""Where the controllers' targets come from: :class:`TargetSource`.

One object per wrapped task holds the keypoint provider (``keypoints.provider``), the schedule
on which it is read, the tracking of reset-time targets on the moving object, and the robot
base frame (``controllers.frames.RobotFrame``) everything is expressed in. It produces the
:class:`~tac_maniskill.controllers.plan.Targets` the controllers read: keypoints (B, K, 3), m,
and the candidate axes (B, 3, 6), columns world x, y, z then object x, y, z, all in the robot
base frame. It needs no env step: it reads the task through the provider and, for tracking,
``object_pose_matrix()``, so it can be driven by hand (see ``tests/test_targets.py``).

**Schedules.** ``keypoint_refresh`` ("reset" | "policy_step" | "control_step") says when the
provider is read again: at reset always, then after every policy step or every control step.
``track_refresh`` (None or a schedule) says when the targets read at reset follow the object's
pose instead: with a provider read less often than the task needs (one camera image at reset:
the descriptors), the reset keypoints and axes are attached to the object's frame
(``env.object_pose_matrix()``, the link the object axes are of) and moved with it; the object's
*pose* comes from the simulator state, as the candidate object axes do in the paper, *where* on
the object the keypoints are comes from the provider. :meth:`TargetSource.for_controllers`
picks both defaults from the controller set and the provider (``TACWrapper``'s docstring).
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import torch

from tac_maniskill.controllers.frames import RobotFrame
from tac_maniskill.controllers.plan import Targets, candidate_axes
from tac_maniskill.controllers.specs import ControllerSet
from tac_maniskill.keypoints.provider import (
    REFRESH_MODES,
    GroundTruthKeypoints,
    coarsest_refresh,
    provider_object_axes,
    provider_refresh,
)

__all__ = ["TargetSource", "check_keypoints"]


def check_keypoints(kp: Any, provider: Callable, num_envs: int) -> torch.Tensor:
    """``kp``, what ``provider`` returned, if it is a torch tensor (num_envs, K >= 1, 3); else a
    ValueError saying what was expected."""
    if not isinstance(kp, torch.Tensor) or kp.dim() != 3 or kp.shape[0] != num_envs or kp.shape[2] != 3 or kp.shape[1] < 1:
        shape = tuple(kp.shape) if hasattr(kp, "shape") else type(kp).__name__
        raise ValueError(f"keypoint provider {provider!r} returned {shape}; expected a torch tensor (num_envs={num_envs}, K, 3)")
    return kp


class TargetSource:
    """The controllers' targets for one task env (module docstring).

    Args:
        env: the unwrapped task: what the provider reads, ``num_envs``, ``agent`` (the robot
            base frame) and, for tracking or ``needs_origin``, ``object_pose_matrix()``
            ((B, 4, 4) object pose in the world).
        provider: a keypoint provider callable ``(env, obs) -> (num_envs, K, 3)``, world frame, m.
        keypoint_refresh: when the provider is read again after reset.
        track_refresh: when the reset-time targets follow the object's pose (None: never).
        needs_origin: also read the object frame's origin (``Targets.origin``: the centre of
            keypoint-free curl attractors).
    """

    def __init__(self, env, provider: Callable, keypoint_refresh: str = "reset", track_refresh: Optional[str] = None,
                 needs_origin: bool = False):
        for name, mode in (("keypoint_refresh", keypoint_refresh), ("track_refresh", track_refresh)):
            if mode is not None and mode not in REFRESH_MODES:
                raise ValueError(f"{name}={mode!r}: allowed one of {list(REFRESH_MODES)}")
        self.env = env
        self.provider = provider
        self.num_envs = env.num_envs
        self.keypoint_refresh = keypoint_refresh
        #: schedule on which reset-time keypoints and axes follow the object's pose (None: off)
        self.track_refresh = None if track_refresh == "reset" else track_refresh
        self.needs_origin = needs_origin
        self.frame = RobotFrame(env.agent)
        self._attached: Optional[tuple[torch.Tensor, torch.Tensor]] = None  # (keypoints, axes) in the object frame
        self._targets: Optional[Targets] = None

    @classmethod
    def for_controllers(cls, env, keypoints: Any, provider: Callable, controllers: ControllerSet, num_keypoints: int,
                        keypoint_refresh: Optional[str] = None, track_object: Optional[bool] = None) -> "TargetSource":
        """The source a controller set needs, with ``TACWrapper``'s defaults and checks.

        Args:
            env: the unwrapped task.
            keypoints: the provider as the user gave it (a name or a callable).
            provider: ``keypoints`` resolved (``keypoints.provider.resolve_provider``).
            controllers: the controller set; its ``refresh`` is the task's schedule.
            num_keypoints: K, how many keypoints ``provider`` returns.
            keypoint_refresh: None (the coarser of the task's and the provider's schedule) or a
                schedule.
            track_object: follow the object (None: whenever the provider is read less often than
                the task's schedule and the env has ``object_pose_matrix()``).
        """
        if controllers.ground_truth_targets:
            if not (isinstance(keypoints, str) and keypoints == "ground_truth" or isinstance(keypoints, GroundTruthKeypoints)):
                raise ValueError(
                    f"the {controllers.name} set targets the ground-truth semantic points; "
                    "pass keypoints='ground_truth', or controllers='keypoints' to use this provider's keypoints"
                )
            provider = GroundTruthKeypoints()
        if num_keypoints < controllers.num_keypoints:
            raise ValueError(f"the keypoint provider returns {num_keypoints} keypoints; the {controllers.name} set needs {controllers.num_keypoints}")
        refresh = keypoint_refresh or coarsest_refresh(controllers.refresh, provider_refresh(provider))
        finer = REFRESH_MODES.index(controllers.refresh) > REFRESH_MODES.index(refresh)
        can_track = callable(getattr(env, "object_pose_matrix", None))
        if track_object and not can_track:
            raise ValueError(f"track_object=True needs env.object_pose_matrix(); {type(env).__name__} has none")
        track = controllers.refresh if (track_object if track_object is not None else (finer and can_track)) else None
        needs_origin = any(c.variant == "curl_origin" for c in controllers)
        if needs_origin and not can_track:
            raise ValueError(f"keypoint-free curl attractors need env.object_pose_matrix(); {type(env).__name__} has none")
        return cls(env, provider, refresh, track, needs_origin)

    # ------------------------------------------------------------------ the schedule
    @property
    def ready(self) -> bool:
        """Whether :meth:`reset` has read the targets."""
        return self._targets is not None

    @property
    def targets(self) -> Targets:
        """The targets now (updated in place on the schedule; do not modify)."""
        if self._targets is None:
            raise RuntimeError("call reset() first")
        return self._targets

    def reset(self, obs: Any, rows: Optional[torch.Tensor] = None) -> Targets:
        """After the env's reset (``rows``: only those envs, after a partial reset): read the
        robot base pose and the provider."""
        self.frame.update(self.env.agent)  # a reconfiguring reset built a new agent
        self._read(obs, rows)
        return self._targets

    def after_control_step(self, obs: Any) -> None:
        """Between two control steps of a hold (``obs``: the latest observation)."""
        if self.keypoint_refresh == "control_step":
            self._read(obs)
        elif self.track_refresh == "control_step":
            self._follow_object()

    def after_policy_step(self, obs: Any) -> None:
        """After the last control step of a hold."""
        if self.keypoint_refresh != "reset":
            self._read(obs)
        elif self.track_refresh is not None:
            self._follow_object()

    # ------------------------------------------------------------------ reading
    def object_pose(self) -> torch.Tensor:
        """The object's pose (B, 4, 4) in the robot base frame (m)."""
        T = self.env.object_pose_matrix()
        out = T.clone()
        out[:, :3, 3] = self.frame.points(T[:, :3, 3])
        out[:, :3, :3] = self.frame.matrices(T[:, :3, :3])
        return out

    def _read(self, obs: Any, rows=None) -> None:
        """Keypoints and object axes from the provider, into the base frame (in place after the
        first call; ``rows``: only those envs)."""
        kp = self.frame.points(check_keypoints(self.provider(self.env, obs), self.provider, self.num_envs))
        axes = self.frame.matrices(provider_object_axes(self.provider, self.env, obs))
        self._store(kp, axes, rows)
        if self.track_refresh is not None:
            T = self.object_pose()
            R, t = T[:, :3, :3], T[:, :3, 3]
            local_kp = (kp.to(torch.float32) - t.unsqueeze(1)) @ R  # R^T (p - t), per keypoint
            local_axes = R.transpose(1, 2) @ axes.to(torch.float32)
            if self._attached is None or rows is None:
                self._attached = (local_kp, local_axes)
            else:
                self._attached[0][rows] = local_kp[rows]
                self._attached[1][rows] = local_axes[rows]

    def _follow_object(self) -> None:
        """Move the reset-time keypoints and axes with the object (module docstring)."""
        T = self.object_pose()
        R, t = T[:, :3, :3], T[:, :3, 3]
        local_kp, local_axes = self._attached
        self._store(local_kp @ R.transpose(1, 2) + t.unsqueeze(1), R @ local_axes)

    def _store(self, kp: torch.Tensor, axes: torch.Tensor, rows=None) -> None:
        """``kp`` (B, K, 3) and object axes ``axes`` (B, 3, 3, columns), base frame, into the targets."""
        origin = self.object_pose()[:, :3, 3].to(torch.float32) if self.needs_origin else None
        if self._targets is None:
            self._targets = Targets(kp.to(torch.float32), candidate_axes(axes.to(torch.float32)), origin)
        elif rows is None:
            self._targets.keypoints.copy_(kp)
            self._targets.object_axes.copy_(axes)
            if origin is not None:
                self._targets.origin.copy_(origin)
        else:
            self._targets.keypoints[rows] = kp[rows].to(torch.float32)
            self._targets.axes[rows, :, 3:] = axes[rows].to(torch.float32)
            if origin is not None:
                self._targets.origin[rows] = origin[rows]
