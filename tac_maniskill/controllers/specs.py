"""Task-axes controllers as data.

A controller is a frozen :class:`ControllerSpec`: a kind, an optional keypoint target (an index
``kp<i>`` into the keypoints a provider returns), an optional signed candidate axis, gains, and
a readable name such as ``force(-z_obj)`` or ``pos(err)@kp2``. Sets of them
(:class:`ControllerSet`) are built by ``tac_maniskill.controllers.sets``. The maths is the one
of ``tac_maniskill.controllers.math``.

Frames and units: everything is evaluated in the robot base frame (positions in metres, forces
in newtons, rotations as axis-angle vectors in radians). The *candidate axes* are six unit
vectors per env, the world axes ``x_w, y_w, z_w`` and the object axes ``x_obj, y_obj, z_obj``
(the columns of the env's ``object_axes()``), both expressed in the base frame and kept as the
columns of a (B, 3, 6) table (``controllers.plan.candidate_axes``); ``x_ee, y_ee,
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

Each controller's law is one of the classes of ``tac_maniskill.controllers.laws``, picked by
its :attr:`ControllerSpec.variant` from the table there; ``tac_maniskill.controllers.plan``
evaluates and composes the chosen controllers every control step.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Iterable, Iterator, Optional

import numpy as np

from tac_maniskill.controllers.action import GRIPPER_CLOSED, GRIPPER_OPEN

__all__ = [
    "Kind",
    "Axis",
    "Gains",
    "ControllerSpec",
    "ControllerSet",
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
        """Column of this (unsigned) axis in the (B, 3, 6) candidate-axes table: world 0–2, object 3–5."""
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


_VARIANTS = {  # (kind, has a keypoint, has an axis) -> law; __post_init__ allows only these
    (Kind.POSITION, True, False): "pos_err",
    (Kind.POSITION, True, True): "pos_axis",
    (Kind.CURL, True, True): "curl",
    (Kind.CURL, False, True): "curl_origin",
    (Kind.FORCE, False, True): "force",
    (Kind.FORCE, True, True): "force_kp",
    (Kind.ROTATION, False, True): "rot",
    (Kind.GRIPPER, False, False): "gripper",
}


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
        """The law this controller evaluates with (its kind, split by keypoint / axis use): the
        key of its class in ``controllers.laws.LAWS``."""
        return _VARIANTS[self.kind, self.keypoint is not None, self.axis is not None]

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


_MOVED = ("EEState", "Targets", "ControllerPlan", "candidate_axes")


def __getattr__(name):
    # deprecated location (one release): the evaluation moved to controllers.plan
    if name in _MOVED:
        from tac_maniskill.controllers import plan

        return getattr(plan, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
