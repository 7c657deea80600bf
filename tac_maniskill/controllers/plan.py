"""What the controllers read (:class:`EEState`, :class:`Targets`) and their composition.

A :class:`ControllerPlan` holds the controllers a policy chose for one policy step, per env
and priority level. Built once per policy step, it groups them by law (one
``controllers.laws`` object per law and level, so a batch of envs with different choices costs
one vectorised evaluation per law and level) and then, every control step, composes their
outputs: translations by :func:`~tac_maniskill.controllers.math.null_space_compose` over the
levels that produce a translation, rotations over the levels that produce a rotation (a level
that produces neither motion constrains nothing, so leaving it out of a chain is exact). The
gripper is not a motion: :meth:`ControllerPlan.gripper_command` returns the gripper target the
plan sets.

Frames and units: robot base frame, metres, newtons, radians (axis-angle vectors). The object
axes are columns everywhere (as ``env.object_axes()`` returns them): :func:`candidate_axes`
builds the (B, 3, 6) table of world and object axes the controllers' axes index.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
import torch

from tac_maniskill.controllers.laws import GRIPPER, ROTATION, Law, law_for
from tac_maniskill.controllers.math import null_space_compose
from tac_maniskill.controllers.specs import ControllerSpec

__all__ = ["EEState", "Targets", "ControllerPlan", "candidate_axes"]


@dataclass
class EEState:
    """End-effector (TCP) state in the robot base frame.

    Attributes:
        position: (B, 3) TCP position, m.
        rotation: (B, 3, 3) TCP rotation (TCP frame to base frame), or None if no active
            controller needs it.
        force: (B, 3) force the EE exerts on the environment, N, or None if not needed.
    """

    position: torch.Tensor
    rotation: Optional[torch.Tensor] = None
    force: Optional[torch.Tensor] = None


def candidate_axes(object_axes: torch.Tensor) -> torch.Tensor:
    """The (B, 3, 6) candidate-axes table: columns world x, y, z, then the object axes.

    Args:
        object_axes: (B, 3, 3) object axes as columns (x_obj, y_obj, z_obj), unit, in the frame
            the table is wanted in (the robot base frame for the controllers). The world axes
            ``x_w, y_w, z_w`` are that frame's own axes (identity columns): the TAC tasks' base
            is world-aligned.

    Returns:
        (B, 3, 6) with ``object_axes``' dtype and device; column ``Axis.slot`` is that axis.
    """
    eye = torch.eye(3, dtype=object_axes.dtype, device=object_axes.device).expand(object_axes.shape[0], 3, 3)
    return torch.cat([eye, object_axes], dim=2)


@dataclass
class Targets:
    """What the controller targets are read from, in the robot base frame.

    Attributes:
        keypoints: (B, K, 3) keypoints, m.
        axes: (B, 3, 6) candidate axes as columns: world x, y, z, then object x, y, z (unit;
            :func:`candidate_axes`).
        origin: (B, 3) origin of the object frame (the frame of the object axes), m, or None
            when the env has no object pose; the centre of keypoint-free curl attractors.
    """

    keypoints: torch.Tensor
    axes: torch.Tensor
    origin: Optional[torch.Tensor] = None

    @property
    def object_axes(self) -> torch.Tensor:
        """(B, 3, 3) the object axes as columns (a view of :attr:`axes`), base frame."""
        return self.axes[:, :, 3:]


class ControllerPlan:
    """The controllers chosen for one policy step, ready to be evaluated every control step.

    Built once per policy step from the action indices; :meth:`evaluate` then costs one
    vectorised law evaluation per (level, law) present and one composition.

    Args:
        controllers: the set's controllers (index ``len(controllers)`` = empty level).
        indices: (B, L) integer array of controller indices per env and priority level
            (level 0 = highest priority).
        device: torch device of the env's tensors.
    """

    def __init__(self, controllers: Sequence[ControllerSpec], indices: np.ndarray, device):
        self.indices = indices
        batch, levels = indices.shape
        n = len(controllers)
        self.batch = batch
        self.device = device
        self.trans_levels: list[list[Law]] = []
        self.rot_levels: list[list[Law]] = []
        gripper: dict[int, float] = {}  # env -> target of its highest-priority gripper controller
        self.needs_rotation = self.needs_force = self.needs_targets = False
        for level in range(levels):
            column = indices[:, level]
            trans, rot = [], []
            by_law: dict[type[Law], list[int]] = {}
            for b, c in enumerate(column.tolist()):
                if c < n:
                    by_law.setdefault(law_for(controllers[c]), []).append(b)
            for law, envs in by_law.items():
                specs = [controllers[c] for c in column[envs].tolist()]
                rows = slice(None) if len(envs) == batch and len({id(s) for s in specs}) == 1 else torch.as_tensor(envs, device=device)
                group = law(rows, specs, device)
                if law.output == GRIPPER:
                    for b, value in zip(envs, group.values):
                        gripper.setdefault(b, value)
                    continue
                (rot if law.output == ROTATION else trans).append(group)
                self.needs_rotation |= law.output == ROTATION
                self.needs_force |= law.needs_force
                self.needs_targets = True
            if trans:
                self.trans_levels.append(trans)
            if rot:
                self.rot_levels.append(rot)
        self._grip_rows = torch.as_tensor(list(gripper), dtype=torch.long, device=device) if gripper else None
        self._grip_vals = torch.as_tensor(list(gripper.values()), dtype=torch.float32, device=device) if gripper else None
        self._zeros = None

    def _level_output(self, groups: list[Law], state: EEState, targets: Targets):
        if len(groups) == 1 and isinstance(groups[0].rows, slice):
            return groups[0].evaluate(state, targets)
        out = torch.zeros(self.batch, 3, dtype=state.position.dtype, device=state.position.device)
        axes = torch.zeros_like(out)
        for g in groups:
            d, a = g.evaluate(state, targets)
            out[g.rows] = d
            axes[g.rows] = a
        return out, axes

    def gripper_command(self, previous: torch.Tensor) -> torch.Tensor:
        """The (B, 1) gripper target after this plan: the target of each env's highest-priority
        gripper controller, else ``previous`` (the target persists). ``previous`` is not
        modified; without gripper controllers it is returned as it is."""
        if self._grip_rows is None:
            return previous
        command = previous.clone()
        command[self._grip_rows, 0] = self._grip_vals
        return command

    def evaluate(self, state: EEState, targets: Targets) -> tuple[torch.Tensor, torch.Tensor]:
        """Composed ``(δx, δR)``: (B, 3) translation (m) and (B, 3) axis-angle rotation (rad),
        base frame."""
        if self._zeros is None or self._zeros.device != state.position.device:
            self._zeros = torch.zeros(self.batch, 3, dtype=state.position.dtype, device=state.position.device)
        zeros = self._zeros
        trans = [self._level_output(g, state, targets) for g in self.trans_levels]
        rots = [self._level_output(g, state, targets)[0] for g in self.rot_levels]
        if not trans:
            dx = zeros
        elif len(trans) == 1:
            dx = trans[0][0]
        else:
            d = torch.stack([t[0] for t in trans], dim=1)
            a = torch.stack([t[1] for t in trans], dim=1)
            dx, _ = null_space_compose(d, a, zeros.unsqueeze(1))
        if not rots:
            dR = zeros
        elif len(rots) == 1:
            dR = rots[0]
        else:
            _, dR = null_space_compose(zeros.unsqueeze(1), zeros.unsqueeze(1), torch.stack(rots, dim=1))
        return dx, dR
