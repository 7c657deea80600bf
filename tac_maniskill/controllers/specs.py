"""Task-axes controllers as data, and their batched evaluation.

A controller is a frozen :class:`ControllerSpec`: a kind, an optional keypoint target (an index
``kp<i>`` into the keypoints a provider returns), an optional signed candidate axis, gains, and
a readable name such as ``force(-z_obj)`` or ``pos(err)@kp2``. Sets of them
(:class:`ControllerSet`) are built by ``tac_maniskill.controllers.sets``. The maths is the one
of ``tac_maniskill.controllers.math``; this module only decides which law gets which inputs.

Frames and units: everything is evaluated in the robot base frame (positions in metres, forces
in newtons, rotations as axis-angle vectors in radians). The *candidate axes* are six unit
vectors per env, the world axes ``x_w, y_w, z_w`` and the object axes ``x_obj, y_obj, z_obj``
(the columns of the env's ``object_axes()``), both expressed in the base frame; ``x_ee, y_ee,
z_ee`` are the EE (TCP) frame's axes, used as the EE axis ``u`` of rotation controllers.

Kinds and names (``a`` a signed candidate axis, ``k`` a keypoint index):

==========================  ==============================================================
``pos(err)@kp<k>``          position attractor along the error axis: δx = k_p (x_d − x_c)
``pos(a)@kp<k>``            position attractor along a fixed axis: δx = k_p P(a)(x_d − x_c)
``force(a)``                force controller: admittance toward the target force f_d·a
``force(a)@kp<k>``          force attractor: target force f_d·sat(a·(x_d − x_c)/band)·a, i.e.
                            f_d along ±a *toward the keypoint's plane*, fading to zero within
                            ``force_band`` of it (no chatter at the plane); in free space it
                            moves the EE to that plane at k_f·f_d per step, in contact it
                            pushes with up to f_d
``curl(a)@kp<k>``           curl attractor: circles the EE right-handed about the line
                            through the keypoint along a, ``curl_speed`` metres per step
``rot(u_ee->a)``            rotation controller aligning the EE axis u (e.g. ``z_ee``) with a
``gripper(open|close)``     sets the gripper target, which then persists
==========================  ==============================================================

Each control step the chosen controllers of every priority level are evaluated; translations
are composed by :func:`~tac_maniskill.controllers.math.null_space_compose` over the levels
that produce a translation, rotations over the levels that produce a rotation (a level that
produces neither motion constrains nothing, so leaving it out of a chain is exact). Only the
active controllers are evaluated, grouped by law so that a batch of envs with different
choices costs one vectorised evaluation per law and level (:class:`ControllerPlan`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Iterable, Iterator, Optional, Sequence

import numpy as np
import torch

from tac_maniskill.controllers.action import GRIPPER_CLOSED, GRIPPER_OPEN
from tac_maniskill.controllers.math import (
    curl_attractor,
    force_admittance,
    null_space_compose,
    position_attractor,
    rotation_alignment,
)

__all__ = [
    "Kind",
    "Axis",
    "Gains",
    "ControllerSpec",
    "ControllerSet",
    "EEState",
    "Targets",
    "ControllerPlan",
    "candidate_axes",
    "NONE_NAME",
]

NONE_NAME = "none"
"""Name reported for an empty priority level."""

_LETTERS = "xyz"
_FRAMES = ("w", "obj", "ee")


class Kind(str, Enum):
    """Controller kinds; the value is the name prefix."""

    POSITION = "pos"
    CURL = "curl"
    FORCE = "force"
    ROTATION = "rot"
    GRIPPER = "gripper"


@dataclass(frozen=True)
class Axis:
    """A signed axis: ``frame`` "w" (world), "obj" (object) or "ee" (EE/TCP frame), ``index``
    0/1/2 for x/y/z, ``sign`` ±1. Its label is e.g. ``x_w``, ``-z_obj``, ``y_ee``."""

    frame: str
    index: int
    sign: int = 1

    def __post_init__(self):
        if self.frame not in _FRAMES:
            raise ValueError(f"axis frame {self.frame!r}: allowed {list(_FRAMES)}")
        if self.index not in (0, 1, 2):
            raise ValueError(f"axis index {self.index!r}: allowed 0, 1, 2 (x, y, z)")
        if self.sign not in (1, -1):
            raise ValueError(f"axis sign {self.sign!r}: allowed +1 or -1")

    @property
    def label(self) -> str:
        return f"{'-' if self.sign < 0 else ''}{_LETTERS[self.index]}_{self.frame}"

    @property
    def slot(self) -> int:
        """Row of this (unsigned) axis in the candidate-axes table: world 0–2, object 3–5."""
        if self.frame == "ee":
            raise ValueError(f"{self.label} is an EE axis, not a candidate axis")
        return self.index + (3 if self.frame == "obj" else 0)

    def __neg__(self) -> "Axis":
        return replace(self, sign=-self.sign)

    def __str__(self) -> str:
        return self.label


WORLD_AXES = tuple(Axis("w", i) for i in range(3))
OBJECT_AXES = tuple(Axis("obj", i) for i in range(3))
EE_AXES = tuple(Axis("ee", i) for i in range(3))


@dataclass(frozen=True)
class Gains:
    """Fixed controller gains (the paper learns targets and axes, not gains).

    Attributes:
        k_p: position attractors: fraction of the projected error commanded per control step.
        f_d: force controllers and attractors: target force magnitude, N.
        k_f: admittance gain, m per N per control step (free-space speed k_f·f_d per step).
            The Panda under ``pd_ee_delta_pose`` presses a rigid surface with ~4.7 kN/m per
            metre of commanded offset, so the law is stable for k_f < ~2e-4 and then settles
            at a contact force of f_d·k_f·K/(1 + k_f·K) (0.41·f_d at the default).
        force_band: force attractors: distance to the keypoint's plane over which the target
            force ramps from f_d to zero, m.
        curl_speed: curl attractors: arc length per control step, m.
        k_r: rotation controllers: fraction of the alignment angle commanded per control step.

    The commanded motion is further capped per control step by
    :class:`~tac_maniskill.controllers.action.EEActionConfig` (5 cm, 0.1 rad by default); the
    arm achieves about 0.4 of a command per step.
    """

    k_p: float = 1.0
    f_d: float = 40.0
    k_f: float = 1.5e-4
    force_band: float = 0.02
    curl_speed: float = 0.015
    k_r: float = 1.0


@dataclass(frozen=True)
class ControllerSpec:
    """One task-axes controller as data (see the module docstring for the kinds).

    Attributes:
        kind: the law.
        keypoint: index of the target keypoint, or None (force controllers without a
            position, rotation, gripper).
        axis: the candidate axis (world or object frame): the fixed axis of a position
            attractor (None = error axis), the force axis, the curl axis, the rotation target.
        ee_axis: rotation controllers: the EE axis ``u`` aligned with ``axis``.
        gripper: gripper controllers: the target, ``GRIPPER_OPEN`` or ``GRIPPER_CLOSED``.
        gains: fixed gains.
    """

    kind: Kind
    keypoint: Optional[int] = None
    axis: Optional[Axis] = None
    ee_axis: Optional[Axis] = None
    gripper: Optional[float] = None
    gains: Gains = field(default_factory=Gains)

    def __post_init__(self):
        object.__setattr__(self, "kind", Kind(self.kind))
        k, kp, ax = self.kind, self.keypoint, self.axis
        if kp is not None and (isinstance(kp, bool) or not isinstance(kp, (int, np.integer)) or kp < 0):
            raise ValueError(f"keypoint={kp!r}: expected None or an index >= 0")
        if ax is not None and ax.frame == "ee":
            raise ValueError(f"axis {ax.label} must be a world or object axis")
        needs = {
            Kind.POSITION: dict(keypoint=True, ee_axis=False, gripper=False),
            Kind.CURL: dict(axis=True, ee_axis=False, gripper=False),  # no keypoint: the object origin
            Kind.FORCE: dict(axis=True, ee_axis=False, gripper=False),
            Kind.ROTATION: dict(keypoint=False, axis=True, ee_axis=True, gripper=False),
            Kind.GRIPPER: dict(keypoint=False, axis=False, ee_axis=False, gripper=True),
        }[k]
        for attr, required in needs.items():
            present = getattr(self, attr) is not None
            if present != required:
                raise ValueError(f"a {k.value} controller {'needs' if required else 'takes no'} {attr} (got {getattr(self, attr)!r})")
        if k is Kind.ROTATION and self.ee_axis.frame != "ee":
            raise ValueError(f"ee_axis {self.ee_axis.label} must be an EE axis (x_ee, y_ee, z_ee)")
        if k is Kind.GRIPPER and self.gripper not in (GRIPPER_OPEN, GRIPPER_CLOSED):
            raise ValueError(f"gripper={self.gripper!r}: allowed {GRIPPER_OPEN} (open) or {GRIPPER_CLOSED} (close)")
        # the sign is meaningless for a projection and for an attractor toward a keypoint:
        # one canonical spelling keeps names unique
        if ax is not None and ax.sign < 0 and (k is Kind.POSITION or (k is Kind.FORCE and kp is not None)):
            raise ValueError(f"{k.value} controller toward a keypoint: the axis sign is irrelevant, use {(-ax).label}")

    @property
    def variant(self) -> str:
        """The law this controller evaluates with (its kind, split by keypoint/axis use)."""
        if self.kind is Kind.POSITION:
            return "pos_err" if self.axis is None else "pos_axis"
        if self.kind is Kind.FORCE:
            return "force" if self.keypoint is None else "force_kp"
        if self.kind is Kind.CURL:
            return "curl" if self.keypoint is not None else "curl_origin"
        return self.kind.value

    @property
    def name(self) -> str:
        k = self.kind
        if k is Kind.GRIPPER:
            return f"gripper({'open' if self.gripper == GRIPPER_OPEN else 'close'})"
        if k is Kind.ROTATION:
            return f"rot({self.ee_axis.label}->{self.axis.label})"
        arg = "err" if self.axis is None else self.axis.label
        at = "" if self.keypoint is None else f"@kp{self.keypoint}"
        return f"{k.value}({arg}){at}"

    @property
    def translates(self) -> bool:
        return self.kind in (Kind.POSITION, Kind.CURL, Kind.FORCE)

    @property
    def rotates(self) -> bool:
        return self.kind is Kind.ROTATION

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class ControllerSet:
    """An ordered, named list of controllers for one task; the policy's action indexes it.

    Attributes:
        name: "manual", "keypoints", "keypoints+axes" or "custom".
        task: the env's task key ("button_press", "block_tumble", "door_open").
        controllers: the controllers, in action-index order.
        num_keypoints: how many keypoints the targets index (``kp0 … kp{K-1}``).
        ground_truth_targets: the targets are the env's ground-truth semantic points whatever
            keypoint provider the wrapper is given (TAC (Manual)).
        default_gripper: gripper target at reset (it persists until a gripper controller acts).
        refresh: the task's keypoint refresh schedule (see ``keypoints.provider``).
    """

    name: str
    task: str
    controllers: tuple[ControllerSpec, ...]
    num_keypoints: int
    ground_truth_targets: bool = False
    default_gripper: float = GRIPPER_CLOSED
    refresh: str = "reset"

    def __post_init__(self):
        object.__setattr__(self, "controllers", tuple(self.controllers))
        if not self.controllers:
            raise ValueError("a controller set needs at least one controller")
        names = [c.name for c in self.controllers]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"controller names must be unique; repeated: {dupes}")
        for c in self.controllers:
            if c.keypoint is not None and c.keypoint >= self.num_keypoints:
                raise ValueError(f"{c.name} targets kp{c.keypoint} but the set has {self.num_keypoints} keypoints")

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.controllers]

    def __len__(self) -> int:
        return len(self.controllers)

    def __iter__(self) -> Iterator[ControllerSpec]:
        return iter(self.controllers)

    def __getitem__(self, i: int) -> ControllerSpec:
        return self.controllers[i]

    def index(self, name: str) -> int:
        """Action index of the controller called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise ValueError(f"unknown controller {name!r} in the {self.name} set of {self.task}; valid names: {self.names}") from None

    def indices(self, names: Iterable[Optional[str]]) -> list[int]:
        """Action indices of ``names``; None or ``"none"`` maps to ``len(self)`` (empty level)."""
        return [len(self) if n is None or n == NONE_NAME else self.index(n) for n in names]


# ----------------------------------------------------------------------------- evaluation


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


@dataclass
class Targets:
    """What the controller targets are read from, in the robot base frame.

    Attributes:
        keypoints: (B, K, 3) keypoints, m.
        axes: (B, 6, 3) candidate axes as rows: world x, y, z, then object x, y, z (unit).
        origin: (B, 3) origin of the object frame (the frame of the object axes), m, or None
            when the env has no object pose; the centre of keypoint-free curl attractors.
    """

    keypoints: torch.Tensor
    axes: torch.Tensor
    origin: Optional[torch.Tensor] = None


def candidate_axes(object_axes: torch.Tensor) -> torch.Tensor:
    """The (B, 6, 3) candidate-axes table from (B, 3, 3) object axes given as *columns*
    (``object_axes()`` convention), both in the base frame: rows world x, y, z, object x, y, z."""
    eye = torch.eye(3, dtype=object_axes.dtype, device=object_axes.device).expand(object_axes.shape[0], 3, 3)
    return torch.cat([eye, object_axes.transpose(1, 2)], dim=1)


class _Group:
    """The items of one priority level that use one law, with their gathered parameters.

    ``rows`` is ``slice(None)`` when every env runs the same controller at this level (then
    the parameters are Python scalars), else a (n,) tensor of env indices with (n,)-shaped
    parameter tensors.
    """

    def __init__(self, variant: str, rows, specs: list[ControllerSpec], device):
        self.variant = variant
        self.rows = rows
        uniform = len({id(s) for s in specs}) == 1
        s0 = specs[0]

        def param(fn, dtype=torch.float32):
            if uniform:
                return fn(s0)
            return torch.tensor([fn(s) for s in specs], dtype=dtype, device=device)

        def column(fn):  # gains that multiply (n, 3) vectors need a trailing dimension
            p = param(fn)
            return p if uniform else p.unsqueeze(-1)

        if variant in ("pos_err", "pos_axis", "force_kp", "curl"):
            self.keypoint = param(lambda s: s.keypoint, torch.long)
        if variant != "pos_err":
            self.slot = param(lambda s: s.axis.slot, torch.long)
            self.sign = column(lambda s: float(s.axis.sign))
        if variant in ("pos_err", "pos_axis"):
            self.k_p = column(lambda s: s.gains.k_p)
        if variant in ("force", "force_kp"):
            self.f_d = param(lambda s: s.gains.f_d)
            self.k_f = param(lambda s: s.gains.k_f)
        if variant == "force_kp":
            self.band = column(lambda s: s.gains.force_band)
        if variant in ("curl", "curl_origin"):
            self.speed = param(lambda s: s.gains.curl_speed)
        if variant == "rot":
            unit = [[float(s.ee_axis.sign) if j == s.ee_axis.index else 0.0 for j in range(3)] for s in specs[: 1 if uniform else None]]
            self.ee_axis = torch.tensor(unit, device=device)  # (1, 3) when uniform, else (n, 3)
            self.k_r = column(lambda s: s.gains.k_r)
        self.uniform = uniform

    def _target(self, targets: Targets) -> torch.Tensor:
        return targets.keypoints[self.rows, self.keypoint]

    def _axis(self, targets: Targets) -> torch.Tensor:
        a = targets.axes[self.rows, self.slot]
        return a if (self.uniform and self.sign == 1.0) else a * self.sign

    def _scaled(self, d: torch.Tensor, gain) -> torch.Tensor:
        return d if (self.uniform and gain == 1.0) else d * gain

    def evaluate(self, state: EEState, targets: Targets) -> tuple[torch.Tensor, torch.Tensor]:
        """(δx or δR, axis) for the group's items: (n, 3) each. For rotations the axis is
        unused (the composition takes the normalised δR)."""
        v, rows = self.variant, self.rows
        if v == "rot":
            R = state.rotation[rows]
            ee = self.ee_axis.expand(R.shape[0], 3) if self.ee_axis.shape[0] == 1 else self.ee_axis
            d = self._scaled(rotation_alignment(R, ee, self._axis(targets)), self.k_r)
            return d, d
        x = state.position[rows]
        if v == "pos_err":
            d, axis = position_attractor(x, self._target(targets), None)
            return self._scaled(d, self.k_p), axis
        if v == "pos_axis":
            d, axis = position_attractor(x, self._target(targets), self._axis(targets))
            return self._scaled(d, self.k_p), axis
        if v == "curl":
            return curl_attractor(x, self._target(targets), self._axis(targets), self.speed)
        if v == "curl_origin":
            if targets.origin is None:
                raise ValueError("a keypoint-free curl attractor circles the object frame's origin, but the targets have none "
                                 "(the env needs object_pose_matrix())")
            return curl_attractor(x, targets.origin[rows], self._axis(targets), self.speed)
        u = self._axis(targets)
        f = state.force[rows]
        if v == "force":
            d, axis, _ = force_admittance(f, self.f_d, u, self.k_f)
            return d, axis
        # force attractor: f_d toward the keypoint's plane along u, saturated within the band
        dist = ((self._target(targets) - x) * u).sum(-1, keepdim=True)
        magnitude = self.f_d * (dist / self.band).clamp(-1.0, 1.0).squeeze(-1)
        d, axis, _ = force_admittance(f, magnitude, u, self.k_f)
        return d, axis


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
        self.trans_levels: list[list[_Group]] = []
        self.rot_levels: list[list[_Group]] = []
        gripper: dict[int, float] = {}  # env -> target of its highest-priority gripper controller
        self.needs_rotation = self.needs_force = self.needs_targets = False
        for level in range(levels):
            column = indices[:, level]
            trans, rot = [], []
            by_variant: dict[str, list[int]] = {}
            for b, c in enumerate(column.tolist()):
                if c < n:
                    by_variant.setdefault(controllers[c].variant, []).append(b)
            for variant, envs in by_variant.items():
                specs = [controllers[c] for c in column[envs].tolist()]
                rows = slice(None) if len(envs) == batch and len({id(s) for s in specs}) == 1 else torch.as_tensor(envs, device=device)
                if variant == "gripper":
                    for b, s in zip(envs, specs):
                        gripper.setdefault(b, s.gripper)
                    continue
                group = _Group(variant, rows, specs, device)
                (rot if variant == "rot" else trans).append(group)
                self.needs_rotation |= variant == "rot"
                self.needs_force |= variant in ("force", "force_kp")
                self.needs_targets = True
            if trans:
                self.trans_levels.append(trans)
            if rot:
                self.rot_levels.append(rot)
        self._grip_rows = torch.as_tensor(list(gripper), dtype=torch.long, device=device) if gripper else None
        self._grip_vals = torch.as_tensor(list(gripper.values()), dtype=torch.float32, device=device) if gripper else None
        self._zeros = None

    def _level_output(self, groups: list[_Group], state: EEState, targets: Targets):
        if len(groups) == 1 and isinstance(groups[0].rows, slice):
            return groups[0].evaluate(state, targets)
        out = torch.zeros(self.batch, 3, dtype=state.position.dtype, device=state.position.device)
        axes = torch.zeros_like(out)
        for g in groups:
            d, a = g.evaluate(state, targets)
            out[g.rows] = d
            axes[g.rows] = a
        return out, axes

    def apply_gripper(self, command: torch.Tensor) -> None:
        """Write the plan's gripper targets into ``command`` (B, 1), in place."""
        if self._grip_rows is not None:
            command[self._grip_rows, 0] = self._grip_vals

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
