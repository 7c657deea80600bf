"""Conversion of EE displacement targets into ManiSkill 3.0.1 ``pd_ee_delta_pose`` actions.

The Panda's ``pd_ee_delta_pose`` action is ``Box(−1, 1, (7,))`` = ``[dx, dy, dz, rx, ry, rz,
gripper]`` with frame ``root_translation:root_aligned_body_rotation``. Measured in
simulation (PushCube-v1, CPU, from the reset pose; see ``tests/test_ee_action_direction.py``):

* Translation: ±1 = ±0.1 m along the base axes, relative to the *current* TCP position.
  The arm reaches ~0.4 of the commanded offset per 20 Hz control step (action 0.5 on x:
  0.020–0.022 m per step). A full 0.1 m command moved 0.041 and 0.047 m, then the CPU IK
  (pinocchio) failed and the arm held still, hence the per-step cap.
* Rotation: the action is a set of intrinsic XYZ Euler angles of a rotation *pre-multiplied*
  onto the TCP orientation (``q_target = q_delta · q_tcp``): its axes are the base frame's,
  and the pivot is the TCP origin (the TCP moved < 0.3 mm while turning). Action +1 on rz
  turned the TCP by −0.039 rad about base z per step (rx: −0.040 about x, ry: −0.040 about
  y), i.e. the rotation sign is inverted, see :data:`MANISKILL_ROTATION_SIGN`. With that
  constant, ``ee_delta_to_action`` with ``δR = (0, 0, 0.05)`` for 10 steps turned the TCP
  by +0.196 rad about base z (−0.196 with the sign set to +1); ``δR = 0.05·(1, −1, 1)/√3``
  gave a base-frame rotation at cos 0.9997 to the commanded axis (a body-frame reading
  would be at cos −1/3, as the reset TCP frame is ≈ diag(1, −1, −1) in the base frame).
* Gripper: absolute target, −1 closed, +1 open.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Union

import torch

from tac_maniskill.controllers.math import matrix_to_euler_angles, rotvec_to_matrix

__all__ = [
    "MANISKILL_ROTATION_SIGN",
    "GRIPPER_OPEN",
    "GRIPPER_CLOSED",
    "EEActionConfig",
    "ee_delta_to_action",
]

MANISKILL_ROTATION_SIGN = -1.0
"""Sign of the rotation ManiSkill 3.0.1 applies per unit rotation action.

``PDEEPoseController._clip_and_scale_action`` scales the rotation part by ``rot_lower``
(−0.1 for the Panda) instead of ``rot_upper``, so action +1 turns by −0.1 rad (upstream issue
1469). Set to +1.0 once running a ManiSkill release that scales by ``rot_upper``.
"""

GRIPPER_OPEN = 1.0
GRIPPER_CLOSED = -1.0


@dataclass(frozen=True)
class EEActionConfig:
    """Gains and limits mapping ``(δx, δR)`` to a normalised ``pd_ee_delta_pose`` action.

    Attributes:
        translation_gain: multiplies ``δx`` (dimensionless).
        rotation_gain: multiplies ``δR`` (dimensionless).
        max_translation: cap on the commanded translation norm, metres per control step
            (the CPU IK fails on ≳ 7 cm commands).
        max_rotation: cap on the commanded rotation angle, radians per control step.
        translation_scale: metres per unit action (the controller's ``pos_upper``).
        rotation_scale: radians per unit action (the controller's ``rot_upper``).
        rotation_sign: sign of the rotation the controller applies per unit action.
    """

    translation_gain: float = 1.0
    rotation_gain: float = 1.0
    max_translation: float = 0.05
    max_rotation: float = 0.1
    translation_scale: float = 0.1
    rotation_scale: float = 0.1
    rotation_sign: float = MANISKILL_ROTATION_SIGN


def _cap_norm(v: torch.Tensor, max_norm: float) -> torch.Tensor:
    """Scale rows of ``v`` down (never up) so that their norm is at most ``max_norm``."""
    norm = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    return v * (max_norm / norm.clamp_min(max_norm))


def _fit_unit_box(v: torch.Tensor) -> torch.Tensor:
    """Scale rows of ``v`` down so that every component lies in [−1, 1], keeping direction."""
    return v / v.abs().amax(dim=-1, keepdim=True).clamp_min(1.0)


def _gripper_column(gripper: Union[float, torch.Tensor], batch: int) -> torch.Tensor:
    g = torch.as_tensor(gripper, dtype=torch.float32)
    g = g.expand(batch, 1) if g.dim() == 0 else g.reshape(batch, 1)
    return g.clamp(GRIPPER_CLOSED, GRIPPER_OPEN)


def ee_delta_to_action(
    delta_x: torch.Tensor,
    delta_R: Optional[torch.Tensor],
    gripper: Union[float, torch.Tensor] = GRIPPER_OPEN,
    gains: EEActionConfig = EEActionConfig(),
) -> torch.Tensor:
    """Normalised ``pd_ee_delta_pose`` action for an EE displacement target.

    The translation ``gain·δx`` is capped as a vector (direction kept) to
    ``max_translation``; the rotation ``gain·δR`` is capped in angle to ``max_rotation``,
    converted exactly to the controller's intrinsic XYZ Euler angles and divided by
    ``rotation_sign·rotation_scale``. The translation part is then scaled (not clipped per
    component) into the unit box and the rotation part to norm ≤ 1, so the output always
    lies in [−1, 1] and directions are kept.

    Args:
        delta_x: (B, 3) translation target, metres, base frame.
        delta_R: (B, 3) axis-angle rotation target, radians, base frame, about the TCP;
            None: no rotation (the same as zeros, without the conversion's cost).
        gripper: absolute gripper target in [−1, 1] (−1 closed, +1 open); float, (B,) or
            (B, 1).
        gains: gains and limits.

    Returns:
        (B, 7) float32 action ``[dx, dy, dz, rx, ry, rz, gripper]`` in [−1, 1], on
        ``delta_x``'s device.
    """
    translation = _cap_norm(gains.translation_gain * delta_x, gains.max_translation)
    pos_action = _fit_unit_box(translation / gains.translation_scale)
    if delta_R is None:
        rot_action = torch.zeros_like(pos_action)
    else:
        rotvec = _cap_norm(gains.rotation_gain * delta_R, gains.max_rotation)
        euler = matrix_to_euler_angles(rotvec_to_matrix(rotvec), "XYZ")
        # ManiSkill rescales a rotation action of norm > 1 to norm 1; doing it here keeps the
        # action in the box and makes the result independent of that rule.
        rot_action = _cap_norm(euler / (gains.rotation_sign * gains.rotation_scale), 1.0)
    grip = _gripper_column(gripper, delta_x.shape[0]).to(delta_x.device)
    return torch.cat([pos_action.float(), rot_action.float(), grip], dim=-1)


def __getattr__(name):
    # deprecated location (one release): the robot-frame helpers are in controllers.frames
    if name == "tcp_pose_in_base":
        from tac_maniskill.controllers.frames import tcp_pose_in_base

        return tcp_pose_in_base
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
