"""The robot base (root) frame: where the controllers work, and how world-frame data gets there.

ManiSkill reports poses in the world frame; the controllers, their targets and the
``pd_ee_delta_pose`` actions (``controllers.action``) are in the frame of
``agent.robot.root``. :class:`RobotFrame` is the one conversion between the two, used for the
keypoints, object axes and object pose (``tac_maniskill.targets``), the TCP state the
controllers read every control step, and :func:`tcp_pose_in_base` (the scripted solvers).
"""

from __future__ import annotations

import torch

from tac_maniskill.controllers.math import quaternion_to_matrix
from tac_maniskill.controllers.plan import EEState

__all__ = ["RobotFrame", "tcp_pose_in_base"]


class RobotFrame:
    """Conversions between the world frame and the robot base frame of ``agent``.

    The root pose is read when built and on :meth:`update` (the wrapper calls it at reset; the
    base is fixed during an episode). A reset that reconfigures the scene builds a new agent, so
    the one who owns the frame passes the env's current agent to :meth:`update` at every reset:
    an old agent's poses are those of a scene that no longer steps. With an identity root
    rotation, the usual case (the TAC tasks' base is world-aligned), the conversions are
    translations only.

    Args:
        agent: a ManiSkill agent (``env.unwrapped.agent``): ``robot.root.pose`` and ``tcp.pose``.
    """

    def __init__(self, agent):
        self.agent = agent
        self.update()

    def update(self, agent=None) -> None:
        """Read the root pose again (of ``agent`` from now on, when given)."""
        if agent is not None:
            self.agent = agent
        root = self.agent.robot.root.pose
        self.p = root.p  # (B, 3) base origin in the world, m
        self.R = quaternion_to_matrix(root.q)  # (B, 3, 3), base -> world
        eye = torch.eye(3, dtype=self.R.dtype, device=self.R.device)
        self.identity = bool(torch.allclose(self.R, eye.expand_as(self.R), atol=1e-6))

    def points(self, x: torch.Tensor) -> torch.Tensor:
        """World points (B, 3) or (B, K, 3), m -> base frame, m."""
        if x.dim() == 2:
            d = x - self.p
            return d if self.identity else (d.unsqueeze(1) @ self.R).squeeze(1)
        d = x - self.p.unsqueeze(1)
        return d if self.identity else d @ self.R

    def vectors(self, v: torch.Tensor) -> torch.Tensor:
        """World vectors (B, 3) (directions, forces in N) -> base frame."""
        return v if self.identity else (v.unsqueeze(1) @ self.R).squeeze(1)

    def matrices(self, m: torch.Tensor) -> torch.Tensor:
        """World-frame rotations / axes as columns (B, 3, 3) -> base frame."""
        return m if self.identity else self.R.transpose(1, 2) @ m

    def tcp_pose(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The TCP position (B, 3), m, and rotation (B, 3, 3, TCP frame -> base frame)."""
        pose = self.agent.tcp.pose
        return self.points(pose.p), self.matrices(quaternion_to_matrix(pose.q))

    def ee_state(self, env, rotation: bool = False, force: bool = False) -> EEState:
        """What the controllers read every control step, base frame: the TCP position, and its
        rotation and the force the EE exerts (N, minus ``env.ee_contact_force()``) when asked."""
        raw = self.agent.tcp.pose.raw_pose
        state = EEState(self.points(raw[:, :3]))
        if rotation:
            state.rotation = self.matrices(quaternion_to_matrix(raw[:, 3:]))
        if force:
            state.force = -self.vectors(env.ee_contact_force())
        return state


def tcp_pose_in_base(agent) -> tuple[torch.Tensor, torch.Tensor]:
    """The TCP position (B, 3, metres) and rotation matrix (B, 3, 3) in the robot base frame.

    ``agent`` is a ManiSkill agent (``env.unwrapped.agent``); its ``tcp.pose`` is in the
    world frame, the controllers work in the frame of ``agent.robot.root``
    (:meth:`RobotFrame.tcp_pose`).
    """
    return RobotFrame(agent).tcp_pose()
