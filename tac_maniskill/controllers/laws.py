"""Controller laws as small classes, and the table that picks one for a controller.

Each :class:`Law` subclass evaluates one law of ``tac_maniskill.controllers.math`` for the
envs of one priority level that chose a controller with that law (a *group*): it gathers the
controllers' parameters once, when the plan is built, and then maps ``(EEState, Targets)`` to
``(δ, axis)`` every control step — (n, 3) each, robot base frame: a translation in metres and
its axis for the translation laws, an axis-angle rotation in radians (twice) for the rotation
law. :data:`LAWS` maps a controller's :attr:`~tac_maniskill.controllers.specs.ControllerSpec.variant`
to its class; :func:`law_for` looks one up. Composition over the levels is
:class:`~tac_maniskill.controllers.plan.ControllerPlan`'s job.

A group's ``rows`` is ``slice(None)`` when every env runs the same controller at that level
(the parameters are then Python scalars), else an (n,) tensor of env indices with (n,)-shaped
parameter tensors ((n, 1) for gains that multiply (n, 3) vectors).
"""

from __future__ import annotations

from typing import Callable, ClassVar

import torch

from tac_maniskill.controllers.math import (
    curl_attractor,
    force_admittance,
    force_attractor,
    position_attractor,
    rotation_alignment,
)
from tac_maniskill.controllers.specs import ControllerSpec

__all__ = [
    "Law",
    "PositionErrorLaw",
    "PositionAxisLaw",
    "CurlLaw",
    "CurlOriginLaw",
    "ForceLaw",
    "ForceAttractorLaw",
    "RotationLaw",
    "GripperLaw",
    "LAWS",
    "law_for",
]

TRANSLATION, ROTATION, GRIPPER = "translation", "rotation", "gripper"


class Law:
    """One law over a group of envs (module docstring).

    Class attributes: ``variant`` (the key in :data:`LAWS`), ``output`` ("translation",
    "rotation" or "gripper": which composition chain it feeds), ``uses_keypoint`` /
    ``uses_axis`` (gathers the keypoint index / the signed candidate axis), ``needs_force``
    (reads the EE force), ``gains`` / ``vector_gains`` (the ``ControllerSpec.gains`` fields it gathers,
    as attributes of the same name: :meth:`param` / :meth:`column`).

    Args:
        rows: ``slice(None)`` or an (n,) long tensor of env indices.
        specs: the controllers of those envs, in ``rows`` order.
        device: torch device of the env's tensors.
    """

    variant: ClassVar[str]
    output: ClassVar[str] = TRANSLATION
    uses_keypoint: ClassVar[bool] = False
    uses_axis: ClassVar[bool] = True
    needs_force: ClassVar[bool] = False
    gains: ClassVar[tuple[str, ...]] = ()
    vector_gains: ClassVar[tuple[str, ...]] = ()

    def __init__(self, rows, specs: list[ControllerSpec], device):
        self.rows = rows
        self.device = device
        self.uniform = len({id(s) for s in specs}) == 1
        self._specs = specs
        if self.uses_keypoint:
            self.keypoint = self.param(lambda s: s.keypoint, torch.long)
        if self.uses_axis:
            self.slot = self.param(lambda s: s.axis.slot, torch.long)
            self.sign = self.column(lambda s: float(s.axis.sign))
        for name in self.gains:
            setattr(self, name, self.param(lambda s, name=name: getattr(s.gains, name)))
        for name in self.vector_gains:
            setattr(self, name, self.column(lambda s, name=name: getattr(s.gains, name)))

    # ------------------------------------------------------------------ parameters
    def param(self, fn: Callable[[ControllerSpec], float], dtype=torch.float32):
        """``fn`` of the group's controllers: a Python scalar when uniform, else an (n,) tensor."""
        if self.uniform:
            return fn(self._specs[0])
        return torch.tensor([fn(s) for s in self._specs], dtype=dtype, device=self.device)

    def column(self, fn: Callable[[ControllerSpec], float]):
        """:meth:`param` with a trailing dimension ((n, 1)) for gains that multiply (n, 3) vectors."""
        p = self.param(fn)
        return p if self.uniform else p.unsqueeze(-1)

    # ------------------------------------------------------------------ inputs
    def target(self, targets) -> torch.Tensor:
        """(n, 3) the controllers' keypoints, m, base frame."""
        return targets.keypoints[self.rows, self.keypoint]

    def axis(self, targets) -> torch.Tensor:
        """(n, 3) the controllers' signed candidate axes (columns of ``targets.axes``), base frame."""
        a = targets.axes[self.rows, :, self.slot].contiguous()
        return a if (self.uniform and self.sign == 1.0) else a * self.sign

    def scaled(self, d: torch.Tensor, gain) -> torch.Tensor:
        return d if (self.uniform and gain == 1.0) else d * gain

    def evaluate(self, state, targets) -> tuple[torch.Tensor, torch.Tensor]:
        """``(δ, axis)`` for the group's envs, (n, 3) each (module docstring)."""
        raise NotImplementedError


class PositionErrorLaw(Law):
    """``pos(err)@kp<k>``: δx = k_p (x_d − x_c) along the error axis."""

    variant = "pos_err"
    uses_keypoint = True
    uses_axis = False
    vector_gains = ("k_p",)

    def evaluate(self, state, targets):
        d, axis = position_attractor(state.position[self.rows], self.target(targets), None)
        return self.scaled(d, self.k_p), axis


class PositionAxisLaw(PositionErrorLaw):
    """``pos(a)@kp<k>``: δx = k_p P(a)(x_d − x_c) along a fixed candidate axis."""

    variant = "pos_axis"
    uses_axis = True

    def evaluate(self, state, targets):
        d, axis = position_attractor(state.position[self.rows], self.target(targets), self.axis(targets))
        return self.scaled(d, self.k_p), axis


class CurlLaw(Law):
    """``curl(a)@kp<k>``: circles the EE right-handed about the line through the keypoint along a."""

    variant = "curl"
    uses_keypoint = True
    gains = ("curl_speed",)

    def center(self, targets) -> torch.Tensor:
        return self.target(targets)

    def evaluate(self, state, targets):
        return curl_attractor(state.position[self.rows], self.center(targets), self.axis(targets), self.curl_speed)


class CurlOriginLaw(CurlLaw):
    """``curl(a)``: the curl about the line through the object frame's origin (no keypoint)."""

    variant = "curl_origin"
    uses_keypoint = False

    def center(self, targets) -> torch.Tensor:
        if targets.origin is None:
            raise ValueError("a keypoint-free curl attractor circles the object frame's origin, but the targets have none "
                             "(the env needs object_pose_matrix())")
        return targets.origin[self.rows]


class ForceLaw(Law):
    """``force(a)``: admittance toward the target force f_d·a."""

    variant = "force"
    needs_force = True
    gains = ("f_d", "k_f")

    def evaluate(self, state, targets):
        d, axis, _ = force_admittance(state.force[self.rows], self.f_d, self.axis(targets), self.k_f)
        return d, axis


class ForceAttractorLaw(ForceLaw):
    """``force(a)@kp<k>``: f_d along ±a toward the keypoint's plane, fading within ``force_band``."""

    variant = "force_kp"
    uses_keypoint = True
    vector_gains = ("force_band",)

    def evaluate(self, state, targets):
        rows = self.rows
        return force_attractor(state.position[rows], self.target(targets), state.force[rows], self.f_d, self.axis(targets),
                               self.k_f, self.force_band)


class RotationLaw(Law):
    """``rot(u_ee->a)``: δR turning the EE axis u onto the candidate axis a, scaled by k_r.
    Its "axis" output is δR itself (the composition normalises it)."""

    variant = "rot"
    output = ROTATION
    vector_gains = ("k_r",)

    def __init__(self, rows, specs, device):
        super().__init__(rows, specs, device)
        chosen = specs[:1] if self.uniform else specs
        unit = [[float(s.ee_axis.sign) if j == s.ee_axis.index else 0.0 for j in range(3)] for s in chosen]
        self.ee_axis = torch.tensor(unit, device=device)  # (1, 3) when uniform, else (n, 3), EE frame

    def evaluate(self, state, targets):
        R = state.rotation[self.rows]
        ee = self.ee_axis.expand(R.shape[0], 3) if self.ee_axis.shape[0] == 1 else self.ee_axis
        d = self.scaled(rotation_alignment(R, ee, self.axis(targets)), self.k_r)
        return d, d


class GripperLaw(Law):
    """``gripper(open|close)``: no motion; the plan reads :attr:`values`, the targets of the
    group's envs (``GRIPPER_OPEN`` / ``GRIPPER_CLOSED``), which then persist."""

    variant = "gripper"
    output = GRIPPER
    uses_axis = False

    def __init__(self, rows, specs, device):
        super().__init__(rows, specs, device)
        self.values = [s.gripper for s in specs]


LAWS: dict[str, type[Law]] = {
    law.variant: law
    for law in (PositionErrorLaw, PositionAxisLaw, CurlLaw, CurlOriginLaw, ForceLaw, ForceAttractorLaw, RotationLaw, GripperLaw)
}
"""Law class by :attr:`ControllerSpec.variant <tac_maniskill.controllers.specs.ControllerSpec.variant>`."""


def law_for(spec: ControllerSpec) -> type[Law]:
    """The law class that evaluates ``spec``."""
    return LAWS[spec.variant]
